"""Training views of a ``hggd-sim dataset`` folder, with their HGGD targets.

:class:`ViewDataset` lists the views of the scenes of one split (from each finished
scene's ``done.json``; unfinished scenes, and scenes that could not be built, are
skipped) and loads one view as a :class:`TrainView`: the network input, the heatmap and
grid targets (:mod:`.targets`), and the labels both as HGGD tuples and as camera-frame
6-DoF grasps (for the region targets).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hggd_sim.detectors.hggd.ghm import preprocess
from hggd_sim.detectors.hggd.model_config import ModelConfig
from hggd_sim.detectors.hggd.targets import GridTargets, grid_targets, heatmap_target
from hggd_sim.errors import HggdSimError
from hggd_sim.labels.dataset import scene_dirs
from hggd_sim.labels.evaluate import read_observation
from hggd_sim.labels.view_labels import ViewLabels, read_view_labels
from hggd_sim.transforms import invert


@dataclass(frozen=True)
class TrainView:
    """One view ready for a training step.

    Attributes:
        path: the view folder.
        input: (4, H, W) float32 network input.
        depth_m: (H, W) float32 observed depth.
        K: (3, 3) intrinsics.
        heatmap: (H, W) float32 heatmap target.
        grid: the grid targets.
        labels: the view's labels (HGGD tuples).
        label_T_camera: (L, 4, 4) the labels as camera-frame grasps.
    """

    path: Path
    input: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    heatmap: np.ndarray
    grid: GridTargets
    labels: ViewLabels
    label_T_camera: np.ndarray


def split_views(data: Path, split: str) -> list[Path]:
    """Sorted view folders of the finished scenes of ``split`` (train, val or test)."""
    data = Path(data)
    if not (data / "scenes").is_dir():
        raise HggdSimError(f"{data}: not a dataset folder (no scenes/ inside)")
    views = []
    for scene_dir in scene_dirs(data, split):
        views += sorted(p for p in scene_dir.glob("view_*") if p.is_dir())
    return views


def load_view(view_dir: Path, config: ModelConfig) -> TrainView:
    """Read a view folder and build its targets."""
    obs = read_observation(view_dir)
    if obs.depth_m.shape != (config.height, config.width):
        raise HggdSimError(
            f"{view_dir}: images are {obs.depth_m.shape[1]}x{obs.depth_m.shape[0]}, the model takes "
            f"{config.width}x{config.height}"
        )
    labels = read_view_labels(view_dir / "labels.npz")
    t = labels.tuples
    grasps = labels.decode(obs.K, obs.T_world_camera, obs.depth_m)
    T_cam = invert(obs.T_world_camera) @ grasps.T_world_grasp if len(grasps) else np.zeros((0, 4, 4))
    return TrainView(
        view_dir,
        preprocess(obs.rgb, obs.depth_m),
        obs.depth_m,
        obs.K,
        heatmap_target(t.u, t.v, obs.depth_m.shape),
        grid_targets(t.u, t.v, t.theta, t.width_px, t.depth_offset_m, config),
        labels,
        T_cam,
    )


class ViewDataset:
    """The views of one split of one or more dataset folders, in the order given, loaded on
    demand (``len``, ``[i]``)."""

    def __init__(self, data: Path | Sequence[Path], split: str, config: ModelConfig = ModelConfig()) -> None:
        self.folders = [Path(data)] if isinstance(data, (str, Path)) else [Path(d) for d in data]
        if not self.folders:
            raise HggdSimError("no dataset folder given")
        self.views = []
        for folder in self.folders:
            found = split_views(folder, split)
            if not found:
                raise HggdSimError(f"{folder}: no finished views in split '{split}'")
            self.views += found
        self.config = config

    def __len__(self) -> int:
        return len(self.views)

    def __getitem__(self, i: int) -> TrainView:
        return load_view(self.views[i], self.config)

    def subset(self, indices: Sequence[int]) -> ViewDataset:
        """The same folders with only the views at ``indices``, in that order."""
        out = copy.copy(self)
        out.views = [self.views[int(i)] for i in indices]
        return out


def nested_subset(n: int, count: int, seed: int) -> np.ndarray:
    """(count,) sorted indices of ``count`` of ``n`` items: the first ``count`` of the seeded
    permutation ``default_rng([seed, 3]).permutation(n)``, so for one seed and ``n`` the subset
    of a smaller count lies inside that of a larger one."""
    if not 0 <= count <= n:
        raise HggdSimError(f"a subset of {count} of {n} items")
    return np.sort(np.random.default_rng([seed, 3]).permutation(n)[:count])
