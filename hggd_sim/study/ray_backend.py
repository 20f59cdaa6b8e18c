"""Run an experiment cell's episodes on a Ray cluster (``hggd-sim experiment --ray ADDRESS``).

Ray is an optional extra (``pip install -e ".[ray]"``), imported only here and only when a
Ray run is asked for. Scheduling is Ray's: this module only hands it episodes.

Each cell gets ``workers`` actors (by default one per CPU of the cluster), each holding one
CPU. An actor builds its cell's detector and object pool once, exactly as a process-pool
worker does (:func:`hggd_sim.study.cells.episode_setup`), and runs the same
per-episode function (:func:`hggd_sim.study.cells.episode_rows`) for each episode
index it is handed. The driver alone writes the returned rows into the cell's
:class:`~hggd_sim.protocol.store.RunStore`, in episode order: an episode that finishes
early waits in memory until every episode before it is written. The files therefore hold
the rows of a 1-worker run, in the same order; only the timing fields differ. For a torch
policy such as HGGD that holds only where the 1-worker run used one torch thread too, as an
actor does on its one CPU (config.json's ``environment`` records it). Resume is the store's:
finished episodes are skipped, and a killed run loses at most the episodes that were
waiting in memory.

Every node of a cluster needs hggd-sim installed (the same version, with its assets). Rows
equal a local run's only where MuJoCo gives bitwise the same physics on the node's CPU.
An actor lost with its node is restarted and its episode rerun from the start.
"""

from __future__ import annotations

import logging
import os
import socket
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from hggd_sim.detectors.registry import PolicySpec
from hggd_sim.errors import HggdSimError
from hggd_sim.protocol.metrics import Summary
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.protocol.run import run_config
from hggd_sim.protocol.store import RunStore, episode_seed
from hggd_sim.study.cells import (
    Cell,
    append_episode_rows,
    episode_rows,
    episode_setup,
    set_worker_torch_threads,
)
from hggd_sim.task import TaskSpec

#: Environment variables the driver passes on to every Ray worker (headless rendering).
FORWARDED_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM")
#: Seconds to wait for a cluster's head node to accept a connection before giving up.
CONNECT_TIMEOUT_S = 5.0
#: Ray Client's port when a ``ray://`` address names none.
RAY_CLIENT_PORT = 10001
#: How often Ray restarts a lost actor (and reruns its episode) before the run fails.
MAX_RESTARTS = 2


class RayUnavailable(HggdSimError):
    """Ray is not installed, or its cluster cannot be reached; the message says what to do."""


def import_ray() -> Any:
    """The ``ray`` module, or RayUnavailable telling how to install it."""
    try:
        import ray
    except ImportError as e:
        raise RayUnavailable(
            f'the Ray backend needs Ray, which is not installed ({e}): pip install -e ".[ray]"'
        ) from None
    return ray


@contextmanager
def ray_connection(address: str) -> Iterator[None]:
    """Connect to the Ray cluster at ``address`` for the duration of the block.

    ``address`` is handed to ``ray.init``: "local" starts a new Ray instance on this machine
    (all its CPUs) and stops it afterwards; "auto" joins the cluster started on this machine
    with ``ray start --head``; "HOST:PORT" joins a cluster's head node, "ray://HOST:10001"
    through Ray Client. Where this process is already connected (``ray.init`` called by the
    caller), that connection is used and left open.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield
        return
    check_reachable(address)
    env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
    try:
        ray.init(address=address, runtime_env={"env_vars": env}, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise RayUnavailable(f"cannot start or join the Ray cluster at {address!r}: {e}") from None
    try:
        yield
    finally:
        ray.shutdown()


def check_reachable(address: str) -> None:
    """Fail fast where nothing listens at a HOST:PORT address (``ray.init`` would retry for minutes)."""
    if address in ("local", "auto"):
        return
    client = address.startswith("ray://")
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep and client:
        host, port = port, str(RAY_CLIENT_PORT)
    if not host or not port.isdigit():
        raise RayUnavailable(f"Ray address {address!r}: expected local, auto, HOST:PORT or ray://HOST[:PORT]")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise RayUnavailable(f"no Ray cluster answers at {address!r}: {e}") from None


class EpisodeWorker:
    """The state of one Ray actor: a cell's episode setup, built once, as ``_init_worker`` does."""

    def __init__(self, task: TaskSpec, policy: PolicySpec) -> None:
        self._setup = episode_setup(task, policy)
        set_worker_torch_threads(policy, 1)  # the actor holds one CPU

    def run(self, episode: int, seed: int) -> tuple[list[AttemptRecord], EpisodeRecord]:
        return episode_rows(self._setup, episode, seed)


def cluster_cpus() -> int:
    """The CPUs of the connected cluster (at least 1)."""
    return max(1, int(import_ray().cluster_resources().get("CPU", 1)))


def run_cell_ray(
    cell: Cell,
    episodes: int,
    seed: int,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Summary:
    """Run (or resume) one cell's ``episodes`` episodes on the connected Ray cluster.

    Call inside :func:`ray_connection`. ``workers`` actors run at once (None: one per CPU of
    the cluster); rows are written in episode order (see the module docstring).
    """
    from tqdm import tqdm

    ray = import_ray()
    if not ray.is_initialized():
        raise RayUnavailable("not connected to a Ray cluster: run inside ray_connection(address)")
    if workers is not None and workers < 1:
        raise HggdSimError(f"workers must be at least 1, got {workers}")
    config = run_config(cell.task, cell.policy, seed, worker_threads=1)
    with RunStore.open(cell.out, config, resume=resume) as store:
        todo = store.remaining(episodes)
        if not todo:
            return store.write_summary()
        n_actors = min(workers or cluster_cpus(), len(todo))
        bar = tqdm(
            total=episodes,
            initial=episodes - len(todo),
            unit="episode",
            desc=f"{cell.task.name}/{cell.policy.name} ray x{n_actors}",
            disable=not progress,
        )
        actor_class = ray.remote(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=MAX_RESTARTS)(
            EpisodeWorker
        )
        actors = [actor_class.remote(cell.task, cell.policy) for _ in range(n_actors)]
        queue = deque(todo)
        running: dict[Any, tuple[Any, int]] = {}  # object ref -> (actor, episode)

        def hand_out(actor: Any) -> None:
            episode = queue.popleft()
            running[actor.run.remote(episode, episode_seed(seed, episode))] = (actor, episode)

        try:
            for actor in actors:
                hand_out(actor)
            waiting: dict[int, tuple[list[AttemptRecord], EpisodeRecord]] = {}
            written = 0
            while running:
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    actor, episode = running.pop(ref)
                    waiting[episode] = ray.get(ref)
                    if queue:
                        hand_out(actor)
                while written < len(todo) and todo[written] in waiting:
                    append_episode_rows(store, *waiting.pop(todo[written]))
                    written += 1
                    bar.update(1)
        finally:
            for actor in actors:
                ray.kill(actor)
            bar.close()
        return store.write_summary()
