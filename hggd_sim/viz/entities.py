"""Entity paths and timeline names of hggd-sim recordings, defined once.

    world                      ViewCoordinates (z up), static
    world/scene/<body>         Mesh3D (body frame, static) + Transform3D T_world_body over time
    world/camera               Transform3D T_world_camera + Pinhole (OpenCV axes)
    world/camera/rgb           Image
    world/camera/depth         DepthImage, metres
    world/cloud                Points3D, world frame
    world/grasps/proposals     LineStrips3D, the top-k grasps coloured by score
    world/grasps/chosen        LineStrips3D, the executed grasp
    log/outcome                TextLog, one line per attempt
    metrics/success_rate       Scalars, running grasp success rate

Timelines: ``sim_time`` (a duration, seconds of simulated time) and ``attempt`` (a sequence).
"""

from __future__ import annotations

WORLD = "world"
SCENE = "world/scene"
CAMERA = "world/camera"
CAMERA_RGB = "world/camera/rgb"
CAMERA_DEPTH = "world/camera/depth"
CLOUD = "world/cloud"
GRASPS = "world/grasps"
GRASP_PROPOSALS = "world/grasps/proposals"
GRASP_CHOSEN = "world/grasps/chosen"
OUTCOME_LOG = "log/outcome"
SUCCESS_RATE = "metrics/success_rate"

SIM_TIME = "sim_time"
ATTEMPT = "attempt"


def scene_body(name: str) -> list[str]:
    """The entity path of a scene body, as parts: a name holding "/" stays one entity."""
    return ["world", "scene", name]
