"""Helpers for tests that run the real ``hil`` CLI as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def hil(*args: str, timeout: float = 300, check: bool = True, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m hil.cli ARGS`` like a user would, from the repository root."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("CANHIL_BUS", None)
    res = subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=ROOT, env=env, timeout=timeout,
                         capture_output=True, text=True, **kw)
    if check and res.returncode != 0:
        raise AssertionError(f"hil {' '.join(args)} exited {res.returncode}\n{res.stdout}\n{res.stderr}")
    return res
