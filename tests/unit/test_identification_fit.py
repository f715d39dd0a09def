"""The identification fits on synthetic data whose truth is known (pure: no bus, no runner)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.identification.fit_breakaway import measured_breakaway, predicted_breakaway
from controller.identification.fit_data import Series
from controller.identification.fit_inertia import fit_inertia
from controller.identification.fit_presliding import fit_presliding
from controller.identification.fit_static import fit_static_map, stribeck
from controller.identification.fit_stats import half_widths, lag_one_correlation, linear_fit
from controller.identification.lugre_sim import LuGreModel, simulate
from controller.identification.programme import Ramp, Step
from plant_emulator.friction.lugre import LuGre, LuGreParams

STANDARD = dict(sigma0=1e5, sigma1=math.sqrt(1e5), sigma2=0.4, Fc=1.0, Fs=1.5, vs=1e-3)


def test_linear_fit_interval_is_the_textbook_one() -> None:
    """Straight line y = a x + b: the half-width of a is t(0.975, n-2) s / sqrt(sum (x - mean x)^2)."""
    from scipy import stats

    rng = np.random.default_rng(1)
    x = np.linspace(0, 10, 50)
    y = 2.0 * x + 1.0 + rng.normal(0, 0.3, x.size)
    res = linear_fit(np.column_stack([x, np.ones_like(x)]), y, ("a", "b"), correlated=False)
    r = y - (res.values[0] * x + res.values[1])
    s = math.sqrt(float(r @ r) / (x.size - 2))
    expected = stats.t.ppf(0.975, x.size - 2) * s / math.sqrt(float(np.sum((x - x.mean()) ** 2)))
    assert res.half_widths[0] == pytest.approx(expected, rel=1e-9)


def test_correlated_residuals_widen_the_interval_by_the_ar1_factor() -> None:
    """AR(1) residuals with rho = 0.9: the variance factor (1 + rho)/(1 - rho) = 19, so about sqrt(19) wider."""
    rng = np.random.default_rng(3)
    n, rho = 4000, 0.9
    e = np.zeros(n)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal()
    A = np.column_stack([np.linspace(0, 1, n), np.ones(n)])
    white = half_widths(A, e, correlated=False)
    ar1 = half_widths(A, e, correlated=True)
    assert lag_one_correlation(e) == pytest.approx(rho, abs=0.02)
    np.testing.assert_allclose(ar1 / white, math.sqrt(19), rtol=0.15)


def test_static_map_fit_recovers_the_stribeck_parameters_and_its_intervals_cover_them() -> None:
    truth = dict(Fc=0.8, Fs=1.3, vs=2e-3, delta=1.6, sigma2=0.7)
    speeds = np.logspace(-4, -1, 12)
    v = np.concatenate([speeds, -speeds])
    rng = np.random.default_rng(7)
    F = stribeck(v, **truth) + rng.normal(0, 1e-3, v.size)
    res = fit_static_map(v, F)
    for name, value in truth.items():
        est = res.estimate(name)
        assert abs(est.value - value) < 3 * est.ci95, (name, est, value)
        assert est.ci95 < 0.05 * value, name
    # noise-free data: exact
    exact = fit_static_map(v, stribeck(v, **truth))
    np.testing.assert_allclose(exact.values, list(truth.values()), rtol=1e-6)


def _coulomb_viscous_relay(
    m: float, Fc: float, sigma2: float, dt: float = 1e-3, substeps: int = 20, late: int = 0, periods: int = 3000
):
    """A mass with Coulomb + viscous friction (exact sign logic) under a velocity relay of ±U. ``late``:
    substeps into its period a command takes effect (the previous one acts until then), as in realtime,
    where the command lands after the sample that reports it."""
    h = dt / substeps
    x = v = 0.0
    xs, vs, us = [0.0], [0.0], []
    u = 3.0
    for _ in range(periods):
        acting = us[-1] if us else u
        if u > 0 and v > 0.2:
            u = -3.0
        elif u < 0 and v < -0.2:
            u = 3.0
        us.append(u)
        for i in range(substeps):
            if i == late:
                acting = u
            F = Fc * np.sign(v) + sigma2 * v if v != 0 else max(min(acting, Fc), -Fc)
            v += h * (acting - F) / m
            x += h * v
        xs.append(x)
        vs.append(v)
    return Series(dt, np.array(xs), np.array(vs), np.array(us))


def test_inertia_fit_on_a_coulomb_viscous_axis() -> None:
    data = _coulomb_viscous_relay(m=2.5, Fc=0.7, sigma2=0.9)
    res = fit_inertia(data, min_speed=0.05)
    np.testing.assert_allclose(res.values, [2.5, 0.9, 0.7], rtol=2e-3)


def test_inertia_fit_is_unmoved_by_a_late_relay_reversal() -> None:
    """Realtime: each command acts 0.8 of a period after the sample that reports it. Over a window where
    the relay reverses, the reported impulse is then off by 2 U 0.8 dt, as much as that window's whole
    momentum change at 100 Hz (m 9 % high, sigma2 negative, had they been kept); at constant torque the
    lateness changes nothing, so the fit stays exact."""
    data = _coulomb_viscous_relay(m=1.0, Fc=1.0, sigma2=0.4, dt=1e-2, substeps=10, late=8, periods=600)
    res = fit_inertia(data, min_speed=0.05, window=2)
    np.testing.assert_allclose(res.values, [1.0, 0.4, 1.0], rtol=2e-3)


def test_inertia_fit_without_fast_motion_is_a_clear_error() -> None:
    data = Series(1e-3, np.zeros(101), np.zeros(101), np.zeros(100))
    with pytest.raises(ValueError, match="step_torques"):
        fit_inertia(data, min_speed=0.05)


def _emulated_presliding(m: float, p: dict, forces: list[float], hold: float, dt: float, counts_per_m: float):
    """The plant emulator's LuGre (an independent implementation) under force steps, encoder-quantised."""
    model = LuGre(LuGreParams(**p))
    substeps = 10
    u = np.repeat(np.array([0.0, *forces]), round(hold / dt))
    x = v = 0.0
    xs, vs = [0.0], [0.0]
    for f in u:
        for _ in range(substeps):
            v, _ = model.step(v, f, m, dt / substeps)
            x += dt / substeps * v
        xs.append(math.floor(x * counts_per_m + 0.5) / counts_per_m)
        vs.append(v)
    steps = [Step(hold * (i + 1), hold * (i + 2), f) for i, f in enumerate(forces)]
    return Series(dt, np.array(xs), np.array(vs), u), steps


