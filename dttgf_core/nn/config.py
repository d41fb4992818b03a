"""The torch-free half of ``dttgf_core.nn``: training configs and version constants.

Everything here is plain Python, so the CLI's argument parser (``dttgf train
--help``), the sub-solver plug-ins (their cache versions) and processes
without PyTorch can read it. The networks, checkpoints and training code
import from this module, never the other way round.
"""

from __future__ import annotations

from dataclasses import dataclass

from dttgf_core.errors import InvalidInputError

# The checkpoint file layout (see ``checkpoint.py``).
CHECKPOINT_FORMAT = "dttgf-checkpoint"
CHECKPOINT_FORMAT_VERSION = 1

# Architecture versions: bump one when a change makes old weights unloadable,
# so a checkpoint of the old network is refused by name and cached heatmaps
# keyed by the solver's version miss.
POMO_VERSION = "1"
GCN_VERSION = "1"

DEVICES = ("cpu", "cuda", "auto")

# What a missing PyTorch is reported as: the extra that installs it.
LEARNED_EXTRA = "pip install 'dttgf[learned]'"


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        val = getattr(obj, name)
        if val is not None and not val > 0:
            raise InvalidInputError(name, f"must be > 0, got {val}")


@dataclass(frozen=True)
class PomoTrainConfig:
    """POMO's shared-baseline REINFORCE on uniform random TSP-n.

    init: a POMO checkpoint to start from (e.g. TSP-50 weights fine-tuned at n = 100).
    time_limit_min: stop early (after the step that crosses it) and keep the best.
    """

    n: int = 50
    epochs: int = 20
    epoch_size: int = 10_000
    batch_size: int = 64
    lr: float = 2e-4
    weight_decay: float = 1e-6
    embed_dim: int = 128
    heads: int = 8
    layers: int = 3
    ff_dim: int = 512
    val_size: int = 256
    seed: int = 1
    device: str = "auto"
    threads: int | None = None
    time_limit_min: float | None = None
    init: str | None = None

    def __post_init__(self) -> None:
        _check_positive(self, "epochs", "epoch_size", "batch_size", "lr", "val_size",
                        "time_limit_min", "threads")
        if self.n < 5:
            raise InvalidInputError("n", f"must be >= 5, got {self.n}")


@dataclass(frozen=True)
class GcnTrainConfig:
    """Supervised edge classification on uniform random TSP-n.

    Labels are near-optimal tours from the labeller the caller passes to
    ``train_gcn`` (the CLI passes our ``heuristic`` sub-solver's 2-opt + Or-opt
    ILS with ``label_iterations`` kicks per instance, which at n = 50 is within
    a few hundredths of a percent of optimal, measured in BENCHMARKS.md).
    """

    n: int = 50
    train_size: int = 50_000
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    hidden: int = 64
    layers: int = 8
    k: int = 12
    label_iterations: int = 1000
    val_size: int = 512
    seed: int = 1
    device: str = "auto"
    threads: int | None = None
    time_limit_min: float | None = None

    def __post_init__(self) -> None:
        _check_positive(self, "train_size", "epochs", "batch_size", "lr", "val_size",
                        "time_limit_min", "threads", "label_iterations", "hidden",
                        "layers", "k")
        if self.n < 5:
            raise InvalidInputError("n", f"must be >= 5, got {self.n}")


TRAIN_CONFIGS: dict[str, type[PomoTrainConfig] | type[GcnTrainConfig]] = {
    "pomo": PomoTrainConfig,
    "gcn": GcnTrainConfig,
}
