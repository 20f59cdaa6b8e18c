"""The command line's words and value checks: the command list, the help layout, argument types.

:data:`COMMANDS` is the one list of sub-commands, grouped and with their one-line summaries;
the top-level help is built from it (:func:`description`). :class:`HelpFormatter` shows each
option's default and fills the ``{tasks}`` and ``{policies}`` marks of any help text with the
names found on disk, importing the listings only when help is printed. The argument types
reject bad counts, seeds and ports with argparse's own error, which names the flag.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

#: The sub-commands by group: (group title, ((command, one-line summary), ...)).
COMMANDS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    (
        "Benchmark a grasp detector",
        (
            ("demo", "run one recorded clutter-clearing episode on the defaults"),
            ("run", "run seeded clutter-clearing episodes of a task with a policy"),
            ("experiment", "run every (task, policy) cell of an experiment file"),
        ),
    ),
    (
        "Read the results",
        (
            ("report", "write report.md and plots for every run under a folder"),
            ("compare", "paired differences (success, completion, declutter) of two runs"),
            ("diagnose", "replay a run's attempts on one object and say why they failed"),
            ("view", "open a recording (.rrd) in the rerun viewer"),
        ),
    ),
    (
        "Scenes and objects",
        (
            ("scene", "build one scene and write its image, depth, camera and object list"),
            ("objects", "list the objects of an object set"),
            ("assets", "convex-decompose an object set into the cache (assets build)"),
        ),
    ),
    (
        "Train and evaluate a learned detector offline",
        (
            ("dataset", "generate a labelled grasp dataset (scenes, views, grasp labels)"),
            ("eval-offline", "score a policy's grasps against a dataset's labels (CR, CFR, AS)"),
            ("train", "train HGGD from a training file (train/*.toml)"),
            ("train-curve", "print or plot the validation curves of training runs"),
        ),
    ),
)

_EXAMPLE = """\
Example: one recorded episode, its recording, 20 episodes of a baseline, a report:
  hggd-sim demo --out demo_out
  hggd-sim view demo_out/recordings/episode_0000.rrd
  hggd-sim run --task pile --policy antipodal --episodes 20 --out runs/pile-ap
  hggd-sim report runs"""


def summary(command: str) -> str:
    """The one-line summary of ``command`` in :data:`COMMANDS`."""
    for _, commands in COMMANDS:
        for name, text in commands:
            if name == command:
                return text
    raise KeyError(f"no command '{command}' in COMMANDS")


def description() -> str:
    """The top-level help text: what the tool does, the commands by group, the names of the
    tasks and policies, and an example."""
    width = max(len(name) for _, commands in COMMANDS for name, _ in commands) + 2
    lines = [
        "Benchmark 6-DoF grasp detectors in simulation: a UR5e arm with a Robotiq 2F-85 gripper",
        "clears cluttered tables in MuJoCo, one seeded scene per episode, and every attempt,",
        "episode and summary is written to a run folder.",
    ]
    for title, commands in COMMANDS:
        lines += ["", f"{title}:"]
        lines += [f"  {name:{width}s}{text}" for name, text in commands]
    lines += [
        "",
        "Tasks (tasks/*.toml, or give a .toml path): {tasks}",
        "Policies (policies/*.toml, or give a .toml path): {policies}",
        "",
        _EXAMPLE,
        "",
        "`hggd-sim COMMAND -h` lists a command's options.",
    ]
    return "\n".join(lines)


def _names() -> dict[str, str]:
    from hggd_sim.detectors.registry import available_policies
    from hggd_sim.task import available_tasks

    return {"tasks": ", ".join(available_tasks()), "policies": ", ".join(available_policies())}


def _fill(text: str) -> str:
    return text.format(**_names()) if "{tasks}" in text or "{policies}" in text else text


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written; each option's help ends with its default where it has
    one (not None, False or empty) and the help does not already say it."""

    def _format_text(self, text: str) -> str:
        width = max(self._width - self._current_indent, 40)
        lines = [
            textwrap.fill(_fill(line), width, subsequent_indent="  ") if _fill(line) != line else line
            for line in text.split("\n")
        ]
        return super()._format_text("\n".join(lines))

    def _get_help_string(self, action: argparse.Action) -> str:
        text = _fill(action.help or "")
        default = action.default
        shown = not (default is None or isinstance(default, bool) or default in ([], argparse.SUPPRESS))
        if shown and "default" not in text and "%(default)" not in text:
            text += " (default: %(default)s)"
        return text


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got '{text}'") from None


def positive_int(text: str) -> int:
    """A count (episodes, workers, scenes, views...): a whole number of at least 1."""
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got '{text}'")
    return value


def non_negative_int(text: str) -> int:
    """A seed or thread count: a whole number of at least 0."""
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got '{text}'")
    return value


def positive_float(text: str) -> float:
    """A duration in seconds: a number greater than 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got '{text}'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be greater than 0, got '{text}'")
    return value


def port(text: str) -> int:
    """A TCP port: a whole number in 1..65535."""
    value = _whole(text)
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port in 1..65535, got '{text}'")
    return value


def index_list(text: str) -> list[int]:
    """Comma-separated episode indices, e.g. ``0,3,7``: whole numbers of at least 0."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"must list at least one episode, got '{text}'")
    return [non_negative_int(p) for p in parts]


def add_command(sub: Any, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A sub-command parser with its summary from :data:`COMMANDS` as its description (the
    top-level help lists the commands by group, from the same table)."""
    text = summary(name)
    return sub.add_parser(name, description=text[0].upper() + text[1:] + ".", **kwargs)
