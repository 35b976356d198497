"""Golden fixtures for gea's RL stage: the PPO loss over token actions and the SFT term.

Run from the repository root:  /usr/bin/python3 tools/golden/rl.py
(PyTorch from Debian's python3-torch.) Writes tests/data/ppo_loss.safetensors,
tests/data/sft_loss.safetensors and tests/data/gae.safetensors.

PPO: logits over a vocabulary slice (ids FIRST_ID .. FIRST_ID + V - 1), two
allowed sets (a range, as GEA's action tokens, and a list, as the tokens of a
discrete action word), steps of 1 to 3 tokens, and the loss written the way
CleanRL writes it, with the value loss in each of gea's four modes and
advantage normalisation on and off; gradients by autograd, in float64.
"""
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")
FIRST_ID = 100
V = 12
RANGE = (100, 108)            # allowed set 0: ids [100, 108)
LIST = [101, 104, 105, 110, 111]  # allowed set 1
COUNTS = [2, 1, 3, 2, 2, 1, 2, 3, 1, 2]  # tokens per step
CLIP, VALUE_CLIP, VALUE_COEF, ENTROPY_COEF = 0.2, 0.2, 0.5, 0.01
MODES = ["none", "mse", "clipped_max", "clipped_prediction"]


def allowed_mask(sets):
    mask = torch.zeros(len(sets), V, dtype=torch.bool)
    for i, s in enumerate(sets):
        ids = range(*RANGE) if s == 0 else LIST
        for t in ids:
            mask[i, t - FIRST_ID] = True
    return mask


def head(logits, mask, taken_cols):
    masked = logits.masked_fill(~mask, float("-inf"))
    logp = torch.log_softmax(masked, dim=-1)
    p = logp.exp()
    entropy = -(p * torch.where(mask, logp, torch.zeros_like(logp))).sum(-1)
    lp_taken = logp.gather(1, taken_cols[:, None]).squeeze(1)
    return logp, lp_taken, entropy


def ppo_case(inputs, mode, normalize):
    logits = inputs["logits"].clone().requires_grad_(True)
    values = inputs["values"].clone().requires_grad_(True)
    logp, lp_tok, ent_tok = head(logits, inputs["mask"], inputs["taken_cols"])
    steps = len(COUNTS)
    step_of = inputs["step_of_token"]
    step_lp = torch.zeros(steps, dtype=torch.float64).index_add(0, step_of, lp_tok)
    step_ent = torch.zeros(steps, dtype=torch.float64).index_add(0, step_of, ent_tok)
    step_lp.retain_grad()
    old, adv, ret, old_v = inputs["old_log_probs"], inputs["advantages"], inputs["returns"], inputs["old_values"]

    logratio = step_lp - old
    ratio = logratio.exp()
    k1 = (-logratio).mean()
    k3 = ((ratio - 1) - logratio).mean()
    clipfrac = ((ratio - 1.0).abs() > CLIP).double().mean()
    mb_adv = (adv - adv.mean()) / (adv.std() + 1e-8) if normalize else adv
    pg1 = -mb_adv * ratio
    pg2 = -mb_adv * torch.clamp(ratio, 1 - CLIP, 1 + CLIP)
    pg_loss = torch.max(pg1, pg2).mean()
    if mode == "none":
        v_loss = torch.zeros((), dtype=torch.float64)
    elif mode == "mse":
        v_loss = 0.5 * ((values - ret) ** 2).mean()
    elif mode == "clipped_max":  # CleanRL
        v_unclipped = (values - ret) ** 2
        v_clipped = old_v + torch.clamp(values - old_v, -VALUE_CLIP, VALUE_CLIP)
        v_loss = 0.5 * torch.max(v_unclipped, (v_clipped - ret) ** 2).mean()
    else:  # Stable-Baselines3's clipped prediction, with gea's 0.5
        v_pred = old_v + torch.clamp(values - old_v, -VALUE_CLIP, VALUE_CLIP)
        v_loss = 0.5 * ((ret - v_pred) ** 2).mean()
    entropy = step_ent.mean()
    loss = pg_loss - ENTROPY_COEF * entropy + VALUE_COEF * v_loss
    loss.backward()
    v, r = values.detach().numpy(), ret.numpy()
    ev = 1 - np.var(r - v) / np.var(r)
    tag = f"{mode}.{'norm' if normalize else 'raw'}"
    scalars = torch.tensor([loss.item(), pg_loss.item(), v_loss.item(), entropy.item(), k1.item(), k3.item(),
                            clipfrac.item(), ev], dtype=torch.float64)
    out = {f"{tag}.scalars": scalars, f"{tag}.d_logits": logits.grad, f"{tag}.d_step_log_probs": step_lp.grad}
    if mode != "none":
        out[f"{tag}.d_values"] = values.grad
    return out, (logp.detach(), lp_tok.detach(), ent_tok.detach(), step_lp.detach(), step_ent.detach())


