"""Pure math never imports the bus, the clock or Rerun (checked in a fresh interpreter)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PURE = (
    "hil.wire.frames",
    "hil.wire.profile",
    "plant_emulator.drive",
    "plant_emulator.mechanics",
    "plant_emulator.friction",
    "controller.laws",
    "controller.reference",
    "hil.metrics",
    "hil.config",
)
# third-party bus/logging packages, and the rig's own bus, codec and clock modules
FORBIDDEN = ("can", "cantools", "rerun", "hil.wire.profiles", "hil.wire.codec", "hil.bus.unixcan", "hil.clock")

# For each pure module, which forbidden modules appeared in sys.modules after importing it (so a
# failure names the culprit, not just the symptom).
_PROBE = """
import importlib, json, sys
pure, forbidden = json.loads(sys.argv[1]), json.loads(sys.argv[2])
def bad():
    return sorted(m for m in sys.modules if any(m == f or m.startswith(f + ".") for f in forbidden))
out = {"before": bad()}
for name in pure:
    importlib.import_module(name)
    out[name] = bad()
print(json.dumps(out))
"""


def test_pure_modules_import_no_bus_clock_or_rerun() -> None:
    # a fresh interpreter: this pytest process has long imported can/cantools via other tests
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(PURE), json.dumps(FORBIDDEN)],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    assert seen["before"] == []
    culprits: dict[str, list[str]] = {}
    already: set[str] = set()
    for name in PURE:
        new = [m for m in seen[name] if m not in already]
        if new:
            culprits[name] = new
        already.update(seen[name])
    assert culprits == {}, f"pure modules pulled in bus/clock/Rerun modules: {culprits}"
