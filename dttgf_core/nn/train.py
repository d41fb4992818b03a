"""Training of the learned sub-solvers: POMO by REINFORCE, the GCN supervised.

Each run writes into its output folder::

    <model>.pt     the checkpoint (best validation so far, see checkpoint.py)
    config.json    the full training config, the torch version and the device
    curve.csv      one row per validation point
    curve.png      loss and validation gap against training time

Reference tours (POMO's validation, the GCN's labels) come from a
:data:`Labeller` the caller passes in; ``dttgf train`` passes the ``heuristic``
sub-solver's. Runs are reproducible on one device and thread count: every
random draw comes from generators seeded by ``seed`` (torch ops on GPU are not
bitwise deterministic; the curve still is, statistically).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from dttgf_core.errors import InvalidInputError
from dttgf_core.nn import gcn as gcn_net
from dttgf_core.nn import pomo as pomo_net
from dttgf_core.nn.checkpoint import load_checkpoint, save_checkpoint
from dttgf_core.nn.config import GCN_VERSION, POMO_VERSION, GcnTrainConfig, PomoTrainConfig
from dttgf_core.nn.device import cap_threads, resolve_device
from dttgf_core.nn.pomo import pomo_tours

Log = Callable[[str], None]

Labeller = Callable[[np.ndarray, int, int], np.ndarray]
"""(coords float64 (m, n, 2), iterations, seed) -> near-optimal tours int32 (m, n).

Training takes its reference tours from the caller, because the solver that
makes them (the ``heuristic`` sub-solver, see
``dttgf_core.subsolvers.learned.reference_tours``) sits above this package:
the sub-solvers depend on the networks, never the reverse.
"""

__all__ = ["GcnTrainConfig", "Labeller", "PomoTrainConfig", "TrainResult", "plot_curve",
           "pomo_validation_gap", "train_gcn", "train_pomo"]


@dataclass
class TrainResult:
    checkpoint: Path
    rows: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0


def _uniform(gen: torch.Generator, count: int, n: int) -> torch.Tensor:
    return torch.rand(count, n, 2, generator=gen)


def _np_lengths(coords: np.ndarray, tours: np.ndarray) -> np.ndarray:
    pts = np.take_along_axis(coords, tours[..., None].astype(np.int64), axis=1)
    return np.linalg.norm(pts - np.roll(pts, -1, axis=1), axis=2).sum(axis=1)


class _Run:
    """Shared bookkeeping: config file, curve rows, plots, the time limit."""

    def __init__(self, model: str, config: PomoTrainConfig | GcnTrainConfig, out: Path,
                 log: Log) -> None:
        self.model, self.config, self.out, self.log = model, config, out, log
        try:  # fail before hours of training, not at the first plot
            import matplotlib  # noqa: F401
        except ImportError:
            raise InvalidInputError("model", "dttgf train draws its curves with matplotlib: "
                                    "pip install 'dttgf[train]'") from None
        out.mkdir(parents=True, exist_ok=True)
        cap_threads(config.threads)
        self.device = resolve_device(config.device)
        self.t0 = time.perf_counter()
        self.rows: list[dict[str, float]] = []
        doc = {"model": model, "config": asdict(config), "torch": torch.__version__,
               "device": str(self.device), "threads": torch.get_num_threads()}
        (out / "config.json").write_text(json.dumps(doc, indent=2) + "\n")

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def out_of_time(self) -> bool:
        lim = self.config.time_limit_min
        return lim is not None and self.elapsed >= lim * 60.0

    def progress(self, step: int, losses: list[float], lengths: list[float] | None = None,
                 every: int = 25) -> None:
        """A log line every ``every`` steps, so a long run shows its speed."""
        if step % every:
            return
        extra = f" train_len={np.mean(lengths[-every:]):.4f}" if lengths else ""
        self.log(f"step {step} {self.elapsed:.0f}s loss={np.mean(losses[-every:]):.5g}{extra}")

    def record(self, row: dict[str, float]) -> None:
        row = {"seconds": round(self.elapsed, 2), **row}
        self.rows.append(row)
        with open(self.out / "curve.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(row))
            w.writeheader()
            w.writerows(self.rows)
        self.log(" ".join(f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in row.items()))

    def plot(self) -> None:
        plot_curve(self.out, self.model)


# What the two panels of curve.png show, per model: (left, right) columns of curve.csv.
_PANELS = {"pomo": (("train_len", "mean sampled tour length (training)"),
                    ("val_gap_pct", "validation greedy gap %")),
           "gcn": (("loss", "weighted BCE (training)"),
                   ("val_top2_recall", "tour edges among each node's top-2"))}


def plot_curve(out: Path, model: str) -> Path:
    """Draws ``out/curve.png`` from ``out/curve.csv`` (also usable after a run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(out / "curve.csv", newline="") as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, (key, label) in zip(axes, _PANELS[model], strict=True):
        pts = [(r["seconds"] / 60, r[key]) for r in rows if not math.isnan(r[key])]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker=".")
        ax.set_xlabel("training time (min)")
        ax.set_ylabel(label)
        if key == "val_gap_pct" and pts and min(p[1] for p in pts) > 0:
            ax.set_yscale("log")  # from ~80% untrained to a few percent
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{model}: training curve")
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=90)
    plt.close(fig)
    return out / "curve.png"


