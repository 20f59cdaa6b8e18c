"""What the policy saw and proposed at one detection, logged to a stream whose time is set.

    log_camera(rec, obs, points_world, colors)    world/camera (+ /rgb, /depth), world/cloud
    log_layers(rec, layers, obs)                  world/camera/<heat map>, world/detector/<spheres>
    log_grasps(rec, grasps, chosen_index)         world/grasps/proposals, world/grasps/chosen
    log_removed_grasps(rec, removed)              world/grasps/removed/<stage>

Each function logs at the stream's current time (:class:`~hggd_sim.viz.recording.EpisodeRecorder`
sets both timelines first) or static. An entity with nothing to show is cleared, so an older
attempt's grasps are not drawn on this one.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence

import numpy as np
import rerun as rr

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.render.observation import Observation
from hggd_sim.viz import archetypes as arch
from hggd_sim.viz import entities as ent
from hggd_sim.viz.detector_layers import HeatmapLayer, SpheresLayer, check_layers, resize_to

#: Grasps drawn per stage in ``world/grasps/removed/<stage>``: the best by score.
REMOVED_TOP_K = 100
#: Line radius of a removed grasp, metres (thinner than the proposals).
REMOVED_RADIUS_M = 0.0008

#: One colour per post-processing stage, by the stage's place in
#: :data:`hggd_sim.postprocess.pipeline.STAGES` (a categorical palette kept apart from the
#: score colormap and the chosen grasp's magenta); other names by a hash of the name.
STAGE_PALETTE = np.array(
    [
        [230, 25, 75],  # red
        [245, 130, 48],  # orange
        [255, 225, 25],  # yellow
        [60, 180, 75],  # green
        [70, 240, 240],  # cyan
        [0, 130, 200],  # blue
        [145, 30, 180],  # purple
        [170, 110, 40],  # brown
        [128, 128, 0],  # olive
        [250, 190, 212],  # pink
        [0, 128, 128],  # teal
        [255, 255, 255],  # white
    ],
    dtype=np.uint8,
)


def stage_color(stage: str) -> np.ndarray:
    """(3,) uint8 RGB of a post-processing stage, the same in every recording."""
    from hggd_sim.postprocess.pipeline import STAGES  # the stage names, only when there are stages

    names = list(STAGES)
    i = names.index(stage) if stage in names else zlib.crc32(stage.encode())
    return STAGE_PALETTE[i % len(STAGE_PALETTE)]


def log_camera(
    rec: rr.RecordingStream,
    obs: Observation,
    points_world: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    static: bool = False,
) -> None:
    """The camera (T_world_camera + Pinhole), its RGB and depth, and the cloud.

    Args:
        obs: the observation the policy saw.
        points_world: (N, 3) back-projected points, world frame, metres.
        colors: optional (N, 3) point colours, uint8 or floats in [0, 1].
    """
    rec.log(ent.CAMERA, arch.transform3d(obs.T_world_camera), arch.pinhole(obs), static=static)
    rec.log(ent.CAMERA_RGB, arch.rgb_image(obs), static=static)
    rec.log(ent.CAMERA_DEPTH, arch.depth_image(obs), static=static)
    rec.log(ent.CLOUD, arch.points3d(points_world, colors), static=static)


def log_layers(
    rec: rr.RecordingStream, layers: Sequence[HeatmapLayer | SpheresLayer], obs: Observation
) -> None:
    """A detector's layers: heat maps at ``world/camera/<name>`` (resized to the image, over
    the RGB), spheres at ``world/detector/<name>`` (cleared when empty)."""
    check_layers(layers)
    for layer in layers:
        if isinstance(layer, HeatmapLayer):
            values = resize_to(layer.values, obs.height, obs.width)
            rec.log(ent.child(ent.CAMERA, layer.name), arch.heatmap_image(values))
        elif len(layer.radii_m) == 0:
            rec.log(ent.child(ent.DETECTOR, layer.name), rr.Clear(recursive=False))
        else:
            path = ent.child(ent.DETECTOR, layer.name)
            scores = layer.scores
            props = [] if scores is None else [rr.AnyValues(score=np.asarray(scores, np.float64))]
            rec.log(path, arch.spheres(layer.centres_world, layer.radii_m, scores), *props)


def _strip_values(grasps: Grasps, order: np.ndarray, **extra: object) -> rr.AnyValues:
    """Per-strip properties (two strips per grasp): rank, score, width_m, and ``extra``."""
    return rr.AnyValues(
        rank=np.repeat(np.arange(len(order)), 2),
        score=np.repeat(grasps.score[order].astype(np.float64), 2),
        width_m=np.repeat(grasps.width_m[order].astype(np.float64), 2),
        **extra,
    )


def log_grasps(
    rec: rr.RecordingStream,
    grasps: Grasps,
    chosen_index: int | None,
    *,
    opening_m: float | None = None,
    top_k: int = 20,
    line_radius_m: float = 0.0015,
    static: bool = False,
) -> None:
    """The ``top_k`` best proposals coloured by score and the chosen grasp highlighted.

    Args:
        grasps: the policy's proposals (any N, 0 included), world frame.
        chosen_index: index into ``grasps`` of the executed grasp, or None (cleared).
        opening_m: draw every gripper at this opening instead of each grasp's own width_m.
        top_k: number of proposals drawn.
        line_radius_m: line radius of the proposals; the chosen grasp is twice as thick.
    """
    proposals = arch.proposal_strips(grasps, top_k, line_radius_m, opening_m)
    if proposals is None:
        rec.log(ent.GRASP_PROPOSALS, rr.Clear(recursive=False), static=static)
    else:
        order = np.argsort(-grasps.score, kind="stable")[: max(int(top_k), 0)]
        rec.log(ent.GRASP_PROPOSALS, proposals, _strip_values(grasps, order), static=static)
    if chosen_index is None:
        rec.log(ent.GRASP_CHOSEN, rr.Clear(recursive=False), static=static)
        return
    chosen = arch.chosen_strips(grasps, chosen_index, line_radius_m, opening_m)
    props = rr.AnyValues(
        index=int(chosen_index),
        score=float(grasps.score[chosen_index]),
        width_m=float(grasps.width_m[chosen_index]),
    )
    rec.log(ent.GRASP_CHOSEN, chosen, props, static=static)


def log_removed_grasps(
    rec: rr.RecordingStream,
    removed: Mapping[str, Grasps],
    *,
    top_k: int = REMOVED_TOP_K,
    line_radius_m: float = REMOVED_RADIUS_M,
) -> None:
    """The grasps each post-processing stage removed, one entity per stage.

    ``world/grasps/removed/<stage>``: the ``top_k`` best by score, drawn in the stage's
    :func:`stage_color`, with ``stage``, ``removed`` (how many it removed in all) and per
    strip ``rank``, ``score``, ``width_m``; cleared where the stage removed nothing.

    Args:
        removed: stage name -> the grasps it removed (world frame), as
            :attr:`hggd_sim.detectors.base.Detection.removed`.
    """
    for stage in sorted(removed):
        grasps = removed[stage]
        if not isinstance(grasps, Grasps):
            raise TypeError(f"removed grasps of stage {stage!r} are a {type(grasps).__name__}, not Grasps")
        path = ent.removed_grasps(stage)
        order = np.argsort(-grasps.score, kind="stable")[: max(int(top_k), 0)]
        if len(order) == 0:
            rec.log(path, rr.Clear(recursive=False))
            continue
        colors = np.tile(stage_color(stage), (len(order), 1))
        strips = arch.grasp_strips(grasps[order], colors, line_radius_m)
        rec.log(path, strips, _strip_values(grasps, order, stage=stage, removed=len(grasps)))
