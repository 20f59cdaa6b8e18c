"""Policies: loading, user classes by "module:Class", validation errors, the run record."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hggd_sim.config import from_table
from hggd_sim.detectors.registry import (
    DETECTORS,
    PolicySpec,
    available_policies,
    detector_class,
    load_policy,
    make_detector,
    policy_settings_dict,
    with_settings,
)
from hggd_sim.errors import ConfigError
from hggd_sim.postprocess.pipeline import DEFAULT_STAGES
from hggd_sim.render.observation import Observation

USER_MODULE = '''
from dataclasses import dataclass

import numpy as np

from hggd_sim.grasp.grasps import Grasps


@dataclass(frozen=True)
class LiftSettings:
    height_m: float = 0.1
    width_m: float = 0.05


class OneGrasp:
    """Always the same top-down grasp above the origin."""

    name = "one_grasp"
    privileged = False
    Settings = LiftSettings

    def __init__(self, settings: LiftSettings) -> None:
        self.settings = settings

    def detect(self, obs, rng):
        T = np.eye(4)[None]
        T[0, :3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]
        T[0, 2, 3] = self.settings.height_m
        return Grasps(T, np.array([self.settings.width_m]), np.array([1.0]))


class NoSettings:
    name = "no_settings"
    privileged = False

    def detect(self, obs, rng):
        return Grasps.empty()


class NotADetector:
    privileged = "yes"
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "user_detectors_for_test.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "user_detectors_for_test"
    sys.modules.pop("user_detectors_for_test", None)


def _write(tmp_path, text: str):
    path = tmp_path / "policy.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _obs() -> Observation:
    return Observation(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.eye(3), np.eye(4))


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_every_registered_detector_has_a_policy_that_builds(name):
    assert name in available_policies()
    policy = load_policy(name)
    detector = make_detector(policy)
    assert policy.name == name and policy.detector == name
    assert detector.name == name
    assert detector.privileged == (name == "oracle")
    assert isinstance(policy.settings, type(detector.detector).Settings)
    assert policy.source.endswith(f"{name}.toml")


def test_a_user_class_loads_by_module_and_class(tmp_path, user_module):
    path = _write(
        tmp_path,
        f"""
        name = "mine"
        detector = "{user_module}:OneGrasp"
        [settings]
        height_m = 0.25
        """,
    )
    policy = load_policy(path)
    assert policy.name == "mine"
    detector = make_detector(policy)
    grasps = detector.detect(_obs(), np.random.default_rng(0))
    raw = detector.last_raw  # the user's grasp, before the default pipeline
    assert raw.centers[0, 2] == pytest.approx(0.25)
    assert raw.width_m[0] == pytest.approx(0.05)  # the default of the user's dataclass
    assert detector.pipeline.names == list(DEFAULT_STAGES)
    assert len(grasps) + sum(len(g) for g in detector.last_removed.values()) == 1
    record = policy_settings_dict(policy)
    assert record["detector_class"] == f"{user_module}:OneGrasp"
    assert record["settings"] == {"height_m": 0.25, "width_m": 0.05}


def test_a_class_without_settings_takes_none(tmp_path, user_module):
    good = _write(tmp_path, f'detector = "{user_module}:NoSettings"\n')
    assert len(make_detector(load_policy(good)).detect(_obs(), np.random.default_rng(0))) == 0
    bad = _write(tmp_path, f'detector = "{user_module}:NoSettings"\n[settings]\nspeed = 1\n')
    with pytest.raises(ConfigError) as info:
        load_policy(bad)
    assert info.value.field == "settings.speed"


def test_a_non_detector_class_is_refused(tmp_path, user_module):
    with pytest.raises(ConfigError, match="is not a detector") as info:
        detector_class(f"{user_module}:NotADetector", "p.toml")
    assert "name: str" in str(info.value) and "privileged: bool" in str(info.value)
    with pytest.raises(ConfigError, match="cannot import"):
        detector_class("no_such_module_anywhere:Thing", "p.toml")
    with pytest.raises(ConfigError, match="has no class"):
        detector_class(f"{user_module}:Missing", "p.toml")


def test_a_wrong_settings_field_names_the_file_and_field(tmp_path):
    path = _write(tmp_path, 'detector = "antipodal"\n[settings]\ntop_down_weigth = 3\n')
    with pytest.raises(ConfigError) as info:
        load_policy(path)
    assert info.value.field == "settings.top_down_weigth"
    assert str(path) in str(info.value) and "top_down_weight" in str(info.value)  # lists the valid ones


@pytest.mark.parametrize(
    "table, field",
    [
        ('[settings]\ntop_down_weight = "much"\n', "settings.top_down_weight"),
        ("[settings.limits]\nmax_approach_deg = 200.0\n", "settings.limits.max_approach_deg"),
        ("[settings.candidates]\nn_seeds = 0\n", "settings.candidates.n_seeds"),
        ("[settings.cloud]\nvoxel = 0.01\n", "settings.cloud.voxel"),
    ],
)
def test_bad_values_name_the_nested_field(tmp_path, table, field):
    path = _write(tmp_path, 'detector = "antipodal"\n' + table)
    with pytest.raises(ConfigError) as info:
        load_policy(path)
    assert info.value.field == field


def test_unknown_names_list_the_valid_ones(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_policy("no-such-policy")
    available = "available: antipodal, heatmap-4dof, hggd, hggd-clear, hggd-paper, hggd-tuned, oracle, random"
    assert available in str(info.value)
    path = _write(tmp_path, 'detector = "gpd"\n')
    with pytest.raises(ConfigError) as info:
        load_policy(path)
    assert info.value.field == "detector"
    assert "antipodal, heatmap-4dof, hggd, oracle, random" in str(info.value)
    with pytest.raises(ConfigError, match="missing"):
        load_policy(_write(tmp_path, 'name = "x"\n'))
    with pytest.raises(ConfigError) as info:
        load_policy(_write(tmp_path, 'detector = "random"\nspeed = 2\n'))
    assert info.value.field == "speed"


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_the_run_record_is_json_and_round_trips(name):
    policy = load_policy(name)
    record = json.loads(json.dumps(policy_settings_dict(policy), allow_nan=False))
    assert record["name"] == name and record["detector"] == name
    cls = type(make_detector(policy).detector).Settings
    assert from_table(cls, record["settings"], "config.json") == policy.settings


def test_the_run_record_names_the_checkpoint_s_bytes(tmp_path):
    """A run of a checkpoint policy records the weights' sha256, so that a resume notices
    new weights under the same path; detectors without weights record none."""
    from hggd_sim.detectors.hggd.detector import DEFAULT_CHECKPOINT

    shipped = policy_settings_dict(load_policy("hggd"))["checkpoint_sha256"]
    assert shipped == hashlib.sha256(DEFAULT_CHECKPOINT.read_bytes()).hexdigest()
    copy = tmp_path / "copy.pt"
    copy.write_bytes(DEFAULT_CHECKPOINT.read_bytes())
    policy = with_settings(load_policy("hggd"), checkpoint=str(copy))
    assert policy_settings_dict(policy)["checkpoint_sha256"] == shipped
    copy.write_bytes(DEFAULT_CHECKPOINT.read_bytes()[:-1] + b"x")  # the same path, other weights
    assert policy_settings_dict(policy)["checkpoint_sha256"] != shipped
    with pytest.raises(ConfigError, match="cannot read") as info:
        policy_settings_dict(with_settings(policy, checkpoint=str(tmp_path / "missing.pt")))
    assert info.value.field == "settings.checkpoint"
    assert "checkpoint_sha256" not in policy_settings_dict(load_policy("antipodal"))


def test_with_settings_and_a_policy_built_in_code():
    policy = with_settings(load_policy("random"), n_grasps=7)
    assert len(make_detector(policy).detect(_blocky_obs(), np.random.default_rng(0))) == 7
    defaults = make_detector(PolicySpec("plain", "antipodal"))
    assert defaults.settings == type(defaults.detector).Settings()


def _blocky_obs() -> Observation:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    depth = np.full((48, 64), 0.46, dtype=np.float32)
    K = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])
    return Observation(np.zeros((48, 64, 3), np.uint8), depth, K, T)


def test_the_registry_imports_no_detector_until_asked():
    code = (
        "import json, sys; import hggd_sim.detectors.registry as r; r.load_policy('random');"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('hggd_sim.detectors.')"
        " or m in ('torch', 'mujoco'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out)
    assert "hggd_sim.detectors.random" in loaded
    assert not {"hggd_sim.detectors.oracle", "hggd_sim.detectors.antipodal", "torch", "mujoco"} & set(loaded)
