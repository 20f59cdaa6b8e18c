"""The report of a folder of runs: ``report.md`` plus PNG plots, from the rows on disk.

A run directory is any folder holding ``config.json`` and ``episodes.jsonl`` (see
:mod:`hggd_sim.protocol.store`). Metrics are recomputed from the rows with
:func:`hggd_sim.protocol.metrics.summarize` (attempt rows of unfinished episodes are left
out), so a report never trusts a stale ``summary.json``. Offline evaluations are JSON files
named ``offline_eval*.json`` (the output of ``hggd-sim eval-offline --json``) anywhere under
the folder (:mod:`hggd_sim.experiments.offline_results`).

Written files (into the folder, or ``out`` if given):
    report.md              per-task metric tables, the failure breakdown, offline results;
    success_rate.png       grasp success rate with 95 % Wilson intervals, per task and policy;
    outcomes.png           attempts per outcome, a stacked bar per (task, policy) cell;
    offline_cfr_vs_cr.png  CFR against CR over the top-k grasps, per offline evaluation
    offline_as_vs_cr.png   and AS against CR (both only where the files hold curve points).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hggd_sim.errors import HggdSimError
from hggd_sim.experiments.offline_results import (
    OfflineResult,
    find_offline,
    offline_markdown,
    plot_offline_curves,
)
from hggd_sim.protocol.metrics import Summary, summarize
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord
from hggd_sim.protocol.store import CONFIG_FILE, EPISODES_FILE, RunConfig, read_finished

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
        object_failures: (object, failed, executed) per object with a failed attempt, most
            failures first: executed attempts are those other than no_grasp and sim_error.
    """

    path: Path
    config: RunConfig
    summary: Summary
    privileged: bool | None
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
    return RunResult(path, config, summary, _is_privileged(config), _object_failures(attempts))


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
    runs = [load_run(p) for p in find_runs(root)]
    if not runs:
        raise HggdSimError(f"{root}: no run directories (folders with {CONFIG_FILE} and {EPISODES_FILE})")
    out.mkdir(parents=True, exist_ok=True)
    plot_success(runs, out / SUCCESS_PNG)
    plot_outcomes(runs, out / OUTCOMES_PNG)
    offline = find_offline(root)
    plotted = plot_offline_curves(offline, out)
    text = render_markdown(runs, offline, root, plotted)
    path = out / REPORT_FILE
    path.write_text(text)
    return path


def render_markdown(
    runs: list[RunResult], offline: list[OfflineResult], root: Path, plotted: bool = False
) -> str:
    """The text of report.md; ``plotted``: the offline curve PNGs were written beside it."""
    lines = [f"# Benchmark report: {root.name}", ""]
    lines += [
        "Grasp success rate = successes / executed attempts (no_grasp and sim_error excluded), "
        "with its 95 % Wilson score interval; completion = episodes fully cleared; declutter = "
        "objects removed by grasping / objects; times are medians over attempt rows in seconds.",
        "Privileged policies see the true scene and are upper bounds, not baselines.",
        "",
    ]
    for task in _ordered(r.config.task for r in runs):
        cells = [r for r in runs if r.config.task == task]
        lines += [f"## Task `{task}`", ""]
        lines += [
            "| policy | episodes | attempts | success % (95 % CI) | completion % | declutter % "
            "| attempts / object | perception s | planning s | execution s |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in cells:
            s = r.summary
            lo, hi = s.grasp_success_rate_ci95
            lines.append(
                f"| {r.label} | {s.episodes} | {s.attempts} | {_pct(s.grasp_success_rate)} "
                f"({100 * lo:.1f}-{100 * hi:.1f}) | {_pct(s.completion_rate)} | {_pct(s.declutter_rate)} "
                f"| {_num(s.attempts_per_object, 2)} | {_num(s.median_perception_s, 3)} "
                f"| {_num(s.median_planning_s, 3)} | {_num(s.median_execution_s, 3)} |"
            )
        seeds = sorted({r.config.seed for r in cells})
        rules = sorted({r.config.protocol for r in cells})
        versions = ", ".join(map(str, rules))
        lines += ["", f"Run seed(s): {', '.join(map(str, seeds))}. Episode rules: version {versions}.", ""]
        if len(rules) > 1:
            lines += [
                "**Warning:** these cells were run under different episode rules "
                "(`protocol` in config.json) and are not comparable; rerun the older ones.",
                "",
            ]
        mixed = _mixed_versions(cells)
        if mixed:
            lines += [
                f"**Note:** these cells were made with different {' and '.join(mixed)} versions "
                "(`environment` in config.json), which give other numbers; see constraints.txt.",
                "",
            ]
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
    """Grouped bars of the success rate per task, one bar per policy, Wilson intervals as error bars."""
    plt = _pyplot()
    tasks = _ordered(r.config.task for r in runs)
    labels = _ordered(r.label for r in runs)
    fig, ax = plt.subplots(figsize=(1.5 + 1.8 * len(tasks), 3.5))
    width = 0.8 / len(labels)
    for j, label in enumerate(labels):
        xs, ys, err = [], [], [[], []]
        for i, task in enumerate(tasks):
            r = next((r for r in runs if r.config.task == task and r.label == label), None)
            if r is None or r.summary.grasp_success_rate is None:
                continue
            p = 100 * r.summary.grasp_success_rate
            lo, hi = r.summary.grasp_success_rate_ci95
            xs.append(i + (j - (len(labels) - 1) / 2) * width)
            ys.append(p)
            err[0].append(p - 100 * lo)
            err[1].append(100 * hi - p)
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=label)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("grasp success rate [%]")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Grasp success rate (95 % Wilson interval)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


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


def _mixed_versions(cells: list[RunResult]) -> list[str]:
    """The packages (mujoco, torch) recorded at more than one version among ``cells``; cells
    that did not record their environment are left out, and torch is compared only between
    cells whose policy ran on torch (``torch_threads`` > 0)."""
    envs = [r.config.environment for r in cells if r.config.environment]
    mujoco = {e.get("mujoco") for e in envs}
    torch = {e.get("torch") for e in envs if e.get("torch_threads")}
    return [name for name, seen in (("mujoco", mujoco), ("torch", torch)) if len(seen) > 1]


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


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"
