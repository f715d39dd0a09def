"""Through the rig, the drive's reported torque is quantised by the DBC. Anti-windup that decides
"saturated?" must take that from the drive's flag: while nothing saturates, conditional integration
must equal the plain controller exactly (a comparison of u_applied with v would see the 1e-6 N
quantisation as saturation on every sample)."""

from __future__ import annotations

import tomllib

import numpy as np

from hil.run.offline import run_offline
from hil.scenario import scenarios_from_dict
from tests.rigutil import SCENARIOS


def _windup(**controller) -> dict:
    raw = tomllib.loads((SCENARIOS / "windup.toml").read_text())
    raw.pop("variant")
    raw["scenario"]["duration"] = 20.0
    raw["reference"]["amplitude"] = 0.01  # small step: the 0.1 N limit is never reached
    raw["controller"].update(controller)
    return raw


def _commands(raw: dict) -> np.ndarray:
    (scn,) = scenarios_from_dict(raw)
    res = run_offline(scn)
    assert res.plant.trace.column("saturated").max() == 0.0  # really unsaturated
    return res.controller.trace.column("command")


def test_pid_clamping_equals_plain_pid_while_unsaturated() -> None:
    plain = _commands(_windup(antiwindup="none"))
    clamped = _commands(_windup(antiwindup="clamping", source="applied"))
    np.testing.assert_array_equal(plain, clamped)


def test_cascade_conditional_integrates_while_the_inner_loop_is_unsaturated() -> None:
    raw = tomllib.loads((SCENARIOS / "control_cascade.toml").read_text())
    raw.pop("variant")
    raw["scenario"]["duration"] = 5.0
    raw["reference"] = {"kind": "step", "amplitude": 0.01}
    raw["controller"] = {
        "law": "cascade",
        "antiwindup": "conditional",
        "outer": {"K": 1.0, "Ti": 3.0},
        "inner": {"K": 4.0, "Ti": 0.5, "antiwindup": "tracking", "Tt": 0.5, "source": "applied"},
    }
    (scn,) = scenarios_from_dict(raw)
    res = run_offline(scn)
    assert res.plant.trace.column("saturated").max() == 0.0
    outer_i = res.controller.trace.column("law_outer.I")
    # the error never vanishes exactly, so an integrator that integrates changes on every sample
    assert np.count_nonzero(np.diff(outer_i)) > 0.95 * (len(outer_i) - 1)
