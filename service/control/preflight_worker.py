"""The start of a pre-flight worker process: lower its priority first, then load the planner.

Apart from `service.control.preflight` (which reads its flags from here) on purpose: a spawned worker imports
the module that holds its initializer before it runs it, and that module's imports (numpy, numba, SQLAlchemy,
the service) are most of a worker's start-up. Done at the control plane's priority, they take the cores from
the control plane's own start-up: on two cores, four processes loading at once kept a restarted service from
driving (or firing routines) for 9-16 s. This module imports only the standard library.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import threading
import time
from typing import Any

#: Pre-flight workers run this much nicer than the service: on a machine with as many workers as cores, the
#: control plane's thread must still get a core the moment a tick is due.
WORKER_NICENESS = 10

#: How often a worker checks that the service that started it is still alive, s.
PARENT_POLL_S = 1.0

#: The cancel flags of a pool's jobs, one byte per slot, shared with its worker processes (set in a worker by
#: the pool's initializer, in the control plane by a pool of threads); a job polls its own every few ticks.
CANCEL_FLAGS: Any = None
#: True in a pool's worker process (one job at a time: a memory cap there holds one pre-flight).
IN_WORKER = False


def exit_with(parent: int) -> None:
    """End this worker when the service that started it is gone. A service killed with -9 cannot shut its pool
    down, and its workers would otherwise wait for work for ever (each holding a few hundred MB)."""

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def start_worker(flags: Any = None, parent: int | None = None) -> None:
    """The pool's initializer: end with the service, lower the priority, then keep the pool's cancel flags and
    load the planner's compiled kernels so the first pre-flight does not wait."""
    if parent is not None:
        exit_with(parent)
    # Not on this platform, or not permitted: run at the same priority.
    with contextlib.suppress(AttributeError, OSError):
        os.nice(WORKER_NICENESS)

    global CANCEL_FLAGS, IN_WORKER
    CANCEL_FLAGS, IN_WORKER = flags, True
    from planner.warm_up import warm_up

    # The module the jobs run in, loaded now so the first job does not wait for it (it reads the flags above).
    importlib.import_module("service.control.preflight")
    warm_up(0.05)
