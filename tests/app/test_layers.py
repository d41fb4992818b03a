"""Process boundaries: the API stays free of numba/torch; blobs round-trip without pickle."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from app.service import codec


def test_api_process_does_not_import_numba_or_torch() -> None:
    code = ("import sys, app.main, app.service.jobs\n"
            "from app.service.jobs import catalog\n"
            "catalog()\n"
            "bad = [m for m in ('numba', 'torch', 'scipy') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("dtype", ["<f8", "<i4", "<i8", "|b1"])
def test_codec_round_trip(dtype: str) -> None:
    a = (np.random.default_rng(0).random((7, 3)) * 100).astype(dtype)
    b = np.arange(5, dtype="<i4")
    out = codec.unpack(codec.pack(a=a, b=b))
    assert np.array_equal(out["a"], a) and out["a"].dtype == np.dtype(dtype)
    assert np.array_equal(out["b"], b)


def test_codec_rejects_foreign_blobs() -> None:
    import pickle

    with pytest.raises(ValueError, match="not a dttgf"):
        codec.unpack(pickle.dumps([1, 2]))
    with pytest.raises(TypeError, match="not encodable"):
        codec.pack(x=np.array(["a"]))
