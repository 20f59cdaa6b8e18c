"""The one grasp type of the project: a ranked batch of 6-DoF parallel-jaw grasps.

Grasp frame (the same as GraspNet and HGGD):
    x: approach direction, pointing into the object;
    y: closing direction, between the fingers;
    z: x cross y, along the finger height;
    origin: the grasp centre, midway between the finger pads.
A grasp rotated by pi about its x axis is the same grasp (gripper symmetry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grasps:
    """A batch of N grasps, ranked best first. N = 0 is valid.

    Attributes:
        T_world_grasp: (N, 4, 4) float64, grasp frame in the world frame.
        width_m: (N,) float64 jaw opening in metres.
        score: (N,) float64, higher is better.
        object_id: optional (N,) int64 index of the object the grasp targets (-1 unknown).
    """

    T_world_grasp: np.ndarray
    width_m: np.ndarray
    score: np.ndarray
    object_id: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.width_m)
        if self.T_world_grasp.shape != (n, 4, 4):
            raise ValueError(f"T_world_grasp must be ({n}, 4, 4), got {self.T_world_grasp.shape}")
        if self.score.shape != (n,) or self.width_m.shape != (n,):
            raise ValueError("width_m and score must both be (N,)")
        if self.object_id is not None and self.object_id.shape != (n,):
            raise ValueError(f"object_id must be ({n},), got {self.object_id.shape}")

    @staticmethod
    def empty() -> Grasps:
        return Grasps(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))

    @staticmethod
    def concatenate(batches: list[Grasps]) -> Grasps:
        batches = [b for b in batches if len(b)]
        if not batches:
            return Grasps.empty()
        return Grasps(
            np.concatenate([b.T_world_grasp for b in batches]),
            np.concatenate([b.width_m for b in batches]),
            np.concatenate([b.score for b in batches]),
            np.concatenate([b.object_ids() for b in batches]),
        )

    def __len__(self) -> int:
        return len(self.width_m)

    def object_ids(self) -> np.ndarray:
        """(N,) int64, -1 where unknown."""
        if self.object_id is None:
            return np.full(len(self), -1, dtype=np.int64)
        return self.object_id.astype(np.int64)

    def __getitem__(self, index) -> Grasps:
        """Select grasps by an index array, a boolean mask or a slice."""
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        return Grasps(
            self.T_world_grasp[index],
            self.width_m[index],
            self.score[index],
            None if self.object_id is None else self.object_id[index],
        )

    def sorted(self) -> Grasps:
        """Ranked by score, best first (stable for ties)."""
        return self[np.argsort(-self.score, kind="stable")]

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) grasp centres in the world frame."""
        return self.T_world_grasp[:, :3, 3]

    @property
    def approach(self) -> np.ndarray:
        """(N, 3) unit approach directions (grasp x axes)."""
        return self.T_world_grasp[:, :3, 0]

    @property
    def closing(self) -> np.ndarray:
        """(N, 3) unit closing directions (grasp y axes)."""
        return self.T_world_grasp[:, :3, 1]
