"""Write a scene and its observation to a folder (``hggd-sim scene --out DIR``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hggd_sim.atomic import atomic_write_json
from hggd_sim.render.observation import Observation


def write_json(path: Path, payload: Any) -> None:
    """Write JSON atomically (see :mod:`hggd_sim.atomic`)."""
    atomic_write_json(path, payload)


def camera_json(obs: Observation) -> dict:
    return {
        "K": obs.K.tolist(),
        "T_world_camera": obs.T_world_camera.tolist(),
        "width": obs.width,
        "height": obs.height,
        "convention": "OpenCV (x right, y down, z forward); T maps camera to world; metres",
    }


def write_observation(out: Path, obs: Observation) -> dict[str, Path]:
    """``rgb.png``, ``depth.npy`` (float32 metres, 0 invalid) and ``camera.json``; optionally
    ``segmentation.png`` (uint16, object index + 1, 0 for anything else)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"rgb": out / "rgb.png", "depth": out / "depth.npy", "camera": out / "camera.json"}
    cv2.imwrite(str(paths["rgb"]), obs.rgb[..., ::-1])
    np.save(paths["depth"], obs.depth_m.astype(np.float32))
    write_json(paths["camera"], camera_json(obs))
    if obs.segmentation is not None:
        paths["segmentation"] = out / "segmentation.png"
        cv2.imwrite(str(paths["segmentation"]), (obs.segmentation + 1).astype(np.uint16))
    return paths


def read_camera(path: Path) -> tuple[np.ndarray, np.ndarray, int, int]:
    """(K, T_world_camera, width, height) from a ``camera.json``."""
    data = json.loads(Path(path).read_text())
    return (
        np.array(data["K"]),
        np.array(data["T_world_camera"]),
        int(data["width"]),
        int(data["height"]),
    )
