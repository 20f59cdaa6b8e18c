"""The success rule (hggd_sim.protocol.success): classifying measured attempts, the lift it
gives the planner, tasks refused on load, and robot/ kept free of the protocol."""

from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import ORACLE_FAST, SMALL_TASK

import hggd_sim
from hggd_sim.errors import ConfigError
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.success import LIFT_MARGIN_M, SuccessRule, execution_options
from hggd_sim.robot.execute import ExecutionOptions
from hggd_sim.robot.measurement import AttemptMeasurement
from hggd_sim.robot.planning import MAX_LIFT_M
from hggd_sim.task import load_task

#: An attempt that lifted its object 11 cm and held it for the whole default hold.
LIFTED = AttemptMeasurement(
    proposed=5,
    grasp_index=1,
    object_index=2,
    closed_on_object=True,
    hold_ran_s=1.0,
    held_at_end=True,
    rise_m=0.11,
)


# Classifying measurements ----------------------------------------------------------------


def _case(measured: AttemptMeasurement, outcome: Outcome, detail: str):
    return pytest.param(measured, outcome, detail, id=f"{outcome.value}: {detail}")


def _lost(hold_ran_s: float, rise_m: float) -> AttemptMeasurement:
    return replace(LIFTED, fell_out=True, hold_ran_s=hold_ran_s, held_at_end=False, rise_m=rise_m)


NAN = "the state is invalid (NaN)"


CASES = [
    _case(LIFTED, Outcome.SUCCESS, ""),
    _case(AttemptMeasurement(proposed=0), Outcome.NO_GRASP, "no grasps"),
    _case(AttemptMeasurement(proposed=3, plan_failure="no IK"), Outcome.UNREACHABLE, "no IK"),
    _case(
        AttemptMeasurement(proposed=1, contact="approach: pad hit table"),
        Outcome.COLLISION,
        "approach: pad hit table",
    ),
    _case(AttemptMeasurement(proposed=1, object_index=0), Outcome.EMPTY, "no object between the fingers"),
    _case(_lost(0.0, 0.01), Outcome.SLIPPED, "lost in the lift"),
    _case(_lost(0.4, 0.02), Outcome.SLIPPED, "lost after 0.40 s of the hold"),
    _case(replace(LIFTED, rise_m=0.099), Outcome.SLIPPED, "rose 99 mm, between the fingers: True"),
    _case(replace(LIFTED, held_at_end=False), Outcome.SLIPPED, "rose 110 mm, between the fingers: False"),
    _case(replace(LIFTED, hold_ran_s=0.5), Outcome.SLIPPED, "held 0.50 s of a 1.00 s hold"),
    _case(replace(LIFTED, sim_error=NAN), Outcome.SIM_ERROR, NAN),
]


def test_every_outcome_has_a_case() -> None:
    assert {case.values[1] for case in CASES} == set(Outcome)


@pytest.mark.parametrize(("measured", "outcome", "detail"), CASES)
def test_each_measurement_gets_its_outcome(measured, outcome, detail) -> None:
    verdict = SuccessRule().classify(measured)
    assert verdict.outcome is outcome
    assert verdict.detail == detail


def test_the_first_failure_of_an_attempt_decides() -> None:
    """A simulation failure outranks whatever was measured before it; a contact outranks an
    empty close; a planning failure outranks the rest."""
    rule = SuccessRule()
    assert (
        rule.classify(replace(LIFTED, sim_error="NaN", contact="transit: a hit b")).outcome
        is Outcome.SIM_ERROR
    )
    assert (
        rule.classify(AttemptMeasurement(proposed=1, contact="descent: a hit b")).outcome is Outcome.COLLISION
    )
    planned_not = AttemptMeasurement(proposed=2, plan_failure="no IK", contact="x")
    assert rule.classify(planned_not).outcome is Outcome.UNREACHABLE
    assert not planned_not.ran_physics and LIFTED.ran_physics


def test_the_rule_thresholds_come_from_the_rule() -> None:
    """The same 11 cm lift held 1 s succeeds under the default rule, not under a 12 cm rise
    or a 1.5 s hold; a rise exactly at the threshold counts."""
    assert SuccessRule(rise_m=0.12).classify(LIFTED).outcome is Outcome.SLIPPED
    assert SuccessRule(hold_s=1.5).classify(LIFTED).outcome is Outcome.SLIPPED
    assert SuccessRule(rise_m=0.11, hold_s=0.0).classify(LIFTED).outcome is Outcome.SUCCESS
    short = replace(LIFTED, hold_ran_s=0.2)
    assert SuccessRule(hold_s=0.2).classify(short).outcome is Outcome.SUCCESS


def test_a_held_object_needs_a_close() -> None:
    with pytest.raises(ValueError, match="held_at_end"):
        AttemptMeasurement(proposed=1, held_at_end=True)
    with pytest.raises(ValueError, match="proposed"):
        AttemptMeasurement(proposed=-1)


