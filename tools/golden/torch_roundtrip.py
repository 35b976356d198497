"""PyTorch -> gea -> PyTorch: the round trip of tools/torch/gea_tokenizer.py.

Run from the repository root:  /usr/bin/python3 tools/golden/torch_roundtrip.py [--gea-test BIN]

Step 1 (always): a small GeaTokenizer of three embodiments (min-max with a
pass-through gripper, mean/std, none) is trained for 5 steps in PyTorch
(AdamW + EMA codebooks, mixed batches) and written with save_gea() to
tests/data/torch_tokenizer.safetensors; its ids, decoded actions and losses on
fresh actions go to tests/data/torch_tokenizer_expected.safetensors. The same
weights are also written as a plain state_dict (no gea.config, no EMA state:
torch_state_dict.safetensors) and with a gea.config that gives only the
fields that differ from GEA's defaults (torch_partial_config.safetensors).
The C++ tests (tests/data_formats/test_torch_roundtrip.cpp) load them and
check gea reproduces PyTorch.

Step 2 (with --gea-test, the path of the built test_data_formats): runs the
C++ round-trip test, which saves the checkpoint gea loaded back to a file,
then loads that file with load_gea() and checks PyTorch gets the same tensors,
ids and decoded actions again.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "torch"))
sys.path.insert(0, HERE)
import gea_tokenizer as gt  # noqa: E402
import safetensors_io  # noqa: E402

OUT = os.path.join(HERE, "..", "..", "tests", "data")
DIMS = {"arm7": 7, "nav2": 2, "grid3": 3}


def make_model():
    torch.manual_seed(1313)
    g = torch.Generator().manual_seed(1313)
    low = [-0.5] * 6 + [-1.0]
    high = [0.5] * 6 + [1.0]
    config = gt.gea_config(hidden=32, layers=3, latent=8, activation="silu",
                           rvq={"codebook_size": 16, "beta": 0.5},
                           embodiments=[gt.embodiment("arm7", 7, gt.min_max(low, high, passthrough=[6])),
                                        gt.embodiment("nav2", 2, gt.mean_std([0.1, -0.2], [0.5, 2.0])),
                                        gt.embodiment("grid3", 3)])
    model = gt.GeaTokenizer(config)
    model.set_codebooks(torch.randn(2, 16, 8, generator=g) * 0.5)
    return model, g


def actions(name, n, g):
    if name == "arm7":
        a = (torch.rand(n, 7, generator=g) * 1.2 - 0.6)
        a[:, 6] = torch.where(torch.rand(n, generator=g) < 0.5, -1.0, 1.0)
        return a
    if name == "nav2":
        return torch.randn(n, 2, generator=g) * torch.tensor([0.5, 2.0]) + torch.tensor([0.1, -0.2])
    return torch.rand(n, 3, generator=g) * 2 - 1


def step1():
    model, g = make_model()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.01)
    for _ in range(5):
        batch = {name: actions(name, 12, g) for name in DIMS}
        loss, stats = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        model.ema_update(stats)
    model.save_gea(os.path.join(OUT, "torch_tokenizer.safetensors"))
    plain = {k: v.detach().float().contiguous() for k, v in model.state_dict().items() if not k.startswith("rvq.ema_")}
    safetensors_io.save(os.path.join(OUT, "torch_state_dict.safetensors"), plain)
    partial = {"hidden": 32, "layers": 3, "latent": 8, "activation": "silu",
               "rvq": {"codebook_size": 16, "beta": 0.5}, "embodiments": model.config["embodiments"]}
    safetensors_io.save(os.path.join(OUT, "torch_partial_config.safetensors"), plain,
                        {"gea.config": json.dumps(partial)})

    expected = {}
    mixed = {}
    for name in DIMS:
        a = actions(name, 9, g)
        ids = model.encode(a, name)
        expected[f"{name}.actions"] = a
        expected[f"{name}.ids"] = ids.to(torch.int32)
        expected[f"{name}.decoded"] = model.decode(ids, name)
        mixed[name] = a
    with torch.no_grad():
        _, stats = model.loss(mixed)
    # Losses of the mixed batch (rows of arm7, nav2, grid3 in that order), in normalised units.
    expected["mixed.reconstruction_mse"] = torch.tensor([float(stats["reconstruction_mse"])], dtype=torch.float64)
    expected["mixed.commitment"] = torch.tensor([float(stats["commitment"])], dtype=torch.float64)
    safetensors_io.save(os.path.join(OUT, "torch_tokenizer_expected.safetensors"), expected,
                        {"source": "tools/golden/torch_roundtrip.py"})
    print("wrote", os.path.normpath(os.path.join(OUT, "torch_tokenizer*.safetensors")))
    return model, expected


def step2(model, expected, gea_test):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "from_gea.safetensors")
        env = dict(os.environ, GEA_TORCH_ROUNDTRIP_OUT=path)
        subprocess.run([gea_test, "[torch]"], check=True, env=env, stdout=subprocess.DEVNULL)
        back = gt.load_gea(path)
    for name, value in model.state_dict().items():
        if not torch.equal(value, back.state_dict()[name]):
            raise SystemExit(f"round trip: {name} changed through gea")
    def canonical(c):  # gea keeps embodiments sorted by name
        return dict(c, embodiments=sorted(c["embodiments"], key=lambda e: e["name"]))

    if canonical(back.config) != canonical(model.config):
        raise SystemExit("round trip: the config changed through gea")
    for name in DIMS:
        ids = back.encode(expected[f"{name}.actions"], name)
        if not torch.equal(ids.to(torch.int32), expected[f"{name}.ids"]):
            raise SystemExit(f"round trip: {name} ids differ after gea")
        if not torch.equal(back.decode(ids, name), expected[f"{name}.decoded"]):
            raise SystemExit(f"round trip: {name} decoded actions differ after gea")
    print("round trip PyTorch -> gea -> PyTorch: every tensor, the config, ids and decoded actions identical")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--gea-test", help="path of the built test_data_formats, to close the loop through gea")
    args = ap.parse_args()
    model, expected = step1()
    if args.gea_test:
        step2(model, expected, args.gea_test)