def ppo_fixture():
    g = torch.Generator().manual_seed(2024)
    tokens = sum(COUNTS)
    step_of = torch.tensor([s for s, c in enumerate(COUNTS) for _ in range(c)])
    # Steps alternate between a continuous action (range set) and a discrete word (list set).
    step_set = [s % 2 for s in range(len(COUNTS))]
    sets = torch.tensor([step_set[s] for s in step_of.tolist()], dtype=torch.int32)
    mask = allowed_mask(sets.tolist())
    logits = torch.randn(tokens, V, generator=g, dtype=torch.float64) * 1.5
    taken = []
    for i in range(tokens):
        ids = list(range(*RANGE)) if sets[i] == 0 else LIST
        taken.append(ids[int(torch.randint(len(ids), (1,), generator=g))])
    taken = torch.tensor(taken, dtype=torch.int32)
    taken_cols = (taken - FIRST_ID).long()
    _, lp_tok, _ = head(logits, mask, taken_cols)
    step_lp = torch.zeros(len(COUNTS), dtype=torch.float64).index_add(0, step_of, lp_tok)
    # Old log-probs: ratios spread around 1 so that some steps clip, none near a clip edge.
    while True:
        shift = torch.randn(len(COUNTS), generator=g, dtype=torch.float64) * 0.25
        ratio = torch.exp(shift)
        if min((ratio - (1 - CLIP)).abs().min(), (ratio - (1 + CLIP)).abs().min()) > 1e-2 and \
                ((ratio - 1).abs() > CLIP).any():
            break
    old = step_lp - shift
    values = torch.randn(len(COUNTS), generator=g, dtype=torch.float64)
    while True:
        dv = torch.randn(len(COUNTS), generator=g, dtype=torch.float64) * 0.3
        if (dv.abs() - VALUE_CLIP).abs().min() > 1e-2 and (dv.abs() > VALUE_CLIP).any():
            break
    old_values = values - dv
    returns = values + torch.randn(len(COUNTS), generator=g, dtype=torch.float64) * 0.8
    advantages = torch.randn(len(COUNTS), generator=g, dtype=torch.float64) * 2 + 0.3
    inputs = {"logits": logits, "values": values, "mask": mask, "taken_cols": taken_cols, "step_of_token": step_of,
              "old_log_probs": old, "advantages": advantages, "returns": returns, "old_values": old_values}
    out = {"logits": logits, "taken": taken, "row_sets": sets, "counts": torch.tensor(COUNTS, dtype=torch.int64),
           "list_set": torch.tensor(LIST, dtype=torch.int32), "old_log_probs": old, "advantages": advantages,
           "returns": returns, "values": values, "old_values": old_values}
    for mode in MODES:
        for normalize in (True, False):
            case, head_out = ppo_case(inputs, mode, normalize)
            out.update(case)
    logp, lp_tok, ent_tok, step_lp, step_ent = head_out
    out.update({"log_softmax": logp, "token_log_probs": lp_tok, "token_entropies": ent_tok,
                "step_log_probs": step_lp, "step_entropies": step_ent})
    safetensors_io.save(os.path.join(OUT, "ppo_loss.safetensors"), out, {
        "first_id": str(FIRST_ID), "range_first": str(RANGE[0]), "range_end": str(RANGE[1]),
        "clip": str(CLIP), "value_clip": str(VALUE_CLIP), "value_coef": str(VALUE_COEF),
        "entropy_coef": str(ENTROPY_COEF), "scalars": "loss,policy_loss,value_loss,entropy,kl_k1,kl_k3,clip_fraction,"
        "explained_variance", "source": "tools/golden/rl.py"})


def sft_fixture():
    g = torch.Generator().manual_seed(77)
    n = 9
    logits = (torch.randn(n, V, generator=g, dtype=torch.float64) * 2).requires_grad_(True)
    labels = torch.randint(V, (n,), generator=g) + FIRST_ID
    labels[[0, 3, 4]] = -100  # prompt and image positions carry no loss
    target = torch.where(labels == -100, labels, labels - FIRST_ID)
    loss = torch.nn.functional.cross_entropy(logits, target, ignore_index=-100)
    loss.backward()
    safetensors_io.save(os.path.join(OUT, "sft_loss.safetensors"), {
        "logits": logits.detach(), "labels": labels.to(torch.int32), "loss": loss.detach().reshape(1),
        "d_logits": logits.grad}, {"first_id": str(FIRST_ID), "source": "tools/golden/rl.py"})


def gae_fixture():
    # An independent loop of the same definition (TorchRL's / Stable-Baselines3's
    # treatment of truncation), on random flags.
    rng = np.random.default_rng(5)
    t_len, envs, gamma, lam = 7, 3, 0.99, 0.9
    rewards = rng.normal(size=(t_len, envs))
    values = rng.normal(size=(t_len, envs))
    next_values = np.vstack([values[1:], rng.normal(size=(1, envs))])
    terminated = rng.random((t_len, envs)) < 0.2
    truncated = (rng.random((t_len, envs)) < 0.2) & ~terminated
    # After a done step the next observation is a reset, whose value is values[t + 1];
    # next_values[t] is then the final observation's value.
    done = terminated | truncated
    next_values[:-1][done[:-1]] = rng.normal(size=int(done[:-1].sum()))
    adv = np.zeros((t_len, envs))
    for e in range(envs):
        last = 0.0
        for t in reversed(range(t_len)):
            delta = rewards[t, e] + gamma * next_values[t, e] * (1 - terminated[t, e]) - values[t, e]
            nonterminal = 0.0 if (t == t_len - 1 or done[t, e]) else 1.0
            last = delta + gamma * lam * nonterminal * last
            adv[t, e] = last
    safetensors_io.save(os.path.join(OUT, "gae.safetensors"), {
        "rewards": rewards, "values": values, "next_values": next_values,
        "terminated": terminated.astype(np.uint8), "truncated": truncated.astype(np.uint8),
        "advantages": adv, "returns": adv + values}, {"gamma": str(gamma), "lambda": str(lam),
                                                     "source": "tools/golden/rl.py"})


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    torch.set_default_dtype(torch.float64)
    ppo_fixture()
    sft_fixture()
    gae_fixture()
    print("wrote fixtures to", os.path.normpath(OUT))
