"""The learning curve of a training run: ``curve.csv``, one row per validation, and its readers.

:mod:`~hggd_sim.detectors.hggd.train` appends a :class:`CurveRow` after each validation
(:mod:`~hggd_sim.detectors.hggd.validation`). ``hggd-sim train-curve RUN [RUN ...]`` reads
the curves of one or more run folders (:func:`read_curve`) and prints them as a text table
(:func:`format_table`) or a markdown table for a model card (:func:`format_markdown`), or
plots the validation loss, CR, CFR and AS against the training step, one line per run
(:func:`plot_curves`): several runs on other amounts of data draw a data-scaling study.

Columns of ``curve.csv``: ``step`` (training steps done), ``train_loss`` (the mean total
training loss of the steps since the validation before), ``val_total`` and ``val_<part>``
for each loss part (:data:`~hggd_sim.detectors.hggd.losses.WEIGHTS`), ``cr``, ``cfr``,
``as``, ``mean`` (of the three), ``views``, ``predictions`` (the grasps judged),
``seconds`` (the validation's wall time) and ``best`` (1 where the row set a new best of
the run's ``select`` metric, whose weights ``best.pt`` then took).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hggd_sim.atomic import atomic_write_text
from hggd_sim.detectors.hggd.losses import WEIGHTS
from hggd_sim.errors import HggdSimError

CURVE_FILE = "curve.csv"
#: The validation loss columns: the weighted total, then each part.
VAL_LOSSES = ("total", *WEIGHTS)
COLUMNS = (
    "step",
    "train_loss",
    *(f"val_{k}" for k in VAL_LOSSES),
    "cr",
    "cfr",
    "as",
    "mean",
    "views",
    "predictions",
    "seconds",
    "best",
)


def metrics_mean(cr: float, cfr: float, as_: float) -> float:
    """The ``mean`` a validation is selected on: the mean of CR, CFR and AS."""
    return (cr + cfr + as_) / 3.0


@dataclass(frozen=True)
class CurveRow:
    """One validation of a run.

    Attributes:
        step: training steps done when it ran.
        train_loss: the mean total training loss over the steps since the last validation.
        val_losses: the mean validation loss of each of :data:`VAL_LOSSES` (nan: none computed).
        cr, cfr, as_: the offline metrics of the validation views, pooled.
        views: validation views.
        predictions: the grasps judged, over all views.
        seconds: wall time of the validation.
        best: whether it set a new best of the run's ``select`` metric.
    """

    step: int
    train_loss: float
    val_losses: Mapping[str, float] = field(default_factory=dict)
    cr: float = 0.0
    cfr: float = 0.0
    as_: float = 0.0
    views: int = 0
    predictions: int = 0
    seconds: float = 0.0
    best: bool = False

    @property
    def mean(self) -> float:
        """The mean of CR, CFR and AS."""
        return metrics_mean(self.cr, self.cfr, self.as_)

    @property
    def val_loss(self) -> float:
        return float(self.val_losses.get("total", math.nan))

    def to_row(self) -> dict[str, object]:
        row: dict[str, object] = {"step": self.step, "train_loss": self.train_loss}
        row.update({f"val_{k}": self.val_losses.get(k, math.nan) for k in VAL_LOSSES})
        row.update(cr=self.cr, cfr=self.cfr, mean=self.mean, views=self.views, predictions=self.predictions)
        row.update({"as": self.as_, "seconds": round(self.seconds, 3), "best": int(self.best)})
        return row

    @staticmethod
    def from_row(row: Mapping[str, str]) -> CurveRow:
        return CurveRow(
            int(row["step"]),
            float(row["train_loss"]),
            {k: float(row[f"val_{k}"]) for k in VAL_LOSSES},
            float(row["cr"]),
            float(row["cfr"]),
            float(row["as"]),
            int(row["views"]),
            int(row["predictions"]),
            float(row["seconds"]),
            row["best"] == "1",
        )


@dataclass(frozen=True)
class Curve:
    """The learning curve of one run folder.

    Attributes:
        run: the run folder.
        rows: its validations, in step order.
        train_views: the train views it trained on (from ``train.json``; None before the run
            has finished).
    """

    run: Path
    rows: tuple[CurveRow, ...]
    train_views: int | None = None

    @property
    def best(self) -> CurveRow | None:
        """The row whose weights are in ``best.pt``: the last that set a new best."""
        marked = [r for r in self.rows if r.best]
        return marked[-1] if marked else None

    @property
    def label(self) -> str:
        views = f" ({self.train_views} train views)" if self.train_views is not None else ""
        return f"{self.run.name}{views}"


def read_rows(path: Path) -> list[CurveRow]:
    """The rows of a ``curve.csv``."""
    with open(path, newline="") as f:
        return [CurveRow.from_row(r) for r in csv.DictReader(f)]


def write_rows(path: Path, rows: Sequence[CurveRow]) -> None:
    """Write ``curve.csv`` at ``path`` with ``rows``, atomically."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(r.to_row() for r in rows)
    atomic_write_text(path, text.getvalue())


