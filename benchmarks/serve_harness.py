"""A real ``dttgf serve`` (and, optionally, a Redis of our own) for the soak and flood
benchmarks: start, find its children in /proc, read their memory, stop everything.

Nothing here is imported by the service; it drives the service from outside, as an
operator would (signals, ``redis-server``, HTTP/gRPC on loopback).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

import httpx
import redis

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:
    # Between fork and exec: PR_SET_PDEATHSIG(SIGTERM), so that a killed benchmark
    # leaves no Redis or serve behind.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)


def _preexec() -> None:
    if sys.platform.startswith("linux"):
        _die_with_parent()


def proc_children(ppid: int, needle: str) -> list[int]:
    """PIDs of ``ppid``'s children whose command line contains ``needle`` (as
    ``tests/app/test_serve.py`` finds serve's children)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid_of = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
        if ppid_of == ppid and needle in cmd:
            out.append(int(d.name))
    return sorted(out)


def proc_mem_kib(pid: int) -> tuple[int, int] | None:
    """(VmRSS, VmHWM) of ``pid`` in KiB, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    vals: dict[str, str] = dict(re.findall(r"^(VmRSS|VmHWM):\s+(\d+) kB", text, re.M))
    if "VmRSS" not in vals:
        return None
    return int(vals["VmRSS"]), int(vals.get("VmHWM") or vals["VmRSS"])


def pid_alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


class RedisServer:
    """Our own ``redis-server`` with an append-only file (fsync every second, no AOF
    rewrite, so the file keeps every write of the run), restartable on the same port."""

    def __init__(self, data_dir: Path, port: int | None = None) -> None:
        exe = shutil.which("redis-server")
        if exe is None:
            raise RuntimeError("redis-server is not on PATH")
        self.exe = exe
        self.dir = data_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.port = port or free_port()
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    def start(self, timeout: float = 120) -> float:
        """Start it and wait until it answers PING (after loading its AOF); seconds."""
        t = time.monotonic()
        self.proc = subprocess.Popen(
            [self.exe, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "yes", "--appendfsync", "everysec",
             "--auto-aof-rewrite-percentage", "0", "--dir", str(self.dir),
             "--logfile", str(self.dir / "redis.log")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_preexec)
        self.starts += 1
        r = redis.Redis.from_url(self.url, socket_timeout=2)
        while time.monotonic() - t < timeout:
            if self.proc.poll() is not None:
                raise RuntimeError(f"redis-server exited; see {self.dir / 'redis.log'}")
            try:
                r.ping()
                return time.monotonic() - t
            except redis.RedisError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not answer")

    def shutdown(self, timeout: float = 60) -> None:
        """SHUTDOWN: Redis flushes and fsyncs its AOF, then exits."""
        if self.proc is None or self.proc.poll() is not None:
            return
        with contextlib.suppress(redis.RedisError):
            redis.Redis.from_url(self.url, socket_timeout=10).shutdown()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class Serve:
    """A real ``dttgf serve`` process. Its stderr (serve's console and its children's
    logs, which they inherit) goes to ``log_path``."""

    def __init__(self, data_dir: Path, log_path: Path, workers: int = 2,
                 port: int | None = None, grpc_port: int | None = None,
                 redis_url: str | None = None, env: dict[str, str] | None = None) -> None:
        self.data_dir = data_dir
        self.log_path = log_path
        self.workers = workers
        self.port = port or free_port()
        self.grpc_port = grpc_port or free_port()
        self.external_redis = redis_url
        # No DTTGF_* of the caller's: serve picks its Redis (embedded unless we give one).
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("DTTGF_")}
        self.env["PYTHONPATH"] = str(ROOT) + (
            os.pathsep + self.env["PYTHONPATH"] if self.env.get("PYTHONPATH") else "")
        if redis_url:
            self.env["DTTGF_REDIS_URL"] = redis_url
        self.env.update(env or {})
        self.base = f"http://127.0.0.1:{self.port}"
        self.p: subprocess.Popen | None = None
        self._log: IO[bytes] | None = None
        self.starts = 0
        self._log_offset = 0

    def start(self) -> None:
        self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        self._log_offset = self.log_path.stat().st_size
        cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
               "--grpc-port", str(self.grpc_port), "--workers", str(self.workers),
               "--data-dir", str(self.data_dir)]
        self.p = subprocess.Popen(cmd, env=self.env, cwd=ROOT, stdout=subprocess.DEVNULL,
                                  stderr=self._log, preexec_fn=_preexec)
        self.starts += 1

    @property
    def pid(self) -> int:
        assert self.p is not None
        return self.p.pid

    def log_text(self, since_start: bool = False) -> str:
        try:
            data = self.log_path.read_bytes()
        except OSError:
            return ""
        return data[self._log_offset if since_start else 0:].decode(errors="replace")

    def redis_url(self) -> str:
        """The Redis this serve uses: ours, or the embedded one it announced."""
        if self.external_redis:
            return self.external_redis
        found = re.findall(r"embedded Redis at (\S+),", self.log_text(since_start=True))
        if not found:
            raise RuntimeError("serve has not announced its embedded Redis yet")
        return str(found[-1])

    def children(self, needle: str) -> list[int]:
        return proc_children(self.pid, needle) if self.p is not None else []

    def api_pid(self) -> int | None:
        pids = self.children("uvicorn")
        return pids[0] if pids else None

    def grpc_pid(self) -> int | None:
        pids = self.children("-m app.grpc")
        return pids[0] if pids else None

    def worker_pids(self) -> list[int]:
        return self.children("-m workers")

    def wait_ready(self, timeout: float = 900, workers: int | None = None) -> float:
        """Wait for ``/readyz`` 200 with ``workers`` (default all) workers registered
        (a cold numba cache makes the first worker compile for minutes); seconds."""
        want = self.workers if workers is None else workers
        t = time.monotonic()
        while time.monotonic() - t < timeout:
            if self.p is None or self.p.poll() is not None:
                raise RuntimeError("dttgf serve exited:\n" + self.log_text()[-3000:])
            with contextlib.suppress(httpx.HTTPError, ValueError):
                r = httpx.get(self.base + "/readyz", timeout=5)
                if r.status_code == 200 and r.json().get("workers", 0) >= want:
                    return time.monotonic() - t
            time.sleep(0.25)
        raise RuntimeError("dttgf serve was not ready in time:\n" + self.log_text()[-3000:])

    def stop(self, sig: int = signal.SIGINT, timeout: float = 90) -> int | None:
        """Ask serve to stop (it stops its children, then its Redis), kill after
        ``timeout``; returns its exit status."""
        rc = None
        if self.p is not None:
            kids = proc_children(self.p.pid, "")
            if self.p.poll() is None:
                self.p.send_signal(sig)
                try:
                    self.p.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    self.p.kill()
                    self.p.wait()
            rc = self.p.returncode
            # Its children get SIGTERM from serve (or PR_SET_PDEATHSIG): make sure none
            # of those we saw outlives it.
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and any(pid_alive(k) for k in kids):
                time.sleep(0.2)
            for k in kids:
                if pid_alive(k):
                    with contextlib.suppress(OSError):
                        os.kill(k, signal.SIGKILL)
        if self._log is not None:
            self._log.close()
            self._log = None
        return rc


def redis_memory(url: str) -> dict[str, int]:
    """used_memory and used_memory_peak of the Redis at ``url`` (empty when it is down)."""
    try:
        info = redis.Redis.from_url(url, socket_timeout=2).info("memory")
    except redis.RedisError:
        return {}
    return {"used_memory": int(info["used_memory"]),
            "used_memory_peak": int(info["used_memory_peak"])}
