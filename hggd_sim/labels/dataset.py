"""The grasp dataset: seeded scenes, random views, per-view labels, resumable.

Layout of ``DIR`` (DESIGN.md, "Files on disk")::

    dataset.json                      the card: counts, objects, seeds, parameters, time
    scenes/<id>/scene.json            scene.to_json() + id, split, layout, scene_seed, labels
    scenes/<id>/view_XX/rgb.png       (H, W, 3) colour
    scenes/<id>/view_XX/depth.npy     (H, W) float32 metres, 0 invalid
    scenes/<id>/view_XX/camera.json   K, T_world_camera (OpenCV axes)
    scenes/<id>/view_XX/labels.npz    the view's labels (:mod:`hggd_sim.labels.view_labels`)
    scenes/<id>/done.json             written last, atomically: the scene is finished

Scene ``k`` (id ``f"{k:05d}"``) uses the ``pile`` task for even k and ``packed`` for odd
k, with the dataset's objects and seed ``SeedSequence([seed, k])``; its views come from
``SeedSequence([seed, k, 1])``. Splits: with ``split="train"`` every ``val_every``-th scene
(k % val_every == val_every - 1) is ``val``, the rest ``train``; ``split="val"`` uses only
``ycb-val`` objects (novel to training) and marks every scene ``val``; ``split="test"`` uses
only ``ycb-test`` objects and marks every scene ``test``. A train split refuses any object of
``ycb-val`` or ``ycb-test`` (also through ``ycb``, which holds them).

Each ``scene.json`` records the CoACD settings of its hulls (``decomposition``), and a
scene is rebuilt with them (:func:`recorded_decomposition`); a scene written before that
was recorded had the defaults of then, :data:`UNRECORDED_DECOMPOSITION`.

Resume: a scene with ``done.json`` is never redone; a scene folder without it is removed
and generated again. A scene whose seed gives no valid scene (every candidate rejected,
e.g. a pile of wide objects that spills out of the workspace) is not an error of the run:
its ``done.json`` records ``failed`` with the reason and no views, the card lists it under
``failed_scenes``, and the run goes on.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from hggd_sim.config import from_table
from hggd_sim.errors import ConfigError, SceneError
from hggd_sim.grasp.robotiq_2f85 import EARLIER_GEOMETRY
from hggd_sim.labels.scene_labels import SceneLabelConfig, scene_labels
from hggd_sim.labels.view_labels import ViewLabelConfig, view_labels, write_view_labels
from hggd_sim.labels.views import ViewSampler, set_camera_pose
from hggd_sim.objects.decompose import EARLIER_DEFAULTS, DecompositionParams
from hggd_sim.workers import exit_with_parent

#: The only object set of each split that is not ``train``.
SPLIT_OBJECTS = {"val": "ycb-val", "test": "ycb-test"}
SPLITS = ("train", *SPLIT_OBJECTS)
LAYOUTS = ("pile", "packed")
DONE = "done.json"
#: The hulls of scenes whose ``scene.json`` does not record them: the earlier defaults,
#: which stand up to 10 mm beyond the meshes (see DecompositionParams).
UNRECORDED_DECOMPOSITION = EARLIER_DEFAULTS


@dataclass(frozen=True)
class DatasetSpec:
    """What to generate.

    Attributes:
        objects: object-set spec (``ycb-train,procedural``; only ``ycb-val`` for val,
            only ``ycb-test`` for test).
        scenes: number of scenes.
        views: camera views per scene.
        seed: the dataset seed.
        split: ``train`` (train + val scenes), ``val`` (ycb-val objects only) or ``test``
            (ycb-test objects only).
        val_every: every n-th scene of a train split is a val scene.
        views_sampler: the random viewpoint ranges.
        labels: scene-label settings; view: per-view visibility settings.
    """

    objects: str = "ycb-train,procedural"
    scenes: int = 10
    views: int = 4
    seed: int = 0
    split: Literal["train", "val", "test"] = "train"
    val_every: int = 10
    views_sampler: ViewSampler = field(default_factory=ViewSampler)
    labels: SceneLabelConfig = field(default_factory=SceneLabelConfig)
    view: ViewLabelConfig = field(default_factory=ViewLabelConfig)

    def validate(self) -> None:
        """Raise ConfigError naming the bad field (also the separation of the splits' objects)."""
        from hggd_sim.objects.sets import resolve_objects

        if self.scenes < 1 or self.views < 1:
            raise ConfigError("", "scenes" if self.scenes < 1 else "views", "must be at least 1")
        for name in ("n_surface_points", "n_approach"):
            value = getattr(self.labels.sampling, name)
            if value < 1:
                raise ConfigError("", f"labels.sampling.{name}", f"must be at least 1, got {value}")
        if self.val_every < 2:
            raise ConfigError("", "val_every", f"must be at least 2, got {self.val_every}")
        if self.split not in SPLITS:
            raise ConfigError("", "split", f"must be one of {', '.join(SPLITS)}, got '{self.split}'")
        if self.split in SPLIT_OBJECTS:
            only = SPLIT_OBJECTS[self.split]
            if self.objects != only:
                raise ConfigError(
                    "", "objects", f"a {self.split} split uses only '{only}', got '{self.objects}'"
                )
            return
        names = {s.name for s in resolve_objects(self.objects)}
        leaks = {held: names & {s.name for s in resolve_objects(held)} for held in SPLIT_OBJECTS.values()}
        held = " and ".join(
            f"{len(v)} {k} objects ({', '.join(sorted(v)[:3])}, ...)" for k, v in leaks.items() if v
        )
        if held:
            raise ConfigError(
                "",
                "objects",
                f"'{self.objects}' holds {held}; a train split must not: use ycb-train (and e.g. procedural)",
            )

    def to_json(self) -> dict:
        return asdict(self)


def scene_id(k: int) -> str:
    return f"{k:05d}"


def scene_split(spec: DatasetSpec, k: int) -> str:
    if spec.split in SPLIT_OBJECTS:
        return spec.split
    return "val" if k % spec.val_every == spec.val_every - 1 else "train"


def scene_seed(seed: int, k: int) -> int:
    """The build_scene seed of scene k."""
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def scene_task(spec_objects: str, k: int, decomposition: DecompositionParams | None = None):
    """The task (pile for even k, packed for odd k) with the dataset's objects, and with
    ``decomposition`` if given (else the task's)."""
    from hggd_sim.task import load_task

    task = load_task(LAYOUTS[k % 2]).with_objects(spec_objects)
    if decomposition is None:
        return task
    return replace(task, scene=replace(task.scene, decomposition=decomposition))


def recorded_decomposition(meta: dict, source: str) -> DecompositionParams:
    """The CoACD settings a ``scene.json`` (``meta``, read from ``source``) records, or
    :data:`UNRECORDED_DECOMPOSITION` for a scene written before they were recorded."""
    if "decomposition" not in meta:
        return UNRECORDED_DECOMPOSITION
    return from_table(DecompositionParams, meta["decomposition"], source, "decomposition.")


def is_done(scene_dir: Path) -> bool:
    return (scene_dir / DONE).is_file()


def generate_scene(spec: DatasetSpec, k: int, out: Path) -> dict:
    """Build scene k, label it, render and label its views; returns its summary row."""
    from hggd_sim.render.observer import Observer
    from hggd_sim.scene.generate import build_scene
    from hggd_sim.scene.io import write_json, write_observation

    t0 = time.perf_counter()
    scene_dir = Path(out) / "scenes" / scene_id(k)
    if scene_dir.exists():
        shutil.rmtree(scene_dir)  # unfinished: start it over
    task = scene_task(spec.objects, k)
    seed = scene_seed(spec.seed, k)
    try:
        scene = build_scene(task.scene, seed, gripper=task.gripper_model)
    except SceneError as exc:
        row = {"id": scene_id(k), "split": scene_split(spec, k), "labels": 0, "views": []}
        row.update(failed=str(exc), seconds=time.perf_counter() - t0)
        write_json(scene_dir / DONE, row)
        return row
    labels = scene_labels(scene, spec.labels, gripper=task.gripper_model)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, k, 1]))
    view_counts = []
    with Observer(scene) as observer:
        for j in range(spec.views):
            set_camera_pose(scene.model, scene.data, spec.views_sampler.sample(rng))
            obs = observer.observe(rng)
            view_dir = scene_dir / f"view_{j:02d}"
            write_observation(view_dir, obs)
            found = view_labels(labels, obs.K, obs.T_world_camera, obs.depth_m, spec.view)
            write_view_labels(view_dir / "labels.npz", found)
            view_counts.append(len(found))
    meta = scene.to_json()
    meta.update(
        id=scene_id(k),
        index=k,
        split=scene_split(spec, k),
        task=task.name,
        scene_seed=seed,
        dataset_seed=spec.seed,
        objects_spec=spec.objects,
        decomposition=asdict(task.scene.decomposition),
        gripper=task.gripper_model.digest,
        n_scene_labels=len(labels),
        view_labels=view_counts,
    )
    write_json(scene_dir / "scene.json", meta)
    row = {"id": scene_id(k), "split": meta["split"], "labels": len(labels), "views": view_counts}
    row["seconds"] = time.perf_counter() - t0
    write_json(scene_dir / DONE, row)
    return row


