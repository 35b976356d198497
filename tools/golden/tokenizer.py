"""Golden fixture for a complete ActionTokenizer training run (3 steps).

Run from the repository root:  /usr/bin/python3 tools/golden/tokenizer.py
Writes tests/data/tokenizer_train.safetensors: the initial weights, codebooks
and EMA state, three batches of two embodiments (4-d and 7-d actions, min-max
normalised), and after each step every parameter, codebook and EMA tensor,
plus the losses. The reference is written from the definitions:
  encoder/decoder MLPs (relu), greedy residual VQ (ties to the lowest index),
  straight-through z_q = z + sg(q - z), commitment beta * sum_q mean((sg(e_q) - r_q)^2),
  reconstruction MSE averaged over each sample's own dims,
  torch.optim.AdamW (decay on weights only) under a cosine schedule with warmup,
  then the EMA codebook update with Laplace smoothing using the step's assignments.
"""
import math
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "torch"))
import gea_tokenizer  # noqa: E402
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data", "tokenizer_train.safetensors")
PADDED, HIDDEN, LAYERS, LATENT, Q, K = 21, 32, 4, 16, 2, 8
BETA, DECAY, EPS = 1.0, 0.99, 1e-5
PEAK, TOTAL, WARMUP, WD = 1e-2, 10, 2, 0.01
DIMS = {"arm4": 4, "arm7": 7}
LOW = {"arm4": [-1.0, -1.0, -1.0, -1.0], "arm7": [-0.5, -0.5, -0.5, -1.0, -1.0, -1.0, -1.0]}
HIGH = {"arm4": [1.0, 1.0, 1.0, 1.0], "arm7": [0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0]}
ROWS = {"arm4": 5, "arm7": 7}


def linear_stack(widths, g):
    layers = []
    for i in range(len(widths) - 1):
        bound = 1.0 / math.sqrt(widths[i])
        w = ((torch.rand(widths[i + 1], widths[i], generator=g) * 2 - 1) * bound).requires_grad_(True)
        b = ((torch.rand(widths[i + 1], generator=g) * 2 - 1) * bound).requires_grad_(True)
        layers.append((w, b))
    return layers


def run(layers, x):
    for i, (w, b) in enumerate(layers):
        x = torch.nn.functional.linear(x, w, b)
        if i + 1 < len(layers):
            x = torch.relu(x)
    return x


def normalize(name, a):
    lo = torch.tensor(LOW[name])
    hi = torch.tensor(HIGH[name])
    return torch.clamp(2 * (a.double() - lo.double()) / (hi.double() - lo.double()) - 1, -1, 1).float()


def cosine(step):
    if step < WARMUP:
        return step / max(1, WARMUP)
    progress = min(1.0, (step - WARMUP) / max(1, TOTAL - WARMUP))
    return max(0.0, 0.5 * (1.0 + math.cos(math.pi * progress)))


