"""Golden fixtures for gea's numeric core: MLP forward/backward and AdamW.

Run from the repository root:  /usr/bin/python3 tools/golden/core.py
(PyTorch from Debian's python3-torch.) Writes tests/data/mlp_<activation>.safetensors
and tests/data/adamw_trajectory.safetensors.
"""
import math
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")
WIDTHS = [5, 16, 12, 3]
BATCH = 8

ACTIVATIONS = {
    "identity": lambda x: x,
    "relu": torch.relu,
    "gelu": lambda x: torch.nn.functional.gelu(x),
    "gelu_tanh": lambda x: torch.nn.functional.gelu(x, approximate="tanh"),
    "silu": torch.nn.functional.silu,
    "tanh": torch.tanh,
}


def mlp_fixture(name, act, seed):
    g = torch.Generator().manual_seed(seed)
    layers32 = []
    for i in range(len(WIDTHS) - 1):
        bound = 1.0 / math.sqrt(WIDTHS[i])
        w = (torch.rand(WIDTHS[i + 1], WIDTHS[i], generator=g) * 2 - 1) * bound
        b = (torch.rand(WIDTHS[i + 1], generator=g) * 2 - 1) * bound
        layers32.append((w, b))
    x32 = torch.randn(BATCH, WIDTHS[0], generator=g) * 1.5
    dy32 = torch.randn(BATCH, WIDTHS[-1], generator=g)
    out = {}
    for tag, dtype in (("f32", torch.float32), ("f64", torch.float64)):
        params = []
        for w, b in layers32:
            params.append((w.to(dtype).clone().requires_grad_(True), b.to(dtype).clone().requires_grad_(True)))
        x = x32.to(dtype).clone().requires_grad_(True)
        h = x
        for i, (w, b) in enumerate(params):
            h = torch.nn.functional.linear(h, w, b)
            if i + 1 < len(params):
                h = act(h)
        (h * dy32.to(dtype)).sum().backward()
        out[f"{tag}.x"] = x.detach()
        out[f"{tag}.dy"] = dy32.to(dtype)
        out[f"{tag}.y"] = h.detach()
        out[f"{tag}.dx"] = x.grad
        for i, (w, b) in enumerate(params):
            out[f"{tag}.layers.{i}.weight"] = w.detach()
            out[f"{tag}.layers.{i}.bias"] = b.detach()
            out[f"{tag}.layers.{i}.weight.grad"] = w.grad
            out[f"{tag}.layers.{i}.bias.grad"] = b.grad
    safetensors_io.save(os.path.join(OUT, f"mlp_{name}.safetensors"), out,
                        {"widths": ",".join(map(str, WIDTHS)), "activation": name})


def cosine_warmup(warmup, total):
    # transformers.get_cosine_schedule_with_warmup, num_cycles = 0.5
    def f(step):
        if step < warmup:
            return step / max(1, warmup)
        progress = (step - warmup) / max(1, total - warmup)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * 0.5 * 2.0 * progress)))
    return f


def adamw_fixture():
    g = torch.Generator().manual_seed(1234)
    steps, n_decay, n_plain = 10, 24, 8
    p_decay = torch.nn.Parameter(torch.randn(n_decay, generator=g))
    p_plain = torch.nn.Parameter(torch.randn(n_plain, generator=g))
    peak, wd = 3e-2, 0.1
    opt = torch.optim.AdamW([{"params": [p_decay], "weight_decay": wd},
                             {"params": [p_plain], "weight_decay": 0.0}],
                            lr=peak, betas=(0.9, 0.999), eps=1e-8, foreach=False)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_warmup(2, steps))
    init = torch.cat([p_decay.detach(), p_plain.detach()]).clone()
    grads, after, lrs = [], [], []
    for _ in range(steps):
        gr = torch.randn(n_decay + n_plain, generator=g) * 0.5
        p_decay.grad = gr[:n_decay].clone()
        p_plain.grad = gr[n_decay:].clone()
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
        grads.append(gr)
        after.append(torch.cat([p_decay.detach(), p_plain.detach()]).clone())
    safetensors_io.save(os.path.join(OUT, "adamw_trajectory.safetensors"), {
        "init": init, "grads": torch.stack(grads), "params": torch.stack(after),
        "lr": torch.tensor(lrs, dtype=torch.float64),
    }, {"peak_lr": str(peak), "weight_decay": str(wd), "decay_count": str(n_decay),
        "warmup": "2", "total": str(steps)})


def dtype_fixture():
    # The same values stored in every dtype gea reads; "expected" holds them in F64.
    values = torch.tensor([[1.0, -2.0, 0.5, 3.0], [0.0, 65504.0, -0.25, 7.0]], dtype=torch.float64)
    tensors = {"expected": values}
    for name, dtype in (("f32", torch.float32), ("f16", torch.float16), ("bf16", torch.bfloat16),
                        ("f64", torch.float64)):
        tensors[name] = values.to(dtype)
    ints = torch.tensor([[1, -2, 3], [-4, 5, 127]])
    tensors["ints"] = ints
    for name, dtype in (("i32", torch.int32), ("i64", torch.int64), ("i8", torch.int8)):
        tensors[name] = ints.to(dtype)
    tensors["f16_subnormal"] = torch.tensor([2.0 ** -24, -(2.0 ** -20), float("inf")], dtype=torch.float16)
    safetensors_io.save(os.path.join(OUT, "dtypes.safetensors"), tensors, {"source": "tools/golden/core.py"})


def npy_fixtures():
    # Arrays as numpy writes them, for gea::load_npy.
    import numpy as np
    base = np.arange(12, dtype=np.float64).reshape(3, 4) / 4.0 - 1.0
    np.save(os.path.join(OUT, "npy_f4.npy"), base.astype("<f4"))
    np.save(os.path.join(OUT, "npy_f8_big_endian.npy"), base.astype(">f8"))
    np.save(os.path.join(OUT, "npy_f8_fortran.npy"), np.asfortranarray(base))
    np.save(os.path.join(OUT, "npy_i8.npy"), (base * 4).astype("<i8"))
    np.save(os.path.join(OUT, "npy_1d.npy"), base[0].astype("<f4"))
    np.save(os.path.join(OUT, "npy_3d.npy"), np.zeros((2, 2, 2), dtype="<f4"))
    np.save(os.path.join(OUT, "npy_u1.npy"), np.zeros((2, 2), dtype="u1"))


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    for i, (name, act) in enumerate(ACTIVATIONS.items()):
        mlp_fixture(name, act, 100 + i)
    adamw_fixture()
    dtype_fixture()
    npy_fixtures()
    print("wrote fixtures to", os.path.normpath(OUT))