def _generate_in_worker(spec: DatasetSpec, k: int, out: str) -> dict:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return generate_scene(spec, k, Path(out))


@dataclass(frozen=True)
class DatasetReport:
    """Attributes: generated (this run), skipped (already done), total_s (this run),
    failed (scenes of the whole dataset that could not be built)."""

    generated: int
    skipped: int
    total_s: float
    failed: int = 0


def generate_dataset(spec: DatasetSpec, out: Path, workers: int = 1, progress: bool = True) -> DatasetReport:
    """Generate (or resume) a dataset in ``out`` and write its card ``dataset.json``."""
    from tqdm import tqdm

    from hggd_sim.scene.io import write_json

    spec.validate()
    out = Path(out)
    _check_same_spec(out / "dataset.json", spec)
    _check_same_gripper(out, spec)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    todo = [k for k in range(spec.scenes) if not is_done(out / "scenes" / scene_id(k))]
    bar = tqdm(
        total=spec.scenes, initial=spec.scenes - len(todo), desc="scenes", unit="scene", disable=not progress
    )
    if workers <= 1:
        for k in todo:
            generate_scene(spec, k, out)
            bar.update(1)
    else:  # EGL contexts do not survive a fork: start workers fresh
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=exit_with_parent) as pool:
            futures = [pool.submit(_generate_in_worker, spec, k, str(out)) for k in todo]
            for future in as_completed(futures):
                future.result()
                bar.update(1)
    bar.close()
    elapsed = time.perf_counter() - t0
    card = dataset_card(spec, out, elapsed)
    write_json(out / "dataset.json", card)
    return DatasetReport(len(todo), spec.scenes - len(todo), elapsed, len(card["failed_scenes"]))


