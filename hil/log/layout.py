"""Which signals each rig process logs to Rerun, grouped into one plot per group (an entity of its
own, or columns of its side's entity for the ``SHARED_GROUPS``).

One table per process says, for every group, its series labels and the trace column each comes
from; the group names, the legend labels and the per-cycle values are all derived from it, so
they cannot drift apart. Both processes and the default blueprint take their entity paths from
here, so the controller's view (measured position) and the emulator's truth (true position,
friction) line up on the same ``cycle`` and ``sim_time`` timelines.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

# Groups whose series the layout fixes (whatever the law or friction model) share one entity per
# side and variant, ``<variant>/ctrl`` or ``<variant>/plant``: every entity costs a row id, a
# ``cycle`` and a ``sim_time`` value and a list offset per row, more than the floats of a small
# group (the demo's recording: 11 entities per variant 2.25 MB, these merged 1.39 MB). Each series
# of a shared entity is named ``"<group leaf>: <label>"`` (``"position: measured"``), which is how
# readers (hil.log.recording) find a group again; the law's and the friction model's groups vary
# in width between variants and stay entities of their own.
SHARED_GROUPS = frozenset(
    {
        "ctrl/position",
        "ctrl/velocity",
        "ctrl/torque",
        "plant/position",
        "plant/velocity",
        "plant/torque",
        "plant/inputs",
        "plant/drive",
    }
)

# group -> [(series label, source)]; a source is a column of the process's trace, "timing:<col>"
# for the controller's timing trace, or None for a constant 0 (a placeholder series)
Layout = dict[str, list[tuple[str, str | None]]]


def plant_layout(friction_state: Sequence[str] = ()) -> Layout:
    return {
        "plant/position": [("true", "x"), ("measured", "x_meas"), ("anchor", "anchor")],
        "plant/velocity": [("true", "v"), ("measured", "v_meas")],
        "plant/torque": [("command", "command"), ("applied", "applied")],
        "plant/friction": [
            ("force", "friction"),
            ("external", "f_ext"),
            *[(f"state {n}", f"fs_{n}") for n in friction_state],
        ],
        "plant/inputs": [
            ("encoder noise", "noise"),
            ("load disturbance", "disturbance"),
            ("friction level", "friction_level"),
            ("temperature", "temperature"),
        ],
        "plant/drive": [
            ("state", "state"),
            ("saturated", "saturated"),
            ("fault_watchdog", "fault_watchdog"),
            ("rejected", "rejected"),
        ],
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


def blueprint_groups(
    law_signals: Sequence[str] = (), friction_state: Sequence[str] = (), realtime: bool = False
) -> dict[str, list[str]]:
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


def row_reader(layout: Layout, trace, timing=None) -> Callable[[int], tuple[float, ...]]:
    """``read(r)``: :func:`row_values` of row r with the groups side by side in one tuple (what
    ``RigRecorder.append_row`` takes), read through the traces' row readers: the loop's path."""
    sources = [src for series in layout.values() for _, src in series]
    own = [s for s in sources if s is not None and not s.startswith("timing:")]
    timed = [s[7:] for s in sources if s is not None and s.startswith("timing:")]
    parts, i, j = [], 0, 0
    for s in sources:
        if s is None:
            parts.append("0.0")
        elif not s.startswith("timing:"):
            parts.append(f"t[{i}]")
            i += 1
        else:
            parts.append(f"g[{j}]" if timing is not None else "nan")
            j += 1
    src = "def read(r):\n    t = read_own(r)\n"
    if timing is not None and timed:
        src += "    g = read_timing(r)\n"
    src += f"    return ({', '.join(parts)},)\n"
    namespace: dict = {
        "read_own": trace.reader(own),
        "read_timing": timing.reader(timed) if timing is not None and timed else None,
        "nan": math.nan,
        "__builtins__": {},
    }
    exec(compile(src, "<layout row reader>", "exec"), namespace)
    return namespace["read"]


def plant_row(tr, r: int, friction_state: Sequence[str]) -> list[tuple[float, ...]]:
    return row_values(plant_layout(friction_state), tr, r)


def controller_row(tr, timing, r: int, law_signals: Sequence[str], realtime: bool) -> list[tuple[float, ...]]:
    return row_values(controller_layout(law_signals, realtime), tr, r, timing)


# -- what one sees first: the lecture's figures of each experiment ---------------------------------
@dataclass(frozen=True)
class LectureView:
    """One plot of the viewer's first tab: ``series`` of ``group`` for every variant overlaid, and
    ``reference`` (a series of the same group) once, from the first variant, as every variant
    follows the same one. ``legend``: the corner where the legend covers the least data."""

    title: str
    group: str
    series: tuple[str, ...]
    reference: str | None = None
    legend: str = "RightBottom"
    reference_group: str | None = None  # where ``reference`` lives, when not in ``group``


def lecture_views(experiment: str | None, signal: str = "position") -> list[LectureView]:
    """The few plots that matter first, per experiment (Åström and Hägglund 1995 for windup; Canudas
    de Wit et al. 1995 for stick-slip and the Stribeck curve; Olsson and Åström 1996 for hunting)."""
    step = [
        LectureView("output y and reference r", "ctrl/position", ("measured",), "reference"),
        LectureView("controller output v", "ctrl/torque", ("command",), legend="RightTop"),
        LectureView("actuator output u", "ctrl/torque", ("applied",), legend="RightTop"),
    ]
    if experiment == "control_hunting":
        return [
            LectureView("position y and reference r", "ctrl/position", ("measured",), "reference"),
            LectureView("control signal u", "ctrl/torque", ("command",), legend="RightTop"),
            LectureView("friction force", "plant/friction", ("force",), legend="RightTop"),
        ]
    if experiment == "friction_stickslip":
        return [
            LectureView("velocity", "plant/velocity", ("true",), legend="RightTop"),
            LectureView("spring force", "plant/friction", ("external",), legend="RightBottom"),
            LectureView("friction force", "plant/friction", ("force",), legend="RightBottom"),
        ]
    if signal == "velocity":
        return [
            # the controller logs its reference with the position group, whatever it controls
            LectureView(
                "velocity and reference",
                "ctrl/velocity",
                ("measured",),
                "reference",
                "RightTop",
                reference_group="ctrl/position",
            ),
            LectureView("applied force", "ctrl/torque", ("applied",), legend="RightTop"),
            LectureView("friction force", "plant/friction", ("force",), legend="RightTop"),
        ]
    return step
