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
            # What a fleet request and an export need in the API process.
            "from app.service.plans import job_fleet, plan_for_export, site_table\n"
            "from app.service.jobs import PlannerService\n"
            "from app.service.schemas import PlanRequest\n"
            "from dttgf_core.export import export\n"
            "import numpy as np\n"
            "req = PlanRequest(sites=[{'x': float(i), 'y': 0.0} for i in range(5)],\n"
            "                  vehicles=[{'max_distance_m': 100}])\n"
            "params = {'home': 0, 'vehicles': [v.spec() for v in req.vehicles]}\n"
            "fleet = job_fleet(params, None, 5)\n"
            "PlannerService.check_feasible(req, fleet, None)\n"
            "table = site_table({'coords': np.zeros((5, 2))}, 'planar', None)\n"
            "export('csv', plan_for_export([], fleet, tour=[0, 1, 2, 3, 4]), table)\n"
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
