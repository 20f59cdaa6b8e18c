"""Offline evaluations in a report: the CR/CFR/AS table per policy and the curves over top-k.

An offline evaluation is a JSON file named ``offline_eval*.json``, the output of
``hggd-sim eval-offline --json`` (:meth:`hggd_sim.labels.evaluate.OfflineReport.to_json`):
``cr``, ``cfr``, ``as`` of all predictions, ``views``, ``curves`` (the same metrics of the
top-k predictions at several k), ``policy``, ``privileged``, ``data``, ``split``, ``seed``.
Only ``cr``, ``cfr`` and ``as`` are required, so older files still make a table row.

As in the HGGD paper's figure, CFR and AS are plotted against CR as k grows: keeping more
of the ranked grasps covers more labels (CR up) at the price of worse grasps (CFR, AS down).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from hggd_sim.errors import HggdSimError

OFFLINE_GLOB = "offline_eval*.json"
CFR_CURVE_PNG = "offline_cfr_vs_cr.png"
AS_CURVE_PNG = "offline_as_vs_cr.png"


@dataclass(frozen=True)
class CurvePoint:
    """The pooled metrics of the top-k predictions (nan where undefined)."""

    k: int
    cr: float
    cfr: float
    as_: float


@dataclass(frozen=True)
class OfflineResult:
    """One offline-evaluation JSON: a policy's CR, CFR and AS on a dataset split.

    Attributes:
        path: the JSON file.
        cr, cfr, as_: the metrics of all predictions (nan where undefined).
        views: views evaluated (None if the file does not say).
        policy: the policy name ("" if the file does not say).
        privileged: whether the detector saw the true scene (None if the file does not say).
        data: the dataset folder ("" if unknown).
        split: the split ("" if unknown).
        curve: the top-k points in increasing k (empty for files without ``curves``).
    """

    path: Path
    cr: float
    cfr: float
    as_: float
    views: int | None
    policy: str = ""
    privileged: bool | None = None
    data: str = ""
    split: str = ""
    curve: tuple[CurvePoint, ...] = ()

    @property
    def label(self) -> str:
        """The policy name (the file stem when unknown), with "(privileged)" for a privileged one."""
        name = self.policy or self.path.stem
        return f"{name} (privileged)" if self.privileged else name


def read_offline(path: Path) -> OfflineResult:
    """Read one ``eval-offline --json`` file; raises HggdSimError naming it if it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        points = [
            CurvePoint(int(c["k"]), float(c["cr"]), float(c["cfr"]), float(c["as"]))
            for c in data.get("curves", [])
        ]
        curve = sorted(points, key=lambda c: c.k)
        privileged = data.get("privileged")
        return OfflineResult(
            path,
            float(data["cr"]),
            float(data["cfr"]),
            float(data["as"]),
            None if data.get("views") is None else int(data["views"]),
            policy=str(data.get("policy") or ""),
            privileged=None if privileged is None else bool(privileged),
            data=str(data.get("data") or ""),
            split=str(data.get("split") or ""),
            curve=tuple(curve),
        )
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as e:
        raise HggdSimError(f"{path}: not an offline evaluation (needs cr, cfr, as): {e!r}") from None


def find_offline(root: Path) -> list[OfflineResult]:
    """Sorted offline-evaluation results under ``root``."""
    return [read_offline(p) for p in sorted(Path(root).rglob(OFFLINE_GLOB))]


def offline_markdown(offline: list[OfflineResult], root: Path, plotted: bool) -> list[str]:
    """The report's "Offline evaluation" section; ``plotted``: the curve PNGs were written."""
    lines = ["## Offline evaluation", ""]
    if not offline:
        return lines + [f"No offline-evaluation results (`{OFFLINE_GLOB}`) in this folder.", ""]
    lines += [
        "CR = labels covered by a prediction (centre within 2 cm, rotation distance <= 0.1) / labels; "
        "CFR = collision-free predictions / predictions; AS = mean antipodal quality of the predictions "
        "(0 for a grasp that holds nothing); all predictions of every view, pooled.",
        "",
        "| policy | data | split | views | CR | CFR | AS | file |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for o in offline:
        views = "-" if o.views is None else str(o.views)
        metrics = " | ".join(_metric(v) for v in (o.cr, o.cfr, o.as_))
        where = f"{o.data or '-'} | {o.split or '-'} | {views}"
        lines.append(f"| {o.label} | {where} | {metrics} | {o.path.relative_to(root)} |")
    lines.append("")
    if plotted:
        ks = sorted({p.k for o in offline for p in o.curve})
        lines += [
            f"CFR and AS against CR of the top-k predictions, k = {', '.join(map(str, ks))}:",
            "",
            f"![CFR vs CR]({CFR_CURVE_PNG})",
            "",
            f"![AS vs CR]({AS_CURVE_PNG})",
            "",
        ]
    else:
        lines += ["No curve points in these files (`curves`, written by `hggd-sim eval-offline --json`).", ""]
    return lines


def plot_offline_curve(offline: list[OfflineResult], metric: str, path: Path) -> None:
    """One line per result of ``metric`` ("cfr" or "as") against CR over k, each point labelled k."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    attr, name = {"cfr": ("cfr", "CFR (collision-free rate)"), "as": ("as_", "AS (antipodal score)")}[metric]
    fig, ax = plt.subplots(figsize=(5.0, 3.8))
    top = 1.0
    for o in offline:
        points = [(p.k, p.cr, getattr(p, attr)) for p in o.curve]
        points = [p for p in points if math.isfinite(p[1]) and math.isfinite(p[2])]
        if not points:
            continue
        legend = f"{o.label} [{o.split}]" if o.split else o.label
        style = "--" if o.privileged else "-"
        xs, ys = [p[1] for p in points], [p[2] for p in points]
        top = max(top, *ys)
        (line,) = ax.plot(xs, ys, style, marker="o", ms=4, label=legend)
        for k, x, y in points:
            ax.annotate(
                str(k), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6, color=line.get_color()
            )
    ax.set_xlabel("CR (coverage rate)")
    ax.set_ylabel(name)
    ax.set_xlim(left=0)
    ax.set_ylim(0, 1.05 * top)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{metric.upper()} vs CR over the top-k grasps (points: k)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_offline_curves(offline: list[OfflineResult], out: Path) -> bool:
    """Write the CFR-vs-CR and AS-vs-CR PNGs into ``out``; False (nothing written) without curves."""
    if not any(o.curve for o in offline):
        return False
    plot_offline_curve(offline, "cfr", Path(out) / CFR_CURVE_PNG)
    plot_offline_curve(offline, "as", Path(out) / AS_CURVE_PNG)
    return True


def _metric(value: float) -> str:
    return f"{value:.3f}" if math.isfinite(value) else "-"
