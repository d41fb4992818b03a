"""``dttgf bench``: mean length and gap on Fu et al.'s test sets.

Gaps are per-instance against ``lkh3_reference.tsv`` (one LKH-3 run per
instance; its README in the data directory says how close to optimal they are),
averaged over instances; the gap against the paper's reference means (16.55,
23.12, 71.77) is printed beside it.

The data is not in the repository: the directory is passed explicitly
(``--data DIR`` or ``$DTTGF_DATA_DIR``, see :func:`resolve_data_dir`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dttgf_core import defaults
from dttgf_core.errors import InvalidInputError
from dttgf_core.io import read_fu
from dttgf_core.pipeline import STAGES, solve

SETS = {
    "tsp500": ("tsp500_test_concorde.txt.gz", 16.55),
    "tsp1000": ("tsp1000_test_concorde.txt.gz", 23.12),
    "tsp10000": ("tsp10000_test_concorde.txt.gz", 71.77),
}


DATA_ENV = "DTTGF_DATA_DIR"
DATA_CONTENTS = ("Fu et al.'s test sets (" + ", ".join(f for f, _ in SETS.values())
                 + ") and lkh3_reference.tsv")
DATA_HELP = (f"directory holding {DATA_CONTENTS} (default ${DATA_ENV}; one of the two is "
             "required)")


def resolve_data_dir(data_dir: str | Path | None = None) -> Path:
    """The benchmark data directory: ``data_dir`` if given, else ``$DTTGF_DATA_DIR``.

    The data is not part of the repository, so there is no default: guessing a
    path outside the checkout would work on one machine and fail obscurely on
    every other.

    Raises:
        InvalidInputError: neither is set, or the directory does not exist; the
            message says what the directory must hold and how to pass it.
    """
    if data_dir is None or str(data_dir) == "":
        data_dir = os.environ.get(DATA_ENV) or None
    if data_dir is None:
        raise InvalidInputError(
            "data", f"no benchmark data directory: pass --data DIR or set ${DATA_ENV} to a "
            f"directory holding {DATA_CONTENTS}")
    path = Path(data_dir)
    if not path.is_dir():
        raise InvalidInputError(
            "data", f"{path} is not a directory; it must hold {DATA_CONTENTS}")
    return path


def load_reference(data_dir: Path, set_name: str) -> dict[int, float]:
    """index -> LKH-3 length for one set, from lkh3_reference.tsv."""
    ref: dict[int, float] = {}
    path = data_dir / "lkh3_reference.tsv"
    if not path.is_file():
        raise InvalidInputError("data", f"{path} not found; the data directory must hold "
                                f"{DATA_CONTENTS}")
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("#") or not line.strip():
                continue
            parts = line.split()
            if parts[0] == set_name:
                ref[int(parts[1])] = float(parts[3])
    return ref


def load_set(data_dir: Path, set_name: str, count: int | None) -> list[np.ndarray]:
    """The first ``count`` instances (all when None) of a set, in file order."""
    if set_name not in SETS:
        raise InvalidInputError("set", f"unknown set {set_name!r}; valid: {', '.join(SETS)}")
    path = data_dir / SETS[set_name][0]
    if not path.is_file():
        raise InvalidInputError("data", f"{path} not found; the data directory must hold "
                                f"{DATA_CONTENTS}")
    insts = read_fu(path)
    return insts[:count] if count else insts


@dataclass(frozen=True)
class BenchRow:
    set_name: str
    solver: str
    decoder: str
    warmup: bool | None
    time_limit: float | None
    count: int
    mean_length: float
    mean_gap: float
    gap_vs_paper_mean: float
    mean_seconds: float
    stage_seconds: dict[str, float]

    def format(self) -> str:
        stages = " ".join(f"{s}={self.stage_seconds[s]:.3f}" for s in STAGES
                          if s in self.stage_seconds)
        return (f"{self.set_name} solver={self.solver} decoder={self.decoder} "
                f"warmup={self.warmup} time_limit={self.time_limit} n_inst={self.count}  "
                f"mean_length={self.mean_length:.4f}  gap_vs_lkh3={100 * self.mean_gap:.3f}%  "
                f"gap_vs_paper_mean={100 * self.gap_vs_paper_mean:.3f}%  "
                f"s/inst={self.mean_seconds:.3f}  [{stages}]")


def run_bench(set_name: str, *, data_dir: str | Path | None = None, count: int | None = 16,
              solver: str = defaults.SOLVER, decoder: str = defaults.DECODER,
              warmup: bool | None = defaults.WARMUP,
              time_limit: float | None = defaults.TIME_LIMIT, seed: int = defaults.SEED,
              solver_params: dict[str, Any] | None = None,
              decoder_params: dict[str, Any] | None = None,
              progress: bool = False,
              deterministic: bool = defaults.DETERMINISTIC) -> BenchRow:
    """Solve the first ``count`` instances of a set and summarise.

    ``data_dir`` (else ``$DTTGF_DATA_DIR``) is resolved by :func:`resolve_data_dir`.
    """
    data = resolve_data_dir(data_dir)
    insts = load_set(data, set_name, count)
    ref = load_reference(data, set_name)
    lengths, gaps, secs = [], [], []
    stage_tot: dict[str, float] = {}
    for i, coords in enumerate(insts):
        t = time.perf_counter()
        res = solve(coords, solver=solver, decoder=decoder, warmup=warmup,
                    time_limit=time_limit, seed=seed + i, solver_params=solver_params,
                    decoder_params=decoder_params, deterministic=deterministic)
        secs.append(time.perf_counter() - t)
        lengths.append(res.length)
        if i in ref:
            gaps.append(res.length / ref[i] - 1.0)
        for k, v in res.timings.items():
            stage_tot[k] = stage_tot.get(k, 0.0) + v
        if progress:
            print(f"  [{i + 1}/{len(insts)}] length={res.length:.4f} "
                  f"gap={100 * gaps[-1]:.3f}% {secs[-1]:.2f}s", flush=True)
    mean_len = float(np.mean(lengths))
    return BenchRow(set_name, solver, decoder, warmup, time_limit, len(insts), mean_len,
                    float(np.mean(gaps)) if gaps else float("nan"),
                    mean_len / SETS[set_name][1] - 1.0, float(np.mean(secs)),
                    {k: v / len(insts) for k, v in stage_tot.items()})
