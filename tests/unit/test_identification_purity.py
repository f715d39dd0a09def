"""The fitting code imports nothing of hil (numpy/scipy only), and scipy only when a fit runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FITS = ("fit_data", "fit_stats", "fit_static", "fit_inertia", "fit_presliding", "fit_breakaway", "lugre_sim")

_PROBE = """
import importlib, json, sys
for name in json.loads(sys.argv[1]):
    importlib.import_module("controller.identification." + name)
print(json.dumps(sorted(m for m in sys.modules if m == "hil" or m.startswith(("hil.", "scipy", "matplotlib")))))
"""


def test_fit_modules_import_no_hil_and_no_scipy_until_used() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(FITS)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []
