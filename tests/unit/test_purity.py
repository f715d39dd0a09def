"""Pure math never imports the bus, the clock or Rerun, and the friction models and control laws import
nothing of ``hil`` at all (checked in a fresh interpreter)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PURE = (
    "plant_emulator.params",
    "hil.wire.frames",
    "hil.wire.profile",
    "plant_emulator.drive",
    "plant_emulator.mechanics",
    "plant_emulator.noise",
    "plant_emulator.disturbance",
    "plant_emulator.inputs",
    "plant_emulator.friction",
    "controller.laws",
    "controller.identification.laws",
    "controller.identification.programme",
    "controller.identification.fit_static",
    "controller.identification.fit_inertia",
    "controller.identification.fit_presliding",
    "controller.identification.fit_breakaway",
    "controller.reference",
    "hil.metrics",
    "hil.config",
    "hil.keyvalue",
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


# the math of the lecture, reusable without the rig: not even hil's own pure modules
MATH = ("plant_emulator.params", "plant_emulator.friction", "controller.laws", "controller.reference")
NOT_IN_MATH = ("hil", "can", "cantools", "rerun", "time", "threading", "asyncio", "sched")


def _culprits(pure: tuple[str, ...], forbidden: tuple[str, ...]) -> dict[str, list[str]]:
    """For each module of ``pure`` (imported in that order into one fresh interpreter), the forbidden
    modules that first appeared with it."""
    # a fresh interpreter: this pytest process has long imported can/cantools via other tests
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(pure), json.dumps(forbidden)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    culprits: dict[str, list[str]] = {}
    already: set[str] = set(seen["before"])
    for name in pure:
        new = [m for m in seen[name] if m not in already]
        if new:
            culprits[name] = new
        already.update(seen[name])
    return culprits


def test_pure_modules_import_no_bus_clock_or_rerun() -> None:
    assert _culprits(PURE, FORBIDDEN) == {}, "pure modules pulled in bus/clock/Rerun modules"


def test_friction_models_and_control_laws_import_nothing_of_hil() -> None:
    # "time" etc. may be loaded by the interpreter itself at start-up: only what these imports add counts
    assert _culprits(MATH, NOT_IN_MATH) == {}, "friction/laws pulled in hil, the bus, Rerun or a clock"
