"""The report of a folder of runs, from hand-written rows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp, EndReason, EpisodeRecord
from hggd_sim.protocol.store import RunConfig
from hggd_sim.study.report import find_offline, find_runs, load_run, write_report

GRASP = ChosenGrasp(np.eye(4), 0.05, 1.0)

# (episode, attempt, outcome, perception_s, planning_s, execution_s)
ROWS = [
    (0, 0, "success", 0.10, 0.01, 0.20),
    (0, 1, "empty", 0.20, 0.02, 0.30),
    (0, 2, "success", 0.30, 0.03, 0.40),
    (1, 0, "slipped", 0.40, 0.04, 0.50),
    (1, 1, "success", 0.50, 0.05, 0.60),
    (1, 2, "no_grasp", 0.60, None, None),
]


def _write_run(folder, task, policy, detector_class, rows, episodes, extra_attempt=False):
    folder.mkdir(parents=True)
    config = RunConfig(task, policy, 7, {"name": task}, {"name": policy, "detector_class": detector_class})
    (folder / "config.json").write_text(json.dumps(config.to_dict()))
    lines = []
    for ep, att, outcome, perc, plan, ex in rows:
        record = AttemptRecord(
            episode=ep,
            episode_seed=100 + ep,
            attempt=att,
            grasp=None if outcome == "no_grasp" else GRASP,
            outcome=outcome,
            object_index=None if outcome == "no_grasp" else 0,
            object_name=None if outcome == "no_grasp" else "cup",
            knocked_off=(),
            perception_s=perc,
            planning_s=plan,
            execution_s=ex,
        )
        lines.append(record.to_json())
    if extra_attempt:  # an attempt row of an unfinished episode: must not count
        lines.append(lines[0].replace('"episode":0', '"episode":9'))
    (folder / "attempts.jsonl").write_text("\n".join(lines) + "\n")
    (folder / "episodes.jsonl").write_text("".join(e.to_json() + "\n" for e in episodes))


def _episodes(task, policy):
    return [
        EpisodeRecord(0, 100, task, policy, 2, 2, 3, True, EndReason.CLEARED, 0, 3.0),
        EpisodeRecord(1, 101, task, policy, 3, 1, 3, False, EndReason.NO_GRASP, 0, 4.0),
    ]


def test_report_tables_and_plots(tmp_path):
    root = tmp_path / "results"
    _write_run(
        root / "tiny-random",
        "tiny",
        "random",
        "hggd_sim.detectors.random:RandomDetector",
        ROWS,
        _episodes("tiny", "random"),
        extra_attempt=True,
    )
    oracle_rows = [r for r in ROWS if r[0] == 0] + [(1, 0, "success", 0.1, 0.1, 0.1)]
    oracle_eps = [
        EpisodeRecord(0, 100, "tiny", "oracle", 2, 2, 3, True, EndReason.CLEARED, 0, 3.0),
        EpisodeRecord(1, 101, "tiny", "oracle", 1, 1, 1, True, EndReason.CLEARED, 0, 1.0),
    ]
    _write_run(
        root / "tiny-oracle",
        "tiny",
        "oracle",
        "hggd_sim.detectors.oracle:OracleDetector",
        oracle_rows,
        oracle_eps,
    )
    (root / "notes").mkdir()  # not a run directory
    assert [p.name for p in find_runs(root)] == ["tiny-oracle", "tiny-random"]

    run = load_run(root / "tiny-random")
    assert run.summary.attempts == 5 and run.summary.successes == 3
    assert not run.privileged and load_run(root / "tiny-oracle").privileged

    text = write_report(root).read_text()
    # random: episode 0 has 2/3 successes, episode 1 1/2. A resample of the two episodes is
    # (0, 0), (1, 1) or mixed with probabilities 1/4, 1/4, 1/2: pooled 4/6, 2/4 or 3/5, so the
    # 2.5th and 97.5th percentiles are 50.0 and 66.7; half-width 8.3 points, and +-2 points
    # would take 2 * (8.33 / 2)^2 = 34.7 -> 35 episodes. Completion 1 or 0 per episode: 0-100;
    # declutter 2/2 or 1/3 per episode: 1/3 .. 1. The extra, Wilson for 3/5 over attempts:
    # centre (0.6 + 1.96^2/10) / (1 + 1.96^2/5) = 0.5566, half-width
    # 1.96 / 1.7683 * sqrt(0.6 * 0.4 / 5 + 1.96^2 / 100) = 0.3258 -> (0.2307, 0.8824).
    # Attempts per object 5/3, median perception of 0.1..0.6 = 0.35, planning of 0.01..0.05 =
    # 0.03, execution of 0.2..0.6 = 0.4.
    row = (
        "| random | 2 | 5 | 60.0 (50.0-66.7) | 8.3 | 35 | 50.0 (0.0-100.0) | 60.0 (33.3-100.0) | 23.1-88.2 "
        "| 1.67 | 0.350 | 0.030 | 0.400 |"
    )
    assert row in text
    # oracle: 2/3 and 1/1: resamples pool 4/6, 2/2 or 3/4 -> 66.7-100.0, +-16.7 points,
    # 2 * (16.67 / 2)^2 = 138.9 -> 139 episodes; both episodes cleared: zero-width intervals (†).
    oracle = (
        "| oracle (privileged) | 2 | 4 | 75.0 (66.7-100.0) | 16.7 | 139 | 100.0 (100.0-100.0) † "
        "| 100.0 (100.0-100.0) † | 30.1-95.4 | 1.33 |"
    )
    assert oracle in text
    # The two cells share episode seeds but not their scenes (episode 1 has 1 object vs 3).
    assert "not paired: 1 of 2 episodes have different numbers of objects, first episode 1" in text
    # failure breakdown in taxonomy order: success no_grasp unreachable collision empty slipped sim_error
    assert "| tiny | random | 3 | 1 | 0 | 0 | 1 | 1 | 0 |" in text
    assert "No offline-evaluation results" in text
    assert "Episode rules: version 2." in text and "different episode rules" not in text
    # Failures by object: the unfinished episode's row and the no-grasp row are not attempts on it.
    assert run.object_failures == (("cup", 2, 5),)
    assert "| tiny | random | 2 | `cup` 2/5 (100 %) |" in text
    assert "| tiny | oracle (privileged) | 1 | `cup` 1/4 (100 %) |" in text
    for name in ("success_rate.png", "outcomes.png"):
        data = (root / name).read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_warns_when_cells_ran_under_different_episode_rules(tmp_path):
    root = tmp_path / "results"
    for policy in ("random", "oracle"):
        _write_run(root / f"tiny-{policy}", "tiny", policy, "x:Y", ROWS, _episodes("tiny", policy))
    config = root / "tiny-oracle" / "config.json"
    old = json.loads(config.read_text())
    del old["protocol"]  # a cell from before the field: version 1
    config.write_text(json.dumps(old))
    text = write_report(root).read_text()
    assert "Episode rules: version 1, 2." in text and "different episode rules" in text


def test_report_notes_cells_made_with_different_versions(tmp_path):
    root = tmp_path / "results"
    for policy in ("random", "oracle", "hggd"):
        _write_run(root / f"tiny-{policy}", "tiny", policy, "x:Y", ROWS, _episodes("tiny", policy))

    def set_environment(policy, **env):
        path = root / f"tiny-{policy}" / "config.json"
        config = json.loads(path.read_text())
        config["environment"] = {"python": "3.11.7", "torch": "2.13.0", "torch_threads": 0, **env}
        path.write_text(json.dumps(config))

    # One cell from before the environment was recorded beside one that records it: no note.
    set_environment("random", mujoco="4.0.1")
    text = write_report(root).read_text()
    assert "different mujoco" not in text and "versions (`environment`" not in text
    assert load_run(root / "tiny-oracle").config.environment == {}
    # torch differs only where a policy did not use it: no note either.
    set_environment("oracle", mujoco="4.0.1", torch="2.12.0")
    assert "versions (`environment`" not in write_report(root).read_text()
    set_environment("hggd", mujoco="4.1.0", torch="2.12.0", torch_threads=2)
    text = write_report(root).read_text()
    assert "made with different mujoco versions (`environment` in config.json)" in text
    set_environment("random", mujoco="4.1.0", torch_threads=2)  # torch 2.13.0 beside hggd's 2.12.0
    text = write_report(root).read_text()
    assert "made with different mujoco and torch versions" in text
    set_environment("oracle", mujoco="4.1.0")
    text = write_report(root).read_text()
    assert "made with different torch versions" in text and "different mujoco" not in text


def test_object_failures_most_first():
    from hggd_sim.study.report import _object_failures

    def row(attempt, outcome, name):
        grasp = None if outcome == "no_grasp" else GRASP
        index = None if name is None else 0
        return AttemptRecord(0, 1, attempt, grasp, outcome, index, name, (), 0.1, None, None)

    rows = [row(0, "slipped", "mug"), row(1, "success", "mug"), row(2, "empty", "can")]
    rows += [row(3, "empty", "can"), row(4, "success", "box"), row(5, "unreachable", "mug")]
    rows += [row(6, "no_grasp", None)]
    assert _object_failures(rows) == (("can", 2, 2), ("mug", 2, 3))


def _offline(policy, privileged, curve):
    """An eval-offline JSON as `hggd-sim eval-offline --json` writes it; curve: (k, cr, cfr, as) rows."""
    from hggd_sim.labels.evaluate import OfflineReport
    from hggd_sim.labels.offline_metrics import OfflineMetrics

    metrics = [OfflineMetrics(cr, cfr, as_, 40, 8 * k) for k, cr, cfr, as_ in curve]
    ks = tuple(k for k, *_ in curve)
    report = OfflineReport(metrics[-1], metrics, ks, 8, policy, privileged, "data/test", "test", 3)
    return json.dumps(report.to_json())


def test_report_includes_offline_results(tmp_path):
    root = tmp_path / "results"
    _write_run(
        root / "tiny-random",
        "tiny",
        "random",
        "hggd_sim.detectors.random:RandomDetector",
        ROWS,
        _episodes("tiny", "random"),
    )
    # an older file: metrics only, no policy and no curve points
    (root / "tiny-random" / "offline_eval_test.json").write_text(
        json.dumps({"cr": 0.5, "cfr": 0.25, "as": 0.125, "n_labels": 3, "n_predictions": 4, "views": 8})
    )
    legacy = "| offline_eval_test | - | - | 8 | 0.500 | 0.250 | 0.125 | tiny-random/offline_eval_test.json |"
    text = write_report(root, tmp_path / "out").read_text()
    assert legacy in text
    assert "No curve points" in text and not (tmp_path / "out" / "offline_cfr_vs_cr.png").exists()
    assert (tmp_path / "out" / "outcomes.png").stat().st_size > 0

    offline = root / "offline"
    offline.mkdir()
    # CR rises with k while CFR and AS fall, as in the HGGD paper's curves (the last k holds all)
    (offline / "offline_eval_oracle.json").write_text(
        _offline("oracle", True, [(1, 0.1, 1.0, 0.9), (10, 0.5, 0.95, 0.8), (100, 0.8, 0.9, 0.7)])
    )
    (offline / "offline_eval_antipodal.json").write_text(
        _offline("antipodal", False, [(1, 0.05, 0.9, 0.6), (10, 0.2, 0.85, 0.5), (100, 0.4, np.nan, 0.4)])
    )
    text = write_report(root, tmp_path / "out").read_text()
    rows = [
        "| antipodal | data/test | test | 8 | 0.400 | - | 0.400 | offline/offline_eval_antipodal.json |",
        "| oracle (privileged) | data/test | test | 8 | 0.800 | 0.900 | 0.700 "
        "| offline/offline_eval_oracle.json |",
        legacy,
    ]
    assert "\n".join(rows) in text  # sorted by file path
    assert "k = 1, 10, 100" in text and "No curve points" not in text
    for name in ("offline_cfr_vs_cr.png", "offline_as_vs_cr.png"):
        assert f"]({name})" in text
        data = (tmp_path / "out" / name).read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"

    result = find_offline(root)[0]
    assert (result.policy, result.privileged, result.split) == ("antipodal", False, "test")
    assert [(p.k, p.cr, p.as_) for p in result.curve] == [(1, 0.05, 0.6), (10, 0.2, 0.5), (100, 0.4, 0.4)]
    assert np.isnan(result.curve[-1].cfr)


def test_success_plot_keeps_title_labels_and_legend_clear_of_the_bars(tmp_path):
    """Seven policies in two tasks, some at 100 %: the title and every label stay inside the
    figure, each bar carries one label with its rate and n, and the legend covers no bar."""
    from hggd_sim.study.report import _pyplot, load_runs, success_figure

    root = tmp_path / "results"
    perfect = [(e, a, "success", 0.1, 0.1, 0.1) for e, a, *_ in ROWS]
    policies = ["antipodal", "heatmap-4dof", "hggd", "hggd-clear", "hggd-paper", "oracle-long-name", "random"]
    for task in ("packed", "pile"):
        for k, policy in enumerate(policies):
            rows = perfect if k % 2 else ROWS  # 6/6 executed or 3/5 executed
            detector = "hggd_sim.detectors.random:RandomDetector"
            _write_run(root / f"{task}-{policy}", task, policy, detector, rows, _episodes(task, policy))
    runs = load_runs(root)
    fig = success_figure(runs)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (ax,) = fig.axes
        page = fig.bbox

        def inside(box):
            return page.x0 - 0.5 <= box.x0 and box.x1 <= page.x1 + 0.5 and box.y1 <= page.y1 + 0.5

        title = ax.title.get_window_extent(renderer)
        assert ax.title.get_text().startswith("Grasp success rate") and inside(title)
        bars = [p for p in ax.patches if p.get_height() > 0]
        assert len(bars) == len(runs) == 14
        labels = [t for t in ax.texts if "n=" in t.get_text()]
        assert len(labels) == len(bars)
        centres = sorted(b.get_x() + b.get_width() / 2 for b in bars)
        assert sorted(t.get_position()[0] for t in labels) == pytest.approx(centres)
        texts = sorted(t.get_text() for t in labels)
        assert texts.count("100 %  n=6") == 6 and texts.count("60 %  n=5") == 8
        for t in labels:
            assert inside(t.get_window_extent(renderer)), t.get_text()
        (legend,) = fig.legends
        box = legend.get_window_extent(renderer)
        assert [t.get_text() for t in legend.get_texts()] == sorted(policies)
        for item in bars + labels:
            assert not box.overlaps(item.get_window_extent(renderer))
        assert not box.overlaps(ax.xaxis.get_tightbbox(renderer)) and inside(box)
    finally:
        _pyplot().close(fig)
