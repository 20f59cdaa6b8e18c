"""Worker processes that end with the process that started them.

``hggd-sim experiment --workers N`` and ``hggd-sim dataset --workers N`` hand their work to a
``ProcessPoolExecutor``. When the parent is killed (SIGTERM, SIGKILL, a closed terminal),
its workers are not: they are handed to init, finish the task they hold, and then wait
forever for more, each holding its detector and its scenes (measured: 0.8 GB for
``antipodal``, 1.4 GB for ``hggd``).
A resumed run shares the cores with them while they finish. :func:`exit_with_parent`, run
first in each worker's initializer, ends the worker within a second of its parent's death.

Finished results are safe either way: experiment rows are written by the parent only, and
a dataset worker marks a scene done only once it is written, so a resumed run starts an
unfinished scene over. But an orphaned dataset worker could still be writing into the very
scene folder that the resumed run has just started over; ending it with its parent rules
that out.
"""

from __future__ import annotations

import os
import threading
import time

#: How often a worker looks for its parent, seconds.
PARENT_POLL_S = 0.5


def exit_with_parent(poll_s: float = PARENT_POLL_S) -> None:
    """End this process (``os._exit(1)``) once the process that started it has gone.

    A daemon thread compares ``os.getppid()`` with the parent's pid every ``poll_s``
    seconds; an orphan is re-parented (to init or a subreaper), which changes it. Meant as
    (the first step of) a pool's ``initializer``.
    """
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