@pytest.mark.parametrize("m, sigma0, zeta", [(1.0, 1e5, 0.5), (2.0, 4e4, 0.3)])
def test_presliding_fit_finds_stiffness_and_damping(m: float, sigma0: float, zeta: float) -> None:
    p = {**STANDARD, "sigma0": sigma0, "sigma1": 2 * zeta * math.sqrt(sigma0 * m) - STANDARD["sigma2"]}
    forces = [f for level in (0.3, 0.6, 0.9) for f in (level, 0.0, -level, 0.0)]
    data, steps = _emulated_presliding(m, p, forces, 0.1, 1e-3, 1e7)
    static = {"Fc": p["Fc"], "Fs": p["Fs"], "vs": p["vs"], "delta": 2.0, "sigma2": p["sigma2"]}
    res = fit_presliding(data, steps, static, m, resolution=1e-7)
    assert res.extra["resolved"]
    assert res.estimate("sigma0").value == pytest.approx(sigma0, rel=0.02)
    assert res.estimate("sigma1").value == pytest.approx(p["sigma1"], rel=0.05)


def test_presliding_below_the_encoder_resolution_gives_a_lower_bound() -> None:
    data, steps = _emulated_presliding(1.0, STANDARD, [0.01, 0.0], 0.1, 1e-3, 1e5)  # 1e-7 m in 1e-5 m counts
    res = fit_presliding(data, steps, {"Fc": 1, "Fs": 1.5, "vs": 1e-3, "delta": 2, "sigma2": 0.4}, 1.0, 1e-5)
    assert not res.extra["resolved"]
    assert res.values[0] == pytest.approx(0.01 / 1e-5)


def test_own_simulation_matches_the_emulators_lugre() -> None:
    """The fit's LuGre simulation and the emulator's model agree (a ramp through break-away)."""
    dt, m = 1e-3, 1.0
    u = 4.0 * dt * np.arange(600)
    _, v_sim = simulate(LuGreModel(m, **STANDARD), u, dt, 10)
    model = LuGre(LuGreParams(**STANDARD))
    v = 0.0
    out = [0.0]
    for f in u:
        for _ in range(10):
            v, _ = model.step(v, f, m, dt / 10)
        out.append(v)
    np.testing.assert_allclose(v_sim, out, rtol=1e-9, atol=1e-12)


