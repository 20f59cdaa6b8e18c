"""Learning curves: curve.csv round trips, resume truncation, and hggd-sim train-curve."""

from __future__ import annotations

import json
import math

import pytest

from hggd_sim.cli import main
from hggd_sim.detectors.hggd import curves
from hggd_sim.errors import HggdSimError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _row(step: int, loss: float, cr: float, best: bool = False) -> curves.CurveRow:
    losses = {k: (loss if k == "total" else loss / 5) for k in curves.VAL_LOSSES}
    return curves.CurveRow(step, 2 * loss, losses, cr, 0.5, 0.25, 4, 120, 3.5, best)


def _run(tmp_path, name: str, rows, train_views: int | None = None):
    run = tmp_path / name
    run.mkdir()
    curves.write_rows(run / curves.CURVE_FILE, rows)
    if train_views is not None:
        (run / "train.json").write_text(json.dumps({"train_views": train_views}))
    return run


def test_rows_round_trip_and_a_resume_keeps_those_through_its_step(tmp_path):
    rows = [_row(100, 3.0, 0.1, True), _row(200, 2.5, 0.3, True), _row(300, 2.4, 0.2)]
    path = tmp_path / curves.CURVE_FILE
    curves.append_row(path, rows[0])
    for r in rows[1:]:
        curves.append_row(path, r)
    got = curves.read_rows(path)
    assert got == rows
    assert got[1].mean == pytest.approx((0.3 + 0.5 + 0.25) / 3) and got[1].val_loss == 2.5
    assert path.read_text().splitlines()[0] == ",".join(curves.COLUMNS)
    assert curves.keep_rows_through(path, 200) == rows[:2] == curves.read_rows(path)
    assert curves.keep_rows_through(tmp_path / "none.csv", 5) == []
    missing = curves.CurveRow.from_row({**rows[0].to_row(), "val_anchor": "nan"})  # no NMG region
    assert math.isnan(missing.val_losses["anchor"])


def test_train_curve_prints_marks_the_best_and_plots_every_run(tmp_path, capsys):
    a = _run(
        tmp_path,
        "views-2000",
        [_row(100, 3.0, 0.1, True), _row(200, 2.5, 0.3, True), _row(300, 2.6, 0.2)],
        2000,
    )
    b = _run(tmp_path, "views-5000", [_row(100, 2.9, 0.2, True), _row(200, 2.8, 0.1)])
    curve = curves.read_curve(a)
    assert (
        curve.best.step == 200
        and curve.label == "views-2000 (2000 train views)"
        and curves.read_curve(b).train_views is None
    )
    png = tmp_path / "plots" / "scaling.png"
    assert main(["train-curve", str(a), str(b), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert f"{a}: 3 validations, 2000 train views" in out and f"{b}: 2 validations" in out
    lines = [line.split() for line in out.splitlines()]
    assert ["step", "val", "loss", "CR", "CFR", "AS", "mean", "best"] in lines
    assert ["200", "2.500", "0.300", "0.500", "0.250", "0.350", "*"] in lines  # a's best
    assert ["100", "3.000", "0.100", "0.500", "0.250", "0.283"] in lines  # an earlier best, no longer
    assert ["100", "2.900", "0.200", "0.500", "0.250", "0.317", "*"] in lines  # b's best
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000
    assert main(["train-curve", str(a), str(b), "--markdown"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0] == "| run | step | val loss | CR | CFR | AS | mean | best |"
    assert "| views-2000 (2000 train views) | 200 | 2.500 | 0.300 | 0.500 | 0.250 | 0.350 | * |" in table
    assert len(table) == 2 + 5
    assert main(["train-curve", str(a), "--markdown"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "| step | val loss | CR | CFR | AS | mean | best |"


def test_a_run_without_a_curve_is_named(tmp_path, capsys):
    with pytest.raises(HggdSimError, match="no curve.csv"):
        curves.read_curve(tmp_path)
    assert main(["train-curve", str(tmp_path)]) == 2
    assert f"{tmp_path}: no curve.csv" in capsys.readouterr().err
