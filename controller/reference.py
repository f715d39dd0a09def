"""Reference signals (and open-loop force profiles) from a scenario table.

``build_reference(section)`` returns a plain scalar function t -> r(t). Keys by ``kind``:

    constant   value = 0
    step       amplitude = 1, t0 = 0, initial = 0
    ramp       slope (required), t0 = 0, initial = 0, t1 = inf (the ramp holds its value after t1)
    sine       amplitude = 1, frequency [Hz] or omega [rad/s] (one of them), offset = 0, phase = 0 [rad]
    square     amplitude = 1, frequency [Hz] or omega [rad/s], offset = 0, duty = 0.5, t0 = 0
               (starts at offset + amplitude at t0, offset - amplitude after duty of each period)
    piecewise  times (strictly increasing), values (same length); linear in between, held outside.
               Alias: trapezoid.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable
from typing import Annotated

from plant_emulator.params import Section, checks_arguments, number

Reference = Callable[[float], float]
KINDS = ("constant", "step", "ramp", "sine", "square", "piecewise", "trapezoid")

# each parameter of a reference is declared once, on the function that makes it
Level = Annotated[float, number("m or rad", "a level of the reference")]
Time = Annotated[float, number("s", "a time")]
Omega = Annotated[float, number("rad/s", "angular frequency", gt=0)]
#: the table may give ``frequency`` [Hz] in place of ``omega``
FREQUENCY = number("Hz", "frequency (the table's alternative to omega)", gt=0)


@checks_arguments
def constant(value: Level = 0.0) -> Reference:
    return lambda t: value


@checks_arguments
def step(amplitude: Level = 1.0, t0: Time = 0.0, initial: Level = 0.0) -> Reference:
    final = initial + amplitude
    return lambda t: final if t >= t0 else initial


@checks_arguments
def ramp(
    slope: Annotated[float, number("m/s or rad/s", "slope")],
    t0: Time = 0.0,
    initial: Level = 0.0,
    t1: Annotated[float, number("s", "end of the ramp (held after)", allow_inf=True)] = math.inf,
) -> Reference:
    if not t1 > t0:
        raise ValueError(f"t1: must be > t0 = {t0!r}, got {t1!r}")

    def r(t: float) -> float:
        return initial + slope * (min(t, t1) - t0) if t > t0 else initial

    return r


@checks_arguments
def sine(
    amplitude: Level = 1.0,
    omega: Omega = 1.0,
    offset: Level = 0.0,
    phase: Annotated[float, number("rad", "phase at t = 0")] = 0.0,
) -> Reference:
    sin = math.sin
    return lambda t: offset + amplitude * sin(omega * t + phase)


@checks_arguments
def square(
    amplitude: Level = 1.0,
    omega: Omega = 1.0,
    offset: Level = 0.0,
    duty: Annotated[float, number("-", "fraction of each period at offset + amplitude")] = 0.5,
    t0: Time = 0.0,
) -> Reference:
    if not 0.0 < duty < 1.0:
        raise ValueError(f"duty: must be in (0, 1), got {duty!r}")
    if not omega > 0:
        raise ValueError(f"omega: must be > 0, got {omega!r}")
    period = 2.0 * math.pi / omega
    high, low = offset + amplitude, offset - amplitude

    def r(t: float) -> float:
        if t < t0:
            return offset
        return high if ((t - t0) % period) < duty * period else low

    return r


def piecewise(times: list[float], values: list[float]) -> Reference:
    if len(times) != len(values):
        raise ValueError(f"values: expected {len(times)} numbers (one per time), got {len(values)}")
    if len(times) < 1:
        raise ValueError("times: expected at least one point, got none")
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"times: must be strictly increasing, got {times!r}")
    ts, vs = list(times), list(values)

    def r(t: float) -> float:
        if t <= ts[0]:
            return vs[0]
        if t >= ts[-1]:
            return vs[-1]
        i = bisect.bisect_right(ts, t)
        t_a, t_b, v_a, v_b = ts[i - 1], ts[i], vs[i - 1], vs[i]
        return v_a + (v_b - v_a) * (t - t_a) / (t_b - t_a)

    return r


def _omega(section: Section) -> float:
    has_f, has_w = section.has("frequency"), section.has("omega")
    section.check(not (has_f and has_w), "frequency", "give frequency [Hz] or omega [rad/s], not both")
    if has_w:
        return section.arg(sine, "omega")
    return 2.0 * math.pi * section.value("frequency", FREQUENCY, 1.0)


def build_reference(section: Section) -> Reference:
    """The reference t -> r(t) described by ``section`` (keys in the module docstring)."""
    kind = section.choice("kind", KINDS)
    if kind in ("sine", "square"):
        ref = section.build(sine if kind == "sine" else square, omega=_omega(section))
    elif kind in ("piecewise", "trapezoid"):
        times = section.numbers("times", min_length=1)
        ref = section.build(piecewise, times=times, values=section.numbers("values", length=len(times)))
    else:
        ref = section.build({"constant": constant, "step": step, "ramp": ramp}[kind])
    section.done()
    return ref
