"""The PID law is the discrete PID of docs/theory.md §pid-discrete, sample for sample.

Åström & Hägglund (1995), Åström & Wittenmark (1997): precompute bi = K h/Ti, ad = Td/(Td + N h),
bd = K Td N/(Td + N h), ao = h/Tt; each sample P = K (b r - y), D = ad D + bd ((c r - y) - (c r_old -
y_old)), v = P + I + D + u_ff, u = sat(v), then I += bi (r - y) + ao (u - v) (tracking), or bi (r - y)
unless saturated with the increment pushing outward (clamping), or bi (r - y) (none). The equations
are written out here independently and run against the law on random settings and random signals;
the bumpless parameter changes keep v continuous (Åström & Hägglund 1995, §3.5).
"""

from __future__ import annotations

import math
import random
from typing import Any

import pytest

from controller.laws.base import Measurement
from controller.laws.pid import PID


def meas(y: float, v: float = 0.0, applied: float = 0.0) -> Measurement:
    return Measurement(t=0.0, position=y, velocity=v, applied_torque=applied, saturated=False)


class TextbookPID:
    def __init__(self, h, K, Ti, Td, N, b, c, aw, Tt, lo, hi, u_ff, velocity_derivative=False):
        self.h, self.K, self.Td, self.b, self.c, self.aw, self.lo, self.hi, self.u_ff = (
            h,
            K,
            Td,
            b,
            c,
            aw,
            lo,
            hi,
            u_ff,
        )
        self.bi = K * h / Ti if math.isfinite(Ti) else 0.0
        self.ad = Td / (Td + N * h) if math.isfinite(N) else 0.0
        self.bd = K * Td * N / (Td + N * h) if math.isfinite(N) else K * Td / h
        self.ao = h / Tt if math.isfinite(Ti) else 0.0
        self.velocity_derivative = velocity_derivative
        self.I = self.D = 0.0
        self.old: tuple[float, float] | None = None
        self.integral = math.isfinite(Ti)

    def update(self, r: float, y: float, vel: float) -> float:
        r_old, y_old = self.old if self.old is not None else (r, y)
        P = self.K * (self.b * r - y)
        if self.velocity_derivative:
            self.D = self.K * self.Td * (self.c * (r - r_old) / self.h - vel)
        else:
            self.D = self.ad * self.D + self.bd * ((self.c * r - y) - (self.c * r_old - y_old))
        v = P + self.I + self.D + self.u_ff
        u = min(max(v, self.lo), self.hi)
        inc = self.bi * (r - y)
        if self.integral:
            if self.aw == "tracking":
                self.I += inc + self.ao * (u - v)
            elif self.aw == "clamping":
                pushing_out = (u != v) and (math.copysign(1, inc) == math.copysign(1, v - u)) and inc != 0
                if not pushing_out:
                    self.I += inc
            else:
                self.I += inc
        self.old = (r, y)
        return u


@pytest.mark.parametrize("seed", range(12))
def test_the_law_is_the_textbook_difference_equations(seed: int) -> None:
    rng = random.Random(seed)
    h = rng.choice([0.001, 0.01, 0.02])
    K = rng.uniform(0.5, 5.0) * rng.choice([1, -1] if seed % 4 == 3 else [1])
    Ti = rng.choice([math.inf, rng.uniform(0.05, 2.0)])
    Td = rng.choice([0.0, rng.uniform(0.01, 0.3)])
    N = rng.choice([math.inf, rng.uniform(3.0, 20.0)])
    b, c = rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)
    aw = ("none", "tracking", "clamping")[seed % 3]
    Tt = rng.uniform(0.05, 1.0)
    lim = rng.uniform(0.3, 2.0)
    lo, hi = (-lim, lim) if aw != "none" else (-math.inf, math.inf)
    u_ff = rng.uniform(-0.5, 0.5)
    derivative = "velocity" if seed % 5 == 4 else "filter"
    kwargs: dict[str, Any] = {"antiwindup": aw, "u_ff": u_ff, "derivative": derivative}
    if aw != "none":
        kwargs |= {"Tt": Tt, "source": "model", "u_min": lo, "u_max": hi}
    law = PID(h, K, Ti, Td, N, b, c, **kwargs)
    ref = TextbookPID(h, K, Ti, Td, N, b, c, aw, Tt, lo, hi, u_ff, derivative == "velocity")
    y = 0.0
    for k in range(300):
        r = 1.0 if k < 150 else -0.5
        y += rng.uniform(-0.02, 0.03)
        vel = rng.uniform(-1, 1)
        I_before = ref.I  # the law finishes the previous sample's integration at the next one
        got = law.update(r, meas(y, vel))
        want = ref.update(r, y, vel)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (k, aw, derivative)
        assert pytest.approx(I_before, rel=1e-9, abs=1e-12) == law.I
    sig = law.signals()
    assert sig["v"] == pytest.approx(sig["P"] + sig["I"] + sig["D"] + sig["u_ff"])
    assert sig["e"] == pytest.approx(r - y)
    assert law.saturated == (sig["u"] != sig["v"])


