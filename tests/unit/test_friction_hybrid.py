"""Armstrong seven-parameter model, reset integrator and bristle model."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from plant_emulator.friction import (
    Armstrong,
    ArmstrongParams,
    Bristle,
    BristleParams,
    ResetIntegrator,
    ResetIntegratorParams,
)
from plant_emulator.friction.experiments import simulate_velocity


def armstrong_breakaway(p: ArmstrongParams, t_hold: float, rate: float, dt: float) -> tuple[float, float]:
    """Hold at rest with no force for t_hold, then ramp; returns (applied force, dwell time) at break."""
    m = Armstrong(p)
    v = 0.0
    t = 0.0
    while True:
        u = rate * max(0.0, t - t_hold)
        dwell = m.state()["t_dwell"] + dt
        v, _ = m.step(v, u, 1.0, dt)
        t += dt
        if not m.state()["stuck"]:
            return u, dwell
        assert t < t_hold + 10 / rate


def test_armstrong_breakaway_rises_with_dwell_time() -> None:
    p = ArmstrongParams(Fc=1.0, Fs_inf=0.8, gamma=0.5)
    forces = []
    for t_hold in (0.05, 0.3, 1.0, 4.0):
        u, td = armstrong_breakaway(p, t_hold, rate=2.0, dt=1e-4)
        expected = p.Fc + p.Fs_inf * td / (td + p.gamma)  # Fs_a = 0 after reset
        assert u == pytest.approx(expected, abs=0.01)
        forces.append(u)
    assert all(b > a for a, b in itertools.pairwise(forces))


def test_armstrong_sticks_and_restarts_from_last_stribeck_level() -> None:
    p = ArmstrongParams(Fc=1.0, Fs_inf=0.8, gamma=0.5, tauL=0.0)
    m = Armstrong(p)
    v = 0.0
    for _ in range(3000):  # long dwell, then push through break-away
        v, _ = m.step(v, 0.0, 1.0, 1e-3)
    for _ in range(200):
        v, _ = m.step(v, 2.5, 1.0, 1e-3)
    assert v > 0 and not m.state()["stuck"]
    for _ in range(5000):  # release: friction stops it exactly
        v, F = m.step(v, 0.0, 1.0, 1e-3)
    assert v == 0.0 and m.state()["stuck"]
    assert abs(F) < 1e-6
    # right after the stop the break-away level starts from Fs_a (the Stribeck term at the stop)
    assert m.breakaway_force() <= p.Fc + p.Fs_inf


def test_armstrong_frictional_memory_lags_by_tauL() -> None:
    p = ArmstrongParams(Fc=1.0, Fv=0.0, Fs_inf=0.5, vs=1e-3, tauL=0.05)
    dt, w = 1e-3, 10.0
    t = np.arange(3000) * dt
    vel = 2e-3 + 1e-3 * np.sin(w * t)
    tr = simulate_velocity(Armstrong(p), vel, dt=dt, reset_v=float(vel[0]))
    F = tr.F[1:]

    def stribeck(v: np.ndarray) -> np.ndarray:
        return p.Fc + p.Fs_inf / (1 + (v / p.vs) ** 2)

    assert np.all(np.isfinite(F))  # also before tauL of history exists
    late = t > 2 * p.tauL
    lagged = stribeck(2e-3 + 1e-3 * np.sin(w * (t - p.tauL)))
    np.testing.assert_allclose(F[late], lagged[late], rtol=1e-4)
    assert np.max(np.abs(F[late] - stribeck(vel[late]))) > 0.05  # not the instantaneous curve


def test_reset_integrator_breakaway_and_drop() -> None:
    p = ResetIntegratorParams(sigma0=1e5, sigma1=316.0, a=0.5, z0=1e-5)
    m = ResetIntegrator(p)
    dt, rate = 1e-4, 0.5
    v, forces, zs = 0.0, [], []
    for k in range(int(4.0 / rate / dt)):
        v, F = m.step(v, rate * k * dt, 1.0, dt)
        forces.append(F)
        zs.append(m.state()["z"])
    forces, zs = np.array(forces), np.array(zs)
    reset_at = int(np.argmax(np.abs(zs) >= p.z0))
    assert reset_at > 0
    F_break = np.max(forces[:reset_at])
    assert F_break == pytest.approx((1 + p.a) * p.sigma0 * p.z0, rel=0.01)
    F_slide = forces[reset_at + 1 :]
    np.testing.assert_allclose(F_slide, p.sigma0 * p.z0, rtol=1e-12)  # integrator stopped
    assert F_slide[0] / F_break == pytest.approx(1 / (1 + p.a), rel=0.01)
    assert v > 0.1


def test_bristle_is_repeatable_and_seedable() -> None:
    vel = 1e-4 * (1.0 + np.sin(np.arange(20000) * 1e-3))
    a = simulate_velocity(Bristle(), vel, dt=1e-3).F
    b = simulate_velocity(Bristle(), vel, dt=1e-3).F
    c = simulate_velocity(Bristle(BristleParams(seed=1)), vel, dt=1e-3).F
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bristle_breakaway_peak_and_sliding_level() -> None:
    p = BristleParams(n=30, sigma0=4e3, delta_s=1e-5)
    m = Bristle(p)
    tr = simulate_velocity(m, np.full(40000, 1e-4), dt=1e-3)  # 4 mm of travel, 1e-7 m per step
    peak = p.n * p.sigma0 * p.delta_s
    assert np.max(tr.F) == pytest.approx(peak, rel=0.01)  # all bristles snap together at first
    sliding = tr.F[len(tr.F) // 2 :].mean()
    assert sliding == pytest.approx(m.steady_state_force(1e-4), rel=0.15)
    assert m.state()["snaps"] > p.n * 10
    assert math.isfinite(sliding)
