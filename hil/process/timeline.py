"""Where a run's wall time goes: phase marks from every process of a run, in one file.

Off unless ``$CANHIL_TIMELINE`` names a file (``python -m bench startup`` sets it): then ``hil run``
and its node processes each append one JSON line per mark — wall time, role, pid, what — so the
phases of a run (process start, imports, start-up, cycles, flush, merge, report) can be laid side by
side. Appends of one short line are atomic between processes (O_APPEND), so no locking. This module
imports nothing heavy: it is loaded before everything else in a node.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

ENV = "CANHIL_TIMELINE"


def enabled() -> bool:
    return bool(os.environ.get(ENV))


def mark(role: str, what: str, **extra: Any) -> None:
    """Record that ``role`` reached ``what`` now (no-op unless $CANHIL_TIMELINE is set)."""
    path = os.environ.get(ENV)
    if not path:
        return
    line = json.dumps({"t": time.time(), "role": role, "pid": os.getpid(), "what": what, **extra}) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


def read(path: str | Path) -> list[dict[str, Any]]:
    """The marks of a file, in time order."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    return sorted(rows, key=lambda r: r["t"])
