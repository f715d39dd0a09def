"""The realtime knobs of a node process: scheduling priority, CPU affinity, the garbage collector.

What each one does and what it bought on the machines measured is in docs/realtime.md; in short:

- ``--rt-priority N``: SCHED_FIFO with priority N and mlockall for the loop's thread, N - 1 for the
  process's other Python threads (they share the GIL with the loop), and for the runner's bus-log
  thread; in realtime and lockstep alike (needs privileges; best effort: SCHED_OTHER without them).
- ``--cpu ROLE=CPUS,...``: pin a role's loop thread (``controller``, ``plant``, ``master``, ``echo``)
  to CPUs, and with ``log=CPUS`` every other thread of the process (Rerun's, the recorder's) and the
  runner's bus-log thread to others. Threads are pinned, not processes: the loop's own thread is the
  one that must not wait behind the logging.
- ``--gc on|freeze|off``: ``freeze`` moves everything allocated during set-up into the permanent
  generation (``gc.freeze()``), so a collection in the loop no longer walks the imported modules,
  codec tables and preallocated traces; ``off`` also disables the collector for the loop (the loop
  makes no reference cycles, so memory stays bounded by reference counting) and collects once after.
- ``--gil-switch-us N``: the GIL's switch interval. A loop thread that wakes while another Python
  thread of its process (the recorder's worker) holds the GIL waits up to this long before the holder
  is asked to let go; Python's default is 5 ms, five periods at 1 kHz.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

from hil.config import ConfigError

ROLES = ("controller", "plant", "master", "echo", "log")
GC_MODES = ("on", "freeze", "off")


def available_cpus() -> frozenset[int]:
    if hasattr(os, "sched_getaffinity"):
        return frozenset(os.sched_getaffinity(0))
    return frozenset(range(os.cpu_count() or 1))


def _parse_cpus(text: str, option: str) -> frozenset[int]:
    out: set[int] = set()
    for part in text.split("+"):
        lo, dash, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if dash else a
        except ValueError:
            raise ConfigError(f"{option}: CPU list {text!r} is not like 0, 1 or 0-3 (join with '+')") from None
        if a < 0 or b < a:
            raise ConfigError(f"{option}: CPU range {part!r} is empty or negative")
        out.update(range(a, b + 1))
    have = available_cpus()
    if not out <= have:
        raise ConfigError(
            f"{option}: CPU(s) {', '.join(map(str, sorted(out - have)))} not available here "
            f"(this process may use {', '.join(map(str, sorted(have)))})"
        )
    return frozenset(out)


def parse_cpu_spec(text: str | None, option: str = "--cpu") -> dict[str, frozenset[int]]:
    """``controller=0,plant=1,log=0+1`` -> {role: CPUs}; empty or None -> {} (no pinning)."""
    if not text:
        return {}
    out: dict[str, frozenset[int]] = {}
    for item in text.split(","):
        role, eq, cpus = item.strip().partition("=")
        role = role.strip()
        if not eq or not cpus.strip():
            raise ConfigError(f"{option}: {item.strip()!r} is not ROLE=CPUS (e.g. controller=0,plant=1)")
        if role not in ROLES:
            raise ConfigError(f"{option}: unknown role {role!r}; known: {', '.join(ROLES)}")
        if role in out:
            raise ConfigError(f"{option}: role {role!r} given twice")
        out[role] = _parse_cpus(cpus.strip(), option)
    return out


def check_gc_mode(mode: str, option: str = "--gc") -> str:
    if mode not in GC_MODES:
        raise ConfigError(f"{option}: expected one of {', '.join(GC_MODES)}, got {mode!r}")
    return mode


@dataclass(frozen=True)
class Knobs:
    """The knobs as one value that travels from the command line to the node processes."""

    rt_priority: int = 0
    cpu: str = ""  # the --cpu spec, as given (checked by parse_cpu_spec)
    gc: str = "on"
    switch_us: float = 0.0  # the GIL's switch interval in the nodes (0: Python's own, 5000 µs)
    cpus: dict[str, frozenset[int]] = field(default_factory=dict, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.rt_priority < 0 or self.rt_priority > 99:
            raise ConfigError(f"--rt-priority: expected 0 (off) to 99, got {self.rt_priority!r}")
        check_gc_mode(self.gc)
        if not (self.switch_us == 0 or 1 <= self.switch_us <= 100_000):
            raise ConfigError(f"--gil-switch-us: expected 0 (Python's default) or 1 to 100000, got {self.switch_us!r}")
        object.__setattr__(self, "cpus", parse_cpu_spec(self.cpu))

    def args(self) -> list[str]:
        """The same knobs as command-line arguments of a node process."""
        out = []
        if self.rt_priority:
            out += ["--rt-priority", str(self.rt_priority)]
        if self.cpu:
            out += ["--cpu", self.cpu]
        if self.gc != "on":
            out += ["--gc", self.gc]
        if self.switch_us:
            out += ["--gil-switch-us", repr(self.switch_us)]
        return out


def pin_thread(cpus: frozenset[int], tid: int = 0) -> bool:
    """Pin one thread (0: the calling one; Linux applies affinity per thread); False where unsupported."""
    if not cpus or not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(tid, cpus)
        return True
    except OSError:
        return False


def pin_other_threads(cpus: frozenset[int]) -> int:
    """Pin every thread of this process but the calling one; returns how many were pinned."""
    me = threading.get_native_id()
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    return sum(pin_thread(cpus, tid) for tid in tids if tid != me)


def realtime_priority(priority: int) -> str:
    from hil.clock import try_realtime_priority

    return try_realtime_priority(priority)


def prioritise_python_threads(priority: int) -> int:
    """SCHED_FIFO ``priority`` for this process's other Python threads (not the native ones, e.g.
    Rerun's). Why: a thread that holds the GIL and is preempted by ordinary load makes the realtime
    loop wait for the GIL behind it (priority inversion); at FIFO it runs its few microseconds and
    lets go. Returns how many threads got it."""
    me = threading.get_native_id()
    n = 0
    for t in threading.enumerate():
        tid = t.native_id
        if tid is None or tid == me or not t.is_alive():
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except (AttributeError, OSError):
            pass
    return n


def tune_log_thread(knobs: Knobs, tid: int | None) -> None:
    """The bus-log thread (of the runner): on the log CPUs, and at FIFO N - 1, so that
    ordinary load cannot starve it into dropping frames (best effort, like the rest)."""
    if not tid:
        return
    if "log" in knobs.cpus:
        pin_thread(knobs.cpus["log"], tid)
    if knobs.rt_priority > 0:
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, knobs.rt_priority - 1)))


@dataclass
class Obtained:
    """What the knobs got in this process (a knob may be refused: no privileges, no such CPU)."""

    priority: str = "SCHED_OTHER"
    items: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        return ", ".join(self.items)


@contextlib.contextmanager
def loop_section(knobs: Knobs, role: str) -> Iterator[Obtained]:
    """Around a node's loop: priority, affinity, the collector, the GIL; yields what was obtained.
    Priority applies in lockstep as well: there it is what keeps the SYNC->answer ping-pong from
    queueing behind other processes at every hand-over (docs/realtime.md).
    Leaving it gives the collector back (and runs it once), so the next variant starts clean."""
    obtained = Obtained()
    got = obtained.items
    if knobs.rt_priority > 0:
        obtained.priority = realtime_priority(knobs.rt_priority)
        got.append(obtained.priority)
        if obtained.priority.startswith("SCHED_FIFO") and (
            n := prioritise_python_threads(max(1, knobs.rt_priority - 1))
        ):
            got.append(f"{n} other Python thread(s) at FIFO {max(1, knobs.rt_priority - 1)}")
    mine = knobs.cpus.get(role)
    if mine and pin_thread(mine):
        got.append(f"{role} on CPU {'+'.join(map(str, sorted(mine)))}")
    log = knobs.cpus.get("log")
    if log and pin_other_threads(log):
        got.append(f"other threads on CPU {'+'.join(map(str, sorted(log)))}")
    switch = sys.getswitchinterval()
    if knobs.switch_us:
        sys.setswitchinterval(knobs.switch_us / 1e6)
        got.append(f"GIL switch {knobs.switch_us:g} µs")
    was_enabled = gc.isenabled()
    if knobs.gc in ("freeze", "off"):
        gc.collect()
        gc.freeze()
        got.append("gc frozen")
    if knobs.gc == "off":
        gc.disable()
        got.append("gc off in the loop")
    try:
        yield obtained
    finally:
        sys.setswitchinterval(switch)
        if knobs.gc == "off" and was_enabled:
            gc.enable()
        if knobs.gc in ("freeze", "off"):
            gc.unfreeze()
            gc.collect()
