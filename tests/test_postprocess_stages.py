"""Post-processing stages: each does its job, and every grasp it returns passes its check."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.centring import CentringSettings, centring_shifts
from hggd_sim.postprocess.fingers import BandSettings, ClearanceSettings, OpeningSettings
from hggd_sim.postprocess.pipeline import STAGES, Pipeline, is_check
from hggd_sim.postprocess.ranking import rank_moved_last
from hggd_sim.postprocess.repair import RepairSettings, repair_moves
from hggd_sim.scene.names import TABLE_TOP_Z
from hggd_sim.transforms import make_T

# A camera 1 m above the table looking straight down (camera y = world -y).
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 180.0], [0.0, 0.0, 1.0]])
T_WC = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, TABLE_TOP_Z + 1.0])
# Top-down grasps closing along world x (grasp z = world -y).
DOWN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def _depth(top_z: float, half_width_m: float | None = None) -> np.ndarray:
    """A box top ``top_z`` above the table (over |x| <= half_width_m, or everywhere)."""
    depth = np.full((360, 640), 1.0, dtype=np.float32)
    if half_width_m is None:
        depth[:] = 1.0 - top_z
    else:
        x = (np.arange(640) - 320.0) / 500.0 * (1.0 - top_z)
        depth[:, np.abs(x) <= half_width_m] = 1.0 - top_z
    return depth


def _pipeline(*stages: tuple[str, dict]) -> Pipeline:
    return Pipeline(tuple(STAGES[name](STAGES[name].Settings(**kw)) for name, kw in stages))


def _ctx(pipeline: Pipeline, points: np.ndarray, depth: np.ndarray | None = None) -> StageContext:
    obs = SimpleNamespace(depth_m=_depth(0.0) if depth is None else depth, K=K, T_world_camera=T_WC)
    ctx = pipeline.context(obs, gripper=ROBOTIQ_2F85)
    ctx.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)  # the observed cloud, given
    return ctx


def _cands(T: np.ndarray, width, score=None) -> Candidates:
    n = len(T)
    score = np.linspace(1.0, 0.5, n) if score is None else np.asarray(score, dtype=np.float64)
    return Candidates.from_raw(
        Grasps(np.asarray(T, dtype=np.float64), np.broadcast_to(width, (n,)).copy(), score), ROBOTIQ_2F85
    )


def _z(h: float) -> float:
    return TABLE_TOP_Z + h


def test_every_stage_has_a_name_settings_and_a_check():
    for name, cls in STAGES.items():
        assert cls.name == name
        stage = cls()
        assert callable(stage.apply) and callable(stage.check)


def test_the_opening_opens_past_the_unseen_back_of_an_object():
    T = np.stack([make_T(DOWN, [0.0, 0.0, _z(0.29)])] * 2)
    p = _pipeline(("occlusion_band", {"band_m": 0.025}), ("opening", {"search": True}))
    far = np.array([[1.0, 1.0, 1.0]])  # no observed point near the gripper
    ctx = _ctx(p, far, _depth(0.3, half_width_m=0.02))
    band, opening = p.stages
    kept = band.apply(
        Candidates.from_raw(Grasps(T, np.array([0.02, 0.085]), np.array([1.0, 0.5])), ROBOTIQ_2F85), ctx
    ).kept
    out = opening.apply(kept, ctx).kept
    assert len(out) == 2 and 0.02 < out.width_m[0] < 0.085 and out.width_m[1] == 0.085
    assert opening.check(out, ctx).all()
    # Under a wide box top no opening gets the fingers out: the band drops the grasps.
    ctx = _ctx(p, far, _depth(0.3))
    assert len(band.apply(_cands(T, 0.02), ctx).kept) == 0


def test_the_opening_keeps_the_fingers_clear_of_the_observed_points():
    T = make_T(DOWN, [0.0, 0.0, _z(0.05)])[None]
    z = np.linspace(_z(0.04), _z(0.06), 5)
    faces = np.array([[sx * 0.021, 0.0, zz] for sx in (-1, 1) for zz in z])  # a 42 mm block's sides
    p = _pipeline(("finger_clearance", {"clearance_m": 0.005}), ("opening", {"search": True}))
    ctx = _ctx(p, faces)
    fingers, opening = p.stages
    kept = fingers.apply(_cands(T, 0.04), ctx).kept
    # At 40 and 50 mm the faces are within 5 mm of the pads; 60 mm leaves them 9 mm.
    assert opening.apply(kept, ctx).kept.width_m[0] == pytest.approx(0.06)
    plain = _pipeline(("opening", {"margin_m": 0.01}))
    assert plain.stages[0].apply(kept, _ctx(plain, faces)).kept.width_m[0] == pytest.approx(0.05)
    # A point 3 mm beside the fully open pad's outer face blocks the approach at 5 mm, not at 2.
    beside = np.vstack([faces, [0.0535, 0.0, _z(0.046)]])
    assert len(fingers.apply(_cands(T, 0.04), _ctx(p, beside)).kept) == 0
    tight = _pipeline(("finger_clearance", {"clearance_m": 0.002}))
    assert len(tight.stages[0].apply(_cands(T, 0.04), _ctx(tight, beside)).kept) == 1


def test_fallback_keeps_every_grasp_when_none_passes_and_only_then():
    T = make_T(DOWN, [0.0, 0.0, _z(0.05)])[None]
    beside = np.array([[0.0535, 0.0, _z(0.046)]])
    for fallback, expected in ((False, 0), (True, 1)):
        p = _pipeline(("finger_clearance", {"clearance_m": 0.005, "fallback": fallback}))
        assert len(p.stages[0].apply(_cands(T, 0.04), _ctx(p, beside)).kept) == expected
    both = np.stack([T[0], make_T(DOWN, [0.0, 0.1, _z(0.05)])])
    p = _pipeline(("finger_clearance", {"clearance_m": 0.005, "fallback": True}))
    out = p.stages[0].apply(_cands(both, 0.04), _ctx(p, beside))
    assert len(out.kept) == 1 and len(out.removed) == 1  # one passes: no fallback


def test_repair_moves_are_a_grid_nearest_first():
    moves = repair_moves(0.01, 0.005, 0.005)
    assert moves[:3] == [(0.005, 0.0), (0.0, 0.005), (0.0, -0.005)]
    assert len(moves) == 3 * 3 - 1 and (0.0, 0.0) not in moves
    assert np.all(np.diff([np.hypot(*m) for m in moves]) >= -1e-12)
    assert repair_moves(0.0, 0.0, 0.005) == [] and repair_moves(0.0, 0.01, 0.005)[-1] == (0.0, -0.01)
    with pytest.raises(ConfigError, match="back_m"):
        RepairSettings(back_m=0.0, side_m=0.0).validate()


def test_repair_moves_a_grasp_off_a_point_and_marks_it_moved():
    # A point just inside the left finger box of a top-down grasp on a 40 mm block; moving
    # 5 mm sideways takes the finger off it.
    T = make_T(DOWN, [0.0, 0.0, _z(0.05)])[None]
    block = np.array(
        [
            [x, y, _z(h)]
            for x in np.arange(-0.012, 0.0121, 0.004)
            for y in (-0.004, 0.0, 0.004)
            for h in (0.04, 0.05)
        ]
    )
    point = np.array([[0.0225, 0.0, _z(0.05)]])
    p = _pipeline(("repair", {"back_m": 0.0, "side_m": 0.005}), ("cloud_collision", {}))
    ctx = _ctx(p, np.vstack([block, point]))
    repair, collision = p.stages
    cands = _cands(T, 0.04)
    assert not collision.check(cands, ctx)[0]
    out = repair.apply(cands, ctx).kept
    assert out.moved[0] and collision.check(out, ctx)[0] and repair.check(out, ctx).all()
    assert np.linalg.norm(out.T[0, :3, 3] - T[0, :3, 3]) == pytest.approx(0.005)


def _disc(radius_m: float, h: float, step_m: float = 0.002) -> np.ndarray:
    g = np.arange(-radius_m, radius_m + 1e-9, step_m)
    xy = np.array([(x, y) for x in g for y in g if x * x + y * y <= radius_m**2])
    return np.column_stack([xy, np.full(len(xy), _z(h))])


def test_a_grasp_near_the_edge_of_an_object_slides_towards_its_middle():
    from scipy.spatial import cKDTree

    disc = _disc(0.04, 0.06)
    s = CentringSettings(window_m=0.03, max_shift_m=0.01)

    def shift(y0: float, points=disc) -> float:
        T = make_T(DOWN, [0.0, y0, _z(0.05)])[None]
        return float(centring_shifts(T, np.array([0.08]), points, cKDTree(points), s, ROBOTIQ_2F85)[0])

    assert shift(0.03) == pytest.approx(0.01, abs=1e-3)
    assert shift(-0.03) == pytest.approx(-0.01, abs=1e-3)
    assert shift(0.035) == pytest.approx(0.01)  # 12.5 mm asked, 10 mm at most
    assert shift(0.0) == 0.0  # across the diameter
    assert shift(0.012) == 0.0  # it ends only 2 mm inside the window: too short a slide
    assert shift(0.002, disc[np.abs(disc[:, 1]) <= 0.006]) == 0.0  # a bar: ends on both sides
    assert shift(0.2) == 0.0  # nothing between the pads


def test_centring_moves_a_grasp_only_where_it_still_passes():
    disc = _disc(0.04, 0.06)
    T = make_T(DOWN, [0.0, 0.03, _z(0.05)])[None]
    p = _pipeline(("cloud_collision", {}), ("open_gripper", {}), ("centring", {}))

    def centre_y(cloud) -> float:
        ctx = _ctx(p, cloud)
        out = p.stages[2].apply(_cands(T, 0.08), ctx).kept
        assert p.stages[2].check(out, ctx).all()
        return round(float(out.T[0, 1, 3]), 4)

    assert centre_y(disc) == 0.02
    post = np.array([[0.045, 0.012, _z(h)] for h in np.arange(0.04, 0.07, 0.002)])
    assert centre_y(np.vstack([disc, post])) == 0.03  # the slid grasp's finger would hit the post


def test_moved_grasps_rank_after_every_unmoved_one():
    ranks = rank_moved_last(np.array([0.9, 0.2, 0.6]), np.array([True, False, True]))
    assert ranks.tolist() == pytest.approx([0.45, 0.6, 0.3])


# Property tests: random grasps and clouds around a block; every stage's output passes its check.
CHECKED = [
    "execution_region",
    "table_clearance",
    "cloud_collision",
    "open_gripper",
    "finger_clearance",
    "occlusion_band",
    "nms",
    "top_k",
]


def _random_scene(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    tilt = Rotation.from_rotvec(rng.normal(scale=0.5, size=(n, 3)))
    R = (tilt * Rotation.from_matrix(np.broadcast_to(DOWN, (n, 3, 3)))).as_matrix()
    centre = np.column_stack([rng.uniform(-0.08, 0.08, (n, 2)), TABLE_TOP_Z + rng.uniform(-0.01, 0.08, n)])
    T = make_T(R, centre)
    width = rng.uniform(0.0, 0.1, n)
    block = np.column_stack([rng.uniform(-0.03, 0.03, (300, 2)), TABLE_TOP_Z + rng.uniform(0.0, 0.05, 300)])
    return T, width, block


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), name=st.sampled_from(CHECKED))
def test_every_grasp_a_stage_returns_passes_its_check(seed, name):
    rng = np.random.default_rng(seed)
    T, width, block = _random_scene(rng, 40)
    kw = {"max_grasps": 5} if name == "top_k" else {}
    p = _pipeline((name, kw))
    ctx = _ctx(p, block, _depth(0.05, half_width_m=0.03))
    stage = p.stages[0]
    cands = Candidates.from_raw(Grasps(T, width, rng.uniform(0, 1, 40)), ROBOTIQ_2F85)
    out = stage.apply(cands, ctx)
    assert stage.check(out.kept, ctx).all()
    assert len(out.kept) + len(out.removed) == len(cands)
    if is_check(stage) and name != "table_clearance":  # a pure check removes exactly the failures
        assert len(out.kept) == int(stage.check(cands, ctx).sum())


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_repair_never_returns_a_grasp_that_collides_where_the_input_did_not(seed):
    rng = np.random.default_rng(seed)
    T, width, block = _random_scene(rng, 40)
    p = _pipeline(
        ("execution_region", {}),
        ("repair", {"back_m": 0.01, "side_m": 0.01}),
        ("cloud_collision", {}),
        ("finger_clearance", {"clearance_m": 0.003}),
        ("open_gripper", {}),
    )
    ctx = _ctx(p, block, _depth(0.05, half_width_m=0.03))
    cands = Candidates.from_raw(Grasps(T, width, rng.uniform(0, 1, 40)), ROBOTIQ_2F85)
    before = ctx.passes(cands)
    out = p.stages[1].apply(cands, ctx).kept
    after = ctx.passes(out)
    assert len(out) == len(cands) and not (before & ~after).any()
    assert (after[out.moved]).all() and not (before & out.moved).any()
    assert np.array_equal(out.T[~out.moved], cands.T[~out.moved])
    assert p.stages[1].check(out, ctx).all()


def test_settings_of_the_tuned_stages_validate():
    for bad in (ClearanceSettings(clearance_m=0.0), BandSettings(band_m=-1.0), OpeningSettings(step_m=0.0)):
        with pytest.raises(ConfigError):
            bad.validate()
