"""Checkpoint files: one dict of tensors and plain values, loaded with weights_only.

Layout (``torch.save`` of a dict)::

    format        "dttgf-checkpoint"
    format_version  FORMAT_VERSION
    model         "pomo" | "gcn"
    model_version the architecture version the weights were trained for
    hparams       dict of ints/floats/strings that rebuild the module
    state_dict    the module's weights
    meta          dict of plain values (seed, steps, validation gap, ...)

A file that is missing, unreadable, of another format or of another model
version raises :class:`ModelError` naming the file, never a bare torch error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import torch

from dttgf_core.errors import ModelError
from dttgf_core.nn.config import CHECKPOINT_FORMAT as FORMAT
from dttgf_core.nn.config import CHECKPOINT_FORMAT_VERSION as FORMAT_VERSION

M = TypeVar("M", bound=torch.nn.Module)

__all__ = ["FORMAT", "FORMAT_VERSION", "Checkpoint", "build_module", "load_checkpoint",
           "save_checkpoint"]


@dataclass(frozen=True)
class Checkpoint:
    model: str
    model_version: str
    hparams: dict[str, Any]
    state_dict: dict[str, torch.Tensor]
    meta: dict[str, Any]
    path: Path


def save_checkpoint(path: str | Path, model: str, model_version: str, hparams: dict[str, Any],
                    state_dict: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "model": model,
           "model_version": model_version, "hparams": dict(hparams),
           "state_dict": {k: v.detach().cpu().contiguous() for k, v in state_dict.items()},
           "meta": dict(meta)}
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(doc, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path, model: str, model_version: str) -> Checkpoint:
    """Reads and checks a checkpoint; raises ModelError naming ``path`` on any problem."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"checkpoint {path}: file not found")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged zip/pickle
        raise ModelError(f"checkpoint {path}: unreadable or corrupt ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ModelError(f"checkpoint {path}: not a dttgf checkpoint")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ModelError(f"checkpoint {path}: format version {doc.get('format_version')!r}, "
                         f"this dttgf reads {FORMAT_VERSION}")
    if doc.get("model") != model:
        raise ModelError(f"checkpoint {path}: holds a {doc.get('model')!r} model, "
                         f"expected {model!r}")
    if doc.get("model_version") != model_version:
        raise ModelError(f"checkpoint {path}: {model} version {doc.get('model_version')!r}, "
                         f"this dttgf needs version {model_version!r}; retrain with "
                         f"`dttgf train {model}`")
    for key in ("hparams", "state_dict", "meta"):
        if not isinstance(doc.get(key), dict):
            raise ModelError(f"checkpoint {path}: missing {key!r}")
    return Checkpoint(model, model_version, doc["hparams"], doc["state_dict"], doc["meta"], path)


def build_module(ckpt: Checkpoint, cls: type[M]) -> M:
    """Instantiates ``cls(**hparams)`` and loads the weights strictly."""
    try:
        module = cls(**ckpt.hparams)
        module.load_state_dict(ckpt.state_dict, strict=True)
    except (TypeError, RuntimeError) as exc:
        raise ModelError(f"checkpoint {ckpt.path}: weights do not fit the {ckpt.model} "
                         f"network ({str(exc).splitlines()[0]})") from None
    return module.eval()
