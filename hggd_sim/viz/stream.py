"""Opening a headless, strict rerun recording that streams to an ``.rrd`` file.

Strict mode makes a bad log call (a wrong shape, a wrong type) raise instead of being stored
as a warning entity. Rerun's strict mode is process-wide: opening a recording turns it on,
as ``rr.init(..., strict=True)`` does. No viewer is spawned.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from hggd_sim.errors import HggdSimError
from hggd_sim.viz import entities as ent


class RecordingError(HggdSimError):
    """A recording could not be written or compacted."""


def default_blueprint(timeline: str = ent.ATTEMPT, play_state: str | None = None) -> rrb.Blueprint:
    """The viewer layout, opened on ``timeline`` (``attempt``, or ``sim_time``); ``play_state``
    ("paused", "playing", "following") as rerun's time panel takes it, its default if None.

    Top: the 3-D world (scene, cloud, grasps, detector layers, pad contacts; the depth image
    and heat map are left out, so the depth is not back-projected a second time) beside the
    RGB with the detector's heat map over it and the depth. Bottom, full width: the outcome
    log beside the success rate, the object's rise and the pad force. The grasps the
    post-processing stages removed start hidden (the eye beside each
    ``world/grasps/removed/<stage>`` in the blueprint panel shows it).
    """
    # The most specific rule wins: of the camera's children only the RGB is in the 3-D view.
    world = rrb.Spatial3DView(
        name="world",
        origin=ent.WORLD,
        contents=[f"+ {ent.WORLD}/**", f"- {ent.CAMERA}/**", f"+ {ent.CAMERA}", f"+ {ent.CAMERA_RGB}"],
        overrides={ent.GRASPS_REMOVED: rrb.EntityBehavior(visible=False)},
    )
    rgb = rrb.Spatial2DView(
        name="rgb + heat map",
        origin=ent.CAMERA,
        contents=[f"+ {ent.CAMERA}/**", f"- {ent.CAMERA_DEPTH}"],  # the RGB and the heat maps
    )
    depth = rrb.Spatial2DView(name="depth", origin=ent.CAMERA, contents=f"+ {ent.CAMERA_DEPTH}")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world, rrb.Vertical(rgb, depth), column_shares=[3, 2]),
            rrb.Horizontal(
                rrb.TextLogView(name="outcomes", origin=ent.OUTCOME_LOG),
                rrb.Vertical(
                    rrb.TimeSeriesView(name="success rate", origin=ent.SUCCESS_RATE),
                    rrb.TimeSeriesView(
                        name="rise (m), pad force (N)",
                        contents=[f"+ {ent.RISE}", f"+ {ent.PAD_FORCE}"],
                    ),
                ),
                column_shares=[3, 2],
            ),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(timeline=timeline, play_state=play_state),
        collapse_panels=False,
    )


#: Rows per chunk: the recorder's log calls are merged into chunks of this many rows or
#: ``BATCH_BYTES``, whichever comes first, instead of about one chunk per call.
BATCH_ROWS = 4096
BATCH_BYTES = 8 * 1024 * 1024
BATCH_TICK_S = 30.0


def open_recording(
    path: str | os.PathLike[str], app_id: str, recording_id: str | None = None
) -> rr.RecordingStream:
    """A strict recording stream saving to ``path`` (parent folders are created).

    Args:
        path: the ``.rrd`` file, overwritten if it exists.
        app_id: the rerun application id (groups recordings in the viewer).
        recording_id: a stable id, e.g. the run and episode; random when None.
    """
    rr.set_strict_mode(True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    batching = rr.ChunkBatcherConfig(
        flush_tick=BATCH_TICK_S, flush_num_bytes=BATCH_BYTES, flush_num_rows=BATCH_ROWS
    )
    rec = rr.RecordingStream(app_id, recording_id=recording_id, batcher_config=batching)
    rec.save(path, default_blueprint=default_blueprint())
    rec.log(ent.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def close_recording(rec: rr.RecordingStream, optimize_path: str | os.PathLike[str] | None = None) -> None:
    """Flush every pending row to the file and close it (the file then has its footer).

    ``optimize_path``: the file ``rec`` saved to, compacted afterwards (:func:`optimize_rrd`).
    """
    rec.flush()
    rec.disconnect()
    if optimize_path is not None:
        optimize_rrd(optimize_path)


def optimize_rrd(path: str | os.PathLike[str]) -> None:
    """Compact an ``.rrd`` in place with ``rerun rrd optimize`` (chunks merged per entity;
    the blueprint is kept), through a temporary file renamed over the original."""
    path = Path(path)
    tmp = path.with_name(path.name + ".optimizing")
    result = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "optimize", str(path), "-o", str(tmp)],
        capture_output=True,
        text=True,
    )
    if result.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"{path}: rerun rrd optimize failed: {result.stderr.strip()[-500:]}")
    tmp.replace(path)
