"""Which signals each rig process logs to Rerun, grouped into one entity (one plot) per group.

Both processes and the default blueprint take their entity paths from here, so a plot of the
controller's view (measured position) and one of the emulator's truth (true position, friction)
line up on the same ``cycle`` and ``sim_time`` timelines.
"""

from __future__ import annotations

from collections.abc import Sequence


def plant_groups(friction_state: Sequence[str] = ()) -> dict[str, list[str]]:
    return {
        "plant/position": ["true", "measured", "anchor"],
        "plant/velocity": ["true", "measured"],
        "plant/torque": ["command", "applied"],
        "plant/friction": ["force", "external", *[f"state {n}" for n in friction_state]],
        "plant/drive": ["state", "saturated", "fault_watchdog", "rejected"],
    }


def controller_groups(law_signals: Sequence[str] = (), realtime: bool = False) -> dict[str, list[str]]:
    groups = {
        "ctrl/position": ["reference", "measured"],
        "ctrl/velocity": ["measured"],
        "ctrl/torque": ["command", "applied"],
        "ctrl/law": list(law_signals) or ["none"],
    }
    if realtime:
        groups["timing/controller"] = ["wake_late_us", "rtt_us", "cmd_to_fb_us"]
    else:
        groups["timing/controller"] = ["rtt_us"]
    return groups


def prefixed(prefix: str, groups: dict[str, list[str]]) -> dict[str, list[str]]:
    return {f"{prefix}/{k}" if prefix else k: v for k, v in groups.items()}


def blueprint_groups(law_signals: Sequence[str] = (), friction_state: Sequence[str] = (),
                     realtime: bool = False) -> dict[str, list[str]]:
    """Every group of both processes (without the variant prefix), for the blueprint."""
    return {**controller_groups(law_signals, realtime), **plant_groups(friction_state)}


def plant_row(tr, r: int, friction_state: Sequence[str]) -> list[tuple[float, ...]]:
    """The values of row r of a plant trace, in the order of :func:`plant_groups`."""
    g = tr.get
    return [
        (g(r, "x"), g(r, "x_meas"), g(r, "anchor")),
        (g(r, "v"), g(r, "v_meas")),
        (g(r, "command"), g(r, "applied")),
        (g(r, "friction"), g(r, "f_ext"), *[g(r, f"fs_{n}") for n in friction_state]),
        (g(r, "state"), g(r, "saturated"), g(r, "fault_watchdog"), g(r, "rejected")),
    ]


def controller_row(tr, timing, r: int, law_signals: Sequence[str], realtime: bool
                   ) -> list[tuple[float, ...]]:
    """The values of row r of a controller trace (+ timing trace), in the order of
    :func:`controller_groups`."""
    g = tr.get
    law = tuple(g(r, f"law_{n}") for n in law_signals) or (0.0,)
    if timing is None:
        t = (float("nan"),) * (3 if realtime else 1)
    elif realtime:
        t = (timing.get(r, "wake_late_us"), timing.get(r, "rtt_us"), timing.get(r, "cmd_to_fb_us"))
    else:
        t = (timing.get(r, "rtt_us"),)
    return [
        (g(r, "reference"), g(r, "position")),
        (g(r, "velocity"),),
        (g(r, "command"), g(r, "applied")),
        law,
        t,
    ]
