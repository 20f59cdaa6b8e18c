"""Frozen dataclasses from TOML, validated on load with errors that name the file and field.

Each config class declares its fields once, with defaults; :func:`from_table` fills a class
from a TOML table, recursing into nested dataclasses, and rejects unknown keys and values
of the wrong type.
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from hggd_sim.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")


def read_toml(path: Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "", "does not exist")
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "", f"is not valid TOML ({exc})") from exc


def spec_path(name_or_path: str | Path, folder: Path, kind: str) -> Path:
    """A ``.toml`` path as given, or ``folder/<name>.toml`` for a bare name (which must exist)."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    if not folder.is_dir():
        problem = f"does not exist (this install of hggd_sim lacks its {kind} files)"
        raise ConfigError(str(folder), "", problem)
    path = folder / f"{name_or_path}.toml"
    if not path.is_file():
        available = ", ".join(sorted(p.stem for p in folder.glob("*.toml")))
        raise ConfigError(str(path), "", f"no {kind} '{name_or_path}'; available: {available}")
    return path


def _coerce(value: Any, hint: Any, source: str, field: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"must be a table, got {type(value).__name__}")
        return from_table(hint, value, source, prefix=field + ".")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, source, field)
            except ConfigError as exc:
                errors.append(exc.problem)
        raise ConfigError(source, field, "; ".join(errors))
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, field, f"must be an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, field, f"must have {len(args)} entries, got {len(value)}")
        return tuple(_coerce(v, a, source, f"{field}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is typing.Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise ConfigError(source, field, f"'{value}' is not one of {', '.join(map(str, allowed))}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, field, f"must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, field, f"must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, field, f"must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(source, field, f"must be a string, got {value!r}")
        return value
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"must be a table, got {type(value).__name__}")
        return dict(value)
    return value


def from_table(cls: type[T], table: dict[str, Any], source: str, prefix: str = "") -> T:
    """Build ``cls`` from a TOML table; unknown keys and bad values raise ConfigError."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(
            source, prefix + unknown[0], f"unknown field; valid fields: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in table.items():
        kwargs[name] = _coerce(value, hints[name], source, prefix + name)
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(source, prefix.rstrip("."), str(exc)) from exc
    validate = getattr(obj, "validate", None)
    if callable(validate):  # not a field named ``validate``
        try:
            validate()
        except ConfigError as exc:
            field = prefix + exc.field if exc.field else prefix.rstrip(".")
            raise ConfigError(source, field, exc.problem) from exc
    return obj


def to_table(obj: Any) -> Any:
    """A dataclass as plain JSON/TOML-compatible values."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_table(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_table(v) for v in obj]
    return obj


def differing_fields(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Sorted dotted names where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in a or key not in b:
                out.append(name)
            else:
                out.extend(differing_fields(a[key], b[key], name))
        return out
    same = a == b and type(a) is type(b)
    return [] if same else [prefix or "<root>"]


def lookup_dotted(data: Any, dotted: str) -> Any:
    """The value at a dotted name of nested dicts, or ``"<absent>"``."""
    for key in dotted.split("."):
        if not isinstance(data, dict) or key not in data:
            return "<absent>"
        data = data[key]
    return data
