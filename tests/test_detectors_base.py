"""The detector interface: who gets the scene, result validation, stage timings."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.detectors.base import (
    Detector,
    DetectorError,
    PrivilegedDetector,
    StageTimer,
    bind_if_privileged,
    observation_for,
    run_detect,
    validate_grasps,
)
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.render.observation import Observation


def _obs() -> Observation:
    depth = np.full((4, 6), 0.5, dtype=np.float32)
    return Observation(np.zeros((4, 6, 3), np.uint8), depth, np.eye(3), np.eye(4), np.zeros((4, 6), np.int32))


def _grasps(n: int = 3) -> Grasps:
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, :3, 3] = np.arange(3 * n).reshape(n, 3) * 0.01
    return Grasps(T, np.full(n, 0.05), np.linspace(1.0, 0.5, n))


class _Recorder:
    """A detector that remembers what it was given."""

    name = "recorder"

    def __init__(self, privileged: bool) -> None:
        self.privileged = privileged
        self.bound = None
        self.seen: list[Observation] = []

    def bind_scene(self, scene) -> None:
        self.bound = scene

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        self.seen.append(obs)
        return _grasps()


def test_only_privileged_detectors_receive_the_scene_and_segmentation():
    scene = object()
    plain, privileged = _Recorder(False), _Recorder(True)
    for detector in (plain, privileged):
        bind_if_privileged(detector, scene)
        run_detect(detector, _obs(), np.random.default_rng(0), ROBOTIQ_2F85)
    assert plain.bound is None and privileged.bound is scene
    assert plain.seen[0].segmentation is None
    assert privileged.seen[0].segmentation is not None
    assert observation_for(plain, _obs()).segmentation is None


def test_protocols_recognise_detectors():
    assert isinstance(_Recorder(False), Detector)
    assert isinstance(_Recorder(True), PrivilegedDetector)
    assert not isinstance(object(), Detector)


def test_a_privileged_detector_without_bind_scene_is_refused():
    class Broken:
        name, privileged = "broken", True

        def detect(self, obs, rng):
            return Grasps.empty()

    with pytest.raises(DetectorError, match="bind_scene"):
        bind_if_privileged(Broken(), object())


def test_validate_accepts_a_good_batch_and_an_empty_one():
    validate_grasps(_grasps(), ROBOTIQ_2F85)
    validate_grasps(Grasps.empty(), ROBOTIQ_2F85)


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda T, w, s: T.__setitem__((0, slice(0, 3), 2), -T[0, :3, 2]), "determinant"),
        (lambda T, w, s: T.__setitem__((1, 0, 0), 1.1), "orthonormal"),
        (lambda T, w, s: T.__setitem__((0, 3, 0), 0.5), "row"),
        (lambda T, w, s: w.__setitem__(0, 0.0), "widths"),
        (lambda T, w, s: w.__setitem__(2, 0.09), "widths"),
        (lambda T, w, s: s.__setitem__(2, 2.0), "ranked"),
        (lambda T, w, s: T.__setitem__((0, 0, 3), np.nan), "NaN"),
    ],
)
def test_validate_rejects_bad_batches(corrupt, message):
    g = _grasps()
    T, w, s = g.T_world_grasp.copy(), g.width_m.copy(), g.score.copy()
    corrupt(T, w, s)
    with pytest.raises(DetectorError, match=message):
        validate_grasps(Grasps(T, w, s), ROBOTIQ_2F85, "test")


def test_run_detect_rejects_a_non_grasps_result():
    class Wrong(_Recorder):
        def detect(self, obs, rng):
            return [1, 2, 3]

    with pytest.raises(DetectorError, match="must return Grasps"):
        run_detect(Wrong(False), _obs(), np.random.default_rng(0), ROBOTIQ_2F85)


def test_stage_timer_accumulates_per_stage():
    timer = StageTimer()
    for _ in range(2):
        with timer.stage("a"):
            sum(range(10_000))
    with timer.stage("b"):
        pass
    assert set(timer.timings) == {"a", "b"}
    assert timer.timings["a"] > timer.timings["b"] >= 0.0
