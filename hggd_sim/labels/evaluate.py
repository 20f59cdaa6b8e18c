"""Offline evaluation of a detector on a dataset split: CR, CFR and AS per view, pooled.

For each finished scene of the split the scene is rebuilt from its recorded task and
``scene_seed`` (``build_scene``), and every object is put back at the pose recorded in
``scene.json``, with the hulls it was labelled on (its recorded CoACD settings), so the
judged geometry is exactly the labelled one even if the physics differed on this machine
or the defaults have changed since; the object names must match, else the scene is an
error. Each view's ``rgb.png``, ``depth.npy`` and ``camera.json`` make the observation; a
privileged detector is bound to the rebuilt scene (with the view's camera), the others get
the observation without segmentation. The detector's rng for view j of scene k is
``SeedSequence([seed, k, j])``. Labels are the view's ``labels.npz`` decoded with its
camera and depth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from hggd_sim.errors import HggdSimError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import DEFAULT_GRIPPER, gripper_by_name
from hggd_sim.labels.dataset import UNRECORDED_GRIPPER, recorded_decomposition, scene_dirs, scene_task
from hggd_sim.labels.offline_metrics import (
    OfflineMetrics,
    PredictionJudgement,
    SceneGeometry,
    judge,
    metric_curves,
    pooled,
)
from hggd_sim.labels.view_labels import read_view_labels
from hggd_sim.labels.views import set_camera_pose
from hggd_sim.render.observation import Observation
from hggd_sim.scene.io import read_camera

CURVE_KS = (1, 5, 10, 20, 50, 100)

#: The gripper offline evaluations judge with unless told otherwise (the default task gripper).
EVAL_GRIPPER: GripperModel = gripper_by_name(DEFAULT_GRIPPER)


@dataclass(frozen=True)
class OfflineReport:
    """One policy's offline evaluation on a dataset split.

    Attributes:
        metrics: CR, CFR and AS of all predictions.
        curves: the pooled metrics of the top-k predictions at each k of ``ks`` (CFR and AS
            against CR as k grows, the HGGD paper's curves).
        ks: the k of each curve point (CURVE_KS by default).
        views: views evaluated.
        policy: the policy name.
        privileged: whether its detector saw the true scene.
        data: the dataset folder, as given.
        split: the split evaluated.
        seed: the seed of the detector's rng.
        labels_gripper: the gripper model(s) the split's labels were made with (their
            scene.json ``gripper``, comma-joined); CR is judged against the labels as stored.
        gripper: the digest of the gripper model CFR and AS were judged with.
    """

    metrics: OfflineMetrics
    curves: list[OfflineMetrics]
    ks: tuple[int, ...]
    views: int
    policy: str = ""
    privileged: bool = False
    data: str = ""
    split: str = ""
    seed: int = 0
    labels_gripper: str = EVAL_GRIPPER.digest
    gripper: str = EVAL_GRIPPER.digest

    def to_json(self) -> dict:
        """``cr``, ``cfr``, ``as``, ``n_labels``, ``n_predictions``, ``views``, ``curves`` (a list
        of those at each ``k``), ``policy``, ``privileged``, ``data``, ``split``, ``seed``."""
        out = self.metrics.to_json()
        out["views"] = self.views
        out["curves"] = [{"k": k, **m.to_json()} for k, m in zip(self.ks, self.curves, strict=True)]
        out.update(policy=self.policy, privileged=self.privileged, data=self.data, split=self.split)
        out["seed"] = self.seed
        out.update(gripper=self.gripper, labels_gripper=self.labels_gripper)
        return out


def read_observation(view_dir: Path) -> Observation:
    """The observation stored in a view folder (no segmentation)."""
    K, T, _, _ = read_camera(view_dir / "camera.json")
    bgr = cv2.imread(str(view_dir / "rgb.png"), cv2.IMREAD_COLOR)
    if bgr is None:
        raise HggdSimError(f"{view_dir / 'rgb.png'}: unreadable")
    depth = np.load(view_dir / "depth.npy").astype(np.float32)
    return Observation(np.ascontiguousarray(bgr[..., ::-1]), depth, K, T)


def restore_scene(scene_dir: Path):
    """The scene of a dataset folder, rebuilt and put at its recorded object poses."""
    from hggd_sim.scene.generate import build_scene

    meta = json.loads((scene_dir / "scene.json").read_text())
    decomposition = recorded_decomposition(meta, str(scene_dir / "scene.json"))
    task = scene_task(meta["objects_spec"], int(meta["index"]), decomposition)
    scene = build_scene(task.scene, int(meta["scene_seed"]), gripper=task.gripper_model)
    recorded = [o["name"] for o in meta["objects"]]
    if [o.name for o in scene.objects] != recorded:
        raise HggdSimError(
            f"{scene_dir}: rebuilt scene has other objects than scene.json ({recorded}); "
            f"'{meta['objects_spec']}' may hold other objects now than when the scene was made"
        )
    for i, o in enumerate(meta["objects"]):
        adr = scene.model.joint(f"object_{i:02d}/free").qposadr[0]
        scene.data.qpos[adr : adr + 3] = o["position_m"]
        scene.data.qpos[adr + 3 : adr + 7] = o["quat_wxyz"]
        scene.active[i] = bool(o["active"])
    scene.data.qvel[:] = 0.0
    mujoco.mj_forward(scene.model, scene.data)
    return scene


def view_rng(seed: int, k: int, j: int) -> np.random.Generator:
    """The detector's rng for view ``j`` of scene ``k``: ``SeedSequence([seed, k, j])``."""
    return np.random.default_rng(np.random.SeedSequence([seed, k, j]))


