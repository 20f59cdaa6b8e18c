"""Entity paths and timeline names of hggd-sim recordings, defined once.

    world                      ViewCoordinates (z up), static
    world/scene/<geom>         Mesh3D of a fixed world geom (table, floor), static, world frame
    world/robot/<link>         Mesh3D (body frame) + Transform3D T_world_body over time
    world/objects/<name>       Mesh3D + AnyValues (name, set, mass_kg, index) + Transform3D over
                               time; cleared when the object leaves the scene
    world/camera               Transform3D T_world_camera + Pinhole (OpenCV axes)
    world/camera/rgb           Image
    world/camera/<layer>       Image (RGBA), a detector's image-space heat drawn over the RGB
                               (HGGD: ghm_heatmap)
    world/camera/depth         DepthImage, metres (kept out of the 3-D view)
    world/cloud                Points3D, world frame
    world/grasps/proposals     LineStrips3D, the top-k grasps coloured by score, + AnyValues
    world/grasps/chosen        LineStrips3D, the executed grasp
    world/grasps/removed/<stage>  LineStrips3D, the grasps one post-processing stage removed,
                               coloured by stage, + AnyValues (stage, removed, score, width_m)
    world/detector/<layer>     a detector's 3-D layers (HGGD: Ellipsoids3D of the NMG regions)
    world/contacts             Arrows3D, finger-pad contacts along the normal, length by force
    log/outcome                TextLog, one line per attempt, at the sim time it was decided
    metrics/success_rate       Scalars, running grasp success rate
    metrics/rise_m             Scalars, the attempt's object's rise since detection, metres
    metrics/pad_force_n        Scalars, summed normal force of the pad contacts, newtons

Timelines: ``sim_time`` (a duration, seconds of simulated time) and ``attempt`` (a sequence).
Every per-attempt entity is on both; body poses are on ``sim_time`` at 25 Hz and on both at
each detection, so either timeline shows the scene as it was.
"""

from __future__ import annotations

WORLD = "world"
SCENE = "world/scene"
ROBOT = "world/robot"
OBJECTS = "world/objects"
CAMERA = "world/camera"
CAMERA_RGB = "world/camera/rgb"
CAMERA_DEPTH = "world/camera/depth"
CLOUD = "world/cloud"
GRASPS = "world/grasps"
GRASP_PROPOSALS = "world/grasps/proposals"
GRASP_CHOSEN = "world/grasps/chosen"
GRASPS_REMOVED = "world/grasps/removed"
DETECTOR = "world/detector"
CONTACTS = "world/contacts"
OUTCOME_LOG = "log/outcome"
METRICS = "metrics"
SUCCESS_RATE = "metrics/success_rate"
RISE = "metrics/rise_m"
PAD_FORCE = "metrics/pad_force_n"

SIM_TIME = "sim_time"
ATTEMPT = "attempt"


def child(parent: str, name: str) -> list[str]:
    """``parent/<name>`` as path parts: a name holding "/" (``ur5e/base``) stays one entity."""
    return [*parent.split("/"), name]


def scene_body(name: str) -> list[str]:
    """The entity path of a fixed scene part, as parts."""
    return child(SCENE, name)


def removed_grasps(stage: str) -> list[str]:
    """The entity of the grasps post-processing stage ``stage`` removed, as parts."""
    return child(GRASPS_REMOVED, stage)


def path_str(parts: list[str]) -> str:
    """Path parts as one escaped entity path string (for ``send_columns`` and blueprints)."""
    import rerun as rr

    return "/".join(rr.escape_entity_path_part(p) for p in parts)
