"""What a rig process tells the person who started it: which bus and profile, what it waits for,
how far it is, and one closing line with how it ended and where its files are.

Progress is drawn with ``rich`` (Textualize's terminal library: maintained, pure Python, and it
draws nothing when stdout is not a terminal). Under ``hil run`` the node's stdout is its log file:
then the same facts go there as plain lines, a progress line every few seconds, which ``hil run``
reads back (:func:`last_progress`) to show how far each variant is.
"""

from __future__ import annotations

import re
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

PROGRESS_LINE = re.compile(r"^progress: (\d+)/(\d+) cycles", re.MULTILINE)
PLAIN_PERIOD_S = 2.0  # a progress line in a log this often
WAIT_HINT_AFTER_S = 1.0  # the "waiting for ..." line comes at once; this is the poll of the bar


def say(role: str, text: str) -> None:
    print(f"hil {role}: {text}", flush=True)


def _peer(role: str) -> str:
    return "a controller" if role == "plant" else "the drive"


def _done(run: Any) -> int:
    """Cycles done so far, read from the run object without locking (an int read is atomic): the
    master loop counts cycles, a drive its node's periods."""
    for owner in (getattr(run, "loop", None), run):
        if owner is not None and hasattr(owner, "cycles_done"):
            return int(owner.cycles_done)
    node = getattr(run, "node", None)
    return int(getattr(node, "period", 0) or 0)


def _exit_reason(run: Any) -> str:
    for owner in (run, getattr(run, "loop", None)):
        reason = getattr(owner, "exit_reason", None)
        if reason and reason != "running":
            return str(reason)
    return "?"


class NodeTalk:
    """Start-up lines, a progress display and the closing line of one ``hil plant|controller``."""

    def __init__(self, role: str, opts: Any, run: Any, profile: str = "canhil") -> None:
        self.role, self.opts, self.run = role, opts, run
        scn = getattr(run, "scn", None)
        self.total = int(getattr(scn, "cycles", 0) or 0)
        self.rate = float(getattr(scn, "rate_hz", 0.0) or 0.0)
        self.profile = profile
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.tty = sys.stdout.isatty()

    def start(self) -> None:
        o = self.opts
        dbc = f" (DBC {_short(o.dbc)})" if getattr(o, "dbc", None) else ""
        node = f", node {o.node}" if getattr(o, "node", None) is not None else ""
        say(
            self.role,
            f"bus {o.bus}, profile {self.profile}{dbc}{node}, mode {o.mode}, {self.total} cycles at {self.rate:g} Hz",
        )
        say(self.role, f"waiting for {_peer(self.role)} on {o.bus} (up to {o.startup_timeout:g} s)")
        self._thread = threading.Thread(target=self._watch, name="talk", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        if self.tty:
            self._watch_tty()
        else:
            self._watch_plain()

    def _watch_plain(self) -> None:
        last = -1
        while not self._stop.wait(PLAIN_PERIOD_S):
            done = _done(self.run)
            if done != last and done > 0:
                print(f"progress: {done}/{self.total} cycles", flush=True)
                last = done

    def _watch_tty(self) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        while not self._stop.wait(0.2):  # the bar only once the run has begun: the wait line says why
            if _done(self.run) > 0:
                break
        else:
            return
        columns = (
            TextColumn(f"hil {self.role}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("cycles"),
            TimeRemainingColumn(),
        )
        with Progress(*columns, transient=True) as bar:
            task = bar.add_task(self.role, total=self.total or None)
            while not self._stop.wait(0.25):
                bar.update(task, completed=_done(self.run))

    def end(self, code: int) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        reason = _exit_reason(self.run)
        how = {0: "ended", 3: "ended: the other side was missing", 130: "stopped"}.get(code, "failed")
        say(
            self.role,
            f"{how} ({reason}; {_done(self.run)}/{self.total} cycles, exit {code}); "
            f"files in {self.opts.out_dir}/ ({self.role}.json, .npz, .rrd)",
        )


def _short(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def last_progress(log: Path) -> tuple[int, int] | None:
    """(done, total) from the last progress line of a node's log, or None."""
    try:
        with open(log, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return None
    found = PROGRESS_LINE.findall(tail)
    return (int(found[-1][0]), int(found[-1][1])) if found else None


class VariantProgress:
    """``hil run``: a bar for the running variant, fed from the controller's log (terminal only)."""

    def __init__(self, log: Path, total: int, label: str, enabled: bool | None = None) -> None:
        self.log, self.total, self.label = log, total, label
        self.enabled = sys.stdout.isatty() if enabled is None else enabled
        self._bar: Any = None
        self._task: Any = None
        self._next = 0.0

    def update(self, now: float) -> None:
        if not self.enabled or now < self._next:
            return
        self._next = now + 0.5
        if self._bar is None:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(
                TextColumn(f"    {self.label}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("cycles"),
                TimeElapsedColumn(),
                transient=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=self.total)
        got = last_progress(self.log)
        if got:
            self._bar.update(self._task, completed=got[0])

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def node_talk(role: str, opts: Any, run: Any) -> NodeTalk:
    return NodeTalk(role, opts, run, profile=getattr(opts, "profile", None) or "canhil")


TalkFactory = Callable[[str, Any, Any], NodeTalk]
