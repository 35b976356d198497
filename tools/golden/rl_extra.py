"""Golden fixtures for the RL pieces rl.py does not cover: LoRA, PopArt and the
PPO loss with GEA's entropy normalised per environment.

Run from the repository root:  /usr/bin/python3 tools/golden/rl_extra.py
(PyTorch from Debian's python3-torch.) Writes, all in float64:

- tests/data/lora.safetensors: a LoRA layer written as PEFT's Linear computes
  it, y = x W^T + b + s (dropout(x) A^T) B^T with dropout off, its gradients
  with respect to A, B and x by autograd for an upstream gradient dy, and the
  merged weight W + s B A.
- tests/data/popart.safetensors: PopArt (van Hasselt et al. 2016) on a
  torch.nn.Linear value layer: the statistics after each of two batches
  (exact running, beta = 0, and a moving average, beta = 0.3), the rescaled
  layer, the unnormalised outputs before and after each update (preserved),
  and the normalised targets.
- tests/data/ppo_entropy_norm.safetensors: one PPO minibatch of single-token
  steps in two "environments" with 3 and 7 allowed ids, the entropy bonus
  weighted as mean(H / log K) (gea's reading of the paper's per-environment
  normalisation), loss and d logits by autograd.
"""
import math
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")
F64 = torch.float64


def lora_fixture():
    g = torch.Generator().manual_seed(77)
    n, d_in, d_out, r, alpha = 4, 6, 5, 3, 6.0
    s = alpha / r
    W = torch.randn(d_out, d_in, generator=g, dtype=F64) * 0.4
    b = torch.randn(d_out, generator=g, dtype=F64) * 0.1
    A = (torch.rand(r, d_in, generator=g, dtype=F64) * 2 - 1) / math.sqrt(d_in)
    B = torch.randn(d_out, r, generator=g, dtype=F64) * 0.2
    x = torch.randn(n, d_in, generator=g, dtype=F64)
    dy = torch.randn(n, d_out, generator=g, dtype=F64)
    A_ = A.clone().requires_grad_(True)
    B_ = B.clone().requires_grad_(True)
    x_ = x.clone().requires_grad_(True)
    base = torch.nn.functional.linear(x_, W, b)
    dropout = torch.nn.Dropout(p=0.0)  # PEFT's lora_dropout; off
    y = base + s * torch.nn.functional.linear(torch.nn.functional.linear(dropout(x_), A_), B_)
    y.backward(dy)
    merged = W + s * (B @ A)
    assert torch.allclose(torch.nn.functional.linear(x, merged, b), y.detach())
    safetensors_io.save(os.path.join(OUT, "lora.safetensors"), {
        "weight": W, "bias": b, "lora_a": A, "lora_b": B, "x": x, "dy": dy, "y": y.detach(),
        "d_lora_a": A_.grad, "d_lora_b": B_.grad, "d_x": x_.grad, "merged_weight": merged,
    }, {"rank": str(r), "alpha": str(alpha), "source": "tools/golden/rl_extra.py"})


class PopArt:
    """van Hasselt et al. 2016, Algorithm 1 with sigma bounded to [1e-4, 1e6]."""

    def __init__(self, layer, beta):
        self.layer, self.beta = layer, beta
        self.mu, self.nu, self.count = 0.0, 1.0, 0

    @property
    def sigma(self):
        return min(max(math.sqrt(max(self.nu - self.mu ** 2, 0.0)), 1e-4), 1e6)

    @torch.no_grad()
    def update(self, returns):
        mu_old, sigma_old = self.mu, self.sigma
        n = returns.numel()
        w = self.beta if self.beta > 0 else n / (self.count + n)
        self.mu += w * (returns.mean().item() - self.mu)
        self.nu += w * ((returns ** 2).mean().item() - self.nu)
        self.count += n
        self.layer.weight.mul_(sigma_old / self.sigma)
        self.layer.bias.mul_(sigma_old).add_(mu_old - self.mu).div_(self.sigma)

    def unnormalised(self, h):
        return self.sigma * self.layer(h) + self.mu


