"""Run an experiment: every (task, policy) cell into ``OUT/<task>-<policy>/``, optionally sharded
over worker processes or over a Ray cluster.

With ``workers == 1`` a cell is exactly ``hggd-sim run`` (:func:`hggd_sim.protocol.run.run`).
With ``workers > 1`` its unfinished episodes are spread over a ``ProcessPoolExecutor`` with the
"spawn" start method (the EGL renderer does not survive a fork). Each worker process builds
its own detector and object pool once, runs :func:`run_episode` for the episode indices it
is handed and returns that episode's attempt and episode records; the parent alone writes
them into the run store, an episode's attempt rows then its episode row, as each episode
finishes. An episode is finished only once its episode row is written, so a killed
experiment resumes (``resume=True``) without losing or duplicating a finished episode.
Rows are in completion order; their content does not depend on the number of workers,
except for a torch policy such as HGGD: each worker runs torch on its share of the cores
(:func:`worker_torch_threads`), and its results change with torch's thread count (recorded
in config.json's ``environment``).

With ``ray_address`` set, the same per-episode function (:func:`episode_rows`) runs in Ray
actors instead (:mod:`hggd_sim.study.ray_backend`, Ray an optional extra).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from hggd_sim.detectors.registry import PolicySpec, load_policy, make_detector
from hggd_sim.errors import HggdSimError
from hggd_sim.protocol.episode import EpisodeSetup, run_episode
from hggd_sim.protocol.metrics import Summary
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.protocol.run import RunRequest, run, run_config, torch_threads
from hggd_sim.protocol.store import RunStore, episode_seed, existing_run_error
from hggd_sim.scene.generate import ObjectPool
from hggd_sim.study.spec import ExperimentSpec
from hggd_sim.task import TaskSpec, load_task
from hggd_sim.workers import exit_with_parent


@dataclass(frozen=True)
class Cell:
    """One (task, policy) cell of an experiment, its run directory and its episode count."""

    task: TaskSpec
    policy: PolicySpec
    out: Path
    episodes: int = 30


@dataclass(frozen=True)
class CellResult:
    """A finished cell: where it ran and its summary."""

    cell: Cell
    summary: Summary


def experiment_cells(spec: ExperimentSpec, out: Path) -> list[Cell]:
    """The cells of ``spec`` in task-major order, tasks and policies loaded (and validated) now."""
    tasks = [load_task(t) for t in spec.tasks]
    if spec.objects:
        tasks = [t.with_objects(spec.objects) for t in tasks]
    policies = [load_policy(p) for p in spec.policies]
    cells = [
        Cell(t, p, Path(out) / f"{t.name}-{p.name}", spec.episodes_for(t_entry))
        for t_entry, t in zip(spec.tasks, tasks)
        for p_entry, p in zip(spec.policies, policies)
        if spec.runs(t_entry, p_entry)
    ]
    names = [c.out.name for c in cells]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise HggdSimError(f"experiment {spec.name!r}: two cells would share the run directory {clash[0]}")
    return cells


def run_experiment(
    spec: ExperimentSpec,
    out: Path,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
    ray_address: str | None = None,
) -> list[CellResult]:
    """Run (or resume) every cell of ``spec`` under ``out``; returns the cells' summaries.

    Args:
        workers: worker processes per cell (None: 1), or with ``ray_address`` Ray actors per
            cell (None: one per CPU of the cluster).
        ray_address: run the episodes on the Ray cluster at this address ("local" starts a
            local instance, see :func:`hggd_sim.study.ray_backend.ray_connection`);
            None uses the process pool.
    """
    if workers is not None and workers < 1:
        raise HggdSimError(f"workers must be at least 1, got {workers}")
    cells = experiment_cells(spec, out)
    if not resume:
        taken = [c for c in cells if (c.out / "config.json").exists()]
        if taken:
            local = None if (workers or 1) == 1 else worker_torch_threads(workers or 1)
            threads = 1 if ray_address is not None else local
            cell = taken[0]
            raise existing_run_error(cell.out, run_config(cell.task, cell.policy, spec.seed, threads))
    if ray_address is None:
        return [
            CellResult(cell, run_cell(cell, cell.episodes, spec.seed, workers or 1, True, progress))
            for cell in cells
        ]
    from hggd_sim.study.ray_backend import ray_connection, run_cell_ray

    with ray_connection(ray_address):
        return [
            CellResult(cell, run_cell_ray(cell, cell.episodes, spec.seed, workers, True, progress))
            for cell in cells
        ]


def run_cell(
    cell: Cell, episodes: int, seed: int, workers: int = 1, resume: bool = False, progress: bool = True
) -> Summary:
    """Run (or resume) one cell's ``episodes`` episodes from run seed ``seed``."""
    if workers == 1:
        return run(RunRequest(cell.task, cell.policy, episodes, seed, cell.out, resume=resume), progress)
    from tqdm import tqdm

    config = run_config(cell.task, cell.policy, seed, worker_threads=worker_torch_threads(workers))
    with RunStore.open(cell.out, config, resume=resume) as store:
        todo = store.remaining(episodes)
        if not todo:
            return store.write_summary()
        bar = tqdm(
            total=episodes,
            initial=episodes - len(todo),
            unit="episode",
            desc=f"{cell.task.name}/{cell.policy.name} x{workers}",
            disable=not progress,
        )
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=min(workers, len(todo)),
            mp_context=context,
            initializer=_init_worker,
            initargs=(cell.task, cell.policy, workers),
        ) as pool:
            pending: set[Future] = {pool.submit(_worker_episode, i, episode_seed(seed, i)) for i in todo}
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in sorted(done, key=lambda f: f.result()[1].episode):
                        append_episode_rows(store, *future.result())
                        bar.update(1)
            except BaseException:
                for future in pending:
                    future.cancel()
                raise
        bar.close()
        return store.write_summary()


