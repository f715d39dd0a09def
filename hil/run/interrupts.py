"""Ctrl-C and SIGTERM for ``hil run``: the first one stops the run, later ones cannot cut the flush.

A KeyboardInterrupt raised at an arbitrary bytecode loses whatever the runner was doing at that
moment (a variant's result, the merge of the recordings, summary.json); a second Ctrl-C during the
clean-up loses the clean-up itself. So the runner does not let signals raise where it can poll: the
first SIGINT/SIGTERM only sets a flag, which the waiting loops check; every later one is counted and
ignored. Only inside ``raising()`` (offline computation, which has no loop to poll from) does the
first signal raise KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """Installed for the life of a run (``with Interrupts() as stop:``); ``stop.requested`` polls."""

    def __init__(self) -> None:
        self.requested = False
        self.count = 0
        self.name = ""
        self._raising = False
        self._old: dict[int, object] = {}

    def __enter__(self) -> Interrupts:
        for sig in _SIGNALS:
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            # once stopping, the process ends: a late Ctrl-C must not turn exit 130 into a traceback
            signal.signal(sig, signal.SIG_IGN if self.requested else old)  # type: ignore[arg-type]

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.requested:
            return  # a second Ctrl-C while stopping: the flush goes on
        self.requested = True
        self.name = signal.Signals(signum).name
        if self._raising:
            self._raising = False
            raise KeyboardInterrupt(self.name)

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """Let the first signal raise KeyboardInterrupt in this block (it has no loop that polls)."""
        if self.requested:
            raise KeyboardInterrupt(self.name)
        self._raising = True
        try:
            yield
        finally:
            self._raising = False