def train_pomo(config: PomoTrainConfig, out: str | Path, log: Log = print, *,
               labeller: Labeller) -> TrainResult:
    """Trains POMO and writes ``pomo.pt`` (the best validation gap) into ``out``.

    The validation gap is measured against ``labeller``'s tours (1000 iterations).
    """
    out = Path(out)
    run = _Run("pomo", config, out, log)
    dev = run.device
    torch.manual_seed(config.seed)
    hparams = {"embed_dim": config.embed_dim, "heads": config.heads, "layers": config.layers,
               "ff_dim": config.ff_dim}
    model = pomo_net.POMO(**hparams).to(dev)
    if config.init:
        ck = load_checkpoint(config.init, "pomo", POMO_VERSION)
        if ck.hparams != hparams:
            raise InvalidInputError("init", f"{config.init} has size {ck.hparams}, "
                                            f"the config asks for {hparams}")
        model.load_state_dict(ck.state_dict)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(config.seed)
    sample_gen = torch.Generator(device=dev).manual_seed(config.seed + 1)
    val_gen = torch.Generator().manual_seed(10_000 + config.seed)
    val = _uniform(val_gen, config.val_size, config.n)
    ref = _np_lengths(val.double().numpy(),
                      labeller(val.double().numpy(), 1000, config.seed))
    starts = torch.arange(config.n, device=dev)
    best = math.inf
    ckpt = out / "pomo.pt"
    step = 0
    steps_per_epoch = max(1, config.epoch_size // config.batch_size)
    run.record({"epoch": 0, "step": 0, "loss": math.nan, "train_len": math.nan,
                "val_gap_pct": pomo_validation_gap(model, val.to(dev), ref)})
    for epoch in range(config.epochs):
        model.train()
        losses, lengths = [], []
        for _ in range(steps_per_epoch):
            coords = _uniform(gen, config.batch_size, config.n).to(dev)
            tours, logp = model.rollout(coords, starts, greedy=False, generator=sample_gen)
            length = pomo_net.tour_lengths(coords, tours)
            # POMO's shared baseline: the mean over the n rollouts of an instance.
            adv = length.mean(dim=1, keepdim=True) - length
            loss = -(adv * logp).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            lengths.append(float(length.mean()))
            step += 1
            run.progress(step, losses, lengths)
            if run.out_of_time():
                break
        gap = pomo_validation_gap(model, val.to(dev), ref)
        run.record({"epoch": epoch + 1, "step": step, "loss": float(np.mean(losses)),
                    "train_len": float(np.mean(lengths)), "val_gap_pct": gap})
        if gap < best:
            best = gap
            save_checkpoint(ckpt, "pomo", POMO_VERSION, hparams, model.state_dict(),
                            {"n": config.n, "seed": config.seed, "step": step, "epoch": epoch + 1,
                             "val_gap_pct": gap, "init": config.init or ""})
        run.plot()
        if run.out_of_time():
            log(f"time limit reached after {step} steps")
            break
    return TrainResult(ckpt, run.rows, run.elapsed)


def pomo_validation_gap(model: pomo_net.POMO, val: torch.Tensor, ref: np.ndarray,
                        folds: int = 1) -> float:
    tours = pomo_tours(model, val, folds).cpu().numpy()
    lengths = _np_lengths(val.double().cpu().numpy(), tours)
    return float(100.0 * np.mean(lengths / ref - 1.0))


def train_gcn(config: GcnTrainConfig, out: str | Path, log: Log = print, *,
              labeller: Labeller) -> TrainResult:
    """Trains the gated GCN and writes ``gcn.pt`` (the best validation loss) into ``out``.

    The edge labels are ``labeller``'s tours (``config.label_iterations`` iterations).
    """
    out = Path(out)
    run = _Run("gcn", config, out, log)
    dev = run.device
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    coords = _uniform(gen, config.train_size + config.val_size, config.n)
    t = time.perf_counter()
    tours = labeller(coords.double().numpy(), config.label_iterations, config.seed)
    log(f"labelled {coords.shape[0]} TSP-{config.n} instances in "
        f"{time.perf_counter() - t:.1f} s ({config.label_iterations} iterations)")
    tours_t = torch.from_numpy(tours.astype(np.int64))
    train_x, val_x = coords[: config.train_size], coords[config.train_size :].to(dev)
    train_y, val_y = tours_t[: config.train_size], tours_t[config.train_size :].to(dev)
    hparams = {"hidden": config.hidden, "layers": config.layers, "k": config.k}
    model = gcn_net.GatedGCN(**hparams).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    k = min(config.k, config.n - 1)
    # Each node has 2 tour edges among its k candidates: weight positives by
    # the class ratio so the loss does not favour "never in the tour".
    pos_weight = torch.tensor((k - 2) / 2.0, device=dev)
    steps_per_epoch = max(1, config.train_size // config.batch_size)
    total_steps = steps_per_epoch * config.epochs
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=total_steps,
                                                pct_start=0.05)
    best = math.inf
    ckpt = out / "gcn.pt"
    step = 0
    val_loss, recall = gcn_validation(model, val_x, val_y, pos_weight)
    run.record({"epoch": 0, "step": 0, "loss": math.nan, "val_loss": val_loss,
                "val_top2_recall": recall})
    for epoch in range(config.epochs):
        model.train()
        perm = torch.randperm(config.train_size, generator=gen)
        losses = []
        for i in range(steps_per_epoch):
            idx = perm[i * config.batch_size : (i + 1) * config.batch_size]
            x, y = train_x[idx].to(dev), train_y[idx].to(dev)
            logits, nbr = model(x)
            target = gcn_net.tour_edge_labels(y, nbr)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, target, pos_weight=pos_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            step += 1
            run.progress(step, losses)
            if run.out_of_time():
                break
        val_loss, recall = gcn_validation(model, val_x, val_y, pos_weight)
        run.record({"epoch": epoch + 1, "step": step, "loss": float(np.mean(losses)),
                    "val_loss": val_loss, "val_top2_recall": recall})
        if val_loss < best:
            best = val_loss
            save_checkpoint(ckpt, "gcn", GCN_VERSION, hparams, model.state_dict(),
                            {"n": config.n, "seed": config.seed, "step": step,
                             "epoch": epoch + 1, "val_loss": val_loss,
                             "val_top2_recall": recall,
                             "labels": f"{getattr(labeller, '__qualname__', 'labeller')}, "
                                       f"{config.label_iterations} iterations"})
        run.plot()
        if run.out_of_time():
            log(f"time limit reached after {step} steps")
            break
    return TrainResult(ckpt, run.rows, run.elapsed)


@torch.no_grad()
def gcn_validation(model: gcn_net.GatedGCN, x: torch.Tensor, y: torch.Tensor,
                   pos_weight: torch.Tensor) -> tuple[float, float]:
    """(weighted BCE, fraction of tour edges among each node's two highest-scored edges)."""
    model.eval()
    logits, nbr = model(x)
    target = gcn_net.tour_edge_labels(y, nbr)
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, target,
                                                                pos_weight=pos_weight)
    top2 = logits.topk(2, dim=2).indices
    recall = target.gather(2, top2).mean()
    return float(loss), float(recall)
