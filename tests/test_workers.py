"""Pool workers end with the process that started them (hggd_sim.workers)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

# A parent that starts one spawned pool worker (with or without the initializer), prints
# the worker's pid, gives it a long task and kills itself with SIGKILL.
PARENT = textwrap.dedent(
    """
    import os, signal, sys, time
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from hggd_sim.workers import exit_with_parent

    init = exit_with_parent if sys.argv[1] == "watch" else None
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=init)
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(time.sleep, 30)
    time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's reaper may be slow)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def _orphan_alive_after(mode: str, wait_s: float) -> tuple[int, bool]:
    # Not subprocess.run: the orphan inherits the pipe, and run() would wait for it to close.
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, mode], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    with parent.stdout:
        pid = int(parent.stdout.readline())
        assert parent.wait(timeout=60) == -signal.SIGKILL
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and _alive(pid):
        time.sleep(0.1)
    return pid, _alive(pid)


def test_a_worker_ends_soon_after_its_parent_is_killed():
    pid, alive = _orphan_alive_after("watch", wait_s=5.0)
    assert not alive, f"worker {pid} outlived its killed parent"


def test_without_it_the_orphaned_worker_keeps_running():
    # The control: the same pool without the initializer leaves its worker behind.
    pid, alive = _orphan_alive_after("plain", wait_s=2.0)
    try:
        assert alive
    finally:
        if alive:
            os.kill(pid, signal.SIGKILL)
