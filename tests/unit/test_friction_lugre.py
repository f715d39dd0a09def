"""LuGre: steady state, pre-sliding spring, z bound, Dahl limit, frictional lag, break-away vs force
rate, and accuracy of the exp-z fixed step against a stiff variable-step reference (scipy Radau)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from plant_emulator.friction import Dahl, DahlParams, LuGre, LuGreParams
from plant_emulator.friction.experiments import (
    breakaway_force,
    frictional_lag,
    loop_area,
    presliding_force_profile,
    simulate_force,
    simulate_spring_pull,
    simulate_velocity,
    slip_onsets,
    steady_state_sweep,
)
from plant_emulator.friction.reference import (
    lugre_spring_pull_explicit_euler,
    lugre_spring_pull_reference,
)
from plant_emulator.friction.stability import check_step, max_stable_step

P = LuGreParams()  # Table I of the 1995 paper


def stribeck(v: float, p: LuGreParams = P) -> float:
    g = p.Fc + (p.Fs - p.Fc) * math.exp(-(abs(v / p.vs) ** p.d))
    return math.copysign(g, v) + p.sigma2 * v


VELOCITIES = [5e-4, 1e-3, 2e-3, 1e-2, 0.1, 1.0]


def test_steady_state_force_is_the_stribeck_curve_and_odd() -> None:
    m = LuGre()
    for v in VELOCITIES:
        assert m.steady_state_force(v) == pytest.approx(stribeck(v), rel=1e-12)
        assert m.steady_state_force(-v) == -m.steady_state_force(v)


def test_simulated_sliding_settles_on_the_stribeck_curve() -> None:
    vel = np.array([-v for v in VELOCITIES] + VELOCITIES)
    for dt in (1e-3, 1e-4):
        F = steady_state_sweep(LuGre(), vel, dt=dt, distance=2e-3)
        np.testing.assert_allclose(F, [stribeck(v) for v in vel], rtol=1e-9)


def test_stribeck_exponent_and_reset_to_steady_state() -> None:
    p = LuGreParams(d=1.0, vs=0.01)
    m = LuGre(p)
    m.reset(0.02)
    _, force = m.step(0.02, 0.0, math.inf, 1e-3)
    assert force == pytest.approx(stribeck(0.02, p), rel=1e-12)
    assert m.state()["z"] == pytest.approx(p.g(0.02) / p.sigma0, rel=1e-12)


def test_presliding_is_a_spring_of_stiffness_sigma0() -> None:
    # slowly applied small force: x ~ F / sigma0, and exactly the quasi-static loading curve
    # x = -(Fs/sigma0) ln(1 - F/Fs) (dz/dt = v (1 - sigma0 z / Fs) for small v > 0)
    for f in (0.01, 0.1):
        tr = simulate_force(LuGre(), lambda t, f=f: f * min(t, 1.0), t_end=2.0, dt=1e-3)
        quasi_static = -(P.Fs / P.sigma0) * math.log(1.0 - f / P.Fs)
        assert tr.x[-1] == pytest.approx(quasi_static, rel=2e-3)
        if f <= 0.01 * P.Fs:  # well below Fs: a linear spring
            assert tr.x[-1] == pytest.approx(f / P.sigma0, rel=0.01)
        assert abs(tr.v[-1]) < 1e-6


def test_presliding_hysteresis_creep_and_permanent_displacement() -> None:
    tr = simulate_force(LuGre(), presliding_force_profile, t_end=60.0, dt=1e-3)
    at = {t: round(t / 1e-3) for t in (10.0, 15.0, 25.0, 35.0, 40.0, 50.0, 60.0)}
    x = {t: tr.x[i] for t, i in at.items()}
    quasi_static = -(P.Fs / P.sigma0) * math.log(1.0 - 0.95)
    assert x[10.0] == pytest.approx(quasi_static, rel=0.01)
    assert x[15.0] > x[10.0]  # creep while holding below Fs (known LuGre drift)
    assert x[40.0] < x[35.0]  # ... in both directions
    assert x[25.0] > 0.5 * x[10.0]  # back at u = 0: a permanent displacement remains
    assert x[50.0] < x[25.0] - 0.5 * x[10.0]  # hysteresis: u = 0 from the other side differs
    assert np.max(np.abs(tr.v)) < 1e-3  # never slides: pre-sliding only


def test_step_rejects_bad_mass_and_step() -> None:
    for bad in (
        {"mass": 0.0, "dt": 1e-3},
        {"mass": -1.0, "dt": 1e-3},
        {"mass": 1.0, "dt": 0.0},
        {"mass": math.nan, "dt": 1e-3},
    ):
        with pytest.raises(ValueError, match="mass" if bad["dt"] > 0 else "dt"):
            LuGre().step(0.0, 1.0, **bad)


def test_linearised_stuck_dynamics_frequency() -> None:
    # m x'' + (sigma1 + sigma2) x' + sigma0 x = u: small step response rings at the damped frequency
    tr = simulate_force(LuGre(), lambda t: 0.01, t_end=0.1, dt=1e-5)
    w0 = math.sqrt(P.sigma0)
    zeta = (P.sigma1 + P.sigma2) / (2 * w0)
    t_peak = math.pi / (w0 * math.sqrt(1 - zeta * zeta))
    i_peak = int(np.argmax(tr.x))
    assert tr.t[i_peak] == pytest.approx(t_peak, rel=0.01)
    assert tr.x[i_peak] / tr.x[-1] - 1 == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=0.02)


def test_z_stays_within_fs_over_sigma0_under_random_inputs() -> None:
    rng = np.random.default_rng(7)
    for p in (P, LuGreParams(d=1.0, vd=0.01, Fs=3.0)):
        m = LuGre(p)
        bound = p.Fs / p.sigma0
        v = 0.0
        for _ in range(20000):
            dt = float(rng.uniform(1e-5, 5e-3))
            f = float(rng.normal(0.0, 3.0))
            v, _ = m.step(v, f, float(rng.uniform(0.1, 3.0)), dt)
            if rng.random() < 0.01:
                v = float(rng.normal(0.0, 1.0))  # arbitrary jumps in velocity too
            assert abs(m.state()["z"]) <= bound * (1 + 1e-12)


def test_lugre_without_damping_and_stribeck_is_dahl() -> None:
    lugre = LuGre(LuGreParams(sigma1=0.0, sigma2=0.0, Fs=1.0, Fc=1.0))
    dahl = Dahl(DahlParams(sigma=1e5, Fc=1.0, alpha=1.0))
    rng = np.random.default_rng(3)
    vel = np.cumsum(rng.normal(0, 2e-4, 5000))
    a = simulate_velocity(lugre, vel, dt=1e-3)
    b = simulate_velocity(dahl, vel, dt=1e-3)
    np.testing.assert_allclose(a.F, b.F, rtol=1e-9, atol=1e-12)
    # and also with the mass in the loop
    ta = simulate_force(lugre, lambda t: 1.2 * math.sin(3 * t), t_end=5.0, dt=1e-3)
    tb = simulate_force(dahl, lambda t: 1.2 * math.sin(3 * t), t_end=5.0, dt=1e-3)
    np.testing.assert_allclose(ta.x, tb.x, rtol=1e-8, atol=1e-12)


def test_frictional_lag_loops_are_clockwise_and_widen_with_frequency() -> None:
    areas = []
    for w in (1.0, 5.0, 10.0, 25.0):
        v, F = frictional_lag(LuGre(), v0=1.5e-3, a=1e-3, w=w, dt=1e-4)
        areas.append(loop_area(v, F))
        rising = np.gradient(v) > 0
        near = np.abs(v - 1.5e-3) < 1e-4  # same velocity, on both branches
        assert F[near & rising].mean() > F[near & ~rising].mean()  # higher while accelerating
    assert all(a < 0 for a in areas)  # clockwise in (v, F)
    assert all(abs(b) > abs(a) for a, b in itertools.pairwise(areas))


def test_breakaway_force_falls_as_the_force_rate_rises() -> None:
    rates = [0.1, 1.0, 10.0, 50.0]
    forces = [breakaway_force(LuGre(), r, dt=1e-4, v_detect=P.vs) for r in rates]
    assert all(b < a for a, b in itertools.pairwise(forces))
    assert forces[0] == pytest.approx(P.Fs, rel=0.02)  # slow loading: about Fs
    assert all(f <= P.Fs * 1.001 for f in forces)


# --- accuracy against the stiff reference ---------------------------------------------------------

T_END = 20.0


@pytest.fixture(scope="module")
def radau() -> dict[str, np.ndarray]:
    return lugre_spring_pull_reference(P, np.arange(round(T_END / 1e-3) + 1) * 1e-3)


@pytest.mark.parametrize(("dt", "time_tol", "x_tol"), [(1e-3, 3e-3, 5e-4), (1e-4, 3e-4, 5e-5)])
def test_stick_slip_matches_radau_reference(radau, dt: float, time_tol: float, x_tol: float) -> None:
    tr = simulate_spring_pull(LuGre(), dt=dt, t_end=T_END)
    ref_on = slip_onsets(radau["t"], radau["v"], 0.01)
    sim_on = slip_onsets(tr.t, tr.v, 0.01)
    assert len(ref_on) >= 2 and len(sim_on) == len(ref_on)
    np.testing.assert_allclose(sim_on, ref_on, atol=time_tol)
    stride = round(1e-3 / dt)
    x = tr.x[::stride]
    assert np.max(np.abs(x - radau["x"])) < x_tol  # error O(dt): the spring force is held per step
    assert np.max(tr.v) == pytest.approx(np.max(radau["v"]), rel=0.01)


def _sign_changes_after(tr, t0: float = 1.0) -> int:
    v = tr.v[tr.t > t0]
    v = v[np.abs(v) > 1e-5]
    return int(np.sum(np.diff(np.sign(v)) != 0))


def test_explicit_euler_diverges_at_1khz_where_exp_z_does_not(radau) -> None:
    x_euler = lugre_spring_pull_explicit_euler(P, dt=1e-3, t_end=T_END)
    assert not np.all(np.isfinite(x_euler))
    tr = simulate_spring_pull(LuGre(), dt=1e-3, t_end=T_END)
    # not just bounded: the same motion as the reference (a fake oscillation would also stay < 1 m/s)
    assert len(slip_onsets(tr.t, tr.v, 0.01)) == len(slip_onsets(radau["t"], radau["v"], 0.01))
    assert tr.v.min() > -7e-4
    assert _sign_changes_after(tr) <= 2 * max(1, _sign_changes_after_ref(radau))
    assert check_step(LuGre(), 1.0, 1e-3) is None


def _sign_changes_after_ref(radau) -> int:
    v = radau["v"][radau["t"] > 1.0]
    v = v[np.abs(v) > 1e-5]
    return int(np.sum(np.diff(np.sign(v)) != 0))


def test_exp_z_stays_right_up_to_its_stable_step(radau) -> None:
    h = max_stable_step(LuGre(), 1.0)  # ~2 ms: the scheme's limit on a unit mass, with margin
    tr = simulate_spring_pull(LuGre(), dt=h, t_end=T_END)
    assert len(slip_onsets(tr.t, tr.v, 0.01)) == len(slip_onsets(radau["t"], radau["v"], 0.01))
    assert tr.v.min() > -7e-4
    assert _sign_changes_after(tr) <= 2 * max(1, _sign_changes_after_ref(radau))
    bad = simulate_spring_pull(LuGre(), dt=3 * h, t_end=T_END)  # past the limit: it rings
    assert _sign_changes_after(bad) > 10 * max(1, _sign_changes_after_ref(radau))
