"""Deferred imports of the numba kernel modules.

Plug-in modules are imported for their registry entries and params
dataclasses by processes that never solve (the API, the CLI's argument
parser). Binding ``_kernels`` lazily keeps numba, and its compile-cache load,
out of those processes; the first attribute access imports the real module.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


class LazyModule:
    """A stand-in for a module that is imported on first attribute access."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)


def lazy_module(name: str) -> Any:
    """A lazily imported module, typed as Any so attribute use type-checks."""
    return LazyModule(name)
