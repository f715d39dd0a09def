"""Dahl and Bliman-Sorine: rate independence, no stiction, spring-like reversal, analytic F(x)/F(s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.friction import (
    BlimanSorine1,
    BlimanSorine1Params,
    BlimanSorine2,
    BlimanSorine2Params,
    Dahl,
    DahlParams,
)
from plant_emulator.friction.experiments import simulate_force, simulate_velocity


def paired_path(rng: np.random.Generator, n_pairs: int, scale: float) -> np.ndarray:
    """A velocity history with reversals, constant over pairs of steps (so 2x speed is representable)."""
    segments = rng.normal(0.0, scale, n_pairs // 50).repeat(50)
    return np.repeat(segments, 2)


@pytest.mark.parametrize("alpha", [1.0, 2.0, 0.5])
def test_dahl_is_rate_independent(alpha: float) -> None:
    dt = 1e-3
    vel = paired_path(np.random.default_rng(1), 4000, 2e-5)
    slow = simulate_velocity(Dahl(DahlParams(alpha=alpha)), vel, dt=dt)
    fast = simulate_velocity(Dahl(DahlParams(alpha=alpha)), 2.0 * vel[::2], dt=dt)  # same path, 2x speed
    np.testing.assert_allclose(fast.x, slow.x[::2], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(fast.F[1:], slow.F[2::2], rtol=1e-9, atol=1e-12)
    # and a different step size along the same path
    fine = simulate_velocity(Dahl(DahlParams(alpha=alpha)), np.repeat(vel, 5), dt=dt / 5)
    np.testing.assert_allclose(fine.F[5::5], slow.F[1:], rtol=1e-9, atol=1e-12)


def test_dahl_loading_curve_and_reversal_stiffness() -> None:
    p = DahlParams(sigma=1e5, Fc=1.0)
    tr = simulate_velocity(Dahl(p), np.full(2000, 1e-5), dt=1e-3)
    expected = p.Fc * (1.0 - np.exp(-p.sigma * tr.x[1:] / p.Fc))
    np.testing.assert_allclose(tr.F[1:], expected, rtol=1e-10)
    # near F = 0, dF/dx = sigma; at a reversal from F = Fc the slope is 2 sigma (alpha = 1)
    assert (tr.F[1] / tr.x[1]) == pytest.approx(p.sigma, rel=1e-3)
    m = Dahl(p)
    m.reset(1.0)
    _, F = m.step(-1e-9, 0.0, math.inf, 1e-3)
    assert (F - p.Fc) / -1e-12 == pytest.approx(2 * p.sigma, rel=1e-3)


@pytest.mark.parametrize("alpha", [1.0, 2.0, 0.5])
def test_dahl_has_no_stiction_and_stays_bounded(alpha: float) -> None:
    p = DahlParams(alpha=alpha)
    rng = np.random.default_rng(5)
    m = Dahl(p)
    v = 0.0
    for _ in range(20000):
        v, F = m.step(v, float(rng.normal(0, 3)), 1.0, float(rng.uniform(1e-5, 3e-3)))
        assert abs(F) <= p.Fc * (1 + 1e-12)
    # a steady push just above Fc keeps accelerating: there is no break-away peak to overcome
    tr = simulate_force(Dahl(p), lambda t: 1.05 * p.Fc, t_end=2.0, dt=1e-3)
    assert np.max(np.abs(tr.F)) <= p.Fc
    assert tr.v[-1] > 0.05


def test_bliman_sorine_first_order_is_dahl() -> None:
    bs = BlimanSorine1(BlimanSorine1Params(f1=1.2, eps_f=2e-5))
    dahl = Dahl(DahlParams(sigma=1.2 / 2e-5, Fc=1.2))
    vel = paired_path(np.random.default_rng(2), 3000, 3e-5)
    np.testing.assert_allclose(
        simulate_velocity(bs, vel, dt=1e-3).F, simulate_velocity(dahl, vel, dt=1e-3).F, rtol=1e-9, atol=1e-12
    )


@pytest.mark.parametrize("speed", [1e-4, 1e-3, 3e-2])
def test_bliman_sorine_F_of_s_does_not_depend_on_velocity(speed: float) -> None:
    p = BlimanSorine2Params()
    dt = 1e-3
    n = math.ceil(8 * p.eps_f / (speed * dt))
    tr = simulate_velocity(BlimanSorine2(p), np.full(n, speed), dt=dt)
    s = tr.x[1:]
    expected = p.f1 * (1 - np.exp(-s / (p.eta * p.eps_f))) - p.f2 * (1 - np.exp(-s / p.eps_f))
    np.testing.assert_allclose(tr.F[1:], expected, rtol=1e-9, atol=1e-12)


def test_bliman_sorine_second_order_peaks_then_settles() -> None:
    p = BlimanSorine2Params(f1=1.5, f2=0.5, eps_f=1e-4, eta=0.05)
    tr = simulate_velocity(BlimanSorine2(p), np.full(20000, 1e-4), dt=1e-3)  # 20 eps_f of travel
    i = int(np.argmax(tr.F))
    assert tr.F[i] > (p.f1 - p.f2) * 1.2  # a stiction-like peak in distance
    assert tr.x[i] < 5 * p.eps_f
    assert tr.F[-1] == pytest.approx(p.f1 - p.f2, rel=1e-6)
    # the same path traversed 10x faster peaks at the same place with the same value
    fast = simulate_velocity(BlimanSorine2(p), np.full(2000, 1e-3), dt=1e-3)
    j = int(np.argmax(fast.F))
    assert fast.F[j] == pytest.approx(tr.F[i], rel=1e-3)
