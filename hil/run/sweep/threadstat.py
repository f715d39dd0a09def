"""What the thread running a batch spent, from the kernel's own counters: CPU (user and system), minor
page faults, and the time it was runnable but waited for a core (run-queue delay).

Wall time inside a task = CPU + run-queue delay + time asleep (the GIL held by another thread, I/O), so
these say whether a slow batch computed slowly (CPU), was crowded off its core (delay: the neighbours'
processes or the engine's own), or waited (asleep). Linux only; elsewhere system time, faults and delay
read 0 and CPU is ``time.thread_time``.
"""

from __future__ import annotations

import resource
import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class ThreadStat:
    cpu_s: float
    sys_s: float
    minflt: int
    run_delay_s: float

    def __sub__(self, other: ThreadStat) -> ThreadStat:
        return ThreadStat(
            self.cpu_s - other.cpu_s,
            self.sys_s - other.sys_s,
            self.minflt - other.minflt,
            self.run_delay_s - other.run_delay_s,
        )


_RUSAGE_THREAD = getattr(resource, "RUSAGE_THREAD", None)


def _run_delay_s() -> float:
    """Field 2 of /proc/<pid>/task/<tid>/schedstat: ns spent on a run queue, waiting for a CPU."""
    try:
        with open(f"/proc/self/task/{threading.get_native_id()}/schedstat") as f:
            return int(f.read().split()[1]) * 1e-9
    except (OSError, ValueError, IndexError):
        return 0.0


def thread_stat() -> ThreadStat:
    if _RUSAGE_THREAD is None:
        return ThreadStat(time.thread_time(), 0.0, 0, 0.0)
    r = resource.getrusage(_RUSAGE_THREAD)
    return ThreadStat(r.ru_utime + r.ru_stime, r.ru_stime, r.ru_minflt, _run_delay_s())
