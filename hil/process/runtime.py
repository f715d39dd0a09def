"""What both rig processes share at their edges: stop signals, result files, run folders."""

from __future__ import annotations

import json
import math
import re
import signal
from pathlib import Path
from typing import Any


class Stopped(KeyboardInterrupt):
    """SIGTERM, turned into an exception so that every ``finally`` (flush, zero torque) runs."""


def install_stop_handlers() -> None:
    """SIGINT stays KeyboardInterrupt; SIGTERM raises Stopped (same handling, different name)."""

    def _term(signum: int, frame: Any) -> None:
        raise Stopped(f"signal {signum}")

    signal.signal(signal.SIGTERM, _term)
    # a process started in the background by a shell inherits SIGINT ignored: restore Ctrl-C
    signal.signal(signal.SIGINT, signal.default_int_handler)


def slug(text: str) -> str:
    """A file- and entity-path-friendly name for a variant ("Tt=0.1" -> "Tt=0.1", "P + est" -> "P_+_est")."""
    return re.sub(r"[^A-Za-z0-9_.=+\-]", "_", text)


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item"):  # numpy scalars
        return _clean(obj.item())
    return obj


def write_json(path: str | Path, data: Any) -> None:
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")
    tmp.replace(path)


def read_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text())
