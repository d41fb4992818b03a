"""Torch device choice and thread caps."""

from __future__ import annotations

import contextlib
import os

import torch

from dttgf_core.errors import InvalidInputError
from dttgf_core.nn.config import DEVICES

__all__ = ["DEVICES", "cap_threads", "default_device", "resolve_device", "set_default_device"]

_default = "auto"


def set_default_device(name: str) -> None:
    """The device a learned sub-solver uses when its params leave ``device`` unset.

    Workers call this once with ``Settings.torch_device``.
    """
    global _default
    resolve_device(name, "torch_device")
    _default = name


def default_device() -> str:
    return _default


def resolve_device(name: str, field: str = "device") -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (cuda when available) as a torch device."""
    if name not in DEVICES:
        raise InvalidInputError(field, f"must be one of {', '.join(DEVICES)}, got {name!r}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InvalidInputError(field, "cuda requested but torch sees no CUDA device")
    return torch.device(name)


def cap_threads(threads: int | None = None) -> None:
    """Caps torch's intra-op pool so it does not fight numba for the cores.

    ``None`` reads ``OMP_NUM_THREADS`` (the worker runtime sets it from
    ``DTTGF_TORCH_THREADS``) and otherwise leaves torch's default. Inter-op
    threads can only be set once per process, before any parallel work, so
    a failure there is ignored.
    """
    if threads is None:
        env = os.environ.get("OMP_NUM_THREADS")
        if not env or not env.isdigit():
            return
        threads = int(env)
    threads = max(1, int(threads))
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    with contextlib.suppress(RuntimeError):
        torch.set_num_interop_threads(threads)
