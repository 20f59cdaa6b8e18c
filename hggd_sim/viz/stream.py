"""Opening a headless, strict rerun recording that streams to an ``.rrd`` file.

Strict mode makes a bad log call (a wrong shape, a wrong type) raise instead of being stored
as a warning entity. Rerun's strict mode is process-wide: opening a recording turns it on,
as ``rr.init(..., strict=True)`` does. No viewer is spawned.
"""

from __future__ import annotations

import os
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from hggd_sim.viz import entities as ent


def default_blueprint() -> rrb.Blueprint:
    """The viewer layout: the 3-D world beside the camera images, success rate and outcomes."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="world", origin=ent.WORLD),
            rrb.Vertical(
                rrb.Spatial2DView(name="rgb", origin=ent.CAMERA, contents=f"+ {ent.CAMERA_RGB}"),
                rrb.Spatial2DView(name="depth", origin=ent.CAMERA, contents=f"+ {ent.CAMERA_DEPTH}"),
                rrb.TimeSeriesView(name="success rate", origin=ent.SUCCESS_RATE),
                rrb.TextLogView(name="outcomes", origin=ent.OUTCOME_LOG),
            ),
            column_shares=[2, 1],
        ),
        collapse_panels=False,
    )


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
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.save(path, default_blueprint=default_blueprint())
    rec.log(ent.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def close_recording(rec: rr.RecordingStream) -> None:
    """Flush every pending row to the file and close it (the file then has its footer)."""
    rec.flush()
    rec.disconnect()
