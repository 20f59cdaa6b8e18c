"""A detector of your own: straight-down grasps at the highest observed points.

The policy is ``examples/my_detector.toml``; from the repository root,
``PYTHONPATH=. hggd-sim run --task pile --policy examples/my_detector.toml --episodes 2 --out runs/mine``.
The default post-processing pipeline (collision checks, NMS, top k) follows ``detect``.
"""

from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.cloud import CloudSettings, cropped_world_points
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.grasp.frames import top_down_grasp
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.render.observation import Observation


@dataclass(frozen=True)
class MySettings:
    cell_m: float = 0.04  # one candidate per cell of this side on the table, at its highest point
    depth_m: float = 0.015  # the grasp centre lies this far below that point, metres
    max_grasps: int = 20


class MyDetector:
    name = "my-detector"
    privileged = False
    Settings = MySettings

    def __init__(self, settings: MySettings) -> None:
        self.settings = settings

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        s, limits = self.settings, ExecutionLimits()
        points = cropped_world_points(obs, CloudSettings(crop_margin_m=0.0), limits)  # (N, 3) world, m
        if len(points) == 0:
            return Grasps.empty()
        cell = np.floor(points[:, :2] / s.cell_m).astype(np.int64)
        order = np.lexsort((-points[:, 2], cell[:, 1], cell[:, 0]))  # by cell, highest point first
        first = np.r_[True, (np.diff(cell[order], axis=0) != 0).any(axis=1)]
        tops = points[order[first]]
        tops = tops[np.argsort(-tops[:, 2])][: s.max_grasps]
        T, width = np.zeros((len(tops), 4, 4)), np.zeros(len(tops))
        for i, top in enumerate(tops):  # close across the narrow side of the points near the top
            near = np.linalg.norm(points[:, :2] - top[:2], axis=1) < s.cell_m
            xy = points[near & (points[:, 2] > top[2] - 0.02), :2] - top[:2]
            narrow = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)[2][-1]  # (2,) least spread
            T[i] = top_down_grasp(top - [0.0, 0.0, s.depth_m], np.arctan2(narrow[1], narrow[0]))
            width[i] = min(np.ptp(xy @ narrow) + 0.02, ROBOTIQ_2F85.max_width_m)
        return Grasps(T, width, tops[:, 2] - limits.table_top_z).sorted()  # score: height, m
