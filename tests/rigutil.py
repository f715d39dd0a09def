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
    res = subprocess.run(
        [sys.executable, "-m", "hil.cli", *args],
        cwd=ROOT,
        env=env,
        timeout=timeout,
        capture_output=True,
        text=True,
        **kw,
    )
    if check and res.returncode != 0:
        raise AssertionError(f"hil {' '.join(args)} exited {res.returncode}\n{res.stdout}\n{res.stderr}")
    return res


def assert_same_traces(run_a: Path, run_b: Path, variant: str, what: str = "offline and lockstep") -> None:
    """Both runs' plant and controller traces of ``variant`` are identical, column by column
    (NaN equal to NaN): the check that the bus path changes nothing."""
    import numpy as np

    from hil.log.trace import load_trace
    from hil.process.runtime import slug

    for role in ("controller", "plant"):
        a = load_trace(run_a / slug(variant) / f"{role}.npz")
        b = load_trace(run_b / slug(variant) / f"{role}.npz")
        assert a.keys() == b.keys(), f"{role}: different columns"
        for col in a:
            same = a[col].shape == b[col].shape and bool(
                np.all((a[col] == b[col]) | (np.isnan(a[col]) & np.isnan(b[col])))
            )
            assert same, f"{role}.{col} differs between {what}"