def scene_views(scene_dir: Path, scene, k: int, seed: int = 0):
    """Each view of a restored scene, in order: (view folder, observation, the detector's rng
    :func:`view_rng`), with the scene's camera moved to the view first."""
    for j, view_dir in enumerate(sorted(scene_dir.glob("view_*"))):
        obs = read_observation(view_dir)
        set_camera_pose(scene.model, scene.data, obs.T_world_camera)
        yield view_dir, obs, view_rng(seed, k, j)


def judge_view(
    detector,
    view_dir: Path,
    obs: Observation,
    geometry: SceneGeometry,
    rng: np.random.Generator,
    gripper: GripperModel = EVAL_GRIPPER,
) -> PredictionJudgement:
    """The detector's grasps on one stored view, judged against the view's labels and the
    scene's true geometry for ``gripper``."""
    labels = read_view_labels(view_dir / "labels.npz").decode(obs.K, obs.T_world_camera, obs.depth_m)
    return judge(labels, detector.detect(obs, rng), geometry, gripper=gripper)


def evaluate_offline(
    data_dir: Path,
    split: str,
    policy_name: str,
    seed: int = 0,
    ks: tuple[int, ...] = CURVE_KS,
    gripper: GripperModel = EVAL_GRIPPER,
) -> OfflineReport:
    """Run the policy's detector for ``gripper`` on every view of the split and pool CR, CFR
    and AS (CFR and AS judged with ``gripper``)."""
    from hggd_sim.detectors.registry import load_policy, make_detector

    policy = load_policy(policy_name)
    detector = make_detector(policy, gripper)
    dirs = scene_dirs(Path(data_dir), split)
    if not dirs:
        raise HggdSimError(f"{data_dir}: no finished scenes in split '{split}'")
    judgements: list[PredictionJudgement] = []
    grippers: set[str] = set()
    for scene_dir in dirs:
        scene = restore_scene(scene_dir)
        meta = json.loads((scene_dir / "scene.json").read_text())
        k = int(meta["index"])
        grippers.add(str(meta.get("gripper", UNRECORDED_GRIPPER)))
        geometry = SceneGeometry.from_scene(scene)
        if detector.privileged:
            detector.bind_scene(scene)
        for view_dir, obs, rng in scene_views(scene_dir, scene, k, seed):
            judgements.append(judge_view(detector, view_dir, obs, geometry, rng, gripper))
    return OfflineReport(
        pooled(judgements),
        metric_curves(judgements, ks),
        tuple(ks),
        len(judgements),
        policy=policy.name,
        privileged=bool(detector.privileged),
        data=str(data_dir),
        split=split,
        seed=seed,
        labels_gripper=",".join(sorted(grippers)),
        gripper=gripper.digest,
    )
