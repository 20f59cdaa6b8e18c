"""Detector layers for recordings: HGGD's heat map and regions, and the generic hook."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.detectors.hggd.model import InferenceTrace
from hggd_sim.render.observation import Observation
from hggd_sim.transforms import make_T
from hggd_sim.viz.detector_layers import (
    HeatmapLayer,
    SpheresLayer,
    check_layers,
    detector_layers,
    resize_to,
    sigmoid,
)

T_WORLD_CAMERA = make_T(np.diag([1.0, -1.0, -1.0]), np.array([0.1, -0.2, 0.8]))


def observation() -> Observation:
    K = np.array([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]])
    return Observation(np.zeros((12, 16, 3), np.uint8), np.ones((12, 16), np.float32), K, T_WORLD_CAMERA)


class FakeHggd:
    def __init__(self) -> None:
        self.last_inference = InferenceTrace(
            heat_logits=np.array([[0.0, 50.0], [-50.0, np.log(3.0)]], dtype=np.float32),
            centre_m=np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.6]]),
            radius_m=np.array([0.02, 0.03]),
            heat=np.array([0.9, 0.4]),
        )


def test_hggd_trace_becomes_heat_map_and_world_regions():
    heat, regions = detector_layers(FakeHggd(), observation())
    assert isinstance(heat, HeatmapLayer) and heat.name == "ghm_heatmap"
    np.testing.assert_allclose(heat.values, [[0.5, 1.0], [0.0, 0.75]], atol=1e-6)
    assert isinstance(regions, SpheresLayer) and regions.name == "nmg_regions"
    # camera (x, y, z) -> world (0.1 + x, -0.2 - y, 0.8 - z)
    np.testing.assert_allclose(regions.centres_world, [[0.1, -0.2, 0.3], [0.2, -0.2, 0.2]], atol=1e-12)
    np.testing.assert_allclose(regions.radii_m, [0.02, 0.03])
    np.testing.assert_allclose(regions.scores, [0.9, 0.4])


def test_own_debug_layers_win_and_plain_detectors_have_none():
    class Own(FakeHggd):
        def debug_layers(self, obs):
            return [SpheresLayer("mine", np.zeros((1, 3)), np.ones(1))]

    assert [layer.name for layer in detector_layers(Own(), observation())] == ["mine"]
    assert detector_layers(object(), observation()) == []


def test_mismatched_regions_and_bad_layers_raise():
    fake = FakeHggd()
    fake.last_inference.radius_m = np.array([0.02])
    with pytest.raises(ValueError, match="2 region centres but 1 radii"):
        detector_layers(fake, observation())
    with pytest.raises(TypeError, match="debug layer 1 is a dict"):
        check_layers([HeatmapLayer("h", np.zeros((2, 2))), {}])


def test_resize_keeps_values_and_interpolates_between_pixel_centres():
    v = np.array([[0.0, 1.0]], dtype=np.float32)
    out = resize_to(v, 2, 4)
    assert out.shape == (2, 4)
    np.testing.assert_allclose(out[0], [0.0, 0.25, 0.75, 1.0], atol=1e-6)
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_array_equal(resize_to(np.eye(3), 3, 3), np.eye(3, dtype=np.float32))
    with pytest.raises(ValueError, match="must be \\(h, w\\)"):
        resize_to(np.zeros(3), 2, 2)


def test_sigmoid_is_stable():
    np.testing.assert_allclose(sigmoid(np.array([-1e4, 0.0, 1e4])), [0.0, 0.5, 1.0])