def popart_fixture():
    g = torch.Generator().manual_seed(5)
    h = torch.randn(6, 4, generator=g, dtype=F64)  # the value MLP's last hidden layer
    weight = torch.randn(1, 4, generator=g, dtype=F64)
    bias = torch.randn(1, generator=g, dtype=F64)
    # Two batches of returns as T x E rollouts (2 x 3 and 3 x 2), flattened t * E + e.
    g1 = torch.randn(2, 3, generator=g, dtype=F64) * 5 + 10
    g2 = torch.randn(3, 2, generator=g, dtype=F64) * 20 - 4
    out = {"hidden": h, "weight": weight, "bias": bias, "returns1": g1, "returns2": g2}
    for tag, beta in (("exact", 0.0), ("ema", 0.3)):
        layer = torch.nn.Linear(4, 1).double()
        with torch.no_grad():
            layer.weight.copy_(weight)
            layer.bias.copy_(bias)
        p = PopArt(layer, beta)
        with torch.no_grad():
            out[f"{tag}.out0"] = p.unnormalised(h)[:, 0].clone()
            for k, g_k in ((1, g1), (2, g2)):
                p.update(g_k.reshape(-1))
                out[f"{tag}.stats{k}"] = torch.tensor([p.mu, p.sigma], dtype=F64)
                out[f"{tag}.weight{k}"] = layer.weight.clone()
                out[f"{tag}.bias{k}"] = layer.bias.clone()
                out[f"{tag}.out{k}"] = p.unnormalised(h)[:, 0].clone()
                out[f"{tag}.targets{k}"] = (g_k.reshape(-1) - p.mu) / p.sigma
    safetensors_io.save(os.path.join(OUT, "popart.safetensors"), out,
                        {"stats": "mean,stddev", "source": "tools/golden/rl_extra.py"})


def ppo_entropy_fixture():
    g = torch.Generator().manual_seed(31)
    n, v = 8, 10
    sizes = [3, 7]  # allowed ids 0..2 in environment 0, 0..6 in environment 1
    env = torch.tensor([i % 2 for i in range(n)])
    mask = torch.zeros(n, v, dtype=torch.bool)
    for i in range(n):
        mask[i, : sizes[env[i]]] = True
    logits = (torch.randn(n, v, generator=g, dtype=F64) * 1.2).requires_grad_(True)
    taken = torch.tensor([int(torch.randint(sizes[env[i]], (1,), generator=g)) for i in range(n)])
    logp = torch.log_softmax(logits.masked_fill(~mask, float("-inf")), dim=-1)
    p = logp.exp()
    entropy = -(p * torch.where(mask, logp, torch.zeros_like(logp))).sum(-1)
    lp = logp.gather(1, taken[:, None]).squeeze(1)
    old = lp.detach() - torch.randn(n, generator=g, dtype=F64) * 0.1
    adv = torch.randn(n, generator=g, dtype=F64)
    clip, coef = 0.2, 0.3  # a large coefficient, so the entropy term shows in the gradient
    max_entropy = torch.tensor([math.log(sizes[e]) for e in env.tolist()], dtype=F64)
    ratio = (lp - old).exp()
    mb_adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = torch.max(-mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
    ent = (entropy / max_entropy).mean()
    loss = pg - coef * ent
    loss.backward()
    safetensors_io.save(os.path.join(OUT, "ppo_entropy_norm.safetensors"), {
        "logits": logits.detach(), "taken": taken.to(torch.int32), "env": env.to(torch.int32),
        "old_log_probs": old, "advantages": adv, "max_entropies": max_entropy,
        "scalars": torch.tensor([loss.item(), pg.item(), ent.item()], dtype=F64), "d_logits": logits.grad,
    }, {"sizes": "3,7", "clip": str(clip), "entropy_coef": str(coef), "scalars": "loss,policy_loss,entropy",
        "source": "tools/golden/rl_extra.py"})


if __name__ == "__main__":
    lora_fixture()
    popart_fixture()
    ppo_entropy_fixture()
