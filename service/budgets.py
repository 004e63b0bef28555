"""Memory budgets for work done in the service's worker processes (pre-flights, report drawings).

A time budget alone does not stop a job that allocates faster than it computes: one absurd request once grew
the service by 150 MB/s. A worker process runs one job at a time, so for the length of a job its data segment
(``RLIMIT_DATA``: heap and private writable mappings, which is where numpy and matplotlib allocate) is capped
at what it holds when the job starts plus the job's budget. An allocation past the cap fails inside the job
(``MemoryError``), which ends as ``MemoryBudgetExceeded`` with the budget in its message; the worker lives on
and the cap is lifted for the next job. Threads share one process, so off a worker process (``processes=0``
set-ups and tests) no cap is set and the job runs unbounded — the service's defaults use worker processes.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

try:
    import resource
except ImportError:  # not on this platform: budgets are not enforced there
    resource = None  # type: ignore[assignment]

MB = 1024 * 1024


class MemoryBudgetExceeded(Exception):
    """A job needed more memory than its budget (raised in the worker, re-raised where it is awaited)."""


def data_segment_bytes() -> int | None:
    """This process's data segment now (Linux: VmData of /proc/self/status), or None where unknown."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmData:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


@contextlib.contextmanager
def memory_budget(budget_bytes: int, what: str) -> Iterator[None]:
    """Run the block with at most ``budget_bytes`` more of data segment than the process holds now.

    Only for a process that runs one job at a time (a worker); ``budget_bytes`` ≤ 0 or a platform without
    RLIMIT_DATA runs the block without a cap.
    """
    current = data_segment_bytes()
    if budget_bytes <= 0 or resource is None or current is None:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_DATA)
    limit = current + budget_bytes
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (limit, hard))
    try:
        yield
    except MemoryError:
        raise MemoryBudgetExceeded(f"{what} ran past its memory budget of {budget_bytes / MB:.0f} MB") from None
    finally:
        gc.collect()  # what the job left behind goes before the cap is lifted
        resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))
