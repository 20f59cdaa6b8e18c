"""HGGD's offline metrics: coverage rate (CR), collision-free rate (CFR), antipodal score (AS).

* **CR**: a label is covered when some predicted grasp has its centre within
  ``translation_m`` (2 cm) of the label's and a rotation distance
  ``1 - |q . q_label| <= rotation_max`` (0.1), minimised over the symmetric twin
  (:func:`hggd_sim.grasp.nms.quaternion_distance`). CR = covered labels / labels.
* **CFR**: the fraction of predicted grasps whose 2F-85 geometry touches neither the true
  hulls nor the table, at the grasp width and fully open as the executor approaches (the test
  the labels pass, :func:`hggd_sim.labels.scene_labels.collision_free_mask`, so CFR of the
  labels themselves is 1).
* **AS**: the mean force-closure quality of the predicted grasps on the true meshes
  (:func:`hggd_sim.grasp.mesh_antipodal.antipodal_scores` in each object's frame, the best over
  the objects near the grasp); a grasp that holds no object scores 0.

Curves of CFR and AS against CR come from the top-k predictions (predictions are ranked
best first) for growing k; one pass computes, per label, the rank of the first prediction
covering it, so every k is cheap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.mesh_antipodal import antipodal_scores
from hggd_sim.grasp.nms import quaternion_distance
from hggd_sim.grasp.raycast import SegmentCaster
from hggd_sim.labels.scene_labels import collision_free_mask
from hggd_sim.scene import names
from hggd_sim.transforms import invert, matrix_to_quat_wxyz

if TYPE_CHECKING:
    from hggd_sim.scene.scene import Scene

COVER_TRANSLATION_M = 0.02
COVER_ROTATION_MAX = 0.1


@dataclass(frozen=True)
class SceneGeometry:
    """The true geometry the metrics judge against (world frame).

    Attributes:
        meshes: each object's mesh, object frame, metres.
        T_world_object: (n, 4, 4) object poses.
        hulls: every object's world hulls, prepared.
        table_top_z: table height, metres (None: no table).
    """

    meshes: tuple[trimesh.Trimesh, ...]
    T_world_object: np.ndarray
    hulls: HullSet
    table_top_z: float | None = names.TABLE_TOP_Z

    @staticmethod
    def from_scene(scene: Scene) -> SceneGeometry:
        """The active objects of a scene at their current poses."""
        active = scene.active_indices()
        hulls = HullSet.from_vertices([h for i in active for h in scene.object_hulls_world(i)])
        T = np.array([scene.object_pose(i) for i in active]).reshape(-1, 4, 4)
        return SceneGeometry(tuple(scene.objects[i].mesh.trimesh() for i in active), T, hulls)


@dataclass(frozen=True)
class OfflineMetrics:
    """Attributes: cr, cfr, as_ (nan when undefined), n_labels, n_predictions."""

    cr: float
    cfr: float
    as_: float
    n_labels: int
    n_predictions: int

    def to_json(self) -> dict:
        return {
            "cr": self.cr,
            "cfr": self.cfr,
            "as": self.as_,
            "n_labels": self.n_labels,
            "n_predictions": self.n_predictions,
        }


def first_cover_rank(
    labels: Grasps,
    predictions: Grasps,
    translation_m: float = COVER_TRANSLATION_M,
    rotation_max: float = COVER_ROTATION_MAX,
) -> np.ndarray:
    """(M,) int64: per label, the index of the first (best ranked) prediction covering it,
    ``len(predictions)`` where none does."""
    n = len(predictions)
    rank = np.full(len(labels), n, dtype=np.int64)
    if n == 0 or len(labels) == 0:
        return rank
    q_pred = matrix_to_quat_wxyz(predictions.T_world_grasp[:, :3, :3])
    q_lab = matrix_to_quat_wxyz(labels.T_world_grasp[:, :3, :3])
    near = cKDTree(predictions.centers).query_ball_point(labels.centers, translation_m)
    for i, idx in enumerate(near):
        if not idx:
            continue
        idx = np.sort(np.asarray(idx, dtype=np.int64))
        ok = quaternion_distance(q_lab[i], q_pred[idx]) <= rotation_max
        if ok.any():
            rank[i] = idx[np.argmax(ok)]
    return rank


def coverage_rate(labels: Grasps, predictions: Grasps) -> float:
    """Covered labels / labels (nan without labels)."""
    if len(labels) == 0:
        return float("nan")
    return float(np.mean(first_cover_rank(labels, predictions) < len(predictions)))


def collision_free(predictions: Grasps, geometry: SceneGeometry, *, gripper: GripperModel) -> np.ndarray:
    """(N,) bool, the predictions free of the true hulls and the table for ``gripper`` (see
    module docstring)."""
    if len(predictions) == 0:
        return np.zeros(0, dtype=bool)
    table = geometry.table_top_z if geometry.table_top_z is not None else -np.inf
    return collision_free_mask(predictions, geometry.hulls, table, gripper=gripper)


def antipodal_quality(predictions: Grasps, geometry: SceneGeometry, *, gripper: GripperModel) -> np.ndarray:
    """(N,) the best force-closure quality of each prediction over the objects (0 if none
    held); objects farther than half ``gripper``'s stroke beyond their extent are skipped."""
    n = len(predictions)
    best = np.zeros(n)
    for mesh, T_wo in zip(geometry.meshes, geometry.T_world_object, strict=True):
        verts = np.asarray(mesh.vertices)
        mid = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
        center = T_wo[:3, :3] @ mid + T_wo[:3, 3]
        reach = float(np.linalg.norm(verts - mid, axis=1).max()) + 0.5 * gripper.max_width_m
        idx = np.flatnonzero(np.linalg.norm(predictions.centers - center, axis=1) <= reach)
        if len(idx) == 0:
            continue
        T_og = invert(T_wo) @ predictions.T_world_grasp[idx]
        score = antipodal_scores(SegmentCaster(mesh), T_og, predictions.width_m[idx]).score
        best[idx] = np.maximum(best[idx], score)
    return best


