"""Object-set specs: a string names one or more sets, which resolve to a sorted list of sources.

Grammar (comma-separated, concatenated in the order given)::

    ycb | ycb-train | ycb-val | ycb-test
    procedural | procedural:N | procedural:N?seed=S
    procedural-wide | procedural-wide:N | procedural-wide:N?seed=S
    mesh-dir:PATH | mesh-dir:PATH?scale=X
    shapenet:PATH | shapenet:PATH?seed=S
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs

from hggd_sim.errors import ConfigError
from hggd_sim.objects.mesh_dir import mesh_dir_sources
from hggd_sim.objects.procedural import procedural_sources
from hggd_sim.objects.shapenet import shapenet_sources
from hggd_sim.objects.source import ObjectSource
from hggd_sim.objects.ycb import ycb_sources

#: The sets shipped with the project, whose decompositions are committed under assets/.
DEFAULT_SETS = ("ycb", "procedural", "procedural-wide")
NAMED = (
    "ycb",
    "ycb-train",
    "ycb-val",
    "ycb-test",
    "procedural",
    "procedural-wide",
    "mesh-dir:PATH",
    "shapenet:PATH",
)
PROCEDURAL = {"procedural": "graspable", "procedural-wide": "wide"}
#: The YCB set names and the split of the graspable subset each gives.
YCB_SPLITS = {"ycb": "all", "ycb-train": "train", "ycb-val": "val", "ycb-test": "test"}
#: The words that start a set spec (a comma-separated part that starts otherwise is a path's).
_SET_WORDS = frozenset(name.partition(":")[0] for name in NAMED)


def _split_query(text: str) -> tuple[str, dict[str, str]]:
    base, _, query = text.partition("?")
    params = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    return base, params


def _number(spec: str, params: dict[str, str], key: str, kind: type, default):
    if key not in params:
        return default
    try:
        return kind(params[key])
    except ValueError as exc:
        raise ConfigError("objects", key, f"'{params[key]}' in '{spec}' is not a {kind.__name__}") from exc


def resolve_one(spec: str) -> list[ObjectSource]:
    spec = spec.strip()
    base, params = _split_query(spec)
    if base in YCB_SPLITS:
        return ycb_sources(YCB_SPLITS[base])
    family_name, _, count_text = base.partition(":")
    if family_name in PROCEDURAL:
        if count_text and (not count_text.isdigit() or int(count_text) < 1):
            raise ConfigError(
                "objects",
                f"{family_name} count",
                f"'{count_text}' in '{spec}' is not a positive integer",
            )
        seed = _number(spec, params, "seed", int, 0)
        count = int(count_text) if count_text else None
        return procedural_sources(count, seed, PROCEDURAL[family_name])
    if base.startswith("mesh-dir:"):
        scale = _number(spec, params, "scale", float, 1.0)
        return mesh_dir_sources(Path(base.removeprefix("mesh-dir:")), scale, set_name=spec)
    if base.startswith("shapenet:"):
        seed = _number(spec, params, "seed", int, 0)
        return shapenet_sources(Path(base.removeprefix("shapenet:")), seed, set_name=spec)
    raise ConfigError("objects", "set", f"unknown object set '{spec}'; valid sets: {', '.join(NAMED)}")


def resolve_objects(spec: str) -> list[ObjectSource]:
    """All sources of a comma-separated set spec. Duplicate (set, name) pairs are an error."""
    if not spec or not spec.strip():
        raise ConfigError("objects", "set", "empty object set spec")
    sources: list[ObjectSource] = []
    for part in _split_specs(spec):
        sources.extend(resolve_one(part))
    seen = set()
    for s in sources:
        if (s.set_name, s.name) in seen:
            raise ConfigError("objects", "set", f"'{s.set_name}/{s.name}' is listed twice in '{spec}'")
        seen.add((s.set_name, s.name))
    return sources


def _split_specs(spec: str) -> list[str]:
    """Split on commas, except inside a path (a part that does not start a known set)."""
    parts: list[str] = []
    for piece in spec.split(","):
        starts = piece.strip().split(":")[0].split("?")[0]
        if parts and starts not in _SET_WORDS:
            parts[-1] += "," + piece
        else:
            parts.append(piece)
    return [p.strip() for p in parts if p.strip()]
