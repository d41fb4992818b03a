"""Compact binary encoding of numpy arrays for Redis: never pickle.

Layout: ``b"DTG1"``, a little-endian uint32 header length, a JSON header
``[[name, dtype, shape], ...]``, then each array's raw little-endian bytes.
"""

from __future__ import annotations

import json
import struct

import numpy as np

_MAGIC = b"DTG1"
_ALLOWED = {"<f8", "<f4", "<i4", "<i8", "|b1"}


def pack(**arrays: np.ndarray) -> bytes:
    header = []
    body = []
    for name, arr in arrays.items():
        a = np.ascontiguousarray(arr)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        if a.dtype.str not in _ALLOWED:
            raise TypeError(f"{name}: dtype {a.dtype} is not encodable")
        header.append([name, a.dtype.str, list(a.shape)])
        body.append(a.tobytes())
    h = json.dumps(header).encode()
    return _MAGIC + struct.pack("<I", len(h)) + h + b"".join(body)


def unpack(blob: bytes) -> dict[str, np.ndarray]:
    if blob[:4] != _MAGIC:
        raise ValueError("not a dttgf array blob")
    (hlen,) = struct.unpack("<I", blob[4:8])
    header = json.loads(blob[8 : 8 + hlen])
    off = 8 + hlen
    out: dict[str, np.ndarray] = {}
    for name, dtype, shape in header:
        if dtype not in _ALLOWED:
            raise ValueError(f"{name}: dtype {dtype} is not allowed")
        count = int(np.prod(shape)) if shape else 1
        size = np.dtype(dtype).itemsize * count
        out[name] = np.frombuffer(blob, dtype=dtype, count=count, offset=off).reshape(shape)
        off += size
    return out
