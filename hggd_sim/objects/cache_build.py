"""The batch build of the decomposition cache: every mesh of a set, several at a time.

Each mesh is prepared in this process and decomposed by :func:`cached_or_decomposed`, whose
CoACD runs in a child process of its own; ``workers`` threads each wait on one child, so a
mesh that crashes or hangs CoACD fails alone and the batch goes on. ``hggd-sim assets
build`` calls :func:`build_cache`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from hggd_sim.errors import ConfigError, HggdSimError
from hggd_sim.objects.coacd_process import DEFAULT_TIMEOUT_S
from hggd_sim.objects.decompose import DecompositionParams, cached_or_decomposed
from hggd_sim.objects.prepare import prepare_source
from hggd_sim.objects.source import ObjectSource
from hggd_sim.paths import BUNDLED_DECOMPOSITIONS, cache_root

log = logging.getLogger(__name__)


def _build_one(
    source: ObjectSource, params: DecompositionParams, root: Path, timeout_s: float, worker: str | None
) -> bool:
    """Prepare and decompose one source into ``root``; whether CoACD ran."""
    mesh = prepare_source(source)
    _, fresh = cached_or_decomposed(mesh, params, root, [root, BUNDLED_DECOMPOSITIONS], timeout_s, worker)
    return fresh


@dataclass(frozen=True)
class BuildReport:
    """What a batch build did, by source name (sorted).

    Attributes:
        built: decomposed now.
        cached: found in the cache.
        failed: skipped, each with why (a bad mesh, a CoACD crash or timeout, or one
            remembered from an earlier try).
    """

    built: list[str]
    cached: list[str]
    failed: dict[str, str]


def build_cache(
    sources: Sequence[ObjectSource],
    params: DecompositionParams,
    cache_dir: Path | None = None,
    workers: int = 2,
    progress: bool = True,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    worker: str | None = None,
) -> BuildReport:
    """Decompose every source not yet cached, ``workers`` CoACD child processes at a time, with
    a progress bar.

    A bad mesh, or one on which CoACD crashes or runs past ``timeout_s`` seconds, is reported
    in ``failed`` with its error and never stops the batch. ``worker`` as in :func:`run_coacd`.
    """
    from tqdm import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("build_cache", "workers", f"must be an integer of at least 1, got {workers!r}")
    if not timeout_s > 0:
        raise ConfigError(
            "build_cache", "timeout_s", f"must be a positive number of seconds, got {timeout_s}"
        )
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "decompositions"
    built, cached, failed = [], [], {}
    bar = tqdm(total=len(sources), desc="decomposing", unit="obj", disable=not progress)

    def one(source: ObjectSource) -> bool:
        return _build_one(source, params, root, timeout_s, worker)

    def record(source: ObjectSource, outcome) -> None:
        try:
            (built if outcome() else cached).append(source.name)
        except HggdSimError as exc:
            failed[source.name] = str(exc)
            log.warning("skipping %s: %s", source.label, exc)
            bar.set_postfix(failed=len(failed))
        bar.update(1)

    try:
        if workers == 1:
            for s in sources:
                record(s, lambda s=s: one(s))
        else:
            # Each thread waits on its own CoACD child process (the GIL is released meanwhile),
            # so a child that crashes takes no other mesh with it.
            with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="coacd") as pool:
                futures = {pool.submit(one, s): s for s in sources}
                try:
                    for future in as_completed(futures):
                        record(futures[future], future.result)
                except BaseException:
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    finally:
        bar.close()
    return BuildReport(sorted(built), sorted(cached), dict(sorted(failed.items())))