def _check_same_spec(card_path: Path, spec: DatasetSpec) -> None:
    """Refuse to resume a dataset whose card holds another spec (more scenes is fine:
    scene k's seed depends only on the dataset seed and k), or whose object set now holds
    other objects than the card lists."""
    from hggd_sim.config import differing_fields, lookup_dotted
    from hggd_sim.objects.sets import resolve_objects

    if not card_path.exists():
        return
    try:
        card = json.loads(card_path.read_text())
        stored = card["spec"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(str(card_path), "spec", f"cannot read the stored spec: {e}") from None
    wanted = json.loads(json.dumps(spec.to_json()))
    diffs = [name for name in differing_fields(stored, wanted) if name != "scenes"]
    if diffs:
        raise ConfigError(
            str(card_path),
            diffs[0],
            f"stored {lookup_dotted(stored, diffs[0])!r}, requested {lookup_dotted(wanted, diffs[0])!r}; "
            "a dataset resumes only with the same spec (except --scenes): use another --out folder",
        )
    now = sorted(s.name for s in resolve_objects(spec.objects))
    if "objects" in card and card["objects"] != now:
        raise ConfigError(
            str(card_path),
            "objects",
            f"'{spec.objects}' held {len(card['objects'])} objects when this dataset was made and "
            f"holds {len(now)} now; a dataset resumes only with the same objects: use another --out folder",
        )


#: The ``gripper`` of a scene labelled before scene.json recorded it (one box per follower).
UNRECORDED_GRIPPER = EARLIER_GEOMETRY


def _check_same_gripper(out: Path, spec: DatasetSpec) -> None:
    """Refuse to resume a dataset whose finished scenes were labelled against another gripper
    model than its layouts' tasks name now (their collision-free labels would not be those of
    the scenes still to make)."""
    expected = {k: scene_task(spec.objects, k).gripper_model.digest for k in range(min(2, spec.scenes))}
    for k in range(spec.scenes):
        path = out / "scenes" / scene_id(k) / "scene.json"
        if not (is_done(path.parent) and path.is_file()):
            continue
        stored = json.loads(path.read_text()).get("gripper", UNRECORDED_GRIPPER)
        if stored != expected[k % 2]:
            raise ConfigError(
                str(path),
                "gripper",
                f"labelled with gripper model {stored!r}, this version has {expected[k % 2]!r}; "
                "a dataset resumes only with the same gripper boxes: use another --out folder",
            )


def dataset_card(spec: DatasetSpec, out: Path, elapsed_s: float) -> dict:
    """The card: counts per split, objects used, seeds, parameters, generation time."""
    from hggd_sim.objects.sets import resolve_objects

    rows = [json.loads((out / "scenes" / scene_id(k) / DONE).read_text()) for k in range(spec.scenes)]
    failed = {r["id"]: r["failed"] for r in rows if "failed" in r}
    rows = [r for r in rows if "failed" not in r]
    splits: dict[str, dict[str, int]] = {}
    for row in rows:
        s = splits.setdefault(row["split"], {"scenes": 0, "views": 0, "view_labels": 0})
        s["scenes"] += 1
        s["views"] += len(row["views"])
        s["view_labels"] += int(sum(row["views"]))
    return {
        "format": "hggd-sim dataset v1",
        "spec": spec.to_json(),
        "objects": sorted(s.name for s in resolve_objects(spec.objects)),
        "scene_seeds": {scene_id(k): scene_seed(spec.seed, k) for k in range(spec.scenes)},
        "splits": dict(sorted(splits.items())),
        "scenes": len(rows),
        "views": len(rows) * spec.views,
        "failed_scenes": failed,
        "scene_labels_mean": float(np.mean([r["labels"] for r in rows])),
        "generation_s_last_run": elapsed_s,
        "generation_s_sum_of_scenes": float(sum(r["seconds"] for r in rows)),
    }


def scene_dirs(out: Path, split: str | None = None) -> list[Path]:
    """Finished scene folders of a dataset (sorted), optionally of one split; scenes that
    could not be built are left out."""
    found = []
    for d in sorted((Path(out) / "scenes").iterdir()):
        if not is_done(d):
            continue
        row = json.loads((d / DONE).read_text())
        if "failed" not in row and (split is None or row["split"] == split):
            found.append(d)
    return found
