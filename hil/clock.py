"""Drift-free periodic scheduling on CLOCK_MONOTONIC with absolute deadlines.

Deadline k is t0 + k * period, never "now + period", so lateness does not accumulate. Waiting is
clock_nanosleep(TIMER_ABSTIME) (via ctypes on Linux) optionally followed by a short spin, with the
timer slack set to 1 ns (the default 50 µs slack otherwise dominates every wake-up). Lateness and
overruns are recorded for the run summary.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import time

import numpy as np

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.clock_nanosleep  # noqa: B018 - probe that the symbol exists
        return libc
    except (OSError, AttributeError):
        return None


_LIBC = _load_libc()


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Lower this thread's timer slack; returns False where the OS does not support it."""
    if _LIBC is None:
        return False
    return _LIBC.prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0


def sleep_until_ns(deadline_ns: int, spin_ns: int = 0) -> None:
    """Sleep until an absolute CLOCK_MONOTONIC deadline; spin the last ``spin_ns`` for precision."""
    target = deadline_ns - spin_ns
    if _LIBC is not None:
        ts = _Timespec(*divmod(max(target, 0), 1_000_000_000))
        while time.monotonic_ns() < target:
            if _LIBC.clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 0:
                break
    else:
        remaining = target - time.monotonic_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)
    if spin_ns:
        while time.monotonic_ns() < deadline_ns:
            pass


def percentiles(values: list[float] | np.ndarray) -> dict[str, float]:
    """p50, p99, max and count of the finite samples (NaN where a cycle was not measured)."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if not a.size:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


class PeriodicClock:
    """Absolute deadlines t0 + k * period. ``wait(k)`` returns the wake-up lateness in ns."""

    def __init__(self, period_s: float, start_ns: int, spin_us: float = 0.0) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0, got {period_s!r}")
        self.period_ns = round(period_s * 1e9)
        self.t0 = start_ns
        self.spin_ns = int(spin_us * 1000)
        set_timer_slack_ns(1)

    def deadline(self, k: int) -> int:
        return self.t0 + k * self.period_ns

    def wait(self, k: int) -> int:
        dl = self.deadline(k)
        if time.monotonic_ns() < dl:
            sleep_until_ns(dl, self.spin_ns)
        return time.monotonic_ns() - dl


def try_realtime_priority(priority: int = 50) -> str:
    """Best effort SCHED_FIFO + mlockall; returns what was obtained (never raises)."""
    got = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        got.append(f"SCHED_FIFO {priority}")
    except (AttributeError, PermissionError, OSError):
        got.append("SCHED_OTHER")
    if _LIBC is not None and _LIBC.mlockall(3) == 0:
        got.append("mlockall")
    return ", ".join(got)
