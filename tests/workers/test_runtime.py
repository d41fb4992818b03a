import os

import pytest

from app.core.config import Settings
from workers.runtime import configure_threads, current_connection, current_worker_name

VARS = ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
        "OPENBLAS_NUM_THREADS", "OMP_WAIT_POLICY")


@pytest.fixture
def clean_env(monkeypatch):
    for v in VARS:
        monkeypatch.delenv(v, raising=False)
    return monkeypatch


def test_workers_split_the_cores_and_never_spin(clean_env):
    env = configure_threads(Settings(workers_per_host=2, torch_threads=1))
    cores = os.cpu_count() or 1
    assert env["NUMBA_NUM_THREADS"] == str(max(1, cores // 2))
    assert env["OMP_NUM_THREADS"] == "1"
    assert env["OMP_WAIT_POLICY"] == "PASSIVE"
    assert env["NUMBA_THREADING_LAYER"] == "workqueue"
    assert all(os.environ[k] == v for k, v in env.items())


def test_an_operators_environment_wins(clean_env):
    clean_env.setenv("OMP_NUM_THREADS", "3")
    env = configure_threads(Settings(torch_threads=1, numba_threads=2))
    assert env["OMP_NUM_THREADS"] == "3" and env["NUMBA_NUM_THREADS"] == "2"


def test_the_job_context_comes_from_rq_only_inside_a_job():
    # Inside a job these are RQ's current job's (the service tests run real ones);
    # outside one there is nothing to fall back on.
    for fn in (current_connection, current_worker_name):
        with pytest.raises(RuntimeError, match="RQ"):
            fn()
