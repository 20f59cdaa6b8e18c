"""The markdown results tables of a folder of runs (``hggd-sim report DIR --markdown``).

Per task: one row per cell with the pooled rates and their episode-bootstrap intervals
(:mod:`hggd_sim.protocol.statistics`), each success interval's half-width, the episodes that
would bring it to +-2 points, and the attempt-level Wilson interval as a labelled extra; then
policy-by-policy matrices of paired differences (row minus column) in success and completion
rate, and the verdicts where a paired interval excludes 0.

The text depends only on the rows on disk and the fixed bootstrap settings, so a committed
table (docs/results/) can be checked against the runs it was made from.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from hggd_sim.paths import REPO_ROOT
from hggd_sim.protocol.compare import PairingError, check_pairable
from hggd_sim.protocol.statistics import (
    TARGET_HALF_WIDTH,
    BootstrapSettings,
    Interval,
    episodes_for_half_width,
    paired_intervals,
)

if TYPE_CHECKING:
    from hggd_sim.study.report import RunResult

#: The rates the matrices compare: (Summary/EpisodeIntervals attribute, heading).
MATRIX_RATES = (("grasp_success_rate", "success"), ("completion_rate", "completion"))


def display_path(root: Path) -> str:
    """``root`` relative to the repository when inside it (posix), else its name."""
    try:
        return Path(root).resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return Path(root).name


def method_note(settings: BootstrapSettings) -> list[str]:
    """The paragraph that says how the intervals were made."""
    points = 100 * TARGET_HALF_WIDTH
    return [
        f"Intervals are {100 * settings.level:.0f} % percentile intervals of a cluster bootstrap over "
        f"episodes ({settings.resamples} resamples, seed {settings.seed}): whole episodes are drawn with "
        "replacement and the pooled rate recomputed, since the attempts of one episode share a scene. "
        f'± is the success interval\'s half-width in points; "episodes for ±{points:.0f}" is the number '
        f"of episodes that would bring it to ±{points:.0f} points, n × (half-width / {points:.0f})², as a "
        'bootstrap half-width shrinks as 1/√n ("-" where every episode gave the same rate). The Wilson '
        "interval over attempts treats attempts as independent and is too narrow; it is shown only as "
        "an extra. † marks a zero-width interval: every episode gave the same rate, so resampling "
        "episodes cannot say how far the rate may be from the truth (more episodes would).",
        "",
        "Paired differences (row minus column, in points) resample the same episode indices for both "
        "cells (same task, objects and episode seeds); **bold** where the interval excludes 0, and only "
        "there does one policy beat the other.",
        "",
    ]


def task_tables(runs: list[RunResult], settings: BootstrapSettings | None = None) -> list[str]:
    """Markdown lines of every task's metric table, paired matrices and verdicts."""
    settings = settings or BootstrapSettings()
    lines: list[str] = []
    points = 100 * TARGET_HALF_WIDTH
    for task in _ordered(r.config.task for r in runs):
        cells = [r for r in runs if r.config.task == task]
        lines += [f"## Task `{task}`", ""]
        lines += [
            f"| policy | episodes | attempts | success % (95 % CI) | ± points | episodes for ±{points:.0f} "
            "| completion % (95 % CI) | declutter % (95 % CI) | success % CI, Wilson over attempts (extra) "
            "| attempts / object | perception s | planning s | execution s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in cells:
            s = r.summary
            hw = None if s.grasp_success_rate_ci95 is None else _half(s.grasp_success_rate_ci95)
            needed = None if hw is None else episodes_for_half_width(hw, s.episodes)
            lines.append(
                f"| {r.label} | {s.episodes} | {s.attempts} "
                f"| {_rate(s.grasp_success_rate, s.grasp_success_rate_ci95)} | {_num(_scaled(hw), 1)} "
                f"| {needed if needed is not None else '-'} "
                f"| {_rate(s.completion_rate, s.completion_rate_ci95)} "
                f"| {_rate(s.declutter_rate, s.declutter_rate_ci95)} "
                f"| {_bounds(s.grasp_success_rate_ci95_wilson_attempt_level)} "
                f"| {_num(s.attempts_per_object, 2)} | {_num(s.median_perception_s, 3)} "
                f"| {_num(s.median_planning_s, 3)} | {_num(s.median_execution_s, 3)} |"
            )
        lines.append("")
        lines += _cell_notes(cells)
        if len(cells) > 1:
            lines += _paired_section(cells, settings)
    return lines


def _cell_notes(cells: list[RunResult]) -> list[str]:
    """The run seeds and episode rules of a task's cells, and warnings where they mix."""
    seeds = sorted({r.config.seed for r in cells})
    rules = sorted({r.config.protocol for r in cells})
    versions = ", ".join(map(str, rules))
    lines = [f"Run seed(s): {', '.join(map(str, seeds))}. Episode rules: version {versions}.", ""]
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
    return lines


def _mixed_versions(cells: list[RunResult]) -> list[str]:
    """The packages (mujoco, torch) recorded at more than one version among ``cells``; cells
    that did not record their environment are left out, and torch is compared only between
    cells whose policy ran on torch (``torch_threads`` > 0)."""
    envs = [r.config.environment for r in cells if r.config.environment]
    mujoco = {e.get("mujoco") for e in envs}
    torch = {e.get("torch") for e in envs if e.get("torch_threads")}
    return [name for name, seen in (("mujoco", mujoco), ("torch", torch)) if len(seen) > 1]


def _paired_section(cells: list[RunResult], settings: BootstrapSettings) -> list[str]:
    pairs: dict[tuple[int, int], object] = {}
    for i, a in enumerate(cells):
        for j, b in enumerate(cells):
            if i == j:
                continue
            try:
                check_pairable(a.config, a.counts, b.config, b.counts, f"`{a.label}` vs `{b.label}`")
            except PairingError as e:
                pairs[i, j] = e
                continue
            pairs[i, j] = paired_intervals(a.counts, b.counts, settings)
    lines: list[str] = []
    verdicts: list[str] = []
    for rate, heading in MATRIX_RATES:
        lines += [f"Paired difference in {heading} rate, row minus column (points, 95 % CI):", ""]
        lines += ["| row − column | " + " | ".join(r.label for r in cells) + " |"]
        lines += ["|---|" + "---|" * len(cells)]
        for i, a in enumerate(cells):
            row = []
            for j, b in enumerate(cells):
                value = pairs.get((i, j))
                if value is None:
                    row.append("")
                elif isinstance(value, PairingError):
                    row.append("not paired")
                else:
                    d: Interval = getattr(value, rate)
                    row.append(_difference(d))
                    if j > i and d.estimate is not None and d.excludes_zero:
                        verdicts.append(_verdict(a.label, b.label, heading, d))
            lines.append(f"| {a.label} | " + " | ".join(row) + " |")
        lines.append("")
    unpaired = [str(e) for (i, j), e in sorted(pairs.items()) if i < j and isinstance(e, PairingError)]
    lines += [f"- {reason}" for reason in unpaired] + ([""] if unpaired else [])
    lines += verdicts or ["No paired difference excludes 0: no policy beats another here."]
    lines.append("")
    return lines


def _verdict(label_a: str, label_b: str, heading: str, d: Interval) -> str:
    """ "- `winner` beats `loser` on <heading> rate: +x (lo, hi)" for an interval excluding 0."""
    if d.low > 0:
        return f"- `{label_a}` beats `{label_b}` on {heading} rate: {_difference(d)}"
    flipped = Interval(None if d.estimate is None else -d.estimate, -d.high, -d.low)
    return f"- `{label_b}` beats `{label_a}` on {heading} rate: {_difference(flipped)}"


def _difference(d: Interval) -> str:
    if d.estimate is None:
        return "-"
    text = f"{100 * d.estimate:+.1f} ({100 * d.low:+.1f}, {100 * d.high:+.1f})"
    return f"**{text}**" if d.excludes_zero else text


def _half(bounds: tuple[float, float]) -> float:
    return (bounds[1] - bounds[0]) / 2


def _scaled(value: float | None) -> float | None:
    return None if value is None else 100 * value


def _rate(value: float | None, bounds: tuple[float, float] | None) -> str:
    if value is None:
        return "-"
    if bounds is None:
        return f"{100 * value:.1f}"
    return f"{100 * value:.1f} ({_bounds(bounds)}){' †' if bounds[0] == bounds[1] else ''}"


def _bounds(bounds: tuple[float, float] | None) -> str:
    return "-" if bounds is None else f"{100 * bounds[0]:.1f}-{100 * bounds[1]:.1f}"


def _ordered(items) -> list[str]:
    """Unique items in first-seen order."""
    return list(dict.fromkeys(items))


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"
