"""Names of the scene's MuJoCo elements, defined once.

Object ``i`` (0-based, in the order of ``scene.json``) is a free body ``object_{i:02d}`` with
a free joint ``object_{i:02d}/free`` and one convex-hull geom per part,
``object_{i:02d}/hull_{k:02d}``. The table top is the geom ``table`` with its top face at
``TABLE_TOP_Z`` in the world frame; world z is up and the workspace is centred on the
world origin.
"""

from __future__ import annotations

TABLE_GEOM = "table"
TABLE_TOP_Z = 0.0
CAMERA = "observation"
PILE_BOX_PREFIX = "pile_box/"


def object_body(i: int) -> str:
    return f"object_{i:02d}"


def object_joint(i: int) -> str:
    return f"object_{i:02d}/free"


def object_geom(i: int, k: int) -> str:
    return f"object_{i:02d}/hull_{k:02d}"


def object_index(body_name: str) -> int | None:
    """The object index of a body name, or None if it is not an object body."""
    if body_name.startswith("object_") and body_name[7:9].isdigit() and len(body_name) == 9:
        return int(body_name[7:9])
    return None
