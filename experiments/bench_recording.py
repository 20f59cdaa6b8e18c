"""Benchmark: what recording an episode costs, and the size and load time of its ``.rrd``.

One pile episode (``--attempts`` attempts at most, default 15) is run four times on the same
seed: unrecorded; recorded with rerun's default chunk batching (about one chunk per log
call); recorded with the project's batching (:mod:`hggd_sim.viz.stream`); and that file
compacted by ``rerun rrd optimize``. For each file it prints the size, the number of chunks
(``rerun rrd stats``) and the time to load it into a chunk store and decode every chunk
(``RrdReader``, the median of ``--repeats``).

``--record-only FILE`` just records the episode to FILE with whichever ``hggd_sim`` is
importable, so another checkout's recording can be made and measured beside this one's
(``--before FILE`` adds its row to the table):

    git clone -q /work/main /tmp/rec_before
    PYTHONPATH=/tmp/rec_before python experiments/bench_recording.py --record-only /tmp/before.rrd
    python experiments/bench_recording.py --before /tmp/before.rrd

Run: ``python experiments/bench_recording.py [--attempts 15] [--policy oracle] [--seed 0]``
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from hggd_sim.detectors.registry import load_policy, make_detector  # noqa: E402
from hggd_sim.protocol.episode import EpisodeSetup, run_episode  # noqa: E402
from hggd_sim.scene.generate import ObjectPool  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({os.cpu_count()} cores)"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def chunks(path: Path) -> int:
    """Number of chunks in an ``.rrd`` (from ``rerun rrd stats``)."""
    out = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "stats", str(path)], capture_output=True, text=True, check=True
    )
    text = out.stdout + out.stderr
    m = re.search(r"num_chunks\s*=\s*([^\n]*)", text)  # digits grouped by thin spaces
    digits = re.sub(r"\D", "", m.group(1)) if m else ""
    return int(digits) if digits else -1


def load_s(path: Path, repeats: int) -> float:
    """Median seconds to read the file into an in-memory chunk store and decode every chunk
    to Arrow (what a reader of the whole recording pays)."""
    from rerun.chunk import RrdReader

    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for chunk in RrdReader(path).store().stream():
            chunk.to_record_batch()
        times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def episode(setup: EpisodeSetup, seed: int, recording: Path | None) -> tuple[float, int]:
    rows = []
    t = time.perf_counter()
    run_episode(setup, 0, seed, rows.append, recording=None if recording is None else str(recording))
    return time.perf_counter() - t, len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=15)
    parser.add_argument("--policy", default="oracle")
    parser.add_argument("--task", default="pile")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="loads per file (the median is shown)")
    parser.add_argument("--record-only", type=Path, help="record the episode to this file and stop")
    parser.add_argument("--before", type=Path, help="another checkout's recording, measured as a row")
    parser.add_argument(
        "--only-ours", action="store_true", help="skip the unrecorded and the default-batching episodes"
    )
    args = parser.parse_args()

    task = load_task(args.task)
    task = replace(task, episode=replace(task.episode, max_attempts=args.attempts))
    policy = load_policy(args.policy)
    setup = EpisodeSetup(task, policy.name, make_detector(policy), ObjectPool.from_recipe(task.scene))
    if args.record_only is not None:
        import hggd_sim

        wall, attempts = episode(setup, args.seed, args.record_only)
        print(f"{args.record_only}: {attempts} attempts in {wall:.1f} s with {hggd_sim.__file__}")
        return
    from hggd_sim.viz import stream

    folder = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    rows = []
    if args.before is not None:
        rows.append(("before (--before file)", None, None, args.before))
    if not args.only_ours:
        wall, attempts = episode(setup, args.seed, None)
        rows.append(("not recorded", wall, attempts, None))
        ours = (stream.BATCH_ROWS, stream.BATCH_BYTES, stream.BATCH_TICK_S)
        stream.BATCH_ROWS, stream.BATCH_BYTES, stream.BATCH_TICK_S = None, None, None  # rerun's defaults
        default = folder / "default_batching.rrd"
        wall, attempts = episode(setup, args.seed, default)
        rows.append(("recorded, rerun's default batching", wall, attempts, default))
        stream.BATCH_ROWS, stream.BATCH_BYTES, stream.BATCH_TICK_S = ours
    batched = folder / "batched.rrd"
    wall, attempts = episode(setup, args.seed, batched)
    rows.append(("recorded, project batching (compacted on close)", wall, attempts, batched))
    optimized = folder / "optimized.rrd"
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "optimize", str(batched), "-o", str(optimized)],
        check=True,
        capture_output=True,
    )
    rows.append(("+ rerun rrd optimize", time.perf_counter() - t, attempts, optimized))

    print(f"# bench_recording: {args.task}, {args.policy}, seed {args.seed}, on {cpu_name()}")
    print("| run | wall s | attempts | file MiB | chunks | load s |")
    print("|---|---|---|---|---|---|")
    for name, wall, n, path in rows:
        cells = ["-" if wall is None else f"{wall:.1f}", "-" if n is None else str(n)]
        if path is None:
            cells += ["-", "-", "-"]
        else:
            mib = path.stat().st_size / 2**20
            cells += [f"{mib:.1f}", str(chunks(path)), f"{load_s(path, args.repeats):.2f}"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\nfiles in {folder}")


if __name__ == "__main__":
    main()
