"""Golden fixtures for gea::ResidualVQ: residual VQ codes, straight-through
output, commitment and codebook losses and their gradients, one EMA codebook
update, and the exhaustive best code tuples.

Run from the repository root:  /usr/bin/python3 tools/golden/rvq.py
(PyTorch from Debian's python3-torch.) Writes tests/data/rvq_<case>.safetensors.

Inputs are drawn in float32 (so they are exact in both precisions) and every
reference value is computed in float64. The script refuses cases where the
nearest code wins by less than a clear margin, so a float implementation must
find the same codes.
"""
import itertools
import os
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(__file__))
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")

# name: levels Q, codes K, dim D, batch N, beta, EMA decay, EMA eps, seed
CASES = {
    "small": dict(Q=2, K=8, D=6, N=16, beta=1.0, decay=0.99, eps=1e-5, seed=31),
    "three_levels": dict(Q=3, K=5, D=4, N=12, beta=0.25, decay=0.9, eps=1e-5, seed=32),
}
MARGIN = 1e-3  # required relative gap between the nearest and second-nearest code


def greedy_codes(z, codebooks):
    """Level by level nearest code of the residual, by explicit distances."""
    r = z.clone()
    codes = []
    for cb in codebooks:
        d = ((r[:, None, :] - cb[None, :, :]) ** 2).sum(-1)
        best = d.argmin(1)
        two = d.topk(2, dim=1, largest=False).values
        gap = (two[:, 1] - two[:, 0]) / (1 + two[:, 0])
        if gap.min() < MARGIN:
            raise RuntimeError("near-tie in the fixture data; change the seed")
        codes.append(best)
        r = r - cb[best]
    return torch.stack(codes, 1)


def exhaustive_codes(z, codebooks):
    """The tuple minimising ||z - sum_q e_q||^2 over all K^Q tuples."""
    K = codebooks.shape[1]
    tuples = torch.tensor(list(itertools.product(range(K), repeat=codebooks.shape[0])))
    recon = sum(codebooks[q][tuples[:, q]] for q in range(codebooks.shape[0]))  # K^Q x D
    err = ((z[:, None, :] - recon[None]) ** 2).sum(-1)
    two = err.topk(2, dim=1, largest=False).values
    if ((two[:, 1] - two[:, 0]) / (1 + two[:, 0])).min() < MARGIN:
        raise RuntimeError("near-tie in the exhaustive search; change the seed")
    return tuples[err.argmin(1)], err.min(1).values


def make_case(name, Q, K, D, N, beta, decay, eps, seed):
    g = torch.Generator().manual_seed(seed)
    scales = torch.tensor([0.5 ** q for q in range(Q)])[:, None, None]
    codebooks32 = torch.randn(Q, K, D, generator=g) * scales
    z32 = torch.randn(N, D, generator=g)
    w32 = torch.randn(N, D, generator=g)
    counts32 = torch.rand(Q, K, generator=g) * 3 + 0.5
    sums32 = counts32[:, :, None] * codebooks32 + 0.1 * torch.randn(Q, K, D, generator=g)

    z = z32.double().requires_grad_(True)
    cb = codebooks32.double().requires_grad_(True)
    w = w32.double()
    codes = greedy_codes(z.detach(), cb.detach())

    # Straight-through RVQ as RQ-VAE trains it; residuals use detached codes.
    r = z
    quant = torch.zeros_like(z)
    commit = torch.zeros((), dtype=torch.float64)
    cb_loss = torch.zeros((), dtype=torch.float64)
    residuals = []
    for q in range(Q):
        e = cb[q][codes[:, q]]
        residuals.append(r.detach())
        commit = commit + F.mse_loss(r, e.detach())
        cb_loss = cb_loss + F.mse_loss(e, r.detach())
        quant = quant + e
        r = r - e.detach()
    z_q = z + (quant - z).detach()
    commitment = beta * commit
    ((w * z_q).sum() + commitment + cb_loss).backward()

    # One EMA step with these assignments (Laplace-smoothed counts).
    counts = counts32.double().clone()
    sums = sums32.double().clone()
    new_cb = torch.empty(Q, K, D, dtype=torch.float64)
    for q in range(Q):
        onehot = F.one_hot(codes[:, q], K).double()  # N x K
        counts[q] = decay * counts[q] + (1 - decay) * onehot.sum(0)
        sums[q] = decay * sums[q] + (1 - decay) * onehot.t() @ residuals[q]
        total = counts[q].sum()
        smoothed = (counts[q] + eps) / (total + K * eps) * total
        new_cb[q] = sums[q] / smoothed[:, None]

    best, best_err = exhaustive_codes(z.detach(), cb.detach())

    tensors = {
        "z": z32, "w": w32, "codebooks": codebooks32,
        "ema_counts": counts32, "ema_sums": sums32,
        "codes": codes.to(torch.int32),
        "quantized": z_q.detach(),
        "commitment_loss": commitment.detach().reshape(1),
        "codebook_loss": cb_loss.detach().reshape(1),
        "grad_z": z.grad,
        "grad_codebooks": cb.grad,
        "ema_counts_after": counts, "ema_sums_after": sums, "codebooks_after": new_cb,
        "codes_exhaustive": best.to(torch.int32), "error_exhaustive": best_err,
    }
    meta = {"levels": Q, "codebook_size": K, "dim": D, "beta": beta, "ema_decay": decay,
            "ema_eps": eps, "source": "tools/golden/rvq.py"}
    safetensors_io.save(os.path.join(OUT, f"rvq_{name}.safetensors"), tensors, meta)


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    for name, case in CASES.items():
        make_case(name, **case)
    print("wrote fixtures to", os.path.normpath(OUT))
