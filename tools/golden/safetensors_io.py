"""Minimal safetensors reader/writer for the golden-fixture scripts.

Debian 12 has python3-torch but no python3-safetensors, so the fixtures are
written with this small implementation of the format: an 8-byte little-endian
header length, a JSON header mapping each tensor name to dtype, shape and
[begin, end) data offsets (plus an optional "__metadata__" string map), then
the little-endian row-major bytes.
"""
import json
import struct

import numpy as np

_NP_TO_ST = {
    np.dtype("float32"): "F32",
    np.dtype("float64"): "F64",
    np.dtype("float16"): "F16",
    np.dtype("int32"): "I32",
    np.dtype("int64"): "I64",
    np.dtype("int8"): "I8",
    np.dtype("uint8"): "U8",
}
_ST_TO_NP = {v: k for k, v in _NP_TO_ST.items()}


def _to_numpy(t):
    if hasattr(t, "detach"):  # a torch tensor
        import torch
        if t.dtype == torch.bfloat16:
            return ("BF16", t.detach().contiguous().view(torch.int16).numpy(), tuple(t.shape))
        t = t.detach().cpu().contiguous().numpy()
    a = np.ascontiguousarray(t)
    return (_NP_TO_ST[a.dtype], a, a.shape)


def save(path, tensors, metadata=None):
    """Writes {name: torch tensor or numpy array} to `path`, names sorted."""
    header = {}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        dtype, arr, shape = _to_numpy(tensors[name])
        data = arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": dtype, "shape": list(shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)  # align the data section to 8 bytes
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)


def load(path):
    """Reads `path` into ({name: numpy array}, metadata dict)."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    base = 8 + n
    out = {}
    for name, info in header.items():
        b, e = info["data_offsets"]
        if info["dtype"] == "BF16":
            import torch
            u = np.frombuffer(raw[base + b:base + e], dtype="<i2").copy()
            out[name] = torch.from_numpy(u).view(torch.bfloat16).float().numpy().reshape(info["shape"])
        else:
            out[name] = np.frombuffer(raw[base + b:base + e],
                                      dtype=_ST_TO_NP[info["dtype"]]).reshape(info["shape"])
    return out, meta
