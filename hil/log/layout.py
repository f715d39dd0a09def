"""Which signals each rig process logs to Rerun, grouped into one entity (one plot) per group.

One table per process says, for every group, its series labels and the trace column each comes
from; the group names, the legend labels and the per-cycle values are all derived from it, so
they cannot drift apart. Both processes and the default blueprint take their entity paths from
here, so the controller's view (measured position) and the emulator's truth (true position,
friction) line up on the same ``cycle`` and ``sim_time`` timelines.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# group -> [(series label, source)]; a source is a column of the process's trace, "timing:<col>"
# for the controller's timing trace, or None for a constant 0 (a placeholder series)
Layout = dict[str, list[tuple[str, str | None]]]


def plant_layout(friction_state: Sequence[str] = ()) -> Layout:
    return {
        "plant/position": [("true", "x"), ("measured", "x_meas"), ("anchor", "anchor")],
        "plant/velocity": [("true", "v"), ("measured", "v_meas")],
        "plant/torque": [("command", "command"), ("applied", "applied")],
        "plant/friction": [("force", "friction"), ("external", "f_ext"),
                           *[(f"state {n}", f"fs_{n}") for n in friction_state]],
        "plant/inputs": [("encoder noise", "noise"), ("load disturbance", "disturbance"),
                         ("friction level", "friction_level"), ("temperature", "temperature")],
        "plant/drive": [("state", "state"), ("saturated", "saturated"), ("fault_watchdog", "fault_watchdog"),
                        ("rejected", "rejected")],
    }


def controller_layout(law_signals: Sequence[str] = (), realtime: bool = False) -> Layout:
    timing = ["wake_late_us", "rtt_us", "cmd_to_fb_us"] if realtime else ["rtt_us"]
    return {
        "ctrl/position": [("reference", "reference"), ("measured", "position")],
        "ctrl/velocity": [("measured", "velocity")],
        "ctrl/torque": [("command", "command"), ("applied", "applied")],
        "ctrl/law": [(n, f"law_{n}") for n in law_signals] or [("none", None)],
        "timing/controller": [(n, f"timing:{n}") for n in timing],
    }


def labels(layout: Layout) -> dict[str, list[str]]:
    return {group: [label for label, _ in series] for group, series in layout.items()}


def plant_groups(friction_state: Sequence[str] = ()) -> dict[str, list[str]]:
    return labels(plant_layout(friction_state))


def controller_groups(law_signals: Sequence[str] = (), realtime: bool = False) -> dict[str, list[str]]:
    return labels(controller_layout(law_signals, realtime))


def prefixed(prefix: str, groups: dict[str, list[str]]) -> dict[str, list[str]]:
    return {f"{prefix}/{k}" if prefix else k: v for k, v in groups.items()}


def blueprint_groups(law_signals: Sequence[str] = (), friction_state: Sequence[str] = (),
                     realtime: bool = False) -> dict[str, list[str]]:
    """Every group of both processes (without the variant prefix), for the blueprint."""
    return {**controller_groups(law_signals, realtime), **plant_groups(friction_state)}


def row_values(layout: Layout, trace, r: int, timing=None) -> list[tuple[float, ...]]:
    """The values of row r, one tuple per group in the layout's order."""
    def value(source: str | None) -> float:
        if source is None:
            return 0.0
        if source.startswith("timing:"):
            return timing.get(r, source[7:]) if timing is not None else math.nan
        return trace.get(r, source)

    return [tuple(value(src) for _, src in series) for series in layout.values()]


def plant_row(tr, r: int, friction_state: Sequence[str]) -> list[tuple[float, ...]]:
    return row_values(plant_layout(friction_state), tr, r)


def controller_row(tr, timing, r: int, law_signals: Sequence[str], realtime: bool) -> list[tuple[float, ...]]:
    return row_values(controller_layout(law_signals, realtime), tr, r, timing)
