"""Golden fixtures for gea/vision/visual_tokens.hpp: bilinear token-grid pooling.

Run from the repository root:
    /usr/bin/python3 tools/golden/vision.py
It writes tests/data/vision_pool.safetensors. For each case NAME it stores
  NAME.in      (F*H*W, C) float32 tokens, one token per row in raster order
  NAME.out32   (F*h*w, C) torch's float32 result
  NAME.out64   (F*h*w, C) torch's float64 result on the same input
and the metadata NAME = "F H W h w C". The tokens go through torch exactly as
LLaVA-OneVision's get_2dPool does: view (F, H, W, C), permute to (F, C, H, W),
F.interpolate(size=(h, w), mode="bilinear", align_corners=False), permute back.
"""
import os
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safetensors_io  # noqa: E402

# name: (frames, H, W, h, w, channels)
CASES = {
    "siglip_27x27_to_14x14": (1, 27, 27, 14, 14, 5),  # GEA's 196 tokens per image
    "langr_27x27_to_4x8": (1, 27, 27, 4, 8, 4),  # GEA's 32 tokens per LangR observation
    "frames_27x27_to_14x14": (2, 27, 27, 14, 14, 3),  # a batch of frames
    "nonsquare_12x20_to_5x7": (2, 12, 20, 5, 7, 6),
    "upsample_3x4_to_7x9": (1, 3, 4, 7, 9, 5),
    "same_5x6_to_5x6": (1, 5, 6, 5, 6, 3),
    "one_row_1x9_to_1x4": (1, 1, 9, 1, 4, 3),
}


def pool(tokens, frames, H, W, h, w):
    c = tokens.shape[1]
    x = tokens.view(frames, H, W, c).permute(0, 3, 1, 2).contiguous()
    y = F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    return y.permute(0, 2, 3, 1).reshape(frames * h * w, c).contiguous()


def main():
    torch.manual_seed(20241211)
    tensors, meta = {}, {}
    for name, (frames, H, W, h, w, c) in CASES.items():
        x = torch.randn(frames * H * W, c, dtype=torch.float32)
        tensors[name + ".in"] = x
        tensors[name + ".out32"] = pool(x, frames, H, W, h, w)
        tensors[name + ".out64"] = pool(x.double(), frames, H, W, h, w)
        meta[name] = f"{frames} {H} {W} {h} {w} {c}"
    meta["torch"] = torch.__version__
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(root, "tests", "data", "vision_pool.safetensors")
    safetensors_io.save(path, tensors, metadata=meta)
    print(f"wrote {path} ({os.path.getsize(path)} bytes, {len(CASES)} cases)")


if __name__ == "__main__":
    main()
