"""Small shared helpers of the control laws: output limits, saturation, sign with deadband, deadzone.

Errors name the parameter and the bad value, so a wrong gain is found without a debugger.
"""

from __future__ import annotations

from controller.laws.params import number

#: the spec of an output limit (u_min, u_max): a number, infinite allowed
LIMIT = number("N or Nm", "output limit of the law (and of its saturation model)", allow_inf=True)


def check_limits(u_min: float, u_max: float) -> tuple[float, float]:
    """(u_min, u_max) as floats, each a number (infinite allowed) and u_min < u_max."""
    u_min = LIMIT.check("u_min", u_min)
    u_max = LIMIT.check("u_max", u_max)
    if not u_min < u_max:
        raise ValueError(f"u_min: must be < u_max = {u_max!r}, got {u_min!r}")
    return u_min, u_max


def sat(v: float, lo: float, hi: float) -> float:
    """Clip v to [lo, hi]; returns v itself (bit for bit) inside the limits."""
    if v > hi:
        return hi
    if v < lo:
        return lo
    return v


def sign(x: float, deadband: float = 0.0) -> float:
    """sgn(x) with sgn = 0 for |x| <= deadband (and for x == 0)."""
    if x > deadband:
        return 1.0
    if x < -deadband:
        return -1.0
    return 0.0


def deadzone(x: float, eta: float) -> float:
    """The deadzone map of docs/theory.md §comp-deadzone: 0 inside [-eta, eta], shifted by eta outside
    (x itself for eta = 0)."""
    if x > eta:
        return x - eta
    if x < -eta:
        return x + eta
    return 0.0
