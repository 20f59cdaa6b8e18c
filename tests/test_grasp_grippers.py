"""The gripper registry: tasks name their gripper, one model is looked up and handed down."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hggd_sim.detectors.base import DetectorError, validate_grasps
from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.grippers import DEFAULT_GRIPPER, GRIPPERS, gripper_by_name
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.robot.box_scene import box_scene
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.task import load_task

#: A narrower gripper than the 2F-85: same boxes, a 5 cm stroke (not a model of real hardware).
NARROW = replace(ROBOTIQ_2F85, name="narrow", max_width_m=0.05, digest="narrow-test")


def test_every_task_names_a_registered_gripper_the_2f85_by_default():
    assert GRIPPERS[DEFAULT_GRIPPER] is ROBOTIQ_2F85
    task = load_task("pile")
    assert task.gripper == DEFAULT_GRIPPER
    assert task.gripper_model is ROBOTIQ_2F85


def test_an_unknown_gripper_is_refused_naming_the_file_the_field_and_the_known_names(tmp_path):
    path = tmp_path / "odd.toml"
    path.write_text('gripper = "franka-hand"\n')
    with pytest.raises(ConfigError, match=r"odd\.toml: field 'gripper': unknown gripper 'franka-hand'") as e:
        load_task(path)
    assert "robotiq_2f85" in str(e.value)
    with pytest.raises(ConfigError, match="known: robotiq_2f85"):
        gripper_by_name("")


def test_the_pinch_offset_lives_on_the_model():
    T = ROBOTIQ_2F85.T_base_grasp()
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, ROBOTIQ_2F85.pinch_in_base_m])
    longer = replace(ROBOTIQ_2F85, pinch_in_base_m=0.2)
    np.testing.assert_allclose(longer.T_base_grasp()[:3, 3], [0.0, 0.0, 0.2])
    with pytest.raises(ValueError, match="pinch_in_base_m must be positive"):
        replace(ROBOTIQ_2F85, pinch_in_base_m=0.0)


def test_robot_handles_carry_the_gripper_and_refuse_commands_outside_its_ctrlrange():
    model, _ = box_scene([])
    h = RobotHandles.from_model(model, ROBOTIQ_2F85)
    assert h.gripper is ROBOTIQ_2F85
    with pytest.raises(ValueError, match="ctrl_closed 300.0 must lie in .*fingers_actuator"):
        RobotHandles.from_model(model, replace(ROBOTIQ_2F85, ctrl_closed=300.0))


def test_widths_are_validated_against_the_gripper_handed_over():
    T = np.eye(4)[None]
    grasps = Grasps(T, np.array([0.07]), np.array([1.0]))
    validate_grasps(grasps, ROBOTIQ_2F85)
    with pytest.raises(DetectorError, match=r"widths must lie in \(0, 0.05\] m \(narrow\)"):
        validate_grasps(grasps, NARROW)


def test_make_detector_hands_the_gripper_to_the_pipeline_and_the_detector():
    detector = make_detector(load_policy("antipodal"), NARROW)
    assert detector.gripper is NARROW
    assert detector.detector.gripper is NARROW
    # A sampler wider than the gripper's stroke is refused when the gripper is handed over.
    with pytest.raises(ConfigError, match="sampling.max_width_m.*exceeds gripper 'narrow'"):
        make_detector(load_policy("oracle"), NARROW)
    with pytest.raises(ConfigError, match="max_width_m.*exceeds gripper 'narrow'"):
        make_detector(load_policy("random"), NARROW)


def test_the_robot_handles_find_the_elements_the_gripper_model_names():
    model, _ = box_scene([], gripper=NARROW)
    h = RobotHandles.from_model(model, NARROW)
    mjcf = NARROW.mjcf
    assert model.actuator(h.gripper_ctrl).name == "ur5e/gripper/" + mjcf.actuator
    assert model.site(h.pinch_site).name == "ur5e/gripper/" + mjcf.pinch_site
    pads = {model.geom(g).name for g in np.flatnonzero(h.pad_geom)}
    assert pads == {"ur5e/gripper/" + n for n in mjcf.pad_geoms}
    # The pads get the torsional friction the arm asks for (the stock file has condim 3).
    assert set(model.geom_condim[h.pad_geom]) == {4}
    for side, bodies in enumerate(mjcf.finger_bodies, start=1):
        on_side = {model.body(model.geom_bodyid[g]).name for g in np.flatnonzero(h.finger_side == side)}
        assert on_side and on_side <= {"ur5e/gripper/" + b for b in bodies}
    driver = model.joint("ur5e/gripper/" + mjcf.driver_joint)
    assert h.driver_dof == driver.dofadr[0]


def test_a_gripper_naming_elements_its_file_lacks_is_refused():
    from hggd_sim.grasp.gripper import GripperMjcf
    from hggd_sim.robot.arm import load_arm_with_gripper

    odd = replace(ROBOTIQ_2F85, mjcf=replace(ROBOTIQ_2F85.mjcf, pad_geoms=("left_pad1", "palm_pad")))
    with pytest.raises(ValueError, match=r"no pad geom \['palm_pad'\] in robotiq_2f85/2f85\.xml"):
        load_arm_with_gripper(odd)
    with pytest.raises(ValueError, match="finger_bodies must be"):
        GripperMjcf("a.xml", "base", "pinch", "act", ("pad",), (("left",), ()), "driver")
    with pytest.raises(ValueError, match="xml must name an .xml file"):
        replace(ROBOTIQ_2F85.mjcf, xml="robotiq_2f85")