# The lift the rule gives the planner ----------------------------------------------------


def test_the_planner_lifts_a_margin_above_the_success_rise() -> None:
    rule = SuccessRule(rise_m=0.12, hold_s=0.5)
    options = execution_options(rule)
    assert options.planning.lift_m == pytest.approx(0.12 + LIFT_MARGIN_M)
    assert options.hold_s == 0.5
    assert 0 < options.fallen_rise_m < rule.rise_m
    # The other settings are the base options'.
    base = ExecutionOptions(settle_s=0.1)
    assert execution_options(rule, base).settle_s == 0.1
    # The executor's defaults are the default rule's motion.
    assert execution_options(SuccessRule()) == ExecutionOptions()


def test_rules_the_planner_cannot_execute_are_refused() -> None:
    with pytest.raises(ConfigError, match="rise_m.*MAX_LIFT_M"):
        SuccessRule(rise_m=MAX_LIFT_M)
    SuccessRule(rise_m=MAX_LIFT_M - LIFT_MARGIN_M)
    with pytest.raises(ConfigError, match="rise_m"):
        SuccessRule(rise_m=0.0)
    with pytest.raises(ConfigError, match="hold_s"):
        SuccessRule(hold_s=-0.1)


def _task(tmp_path: Path, episode: str) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_TASK.replace("[episode]\n", f"[episode]\n{episode}\n"))
    return path


@pytest.mark.parametrize(
    ("episode", "field"),
    [
        ("lift_m = 0.6", "episode.lift_m"),
        ("lift_m = 0.0", "episode.lift_m"),
        ("hold_s = -1.0", "episode.hold_s"),
    ],
)
def test_a_task_with_an_impossible_rule_is_refused_on_load(tmp_path, episode, field) -> None:
    path = _task(tmp_path, episode)
    with pytest.raises(ConfigError) as caught:
        load_task(path)
    assert caught.value.field == field
    assert str(path) in str(caught.value)


def test_a_task_rising_12_cm_loads_and_runs_an_episode(tmp_path) -> None:
    from hggd_sim.detectors.base import run_detect
    from hggd_sim.detectors.registry import load_policy, make_detector
    from hggd_sim.protocol.stepper import EpisodeStepper
    from hggd_sim.protocol.store import episode_seed
    from hggd_sim.scene.generate import ObjectPool

    task = load_task(_task(tmp_path, "lift_m = 0.12"))
    assert task.episode.lift_m == 0.12
    detector = make_detector(load_policy(ORACLE_FAST))
    steps = []
    with EpisodeStepper(task, ObjectPool.from_recipe(task.scene), 0, episode_seed(0, 0)) as stepper:
        assert stepper.executor.options.planning.lift_m == pytest.approx(0.12 + LIFT_MARGIN_M)
        detector.bind_scene(stepper.scene)
        while not stepper.done:
            obs = stepper.observe(segmentation=True)
            steps.append(
                stepper.attempt(run_detect(detector, obs, stepper.detect_rng, stepper.gripper).grasps, 0.0)
            )
    assert steps and all(s.verdict.outcome is s.record.outcome for s in steps)
    wins = [s for s in steps if s.record.outcome is Outcome.SUCCESS]
    assert wins, [(s.record.outcome.value, s.record.detail) for s in steps]
    assert all(s.execution.rise_m >= 0.12 and s.execution.held_at_end for s in wins)


# robot/ measures, protocol/ judges --------------------------------------------------------


def _protocol_imports(source: str, module: str) -> list[str]:
    """The hggd_sim.protocol modules that ``source`` (the module ``module``) imports."""
    package = module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found += [n for n in names if n == "hggd_sim.protocol" or n.startswith("hggd_sim.protocol.")]
    return found


def test_the_import_check_sees_every_import_form() -> None:
    m = "hggd_sim.robot.x"
    assert _protocol_imports("from hggd_sim.protocol.outcomes import Outcome", m)
    assert _protocol_imports("import hggd_sim.protocol.success as s", m)
    assert _protocol_imports("from hggd_sim import protocol", m)
    assert _protocol_imports("from ..protocol import outcomes", m)
    assert _protocol_imports("def f():\n    from hggd_sim.protocol import success\n", m)
    assert not _protocol_imports("from hggd_sim.robot import planning\nfrom . import ik", m)


def test_no_robot_module_imports_the_protocol() -> None:
    robot = Path(hggd_sim.__file__).parent / "robot"
    files = sorted(robot.rglob("*.py"))
    assert len(files) > 5 and robot / "execute.py" in files
    offenders = {}
    for path in files:
        module = "hggd_sim." + ".".join(path.relative_to(robot.parent).with_suffix("").parts)
        found = _protocol_imports(path.read_text(), module)
        if found:
            offenders[str(path.relative_to(robot.parent))] = found
    assert offenders == {}
