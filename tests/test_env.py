"""The environments: the action codec, seeding, the privileged view, dm_env's and Gymnasium's
own checkers, and equality with ``hggd-sim run`` on the same episode seeds."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dm_env")
pytest.importorskip("gymnasium")

import gymnasium  # noqa: E402
from absl.testing import absltest  # noqa: E402
from conftest import SMALL_TASK  # noqa: E402
from dm_env import StepType, test_utils  # noqa: E402

from hggd_sim.env import NO_GRASP, ClutterEnv, action_to_grasps, grasp_action, observation_from  # noqa: E402
from hggd_sim.env.action import ActionError  # noqa: E402
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85  # noqa: E402
from hggd_sim.protocol.store import episode_seed  # noqa: E402
from hggd_sim.transforms import make_T, quat_wxyz_to_matrix  # noqa: E402

_TASK_DIR = Path(tempfile.mkdtemp(prefix="hggd-env-test-"))
SMALL = _TASK_DIR / "small.toml"
SMALL.write_text(SMALL_TASK)


# The action codec ------------------------------------------------------------------------


def test_action_round_trips_a_grasp_and_refuses_bad_fields():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    T = make_T(quat_wxyz_to_matrix(q / np.linalg.norm(q)), [0.05, -0.1, 0.04])
    a = grasp_action(T, 0.06)
    g = action_to_grasps(a, ROBOTIQ_2F85)
    assert len(g) == 1 and g.width_m[0] == 0.06
    np.testing.assert_allclose(g.T_world_grasp[0], T, atol=1e-12)
    # A quaternion of any scale is the same rotation; a zero one is "no grasp".
    scaled = a.copy()
    scaled[3:7] *= 0.3
    np.testing.assert_allclose(action_to_grasps(scaled, ROBOTIQ_2F85).T_world_grasp[0], T, atol=1e-12)
    assert len(action_to_grasps(NO_GRASP, ROBOTIQ_2F85)) == 0
    wide = a.copy()
    wide[7] = 0.2
    with pytest.raises(ActionError, match="'width_m'"):
        action_to_grasps(wide, ROBOTIQ_2F85)
    with pytest.raises(ActionError, match="'x'"):
        action_to_grasps(np.r_[np.nan, a[1:]], ROBOTIQ_2F85)
    with pytest.raises(ActionError, match="8 values"):
        action_to_grasps(a[:7], ROBOTIQ_2F85)


# dm_env's own suite ----------------------------------------------------------------------


class ClutterEnvContractTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's interface checks on the small task; the spec's minimum action (a grasp far
    off the table) is unreachable, so each attempt is quick and an episode ends after 4."""

    def make_object_under_test(self):
        return ClutterEnv(str(SMALL), seed=0)

    def make_action_sequence(self):
        for _ in range(5):  # 4 attempts end the episode, the 5th step starts the next
            yield self.make_action()


# Seeding and the privileged view ---------------------------------------------------------


def test_reset_seeds_follow_the_run_and_the_privileged_view_reads_the_scene():
    env = ClutterEnv(str(SMALL), seed=7, privileged=True)
    try:
        first = env.reset()
        assert env.episode_seed == episode_seed(7, 0)
        env.reset()
        assert env.episode_seed == episode_seed(7, 1)
        env.reset(episode=5)
        assert env.episode_seed == episode_seed(7, 5)
        env.reset(run_seed=2)
        assert env.episode_seed == episode_seed(2, 0)
        ts = env.reset(episode_seed=episode_seed(7, 0))
        assert env.episode_seed == episode_seed(7, 0)
        np.testing.assert_array_equal(ts.observation["rgb"], first.observation["rgb"])
        priv = ts.observation["privileged"]
        scene = env.scene
        n = scene.num_objects
        assert list(priv["object_names"][:n]) == [o.name for o in scene.objects]
        assert all(name == "" for name in priv["object_names"][n:])
        for i in range(n):
            np.testing.assert_allclose(priv["object_poses"][i, :3], scene.object_pose(i)[:3, 3], atol=1e-12)
        assert priv["object_present"][:n].all() and not priv["object_present"][n:].any()
        seg = priv["segmentation"]
        assert set(np.unique(seg)) <= set(range(-1, n)) and (seg >= 0).any()
        # "No grasp" ends the episode with the benchmark's outcome.
        ts = env.step(NO_GRASP)
        assert ts.step_type == StepType.LAST and ts.discount == 0.0 and ts.reward == 0.0
        assert env.last_attempt.record.outcome.value == "no_grasp"
        assert env.episode_record().end_reason.value == "no_grasp"
        assert "privileged" not in ClutterEnv(str(SMALL)).observation_spec()
    finally:
        env.close()


# Equal to the benchmark ------------------------------------------------------------------


def test_env_driven_by_a_detector_gives_the_rows_of_hggd_sim_run(tmp_path):
    from test_protocol_run import _deterministic, _rows

    from hggd_sim.detectors.registry import load_policy, make_detector
    from hggd_sim.protocol.run import RunRequest, run
    from hggd_sim.task import load_task

    policy = load_policy("antipodal")
    run(RunRequest(load_task(SMALL), policy, 2, 4, tmp_path / "run"), progress=False)
    run_attempts, run_episodes = _rows(tmp_path / "run")

    detector = make_detector(policy)
    env = ClutterEnv(str(SMALL), seed=4, privileged=True, policy="antipodal")
    env_attempts, env_episodes = [], []
    for _ in range(2):
        ts = env.reset()
        while not ts.last():
            ts = env.step(detector.detect(observation_from(ts.observation), env.policy_rng))
            env_attempts.append(env.last_attempt.record)
        env_episodes.append(env.episode_record())
    env.close()
    assert [_deterministic(r) for r in env_attempts] == [_deterministic(r) for r in run_attempts]
    keys = ("episode_seed", "num_objects", "objects_removed", "attempts", "cleared", "end_reason")
    assert [[getattr(e, k) for k in keys] for e in env_episodes] == [
        [getattr(e, k) for k in keys] for e in run_episodes
    ]


# Gymnasium's own checker -----------------------------------------------------------------


@pytest.mark.parametrize("env_id", ["hggd_sim/Pile-v0", "hggd_sim/Packed-v0"])
def test_registered_gym_envs_pass_gymnasiums_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(env_id, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
        obs, info = env.reset(seed=3)
        assert obs["rgb"].shape == (360, 640, 3) and obs["depth"].dtype == np.float32
        assert info["episode_seed"] == episode_seed(3, 0)
        np.testing.assert_array_equal(env.render(), obs["rgb"])
    finally:
        env.close()


def test_gym_privileged_observation_is_in_its_space():
    env = gymnasium.make("hggd_sim/Packed-v0", objects="ycb-test", privileged=True)
    try:
        obs, _ = env.reset(options={"episode_seed": 11})
        assert obs in env.observation_space
        assert any(obs["privileged"]["object_names"]) and obs["privileged"]["object_present"].any()
        obs, reward, terminated, truncated, info = env.step(NO_GRASP)
        assert (reward, terminated, truncated, info["outcome"]) == (0.0, True, False, "no_grasp")
        with pytest.raises(RuntimeError, match="reset"):
            env.step(NO_GRASP)
    finally:
        env.close()