def main():
    g = torch.Generator().manual_seed(2024)
    enc = linear_stack([PADDED] + [HIDDEN] * (LAYERS - 1) + [LATENT], g)
    dec = linear_stack([LATENT] + [HIDDEN] * (LAYERS - 1) + [PADDED], g)
    codebooks = torch.randn(Q, K, LATENT, generator=g) * 0.3
    counts = torch.rand(Q, K, generator=g) * 2 + 0.5
    sums = codebooks * counts[:, :, None]
    out = {}
    for prefix, layers in (("encoder", enc), ("decoder", dec)):
        for i, (w, b) in enumerate(layers):
            out[f"init.{prefix}.layers.{i}.weight"] = w.detach().clone()
            out[f"init.{prefix}.layers.{i}.bias"] = b.detach().clone()
    out["init.rvq.codebooks"] = codebooks.clone()
    out["init.rvq.ema_counts"] = counts.clone()
    out["init.rvq.ema_sums"] = sums.clone()

    weights = [w for w, _ in enc + dec]
    biases = [b for _, b in enc + dec]
    opt = torch.optim.AdamW([{"params": weights, "weight_decay": WD}, {"params": biases, "weight_decay": 0.0}],
                            lr=PEAK, foreach=False)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine)
    losses = []
    for step in range(3):
        raw = {name: (torch.rand(ROWS[name], DIMS[name], generator=g) * 2.4 - 1.2) * torch.tensor(HIGH[name])
               for name in DIMS}
        for name in DIMS:
            out[f"step{step}.actions.{name}"] = raw[name]
        x = torch.zeros(sum(ROWS.values()), PADDED)
        dims = []
        row = 0
        for name in DIMS:
            x[row:row + ROWS[name], :DIMS[name]] = normalize(name, raw[name])
            dims += [DIMS[name]] * ROWS[name]
            row += ROWS[name]
        dims = torch.tensor(dims)

        opt.zero_grad()
        z = run(enc, x)
        residual = z
        quantized = torch.zeros_like(z)
        commitment = 0.0
        codes, residuals = [], []
        for q in range(Q):
            d = (residual.detach()[:, None, :] - codebooks[q][None, :, :]).pow(2).sum(-1)
            c = d.argmin(dim=1)  # first minimum on ties
            e = codebooks[q][c]
            commitment = commitment + BETA * ((e.detach() - residual) ** 2).mean()
            codes.append(c)
            residuals.append(residual.detach().clone())
            quantized = quantized + e
            residual = residual - e
        zq = z + (quantized - z).detach()
        xhat = run(dec, zq)
        mask = (torch.arange(PADDED)[None, :] < dims[:, None]).float()
        recon = (((xhat - x) ** 2 * mask).sum(1) / dims.float()).mean()
        loss = recon + commitment
        loss.backward()
        losses.append([loss.item(), recon.item(), float(commitment), opt.param_groups[0]["lr"]])
        opt.step()
        sched.step()
        # EMA update with this step's assignments and residuals.
        with torch.no_grad():
            for q in range(Q):
                onehot = torch.nn.functional.one_hot(codes[q], K).float()
                n_k = onehot.sum(0)
                s_k = onehot.t() @ residuals[q]
                counts[q] = DECAY * counts[q] + (1 - DECAY) * n_k
                sums[q] = DECAY * sums[q] + (1 - DECAY) * s_k
                total = counts[q].sum()
                smoothed = (counts[q] + EPS) / (total + K * EPS) * total
                codebooks[q] = sums[q] / smoothed[:, None]
        out[f"step{step}.codes"] = torch.stack(codes, 1).to(torch.int32)
        for prefix, layers in (("encoder", enc), ("decoder", dec)):
            for i, (w, b) in enumerate(layers):
                out[f"step{step}.{prefix}.layers.{i}.weight"] = w.detach().clone()
                out[f"step{step}.{prefix}.layers.{i}.bias"] = b.detach().clone()
        out[f"step{step}.rvq.codebooks"] = codebooks.clone()
        out[f"step{step}.rvq.ema_counts"] = counts.clone()
        out[f"step{step}.rvq.ema_sums"] = sums.clone()
    out["losses"] = torch.tensor(losses, dtype=torch.float64)  # loss, recon, commitment, lr
    safetensors_io.save(OUT, out, {"note": "see tools/golden/tokenizer.py"})
    print("wrote", os.path.normpath(OUT))


def checkpoint_fixture():
    import json
    torch.manual_seed(77)  # torch.nn.Linear's own initialisation
    g = torch.Generator().manual_seed(77)
    config = {
        "padded_dim": PADDED, "hidden": HIDDEN, "layers": LAYERS, "latent": LATENT, "activation": "relu",
        "rvq": {"levels": Q, "codebook_size": K, "beta": BETA, "update": "ema", "ema_decay": DECAY,
                "ema_eps": EPS, "dead_code_threshold": 0.0, "init": "kmeans", "kmeans_iters": 10},
        "tokens": {"offset": 30000, "layout": "shared"},
        "mse_includes_padding": False,
        "embodiments": [
            {"name": name, "dim": DIMS[name],
             "normalizer": {"kind": "min_max", "low": LOW[name], "high": HIGH[name], "out_of_range": "clip",
                            "passthrough": []}}
            for name in DIMS],
    }
    # The PyTorch twin of gea's tokenizer (tools/torch/gea_tokenizer.py); saved without its EMA state.
    model = gea_tokenizer.GeaTokenizer(config)
    model.set_codebooks(torch.randn(Q, K, LATENT, generator=g) * 0.5)
    state = {k: v.detach() for k, v in model.state_dict().items() if not k.startswith("rvq.ema_")}
    path = os.path.join(os.path.dirname(OUT), "tokenizer_torch_checkpoint.safetensors")
    safetensors_io.save(path, state, {"gea.config": json.dumps(config)})
    expected = {}
    with torch.no_grad():
        for name in DIMS:
            raw = (torch.rand(9, DIMS[name], generator=g) * 2 - 1) * torch.tensor(HIGH[name])
            x = torch.zeros(9, PADDED)
            x[:, :DIMS[name]] = normalize(name, raw)
            codes = model.quantize(model.mlp(model.encoder.layers, x))[0]
            decoded = model.mlp(model.decoder.layers, sum(model.rvq.codebooks[q][codes[:, q]] for q in range(Q)))
            decoded = decoded[:, :DIMS[name]]
            lo = torch.tensor(LOW[name])
            hi = torch.tensor(HIGH[name])
            denorm = lo + (decoded.clamp(-1, 1) + 1) * 0.5 * (hi - lo)
            expected[f"{name}.actions"] = raw
            expected[f"{name}.ids"] = (codes + 30000).to(torch.int32)
            expected[f"{name}.decoded"] = denorm
            expected[f"{name}.latent"] = model.mlp(model.encoder.layers, x)
    safetensors_io.save(os.path.join(os.path.dirname(OUT), "tokenizer_torch_forward.safetensors"), expected)
    print("wrote", os.path.normpath(path))


if __name__ == "__main__":
    main()
    checkpoint_fixture()