def test_breakaway_prediction_falls_with_the_rate_and_matches_a_measured_ramp() -> None:
    model = LuGreModel(1.0, **STANDARD)
    slow, fast = (predicted_breakaway(model, r, 1e-3, 2.5, 1e-3, 10) for r in (1.0, 30.0))
    assert 1.3 < slow <= 1.5 and fast < slow
    dt, rate = 1e-3, 4.0
    u = rate * dt * np.arange(1000)
    x, v = simulate(model, u, dt, 10)
    data = Series(dt, x, v, u)
    (measured,) = measured_breakaway(data, [Ramp(0.0, 0.999, rate)], 1e-3)
    assert measured == pytest.approx(predicted_breakaway(model, rate, dt, 4.0, 1e-3, 10))


def test_a_plateau_whose_every_sample_came_late_is_left_out() -> None:
    """Realtime: when no sample of a plateau's window arrived, that plateau is left out of the static
    map (like any missing sample) instead of a NaN point that breaks the least squares."""
    from controller.identification.fit_static import plateau_means
    from controller.identification.programme import Plateau

    dt, n = 0.01, 300
    v = np.concatenate([np.full(100, 0.1), np.full(100, 0.2), np.full(100, 0.3)])
    v[150:200] = np.nan  # the last half of the second plateau: its whole averaging window
    u = np.concatenate([np.full(100, 1.1), np.full(100, 1.2), np.full(100, 1.3)])[: n - 1]
    data = Series(dt, np.cumsum(np.nan_to_num(v)) * dt, v, u)
    plateaus = [Plateau(0.0, 1.0, 0.1), Plateau(1.0, 2.0, 0.2), Plateau(2.0, 2.98, 0.3)]
    speeds, forces, _ = plateau_means(data, plateaus)
    assert speeds.tolist() == pytest.approx([0.1, 0.3]) and forces.tolist() == pytest.approx([1.1, 1.3])


def test_a_plateau_not_yet_settled_gives_the_friction_at_its_mean_speed() -> None:
    """Momentum over the window: mean(u) = F + m a. With the mass, the force of a plateau the loop is still
    decelerating into (realtime: the delay-tolerant loop trails the reference) is the friction, not F + m a."""
    from controller.identification.fit_static import plateau_points
    from controller.identification.programme import Plateau

    dt, m, a, F = 0.01, 2.0, -0.05, 1.2
    t = np.arange(101) * dt
    v = 0.06 + a * t
    x = 0.06 * t + a * t**2 / 2
    data = Series(dt, x, v, np.full(100, F + m * a))
    (plateau,) = [Plateau(0.0, 1.0, 0.05)]
    assert plateau_points(data, [plateau], mass=m).F[0] == pytest.approx(F, rel=1e-9)
    assert plateau_points(data, [plateau]).F[0] == pytest.approx(F + m * a)  # 8 % low without


def test_a_plateau_the_loop_did_not_hold_is_no_point_of_the_map() -> None:
    """A stuck axis (v = 0 at a target of 2 mm/s) or a stick-slip cycle (the right mean speed, but it
    swings by more than the speed) gives no steady sliding point; a plateau within 4 % of its target is held."""
    from controller.identification.fit_static import plateau_points
    from controller.identification.programme import Plateau

    dt, n = 0.01, 100
    plateaus = [Plateau(i * 1.0, (i + 1) * 1.0, 0.002) for i in range(3)]
    stuck = np.zeros(n)
    slip = np.where(np.arange(n) % 10 < 5, 0.0, 0.004)  # mean 0.002, swinging between stuck and 2x
    held = np.full(n, 0.00208)
    v = np.concatenate([stuck, slip, held, [0.00208]])
    data = Series(dt, np.cumsum(v) * dt, v, np.ones(3 * n))
    assert plateau_points(data, plateaus).held().tolist() == [False, False, True]


def test_the_relay_windows_start_where_the_fitted_stribeck_term_has_died_out() -> None:
    """(Fs - Fc) exp(-|v/vs|^delta) = 1e-3 Fc at the speed returned: 2.5 vs for the standard set."""
    from hil.run.identify_fit import STRIBECK_DEAD, stribeck_dead_speed

    sv = {"Fc": 1.0, "Fs": 1.5, "vs": 1e-3, "delta": 2.0}
    v = stribeck_dead_speed(sv)
    assert 0.5 * math.exp(-((v / 1e-3) ** 2)) == pytest.approx(STRIBECK_DEAD * 1.0)
    assert v == pytest.approx(2.49e-3, rel=0.01)
    assert stribeck_dead_speed({**sv, "delta": 1.0}) == pytest.approx(1e-3 * math.log(500))
    assert stribeck_dead_speed({**sv, "vs": math.nan}) == 0.0  # not identifiable, nothing assumed
