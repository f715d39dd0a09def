"""The limit-cycle period is reported only from at least two full cycles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.metrics import limit_cycle

PERIOD = 7.611  # the stick-slip period of the Coulomb + static friction model (exact solution)


def _stick_slip_like(duration: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """A staircase: a steady drift plus a periodic deviation of PERIOD (sawtooth-like harmonics)."""
    t = np.arange(0.0, duration, dt)
    w = 2 * math.pi / PERIOD
    x = 0.1 * t + 0.2 * np.sin(w * t) + 0.05 * np.sin(2 * w * t + 0.3)
    return t, x


def test_period_from_enough_cycles_is_the_true_one() -> None:
    t, x = _stick_slip_like(80.0)
    amp, period = limit_cycle(t, x, window=0.5)  # 40 s: five cycles
    assert amp > 0.1
    assert period == pytest.approx(PERIOD, rel=0.01)


def test_period_from_fewer_than_two_cycles_is_left_out() -> None:
    t, x = _stick_slip_like(25.0)
    amp, period = limit_cycle(t, x, window=0.5)  # 12.5 s: 1.6 cycles, where the bias was
    assert amp > 0.1  # the oscillation is still reported
    assert math.isnan(period)


def test_a_window_of_three_cycles_suffices() -> None:
    # two full cycles between crossings need three crossings: certain from three cycles of window
    t, x = _stick_slip_like(2 * 3.05 * PERIOD)
    _, period = limit_cycle(t, x, window=0.5)
    assert not math.isnan(period)
    assert period == pytest.approx(PERIOD, rel=0.05)
