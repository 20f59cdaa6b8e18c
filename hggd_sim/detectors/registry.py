"""Policies: a detector plus its settings, as TOML files in ``policies/``.

A policy file::

    name = "antipodal"                 # optional, defaults to the file stem
    description = "one line for reports"
    detector = "antipodal"             # a registered name, or "my_pkg.my_module:MyDetector"

    [settings]                         # fields of the detector's Settings dataclass
    max_grasps = 50
    [settings.limits]                  # nested dataclasses are nested tables
    max_approach_deg = 60.0

    [[pipeline]]                       # optional: the post-processing stages, in order
    stage = "execution_region"         # (hggd_sim.postprocess; default DEFAULT_STAGES)

The detector class is imported when the policy is loaded (so its settings are validated
then, and a wrong field is a :class:`ConfigError` naming the file and ``settings.<field>``),
never when this module is: registered classes are ``"module:Class"`` strings, so a
torch-based detector costs nothing until a policy names it. A user's own class needs no
change to the library: name it as ``"module:Class"`` (importable from ``sys.path``); it
must satisfy :class:`hggd_sim.detectors.base.Detector` and, to take settings, declare
them as a frozen dataclass in a ``Settings`` class attribute (see that module).

A detector returns its raw grasps; :func:`make_detector` wraps it with its policy's
post-processing pipeline (:mod:`hggd_sim.postprocess`), the same default one for every
detector whose policy lists no ``[[pipeline]]``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hggd_sim.config import from_table, read_toml, spec_path, to_table
from hggd_sim.detectors.base import bind_gripper_if_used
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import DEFAULT_GRIPPER, gripper_by_name
from hggd_sim.paths import POLICIES_DIR
from hggd_sim.postprocess.pipeline import Pipeline, default_pipeline, pipeline_from_table
from hggd_sim.postprocess.wrapped_detector import PostProcessedDetector

#: Registered detectors: name -> "module:Class", imported only when used.
DETECTORS: dict[str, str] = {
    "antipodal": "hggd_sim.detectors.antipodal:AntipodalDetector",
    "heatmap-4dof": "hggd_sim.detectors.hggd.detector:Heatmap4DofDetector",
    "hggd": "hggd_sim.detectors.hggd.detector:HggdDetector",
    "oracle": "hggd_sim.detectors.oracle:OracleDetector",
    "random": "hggd_sim.detectors.random:RandomDetector",
}


@dataclass(frozen=True)
class PolicySpec:
    """A loaded policy.

    Attributes:
        name: the policy name (written into results).
        detector: the detector reference, a registered name or ``"module:Class"``.
        settings: an instance of the detector's ``Settings`` dataclass (None if it has none).
        description: one line for reports.
        source: the file it was loaded from ("" when built in code).
        pipeline: the post-processing stages its detector's raw grasps go through.
    """

    name: str
    detector: str
    settings: Any = None
    description: str = ""
    source: str = ""
    pipeline: Pipeline = field(default_factory=default_pipeline)


@dataclass(frozen=True)
class _PolicyFile:
    name: str = ""
    description: str = ""
    detector: str = ""
    settings: dict = field(default_factory=dict)


def available_detectors() -> list[str]:
    return sorted(DETECTORS)


def available_policies() -> list[str]:
    return sorted(p.stem for p in POLICIES_DIR.glob("*.toml"))


def detector_class(ref: str, source: str = "<policy>") -> type:
    """The class a detector reference names (imported now); ConfigError if it cannot be used."""
    target = DETECTORS.get(ref, ref)
    if ":" not in target:
        raise ConfigError(
            source,
            "detector",
            f"unknown detector '{ref}'; registered: {', '.join(available_detectors())}, "
            "or give a class as 'module:Class'",
        )
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(source, "detector", f"cannot import '{module_name}' ({exc})") from exc
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise ConfigError(source, "detector", f"module '{module_name}' has no class '{class_name}'")
    problems = []
    if not isinstance(getattr(cls, "name", None), str):
        problems.append("a class attribute 'name: str'")
    if not isinstance(getattr(cls, "privileged", None), bool):
        problems.append("a class attribute 'privileged: bool'")
    if not callable(getattr(cls, "detect", None)):
        problems.append("a method detect(obs, rng)")
    if getattr(cls, "privileged", False) is True and not callable(getattr(cls, "bind_scene", None)):
        problems.append("a method bind_scene(scene), as it is privileged")
    settings_cls = getattr(cls, "Settings", None)
    if settings_cls is not None and not dataclasses.is_dataclass(settings_cls):
        problems.append("'Settings' to be a dataclass")
    if problems:
        raise ConfigError(source, "detector", f"'{target}' is not a detector: it needs {'; '.join(problems)}")
    return cls


def policy_from_table(table: dict[str, Any], source: str, default_name: str = "") -> PolicySpec:
    """A policy from a parsed TOML table; the detector is imported, its settings and pipeline
    validated."""
    pipeline = pipeline_from_table(table, source)
    table = {k: v for k, v in table.items() if k not in ("pipeline", "pipeline_cloud")}
    spec = from_table(_PolicyFile, table, source)
    if not spec.detector:
        raise ConfigError(source, "detector", f"missing; registered: {', '.join(available_detectors())}")
    cls = detector_class(spec.detector, source)
    settings_cls = getattr(cls, "Settings", None)
    if settings_cls is None:
        if spec.settings:
            raise ConfigError(
                source, f"settings.{sorted(spec.settings)[0]}", f"'{spec.detector}' takes no settings"
            )
        settings = None
    else:
        settings = from_table(settings_cls, spec.settings, source, prefix="settings.")
    name = spec.name or default_name or cls.name
    return PolicySpec(name, spec.detector, settings, spec.description, source, pipeline)


def load_policy(name_or_path: str | Path) -> PolicySpec:
    """Load ``policies/<name>.toml`` or a TOML file path."""
    path = spec_path(name_or_path, POLICIES_DIR, "policy")
    return policy_from_table(read_toml(path), str(path), default_name=path.stem)


def make_detector(policy: PolicySpec, gripper: GripperModel | None = None) -> PostProcessedDetector:
    """A new detector instance for ``policy``, followed by the policy's pipeline checking the
    grasps for ``gripper`` (the task's, :attr:`hggd_sim.task.TaskSpec.gripper_model`; None:
    the default task gripper, :data:`~hggd_sim.grasp.grippers.DEFAULT_GRIPPER`)."""
    cls = detector_class(policy.detector, policy.source or policy.name)
    if getattr(cls, "Settings", None) is None:
        detector = cls()
    else:
        detector = cls(policy.settings if policy.settings is not None else cls.Settings())
    return with_pipeline(policy, detector, gripper)


def with_pipeline(
    policy: PolicySpec, detector: Any, gripper: GripperModel | None = None
) -> PostProcessedDetector:
    """``detector``, an instance of ``policy``'s detector built by the caller (e.g. HGGD on
    weights in memory, :meth:`~hggd_sim.detectors.hggd.detector.HggdDetector.from_model`),
    followed by the policy's pipeline for ``gripper`` as :func:`make_detector` does."""
    gripper = gripper if gripper is not None else gripper_by_name(DEFAULT_GRIPPER)
    bind_gripper_if_used(detector, gripper)
    return PostProcessedDetector(detector, policy.pipeline, gripper)


