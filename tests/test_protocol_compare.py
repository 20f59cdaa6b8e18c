"""Paired comparison of two run directories, and ``hggd-sim compare`` / ``report --markdown``."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.cli import main
from hggd_sim.protocol.compare import PairingError, compare_runs, format_comparison
from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp, EndReason, EpisodeRecord
from hggd_sim.protocol.store import RunConfig, RunStore
from hggd_sim.study.report import load_runs, render_tables

GRASP = ChosenGrasp(np.eye(4), 0.05, 1.0)


def _write(folder, policy, outcomes, objects=3, task="pile", object_set="ycb-test", seed=0):
    """A run whose episode i made the attempts ``outcomes[i]`` on ``objects`` objects."""
    config = RunConfig(task, policy, seed, {"name": task, "scene": {"objects": object_set}}, {"name": policy})
    with RunStore.open(folder, config) as store:
        for episode, row in enumerate(outcomes):
            s = store.episode_seed(episode)
            for attempt, outcome in enumerate(row):
                store.append_attempt(
                    AttemptRecord(episode, s, attempt, GRASP, outcome, 0, "cup", (), 0.1, 0.01, 0.2)
                )
            removed = row.count("success")
            cleared = removed == objects
            reason = EndReason.CLEARED if cleared else EndReason.MAX_ATTEMPTS
            store.append_episode(
                EpisodeRecord(episode, s, task, policy, objects, removed, len(row), cleared, reason, 0, 1.0)
            )
    return folder


# A clears each of its 4 episodes (3 objects) in 3 attempts; B removes 2 of the 3 objects in
# every episode, with 4 attempts in episodes 0 and 1 and 5 in episodes 2 and 3.
A = [["success"] * 3] * 4
B = [["slipped", "success", "success", "empty"]] * 2 + [["empty", "success", "empty", "success", "empty"]] * 2


def test_compare_runs_by_hand(tmp_path):
    a = _write(tmp_path / "pile-a", "a", A)
    b = _write(tmp_path / "pile-b", "b", B)
    c = compare_runs(a, b)
    assert (c.label_a, c.label_b, c.task, c.episodes) == ("a", "b", "pile", 4)
    # success: A 12/12, B 8/18 -> 1 - 4/9 = +0.556. B's per-episode rates are 2/4 or 2/5, so its
    # pooled rate lies in [2/5, 2/4] in any resample: the difference in [0.5, 0.6], above 0.
    d = c.difference.grasp_success_rate
    assert d.estimate == pytest.approx(1 - 8 / 18)
    assert 0.5 <= d.low < d.estimate < d.high <= 0.6
    assert c.verdict("grasp_success_rate") == "a beats b on grasp success rate"
    # completion: 4/4 - 0/4 and declutter 12/12 - 8/12 in every resample.
    for rate, value in (("completion_rate", 1.0), ("declutter_rate", 1 / 3)):
        diff = getattr(c.difference, rate)
        assert diff.estimate == pytest.approx(value) and diff.low == pytest.approx(value)
        assert diff.high == pytest.approx(value)
    assert c.rates_b.grasp_success_rate.estimate == pytest.approx(8 / 18)
    text = format_comparison(c)
    assert "A = a, B = b, 4 paired episodes" in text and "+55.6" in text
    # B against itself under another name: no difference, and the verdict says so.
    b2 = _write(tmp_path / "pile-b2", "b2", B)
    same = compare_runs(b, b2)
    assert same.difference.grasp_success_rate.estimate == 0.0
    assert (
        same.verdict("completion_rate") == "no difference shown on completion rate (the interval includes 0)"
    )
    # the same policy name: the runs are named by their paths
    assert compare_runs(b, b).label_a == str(b)


def test_compare_refuses_runs_that_are_not_paired(tmp_path):
    a = _write(tmp_path / "a", "a", A)
    cases = {
        "task differs": _write(tmp_path / "t", "b", B, task="packed"),
        "object set .* differs": _write(tmp_path / "o", "b", B, object_set="ycb-train"),
        "4 of 4 episodes have different seeds": _write(tmp_path / "s", "b", B, seed=1),
        "finished episodes differ .1 only in the first": _write(tmp_path / "e", "b", B[:3]),
        "4 of 4 episodes have different numbers of objects": _write(tmp_path / "n", "b", B, objects=4),
    }
    for message, other in cases.items():
        with pytest.raises(PairingError, match=message):
            compare_runs(a, other)


def test_cli_compare_and_markdown_tables(tmp_path, capsys):
    root = tmp_path / "results"
    _write(root / "pile-a", "a", A)
    _write(root / "pile-b", "b", B)
    assert main(["compare", str(root / "pile-a"), str(root / "pile-b")]) == 0
    out = capsys.readouterr().out
    assert "a beats b on grasp success rate" in out and "a beats b on completion rate" in out
    assert main(["compare", str(root / "pile-a"), str(_write(tmp_path / "x", "b", B, seed=3))]) == 2
    assert f"{root / 'pile-a'} vs {tmp_path / 'x'}: not paired" in capsys.readouterr().err
    # --markdown without a file: the tables on stdout; with one: the same text in the file.
    assert main(["report", str(root), "--markdown"]) == 0
    stdout = capsys.readouterr().out
    assert stdout == render_tables(load_runs(root), root)
    assert "| a |  | **+55.6 (" in stdout and "- `a` beats `b` on success rate: **+55.6 (" in stdout
    assert "| b | **-55.6 (" in stdout
    assert "- `a` beats `b` on completion rate: **+100.0 (+100.0, +100.0)**" in stdout
    assert main(["report", str(root), "--markdown", str(tmp_path / "t" / "tables.md")]) == 0
    assert (tmp_path / "t" / "tables.md").read_text() == stdout
    assert not (root / "report.md").exists()