def test_the_applied_torque_is_what_tracking_sees_by_default() -> None:
    # source = applied: u in I += ao (u - v) is the drive's applied torque, not the law's model
    h, K, Ti, Tt = 0.01, 2.0, 0.5, 0.2
    law = PID(h, K, Ti, antiwindup="tracking", Tt=Tt, u_min=-1.0, u_max=1.0)
    u0 = law.update(1.0, meas(0.0))
    v0 = law.signals()["v"]
    law.update(1.0, meas(0.0, applied=0.25))  # the drive applied 0.25 of the command
    assert pytest.approx(K * h / Ti * 1.0 + h / Tt * (0.25 - v0)) == law.I
    assert u0 == 1.0


def test_gain_and_weight_changes_are_bumpless() -> None:
    h = 0.01
    law = PID(h, 2.0, 0.5, 0.05, 10.0, b=0.5)
    for _ in range(20):
        law.update(1.0, meas(0.2))
    v_before = law.signals()["v"]
    law.set_K(3.0)
    law.set_b(0.8)
    u = law.update(1.0, meas(0.2))  # the same r and y: v changes only by one integration step
    step = 2.0 * h / 0.5 * 0.8  # the last increment, at the old K
    assert u == pytest.approx(v_before + step, rel=1e-9)
    assert law.K == 3.0 and law.b == 0.8
    # Ti, Td, N and Tt take effect in the coefficients
    law.set_Ti(0.25)
    assert law.bi == pytest.approx(3.0 * h / 0.25)
    law.set_Td(0.1, N=5.0)
    assert (law.ad, law.bd) == (pytest.approx(0.1 / (0.1 + 5 * h)), pytest.approx(3.0 * 0.1 * 5 / (0.1 + 5 * h)))
    law.set_Td(0.2)
    assert law.N == 5.0 and law.ad == pytest.approx(0.2 / (0.2 + 5 * h))
    law.set_Tt(0.4)
    assert law.ao == pytest.approx(h / 0.4)
    law.set_limits(-0.1, 0.1)
    assert (law.u_min, law.u_max) == (-0.1, 0.1)
    # before any sample a gain change has nothing to carry over
    fresh = PID(h, 2.0, 0.5)
    fresh.set_K(4.0)
    fresh.set_b(0.3)
    assert fresh.I == 0.0


def test_no_integrator_no_tracking() -> None:
    law = PID(0.01, 2.0, antiwindup="tracking", Tt=0.1, source="model", u_min=-1.0, u_max=1.0)
    assert law.ao == 0.0 and not law.has_integral
    for _ in range(50):
        law.update(10.0, meas(0.0))
    assert law.I == 0.0


def test_velocity_feedback_uses_the_measured_velocity() -> None:
    law = PID(0.01, 2.0, feedback="velocity")
    assert law.update(1.0, meas(5.0, v=0.25)) == pytest.approx(2.0 * 0.75)


def test_hold_skips_the_pending_increment() -> None:
    h, K, Ti = 0.01, 1.0, 0.1
    law = PID(h, K, Ti)
    law.update(1.0, meas(0.0))
    law.update(1.0, meas(0.0), hold=True)
    assert law.I == 0.0
    law.update(1.0, meas(0.0))
    assert pytest.approx(K * h / Ti) == law.I
    # u_track overrides the source: tracking from the realised value given by a cascade
    law = PID(h, K, Ti, antiwindup="tracking", Tt=0.5, source="model", u_min=-1.0, u_max=1.0)
    law.update(5.0, meas(0.0))
    v0 = law.signals()["v"]
    law.update(5.0, meas(0.0), u_track=0.5)
    assert pytest.approx(K * h / Ti * 5.0 + h / 0.5 * (0.5 - v0)) == law.I
    law.reset()
    assert law.I == 0.0 and law.D == 0.0 and law.signals()["v"] == 0.0


def test_signal_values_are_the_signals_of_the_sample() -> None:
    """The controller's row takes a law's signals as values: PID hands its own tuple in the order of
    signals(); a name it does not report is NaN (the base class's way, for every other law)."""
    law = PID(0.01, 2.0, 0.5, 0.05, 10.0, antiwindup="clamping", source="model", u_min=-0.4, u_max=0.4)
    names = tuple(law.signals())
    assert law.signal_values(names) == (0.0,) * len(names)  # every signal from the start
    for k in range(50):
        law.update(1.0, meas(0.01 * k, 0.1))
        sig = law.signals()
        assert law.signal_values(names) == tuple(sig[n] for n in names)
        other = law.signal_values(("u", "not_a_signal", "e"))
        assert other[0] == sig["u"] and math.isnan(other[1]) and other[2] == sig["e"]
    assert law.saturated == (sig["u"] != sig["v"])
