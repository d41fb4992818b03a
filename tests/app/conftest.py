"""Service test fixtures: the real Redis on 127.0.0.1:6379 (a test DB) and real workers."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from app.core.config import Settings
from app.service.store import as_text, job_key, workers_alive

REDIS_URL = os.environ.get("DTTGF_TEST_REDIS_URL", "redis://127.0.0.1:6379/9")
ENV = {
    "DTTGF_REDIS_URL": REDIS_URL,
    "DTTGF_LEASE_TTL_S": "2",
    "DTTGF_PROGRESS_INTERVAL_S": "0.05",
    "DTTGF_WORKERS_PER_HOST": "2",
    "DTTGF_DEFAULT_TIME_LIMIT_S": "2",
}


def make_settings(**over: object) -> Settings:
    base: dict[str, object] = {k.removeprefix("DTTGF_").lower(): v for k, v in ENV.items()}
    base.update(over)
    return Settings.model_validate(base)


class WorkerPool:
    """Real ``python -m workers`` processes against the test Redis."""

    def __init__(self, r: redis.Redis) -> None:
        self.r = r
        self.procs: list[subprocess.Popen] = []

    def alive(self) -> list[subprocess.Popen]:
        self.procs = [p for p in self.procs if p.poll() is None]
        return self.procs

    def registered(self) -> int:
        return len(workers_alive(self.r))

    def start(self, extra_env: dict[str, str] | None = None, burst: bool = False,
              wait: bool = True) -> subprocess.Popen:
        env = {**os.environ, **ENV, **(extra_env or {})}
        # Names, not a count: a stopped worker's announcement may linger a few seconds.
        before = set(workers_alive(self.r))
        p = subprocess.Popen([sys.executable, "-m", "workers", *(["--burst"] if burst else [])],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if not burst:
            self.procs.append(p)
        if wait and not burst:
            # The first start may compile every numba kernel (cold cache): be patient.
            deadline = time.monotonic() + 600
            while not set(workers_alive(self.r)) - before:
                if p.poll() is not None:
                    err = p.stderr.read().decode() if p.stderr is not None else ""
                    raise RuntimeError("worker died on start: " + err[-2000:])
                if time.monotonic() > deadline:
                    raise RuntimeError("worker did not register within 600 s")
                time.sleep(0.2)
        return p

    def ensure(self, n: int) -> None:
        while len(self.alive()) < n:
            self.start()

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                # Idle RQ workers sit in a blocking pop; a kill is as good as a stop here.
                p.kill()
                p.wait()


@pytest.fixture(scope="session")
def redis_client() -> Iterator[redis.Redis]:
    r = redis.Redis.from_url(REDIS_URL)
    try:
        r.ping()
    except redis.ConnectionError as exc:
        pytest.fail(f"the service tests need a real Redis at {REDIS_URL}: {exc} "
                    "(.ci/run starts one)")
    r.flushdb()
    yield r
    r.flushdb()


@pytest.fixture(scope="session")
def workers(redis_client: redis.Redis) -> Iterator[WorkerPool]:
    pool = WorkerPool(redis_client)
    try:
        pool.ensure(2)
        yield pool
    finally:
        pool.stop()


@pytest.fixture()
def pool(workers: WorkerPool) -> WorkerPool:
    workers.ensure(2)
    return workers


@pytest.fixture(scope="session")
def client(redis_client: redis.Redis) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings())) as c:
        yield c


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def redis_server_binary() -> str:
    exe = shutil.which("redis-server")
    if exe is None:
        pytest.fail("redis-server is needed for the Redis-outage test")
    return exe


def wait_status(client: TestClient, job_id: str, statuses: set[str],
                timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        view = client.get(f"/v1/jobs/{job_id}").json()
        if view["status"] in statuses:
            return view
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} stuck in {view['status']}: {view}")
        time.sleep(0.05)


def job_field(r: redis.Redis, job_id: str, name: str) -> str:
    """One field of a job's hash, which must be there."""
    raw = r.hget(job_key(job_id), name)
    assert raw is not None, f"job {job_id} has no {name!r}"
    return as_text(raw)


def _hex_address(text: str) -> str:
    """A /proc/net/tcp* address (hex, 32-bit words in host order) as text."""
    import ipaddress

    raw = bytes.fromhex(text)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    addr = ipaddress.ip_address(words)
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        return str(addr.ipv4_mapped)
    return str(addr)


def listening_addresses(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every listening TCP socket that process ``pid`` holds open."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = set()
    for table in ("tcp", "tcp6"):
        with open(f"/proc/{pid}/net/{table}") as fh:
            for line in fh.readlines()[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                    addr, port = cols[1].split(":")
                    found.add((_hex_address(addr), int(port, 16)))
    return found


def refuses(host: str, port: int) -> bool:
    """Whether a TCP connection to host:port is refused."""
    try:
        socket.create_connection((host, port), timeout=2).close()
    except ConnectionRefusedError:
        return True
    return False
