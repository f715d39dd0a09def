"""Small shared helpers of the control laws: argument checks, saturation, sign with deadband.

Errors name the parameter and the bad value, so a wrong gain is found without a debugger.
"""

from __future__ import annotations

import math


def check_number(name: str, value: float, *, min: float | None = None, min_exclusive: bool = False,
                 allow_inf: bool = False) -> float:
    """``value`` as float; ValueError naming ``name`` if it is NaN, infinite or too small."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if min is not None and (value < min or (min_exclusive and value == min)):
        raise ValueError(f"{name}: must be {'>' if min_exclusive else '>='} {min:g}, got {value!r}")
    return value


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def check_limits(u_min: float, u_max: float) -> tuple[float, float]:
    u_min = check_number("u_min", u_min, allow_inf=True)
    u_max = check_number("u_max", u_max, allow_inf=True)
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
    """The deadzone map of C.7: 0 inside [-eta, eta], shifted by eta outside (x itself for eta = 0)."""
    if x > eta:
        return x - eta
    if x < -eta:
        return x + eta
    return 0.0