@dataclass(frozen=True)
class PredictionJudgement:
    """Everything the metrics need about one view, computed once.

    Attributes:
        cover_rank: (M,) per label, the first covering prediction's index (N: none).
        free: (N,) bool collision-free predictions.
        quality: (N,) antipodal quality of the predictions.
    """

    cover_rank: np.ndarray
    free: np.ndarray
    quality: np.ndarray

    @property
    def n_predictions(self) -> int:
        return len(self.free)

    def at_k(self, k: int | None = None) -> OfflineMetrics:
        """The metrics of the top-k predictions (all when k is None)."""
        k = self.n_predictions if k is None else min(int(k), self.n_predictions)
        m = len(self.cover_rank)
        cr = float(np.mean(self.cover_rank < k)) if m else float("nan")
        cfr = float(np.mean(self.free[:k])) if k else float("nan")
        as_ = float(np.mean(self.quality[:k])) if k else float("nan")
        return OfflineMetrics(cr, cfr, as_, m, k)


def judge(
    labels: Grasps, predictions: Grasps, geometry: SceneGeometry, *, gripper: GripperModel
) -> PredictionJudgement:
    """Judge ranked predictions for ``gripper`` against one view's labels and the true geometry."""
    return PredictionJudgement(
        first_cover_rank(labels, predictions),
        collision_free(predictions, geometry, gripper=gripper),
        antipodal_quality(predictions, geometry, gripper=gripper),
    )


def offline_metrics(
    labels: Grasps, predictions: Grasps, geometry: SceneGeometry, *, gripper: GripperModel
) -> OfflineMetrics:
    """CR, CFR and AS of all predictions for ``gripper``."""
    return judge(labels, predictions, geometry, gripper=gripper).at_k()


def pooled(judgements: Sequence[PredictionJudgement], k: int | None = None) -> OfflineMetrics:
    """Metrics over many views at top-k: CR pools labels, CFR and AS pool predictions."""
    covered = labels = free = quality = preds = 0
    for j in judgements:
        kk = j.n_predictions if k is None else min(int(k), j.n_predictions)
        covered += int(np.count_nonzero(j.cover_rank < kk))
        labels += len(j.cover_rank)
        free += int(np.count_nonzero(j.free[:kk]))
        quality += float(np.sum(j.quality[:kk]))
        preds += kk
    nan = float("nan")
    return OfflineMetrics(
        covered / labels if labels else nan,
        free / preds if preds else nan,
        quality / preds if preds else nan,
        labels,
        preds,
    )


def metric_curves(judgements: Sequence[PredictionJudgement], ks: Sequence[int]) -> list[OfflineMetrics]:
    """CFR and AS against CR: the pooled metrics at each top-k in ``ks``."""
    return [pooled(judgements, k) for k in ks]