def episode_setup(task: TaskSpec, policy: PolicySpec) -> EpisodeSetup:
    """What a worker builds once per cell: the detector and the object pool."""
    return EpisodeSetup(
        task, policy.name, make_detector(policy, task.gripper_model), ObjectPool.from_recipe(task.scene)
    )


def episode_rows(setup: EpisodeSetup, episode: int, seed: int) -> tuple[list[AttemptRecord], EpisodeRecord]:
    """Run one episode without recording; its attempt rows and its episode row."""
    attempts: list[AttemptRecord] = []
    record = run_episode(setup, episode, seed, attempts.append, None)
    return attempts, record


def append_episode_rows(store: RunStore, attempts: list[AttemptRecord], record: EpisodeRecord) -> None:
    """Write one finished episode: its attempt rows, then its episode row, then the summary."""
    for attempt in attempts:
        store.append_attempt(attempt)
    store.append_episode(record)
    store.write_summary()


#: The per-process episode setup of a worker, built once by :func:`_init_worker`.
_SETUP: EpisodeSetup | None = None


def worker_torch_threads(workers: int) -> int:
    """The torch threads of each of ``workers`` worker processes: the cores shared out (the
    policy's own ``threads``, where set, wins: :func:`~hggd_sim.protocol.run.torch_threads`)."""
    return max(1, (os.cpu_count() or 1) // workers)


def set_worker_torch_threads(policy: PolicySpec, share: int) -> None:
    """In a worker process given ``share`` cores, once its detector is built: torch's threads
    as ``run_config(..., worker_threads=share)`` records them (the policy's own ``threads``
    where set), so as not to oversubscribe the cores; nothing where torch is not loaded."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(torch_threads(policy, share) or share)


def _init_worker(task: TaskSpec, policy: PolicySpec, workers: int = 1) -> None:
    global _SETUP
    exit_with_parent()
    _SETUP = episode_setup(task, policy)
    set_worker_torch_threads(policy, worker_torch_threads(workers))


def _worker_episode(episode: int, seed: int) -> tuple[list[AttemptRecord], EpisodeRecord]:
    if _SETUP is None:
        raise HggdSimError("worker process used before its initializer ran")
    return episode_rows(_SETUP, episode, seed)