def append_row(path: Path, row: CurveRow) -> None:
    """Append ``row`` to ``curve.csv`` at ``path`` (with the header when the file is new)."""
    new = not Path(path).exists()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row.to_row())


def keep_rows_through(path: Path, step: int) -> list[CurveRow]:
    """Drop the rows after ``step`` from ``curve.csv`` (those a killed run wrote after its
    last checkpoint) and return the rows kept; a missing file keeps none."""
    path = Path(path)
    if not path.exists():
        return []
    kept = [r for r in read_rows(path) if r.step <= step]
    write_rows(path, kept)
    return kept


def read_curve(run: Path) -> Curve:
    """The curve of a run folder (``RUN/curve.csv``), with its train views from ``train.json``."""
    run = Path(run)
    path = run / CURVE_FILE
    if not path.is_file():
        raise HggdSimError(f"{run}: no {CURVE_FILE} (train with a [validate] table and every > 0)")
    card = run / "train.json"
    views = json.loads(card.read_text()).get("train_views") if card.is_file() else None
    return Curve(run, tuple(read_rows(path)), views)


def _number(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "-"


def _cells(row: CurveRow, best: CurveRow | None) -> list[str]:
    mark = "*" if row is best else ""
    values = (row.val_loss, row.cr, row.cfr, row.as_, row.mean)
    return [str(row.step), *(_number(v) for v in values), mark]


HEADER = ("step", "val loss", "CR", "CFR", "AS", "mean", "best")


def format_table(curves: Sequence[Curve]) -> str:
    """Each run's validations as a text table; ``*`` marks the row in ``best.pt``."""
    blocks = []
    for c in curves:
        best = c.best
        rows = [list(HEADER)] + [_cells(r, best) for r in c.rows]
        widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
        lines = [
            f"{c.run}: {len(c.rows)} validations"
            + (f", {c.train_views} train views" if c.train_views else "")
        ]
        lines += ["  " + "  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in rows]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def format_markdown(curves: Sequence[Curve]) -> str:
    """The validations as one markdown table (with a ``run`` column for several runs)."""
    several = len(curves) > 1
    header = (["run"] if several else []) + list(HEADER)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in curves:
        best = c.best
        for r in c.rows:
            cells = ([c.label] if several else []) + _cells(r, best)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: The plot's panels: (title, the value of a row).
PANELS = (
    ("validation loss", lambda r: r.val_loss),
    ("CR (coverage rate)", lambda r: r.cr),
    ("CFR (collision-free rate)", lambda r: r.cfr),
    ("AS (antipodal score)", lambda r: r.as_),
)


def plot_curves(curves: Sequence[Curve], path: Path) -> Path:
    """A PNG of the validation loss, CR, CFR and AS against the training step, one line per
    run, each run's best row ringed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(9.0, 6.4), sharex=True)
    for ax, (title, value) in zip(axes.flat, PANELS, strict=True):
        for c in curves:
            (line,) = ax.plot(
                [r.step for r in c.rows], [value(r) for r in c.rows], marker="o", ms=3, label=c.label
            )
            if c.best is not None:
                ax.plot([c.best.step], [value(c.best)], "o", ms=9, mfc="none", color=line.get_color())
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("training step")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("validation during training (rings: best.pt)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
