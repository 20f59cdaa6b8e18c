"""The outcome taxonomy."""

from __future__ import annotations

import pytest

from hggd_sim.protocol.outcomes import Outcome


def test_outcome_values_and_descriptions():
    assert [o.value for o in Outcome] == [
        "success",
        "no_grasp",
        "unreachable",
        "collision",
        "empty",
        "slipped",
        "sim_error",
    ]
    for o in Outcome:
        assert o.description and "\n" not in o.description
    assert Outcome("collision") is Outcome.COLLISION
    assert Outcome.SUCCESS == "success"  # a str enum compares to its on-disk string


def test_executed_attempts_exclude_no_grasp_and_sim_error():
    executed = {o for o in Outcome if o.is_executed_attempt}
    assert executed == {
        Outcome.SUCCESS,
        Outcome.UNREACHABLE,
        Outcome.COLLISION,
        Outcome.EMPTY,
        Outcome.SLIPPED,
    }


def test_unknown_outcome_lists_valid_names():
    with pytest.raises(ValueError, match="valid outcomes: success, no_grasp"):
        Outcome.parse("dropped")
