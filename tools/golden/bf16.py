"""Golden fixture for gea::MlpBf16: bfloat16 rounding and an MLP with bfloat16 weights.

Run from the repository root:  /usr/bin/python3 tools/golden/bf16.py
(PyTorch from Debian's python3-torch.) Writes tests/data/bf16.safetensors:
  values          F32 [N]: ties, subnormals, +-0, +-inf, NaNs, values that
                  round past the largest bfloat16, and random bit patterns;
  values.bf16     BF16 [N]: values.bfloat16() (torch's rounding);
  values.bits     I32 [N]: the same bfloat16 as integer bits (0..65535);
  <act>.x, <act>.layers.<i>.weight / .bias (F32), <act>.y (F32): an MLP
                  {5, 8, 3}; y is its output with each weight cast to bfloat16
                  and back, the products done in float64 and cast to float32.
"""
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
import safetensors_io  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")
WIDTHS = [5, 8, 3]
BATCH = 6


def special_bits():
    f = lambda v: int(np.array([v], dtype=np.float32).view(np.uint32)[0])  # noqa: E731
    bits = [
        0x00000000, 0x80000000,                          # +-0
        0x3F808000, 0x3F818000, 0xBF808000, 0xBF818000,  # exact ties: to the even neighbour
        0x3F808001, 0x3F807FFF, 0x3F818001, 0x3F817FFF,  # one ulp either side of a tie
        0x00000001, 0x80000001, 0x00008000, 0x00018000,  # subnormals, ties among them
        0x00007FFF, 0x007FFFFF, 0x807FFFFF, 0x00400000,
        0x007F8000, 0x007F7FFF,                          # a subnormal that rounds to the smallest normal
        0x00800000, 0x00808000,                          # smallest normal, a tie just above it
        0x7F7FFFFF, 0xFF7FFFFF, 0x7F7F8000, 0x7F7F7FFF,  # near the largest float: past it is inf
        0x7F7F0000, 0x7F7EFFFF, 0x7F7E8000,
        0x7F800000, 0xFF800000,                          # +-inf
        0x7FC00000, 0xFFC00000, 0x7F800001, 0xFF800001,  # NaNs: quiet, signalling
        0x7FA00000, 0x7FFFFFFF, 0x7F80FFFF, 0x7FBF0000,
        f(1.0), f(-1.0), f(math.pi), f(1e-40), f(-3e38), f(65504.0), f(1.0 / 3.0), f(0.1),
    ]
    return bits


def rounding(g):
    rand = torch.randint(0, 2 ** 32, (4096,), generator=g, dtype=torch.int64).numpy().astype(np.uint32)
    bits = np.concatenate([np.array(special_bits(), dtype=np.uint32), rand])
    values = torch.from_numpy(bits.view(np.float32).copy())
    b = values.bfloat16()
    return {"values": values, "values.bf16": b,
            "values.bits": (b.view(torch.int16).to(torch.int32) & 0xFFFF)}


ACTIVATIONS = {
    "relu": torch.relu,
    "gelu": lambda x: torch.nn.functional.gelu(x),
}


def mlp(name, act, g):
    out = {}
    x = torch.randn(BATCH, WIDTHS[0], generator=g) * 1.5
    out[f"{name}.x"] = x
    h = x.double()
    for i in range(len(WIDTHS) - 1):
        bound = 1.0 / math.sqrt(WIDTHS[i])
        w = (torch.rand(WIDTHS[i + 1], WIDTHS[i], generator=g) * 2 - 1) * bound
        b = (torch.rand(WIDTHS[i + 1], generator=g) * 2 - 1) * bound
        out[f"{name}.layers.{i}.weight"] = w
        out[f"{name}.layers.{i}.bias"] = b
        h = torch.nn.functional.linear(h, w.bfloat16().double(), b.double())
        if i + 2 < len(WIDTHS):
            # The activation on float32 values, as gea applies it.
            h = act(h.float()).double()
    out[f"{name}.y"] = h.float()
    return out


def main():
    g = torch.Generator().manual_seed(2026)
    tensors = rounding(g)
    for name, act in ACTIVATIONS.items():
        tensors.update(mlp(name, act, g))
    safetensors_io.save(os.path.join(OUT, "bf16.safetensors"), tensors,
                        {"source": "tools/golden/bf16.py", "widths": ",".join(map(str, WIDTHS))})


if __name__ == "__main__":
    main()