def with_settings(policy: PolicySpec, **changes: Any) -> PolicySpec:
    """The same policy with some top-level settings fields replaced (e.g. in tests and sweeps)."""
    return replace(policy, settings=replace(policy.settings, **changes))


#: Fields :func:`policy_settings_dict` added after runs had been made without them; such a run
#: resumes compared without them (:func:`hggd_sim.protocol.run.run_config`).
LATER_POLICY_FIELDS = ("checkpoint_sha256",)


def policy_settings_dict(policy: PolicySpec) -> dict[str, Any]:
    """The resolved policy as JSON-able values, for a run's ``config.json``.

    A detector that loads weights (its settings have a ``checkpoint_path()`` method, as
    :class:`~hggd_sim.detectors.hggd.detector.HggdSettings`) also gets
    ``checkpoint_sha256``, the hash of the file's bytes: its settings name the checkpoint
    only by path ("" = the shipped one), so without it a run would resume with other weights
    after the file changed.
    """
    settings = {} if policy.settings is None else to_table(policy.settings)
    out = {
        "name": policy.name,
        "detector": policy.detector,
        "detector_class": DETECTORS.get(policy.detector, policy.detector),
        "description": policy.description,
        "settings": settings,
        **policy.pipeline.to_table(),
    }
    checkpoint_path = getattr(policy.settings, "checkpoint_path", None)
    if callable(checkpoint_path):
        out["checkpoint_sha256"] = _checkpoint_sha256(Path(checkpoint_path()), policy.source or policy.name)
    return out


def _checkpoint_sha256(path: Path, source: str = "<policy>") -> str:
    """The hex sha256 of a checkpoint's bytes; an unreadable file is a :class:`ConfigError` of
    ``source`` on ``settings.checkpoint``."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    except OSError as e:
        raise ConfigError(source, "settings.checkpoint", f"cannot read {path}: {e.strerror or e}") from None
    return digest.hexdigest()
