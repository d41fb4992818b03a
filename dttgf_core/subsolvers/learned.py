"""What the torch sub-solvers share: params checks, the per-process model cache
and the reference tours their training learns from.

Torch is imported inside functions only, so registering ``pomo``/``gcn``
costs nothing in processes that never run them, and PyTorch is an optional
extra (``dttgf[learned]``): without it the two solvers are still listed and
their params validated, and building one raises :class:`ModelError` naming
the extra.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import threading
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.errors import ModelError
from dttgf_core.nn.config import DEVICES, LEARNED_EXTRA

_kernels = lazy_module("dttgf_core.subsolvers._kernels")

_cache: dict[tuple[str, int, int, str], Any] = {}
_lock = threading.Lock()


class LearnedParamsMixin:
    """Checks for the fields every learned sub-solver's params have."""

    batch_size: int
    device: str | None
    threads: int | None
    subgraph_size: int

    def check_common(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.device is not None and self.device not in DEVICES:
            raise ValueError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if not 4 <= self.subgraph_size <= 1000:
            raise ValueError(f"subgraph_size must be in 4..1000, got {self.subgraph_size}")


def require_torch(solver: str) -> None:
    """Raises :class:`ModelError` naming the ``learned`` extra when PyTorch is absent.

    Called when a learned solver is built, so a request fails before any
    triangulation or sampling work, with the fix in the message.
    """
    try:
        found = importlib.util.find_spec("torch") is not None
    except ValueError:  # a torch module without a spec: present, if unusual
        found = True
    if not found:
        raise ModelError(f"solver {solver!r} needs PyTorch: {LEARNED_EXTRA}")


def reference_tours(coords: np.ndarray, iterations: int, seed: int) -> np.ndarray:
    """Near-optimal tours of float64 (m, n, 2) instances by the ``heuristic`` kernel.

    The :data:`dttgf_core.nn.train.Labeller` that ``dttgf train`` passes:
    POMO's validation reference and the GCN's edge labels.
    """
    return _kernels.heuristic_batch(np.ascontiguousarray(coords, dtype=np.float64),
                                    np.int64(iterations), np.int64(seed))


def bundled_path(filename: str) -> Path:
    """The path of a checkpoint shipped inside the package (``data/checkpoints/``)."""
    return Path(str(resources.files("dttgf_core").joinpath("data", "checkpoints", filename)))


def checkpoint_version(code_version: str, checkpoint: str | None, bundled: str) -> str:
    """``<code version>+<sha256 prefix of the weights file>``: caches keyed by a
    solver's version then miss when the weights change. A file that cannot be
    read gives ``+unreadable``; solving then raises the checkpoint's clear error."""
    path = Path(checkpoint) if checkpoint else bundled_path(bundled)
    try:
        st = path.stat()
    except OSError:
        return f"{code_version}+unreadable"
    return f"{code_version}+{_digest(str(path.resolve()), st.st_mtime_ns, st.st_size)}"


@functools.lru_cache(maxsize=32)
def _digest(path: str, mtime_ns: int, size: int) -> str:
    # Keyed like the model cache: a worker builds each solver twice per job, and
    # re-hashing megabytes of weights every time is wasted I/O.
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    except OSError:
        return "unreadable"


def trivial_tours(batch: Any) -> np.ndarray:
    """Sub-graphs of <= 3 nodes have one tour; no model needed."""
    return np.tile(np.arange(batch.size, dtype=np.int32), (batch.count, 1))


def load_model(params: Any, bundled: str, model: str, version: str, cls: type) -> tuple[Any, Any]:
    """The eval-mode module for ``params.checkpoint`` (or the bundled file) on its device.

    Loaded once per process and file version: workers keep it warm across jobs.
    Returns (module, torch.device).
    """
    from dttgf_core.nn.checkpoint import build_module, load_checkpoint
    from dttgf_core.nn.device import cap_threads, default_device, resolve_device

    cap_threads(params.threads)
    dev = resolve_device(params.device or default_device(), "solver_params.device")
    path = Path(params.checkpoint) if params.checkpoint else bundled_path(bundled)
    try:
        st = path.stat()
    except OSError:
        raise ModelError(f"checkpoint {path}: file not found") from None
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, str(dev))
    with _lock:
        module = _cache.get(key)
        if module is None:
            module = build_module(load_checkpoint(path, model, version), cls).to(dev)
            _cache[key] = module
    return module, dev
