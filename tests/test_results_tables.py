"""The committed results tables (docs/results/) are what the committed runs give."""

from __future__ import annotations

import difflib

import pytest

from hggd_sim.study.report import load_runs, render_tables
from hggd_sim.study.tables import REPO_ROOT

#: Result folders under experiments/results/ whose tables are committed as docs/results/<name>.md.
TABLES = ("benchmark", "compare", "heldout", "heldout-seed1")


@pytest.mark.parametrize("name", TABLES)
def test_committed_table_matches_the_runs(name):
    root = REPO_ROOT / "experiments" / "results" / name
    committed = REPO_ROOT / "docs" / "results" / f"{name}.md"
    assert root.is_dir() and committed.is_file(), f"{root} or {committed} is missing"
    made = render_tables(load_runs(root), root)
    old = committed.read_text(encoding="utf-8")
    diff = "\n".join(
        difflib.unified_diff(
            old.splitlines(), made.splitlines(), str(committed), "from the runs", lineterm="", n=0
        )
    )
    assert made == old, (
        f"{committed} differs from what the runs in {root} give; regenerate it with "
        f"`hggd-sim report experiments/results/{name} --markdown docs/results/{name}.md`:\n{diff[:3000]}"
    )


def test_tables_name_their_folder_and_method():
    text = (REPO_ROOT / "docs" / "results" / "heldout.md").read_text(encoding="utf-8")
    assert "`hggd-sim report experiments/results/heldout --markdown`" in text
    assert "cluster bootstrap over episodes (2000 resamples, seed 0)" in text
    assert "## Task `pile`" in text and "## Task `packed`" in text
