"""The report of a folder of runs: ``report.md`` plus PNG plots, from the rows on disk.

A run directory is any folder holding ``config.json`` and ``episodes.jsonl`` (see
:mod:`hggd_sim.protocol.store`). Metrics are recomputed from the rows with
:func:`hggd_sim.protocol.metrics.summarize` (attempt rows of unfinished episodes are left
out), so a report never trusts a stale ``summary.json``. Offline evaluations are JSON files
named ``offline_eval*.json`` (the output of ``hggd-sim eval-offline --json``) anywhere under
the folder (:mod:`hggd_sim.study.offline_results`).

Intervals are episode-level (a cluster bootstrap over episodes); the per-task tables and
paired matrices are those of :mod:`hggd_sim.study.tables`, which
:func:`write_tables` writes alone (``hggd-sim report DIR --markdown``).

Written files (into the folder, or ``out`` if given):
    report.md              per-task metric tables and paired differences, the failure
                           breakdown, offline results;
    success_rate.png       grasp success rate with its 95 % episode-bootstrap interval, per
                           task and policy, each bar labelled with its rate and attempts;
    outcomes.png           attempts per outcome, a stacked bar per (task, policy) cell;
    offline_cfr_vs_cr.png  CFR against CR over the top-k grasps, per offline evaluation
    offline_as_vs_cr.png   and AS against CR (both only where the files hold curve points).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from hggd_sim.errors import HggdSimError
from hggd_sim.protocol.metrics import Summary, summarize
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord
from hggd_sim.protocol.statistics import BootstrapSettings, EpisodeCounts
from hggd_sim.protocol.store import CONFIG_FILE, EPISODES_FILE, RunConfig, read_finished
from hggd_sim.study.offline_results import (
    OfflineResult,
    find_offline,
    offline_markdown,
    plot_offline_curves,
)
from hggd_sim.study.tables import display_path, method_note, task_tables

REPORT_FILE = "report.md"
SUCCESS_PNG = "success_rate.png"
OUTCOMES_PNG = "outcomes.png"
#: Objects listed per cell in the report's failures-by-object table.
TOP_FAILING_OBJECTS = 3


@dataclass(frozen=True)
class RunResult:
    """One run directory, read back.

    Attributes:
        path: the run directory.
        config: its ``config.json``.
        summary: metrics recomputed from its finished episodes.
        privileged: whether its detector sees the true scene (None if the class cannot be imported).
        counts: per-episode counts, for the paired comparisons.
        object_failures: (object, failed, executed) per object with a failed attempt, most
            failures first: executed attempts are those other than no_grasp and sim_error.
    """

    path: Path
    config: RunConfig
    summary: Summary
    privileged: bool | None
    counts: EpisodeCounts
    object_failures: tuple[tuple[str, int, int], ...] = ()

    @property
    def label(self) -> str:
        """The policy name, with "(privileged)" for a privileged detector."""
        return f"{self.config.policy} (privileged)" if self.privileged else self.config.policy


def find_runs(root: Path) -> list[Path]:
    """Sorted run directories under ``root`` (``root`` itself included)."""
    root = Path(root)
    found = {p.parent for p in root.rglob(CONFIG_FILE) if (p.parent / EPISODES_FILE).is_file()}
    return sorted(found)


def load_run(path: Path) -> RunResult:
    """Read one run directory; attempt rows of unfinished episodes are dropped."""
    path = Path(path)
    config, episodes, attempts = read_finished(path)
    summary = summarize(attempts, episodes, task=config.task, policy=config.policy, seed=config.seed)
    counts = EpisodeCounts.from_records(attempts, episodes)
    return RunResult(path, config, summary, _is_privileged(config), counts, _object_failures(attempts))


def load_runs(root: Path) -> list[RunResult]:
    """Every run directory under ``root``, read; raises HggdSimError when there is none."""
    runs = [load_run(p) for p in find_runs(Path(root))]
    if not runs:
        raise HggdSimError(f"{root}: no run directories (folders with {CONFIG_FILE} and {EPISODES_FILE})")
    return runs


def _object_failures(attempts: list[AttemptRecord]) -> tuple[tuple[str, int, int], ...]:
    executed: dict[str, int] = {}
    failed: dict[str, int] = {}
    for a in attempts:
        if a.object_name is None or a.outcome in (Outcome.NO_GRASP, Outcome.SIM_ERROR):
            continue
        executed[a.object_name] = executed.get(a.object_name, 0) + 1
        if a.outcome != Outcome.SUCCESS:
            failed[a.object_name] = failed.get(a.object_name, 0) + 1
    rows = [(name, n, executed[name]) for name, n in failed.items()]
    return tuple(sorted(rows, key=lambda row: (-row[1], row[0])))


def write_report(root: Path, out: Path | None = None) -> Path:
    """Write ``report.md`` and the PNGs for every run under ``root``; returns the report path."""
    root = Path(root)
    out = Path(out) if out is not None else root
    runs = load_runs(root)
    out.mkdir(parents=True, exist_ok=True)
    plot_success(runs, out / SUCCESS_PNG)
    plot_outcomes(runs, out / OUTCOMES_PNG)
    offline = find_offline(root)
    plotted = plot_offline_curves(offline, out)
    text = render_markdown(runs, offline, root, plotted)
    path = out / REPORT_FILE
    path.write_text(text)
    return path


#: What a privileged policy's figures mean, under every results table.
PRIVILEGED_NOTE = (
    "Privileged policies see the true scene: a reference for the executor with perfect perception, "
    "not a baseline. They propose only the grasps they hold for each object (the oracle: those "
    "sampled on its mesh); where none of them passes the pipeline they propose none, which ends "
    "the episode (`no_grasp`), so their completion rate is no upper bound."
)


def render_tables(runs: list[RunResult], root: Path) -> str:
    """The markdown results tables alone (what ``hggd-sim report DIR --markdown`` writes)."""
    source = display_path(root)
    lines = [
        f"# Results: {Path(root).name}",
        "",
        f"Generated from the run folders in `{source}` by `hggd-sim report {source} --markdown`; "
        "do not edit by hand (tests/test_results_tables.py compares the committed tables with the runs).",
        "",
        *method_note(BootstrapSettings()),
        PRIVILEGED_NOTE,
        "",
        *task_tables(runs),
        "Run directories: " + ", ".join(f"`{r.path.relative_to(root).as_posix()}`" for r in runs),
        "",
    ]
    return "\n".join(lines)


def write_tables(root: Path, out: str | Path | None = None) -> str:
    """Write the results tables of the runs under ``root`` to ``out`` (stdout when None or
    "-"); returns the text."""
    text = render_tables(load_runs(root), Path(root))
    if out is None or str(out) == "-":
        sys.stdout.write(text)
    else:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text, encoding="utf-8")
    return text


def render_markdown(
    runs: list[RunResult], offline: list[OfflineResult], root: Path, plotted: bool = False
) -> str:
    """The text of report.md; ``plotted``: the offline curve PNGs were written beside it."""
    lines = [f"# Benchmark report: {root.name}", ""]
    lines += [
        "Grasp success rate = successes / executed attempts (no_grasp and sim_error excluded); "
        "completion = episodes fully cleared; declutter = objects removed by grasping / objects; "
        "times are medians over attempt rows in seconds.",
        "",
        *method_note(BootstrapSettings()),
        PRIVILEGED_NOTE,
        "",
    ]
    lines += task_tables(runs)
    outcomes = [o.value for o in Outcome]
    lines += ["## Failure breakdown", "", "Attempt rows per outcome (all rows, no_grasp included).", ""]
    lines += ["| task | policy | " + " | ".join(outcomes) + " |", "|---|---|" + "---|" * len(outcomes)]
    for r in runs:
        counts = " | ".join(str(r.summary.outcomes.get(o, 0)) for o in outcomes)
        lines.append(f"| {r.config.task} | {r.label} | {counts} |")
    lines += [
        "",
        "## Failed attempts by object",
        "",
        f"The {TOP_FAILING_OBJECTS} objects with the most failed attempts in each cell: failed / executed "
        "attempts on that object, and that object's share of the cell's failures.",
        "",
        "| task | policy | failed attempts | objects |",
        "|---|---|---|---|",
    ]
    for r in runs:
        total = sum(n for _, n, _ in r.object_failures)
        top = ", ".join(
            f"`{name}` {n}/{executed} ({100 * n / total:.0f} %)"
            for name, n, executed in r.object_failures[:TOP_FAILING_OBJECTS]
        )
        lines.append(f"| {r.config.task} | {r.label} | {total} | {top or '-'} |")
    lines += ["", f"![success rate]({SUCCESS_PNG})", "", f"![outcomes]({OUTCOMES_PNG})", ""]
    lines += offline_markdown(offline, root, plotted)
    lines += ["Run directories: " + ", ".join(f"`{r.path.relative_to(root)}`" for r in runs), ""]
    return "\n".join(lines)


def plot_success(runs: list[RunResult], path: Path) -> None:
    """Write :func:`success_figure` of ``runs`` to ``path`` (PNG)."""
    plt = _pyplot()
    fig = success_figure(runs)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def success_figure(runs: list[RunResult]):
    """Grouped bars of the grasp success rate per task, one bar per policy, with the
    episode-bootstrap 95 % interval as error bars.

    Each bar is labelled above its interval with its rate (percent) and ``n``, its executed
    attempts. The legend sits below the axes, where it covers no bar, and the layout is
    constrained so that the title and labels stay inside the figure. Returns the
    matplotlib Figure (the caller closes it).
    """
    plt = _pyplot()
    tasks = _ordered(r.config.task for r in runs)
    labels = _ordered(r.label for r in runs)
    width = 0.8 / len(labels)
    fig, ax = plt.subplots(
        figsize=(max(6.4, 1.2 + 0.42 * len(tasks) * len(labels)), 4.6), layout="constrained"
    )
    for j, label in enumerate(labels):
        for i, task in enumerate(tasks):
            r = next((r for r in runs if r.config.task == task and r.label == label), None)
            if r is None or r.summary.grasp_success_rate is None:
                continue
            p = 100 * r.summary.grasp_success_rate
            ci = r.summary.grasp_success_rate_ci95
            lo, hi = (p, p) if ci is None else (100 * ci[0], 100 * ci[1])
            x = i + (j - (len(labels) - 1) / 2) * width
            ax.bar(
                x,
                p,
                width,
                yerr=[[p - lo], [hi - p]],
                capsize=2,
                color=f"C{j}",
                label=label if i == 0 else None,
            )
            text = f"{p:.0f} %  n={r.summary.attempts}"
            ax.text(x, hi + 2, text, rotation=90, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_xlim(-0.5, len(tasks) - 0.5)
    ax.set_ylabel("grasp success rate [%]")
    ax.set_ylim(0, 140)
    ax.set_yticks(range(0, 101, 20))
    ax.spines[["top", "right"]].set_visible(False)
    ax.spines["left"].set_bounds(0, 100)
    note = "95 % interval: bootstrap over episodes; n = executed attempts"
    ax.set_title(f"Grasp success rate per task and policy\n{note}", fontsize=10)
    fig.legend(loc="outside lower center", ncols=min(len(labels), 4), fontsize=8, frameon=False)
    return fig


def plot_outcomes(runs: list[RunResult], path: Path) -> None:
    """A stacked bar of attempt rows per outcome for every (task, policy) cell."""
    plt = _pyplot()
    names = [f"{r.config.task}\n{r.label}" for r in runs]
    fig, ax = plt.subplots(figsize=(1.5 + 1.3 * len(runs), 4.0))
    bottom = [0] * len(runs)
    for outcome in Outcome:
        counts = [r.summary.outcomes.get(outcome.value, 0) for r in runs]
        if not any(counts):
            continue
        ax.bar(range(len(runs)), counts, bottom=bottom, label=outcome.value)
        bottom = [b + c for b, c in zip(bottom, counts, strict=True)]
    ax.set_xticks(range(len(runs)), names, fontsize=7)
    ax.set_ylabel("attempt rows")
    ax.set_title("Attempts by outcome")
    ax.legend(fontsize=8, bbox_to_anchor=(1.0, 1.0), loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _is_privileged(config: RunConfig) -> bool | None:
    from hggd_sim.detectors.registry import detector_class

    ref = config.policy_settings.get("detector_class") or config.policy_settings.get("detector")
    if not ref:
        return None
    try:
        return bool(detector_class(str(ref)).privileged)
    except HggdSimError:
        return None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ordered(items) -> list[str]:
    """Unique items in first-seen order."""
    return list(dict.fromkeys(items))
