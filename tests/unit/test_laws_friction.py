"""Friction compensation (docs/theory.md §compensation: deadzone, dither, adaptive, Knocker, LuGre observer) and
their composition with a base law."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from test_laws_sim import DoubleIntegrator, LuGreMass, simulate

from controller.laws.base import Measurement
from controller.laws.composite import CompensatedLaw
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import STANDARD, LuGreObserver
from controller.laws.pid import PID

H = 0.001


def meas(t=0.0, x=0.0, v=0.0, applied=0.0):
    return Measurement(t, x, v, applied)


# --- adaptive Coulomb estimator ------------------------------------------------------------------


def test_adaptive_coulomb_error_decays_as_one_minus_kh_to_the_n_while_sliding():
    a, k, m = 1.0, 20.0, 1.5
    law = CompensatedLaw(PID(H, K=3.0, feedback="velocity"), [AdaptiveCoulomb(H, k=k, mass=m)])
    out = simulate(law, DoubleIntegrator(mass=m, coulomb=a, v0=0.5), lambda t: 1.0, 3000)
    assert np.all(out["v"] > 0)  # sliding all the time
    n = np.arange(out["t"].size)
    e = a - out["sig.adaptive_coulomb.a_hat"]
    np.testing.assert_allclose(e, e[0] * (1 - k * H) ** n, rtol=1e-9, atol=1e-12)
    assert abs(e[-1]) < 0.01 * abs(e[0])  # 3 s = 60/k: converged


def test_adaptive_coulomb_freezes_z_inside_the_velocity_deadband():
    est = AdaptiveCoulomb(H, k=10.0, mass=1.0, v_eps=0.01, a0=0.3)
    for v in (0.0, 0.005, -0.01):
        assert est.update(0.0, meas(v=v), u_base=5.0) == 0.0
    assert est.z == 0.3
    est.update(0.0, meas(v=0.2), u_base=5.0)
    assert est.z == pytest.approx(0.3 + H * 10.0 * 5.0)
    with pytest.raises(ValueError, match="k: k\\*dt"):
        AdaptiveCoulomb(H, k=1000.0, mass=1.0)


# --- Knocker -------------------------------------------------------------------------------------


def knocker_run(uc, a=0.4, tau=0.003, hk=0.010, deadband=0.0):
    kn = Knocker(H, a=a, tau=tau, hk=hk, deadband=deadband)
    return np.array([kn.update(0.0, meas(t=i * H), u_base=u) for i, u in enumerate(uc)]), kn


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_knocker_pulses_have_amplitude_width_period_and_sign_of_duc(direction):
    a, tau_n, hk_n = 0.4, 3, 10
    uk, _ = knocker_run(direction * 0.01 * np.arange(200), a=a)
    expected = np.zeros(200)
    for start in range(hk_n, 200, hk_n):  # the first pulse slot has no previous u_c to compare with
        expected[start : start + tau_n] = direction * a
    np.testing.assert_array_equal(uk, expected)
    full = uk[hk_n:]  # whole periods: mean offset a tau/hk
    assert full.mean() == pytest.approx(direction * a * tau_n / hk_n)


def test_knocker_gives_no_pulses_for_constant_or_dead_band_changes():
    uk, _ = knocker_run(np.full(100, 2.0))
    assert np.all(uk == 0.0)
    uk, _ = knocker_run(2.0 + 1e-4 * np.arange(100), deadband=0.01)  # 1e-3 per period < deadband
    assert np.all(uk == 0.0)


def test_knocker_rejects_bad_timing():
    with pytest.raises(ValueError, match="tau: must be shorter"):
        Knocker(H, a=1.0, tau=0.01, hk=0.01)
    with pytest.raises(ValueError, match="tau: must be at least one sample"):
        Knocker(H, a=1.0, tau=1e-5, hk=0.01)


# --- dither and Coulomb feed-forward ---------------------------------------------------------------


@pytest.mark.parametrize("waveform", ["sine", "square"])
def test_dither_has_the_amplitude_and_frequency_and_zero_mean(waveform):
    A, f = 0.3, 50.0  # 20 samples per period
    d = Dither(H, amplitude=A, frequency=f, waveform=waveform)
    u = np.array([d.update(0.0, meas(t=i * H), 0.0) for i in range(200)])
    assert np.max(np.abs(u)) == pytest.approx(A, rel=1e-9 if waveform == "square" else 1e-2)
    assert abs(u.mean()) < 1e-9
    np.testing.assert_allclose(u[20:], u[:-20], atol=1e-12)  # period 1/f
    if waveform == "square":
        assert set(np.round(u / A, 12)) == {1.0, -1.0}
    with pytest.raises(ValueError, match="frequency: must be <= the Nyquist"):
        Dither(H, amplitude=A, frequency=600.0)


def test_coulomb_feedforward_signs_and_deadband():
    ff = CoulombFeedforward(H, Fc=0.8, deadband=0.01)
    assert [ff.update(0.0, meas(v=v), 0.0) for v in (0.5, -0.2, 0.005, 0.0)] == [0.8, -0.8, 0.0, 0.0]
    ref_vel = CoulombFeedforward(H, Fc=0.8, sign_of="reference_velocity")
    outs = [ref_vel.update(r, meas(v=-1.0), 0.0) for r in (0.0, 0.001, 0.002, 0.0015)]
    assert outs == [0.0, 0.8, 0.8, -0.8]
    ref = CoulombFeedforward(H, Fc=0.8, sign_of="reference")
    assert ref.update(-0.3, meas(v=1.0), 0.0) == -0.8


# --- LuGre friction observer ------------------------------------------------------------------------


@pytest.mark.parametrize("v", [5e-4, 1e-3, 2e-3, 1e-2, 0.1])
def test_lugre_observer_converges_to_the_stribeck_curve_at_constant_velocity(v):
    obs = LuGreObserver(H)
    g = STANDARD["Fc"] + (STANDARD["Fs"] - STANDARD["Fc"]) * math.exp(-((v / STANDARD["vs"]) ** 2))
    for sign in (1.0, -1.0):
        obs.reset()
        for i in range(20000):  # 20 s: long enough for the slowest (v = 5e-4) case
            force = obs.update(0.0, meas(t=i * H, v=sign * v), 0.0)
        assert force == pytest.approx(sign * (g + STANDARD["sigma2"] * v), rel=1e-6)
        assert abs(obs.z_hat) <= STANDARD["Fs"] / STANDARD["sigma0"]


def test_lugre_observer_error_injection_uses_the_position_error_only():
    a, b = LuGreObserver(H, k=0.0), LuGreObserver(H, k=2.0)
    for i in range(10):
        Fa = a.update(1.0, meas(t=i * H, x=1.0, v=0.0), 0.0)  # e = y - r = 0: k has no effect
        Fb = b.update(1.0, meas(t=i * H, x=1.0, v=0.0), 0.0)
    assert Fa == Fb == 0.0
    b.update(1.0, meas(x=0.5, v=0.0), 0.0)  # e = -0.5 -> zhat grows at k |e|
    assert b.z_hat == pytest.approx(H * 2.0 * 0.5)


# --- composition ------------------------------------------------------------------------------------


def test_base_tracking_sees_the_saturation_of_the_total_command():
    """PID + constant compensation behaves like the PID with that feed-forward inside its limited sum."""
    Fc, lim = 0.05, (-0.1, 0.1)
    composed = CompensatedLaw(
        PID(0.01, K=0.75, Ti=6.0, Td=2.0, antiwindup="tracking", Tt=1.0),
        [CoulombFeedforward(0.01, Fc=Fc, sign_of="reference")],
    )
    direct = PID(0.01, K=0.75, Ti=6.0, Td=2.0, antiwindup="tracking", Tt=1.0, u_ff=Fc)
    a = simulate(composed, DoubleIntegrator(), lambda t: 1.0, 6000, lim)
    b = simulate(direct, DoubleIntegrator(), lambda t: 1.0, 6000, lim)
    assert np.any(a["u"] != a["ua"])
    np.testing.assert_allclose(a["x"], b["x"], atol=1e-9, rtol=0)
    assert set(composed.signals()) >= {"I", "v", "coulomb.u", "coulomb.w", "u_base", "u_comp"}


# --- deadzone-modified integral action (§comp-deadzone) on the hunting loop (§exp-hunting)---------------------------


def test_deadzone_integral_stops_the_hunting_of_the_paper_pid():
    """The §exp-hunting PID (Kv = 6, Kp = 3, Ki = 4) on a unit mass with stiction (model c, Fs = 1.5 > Fc = 1)."""

    def run(eta):
        law = PID(0.002, K=3.0, Ti=3.0 / 4.0, Td=6.0 / 3.0, derivative="velocity", deadzone=eta)
        plant = DoubleIntegrator(coulomb=1.0, stiction=1.5)
        return simulate(law, plant, lambda t: 1.0, 25000)["x"][-10000:]  # the last 20 of 50 s

    hunting = run(0.0)
    half_amplitude = np.ptp(hunting) / 2
    assert half_amplitude > 0.03  # a sustained stick-slip limit cycle around the reference
    still = run(1.5 * half_amplitude)
    assert np.ptp(still) < 0.01 * np.ptp(hunting)  # stopped (up to a slow final creep towards u = Fc)
    assert abs(still[-1] - 1.0) <= 1.5 * half_amplitude  # at the price of a steady error below eta


def test_B5_velocity_control_p_plus_coulomb_estimation_beats_p():
    """m v' = u - a sgn v (sticking), v_ref = sin t, |u| <= 10: compare P and P + estimation (§comp-adaptive)."""

    def run(law):
        out = simulate(law, DoubleIntegrator(coulomb=1.0), math.sin, 8000, (-10.0, 10.0))
        late = out["t"] > 4.0  # after the estimate has converged
        return out, np.mean(out["v"][late] == 0.0), np.max(np.abs(out["r"] - out["v"])[late])

    _, stuck_p, worst_p = run(PID(H, K=5.0, feedback="velocity"))
    est = AdaptiveCoulomb(H, k=5.0, mass=1.0, v_eps=1e-3)
    out, stuck_est, worst_est = run(CompensatedLaw(PID(H, K=5.0, feedback="velocity"), [est]))
    assert out["sig.adaptive_coulomb.a_hat"][-1] == pytest.approx(1.0, rel=0.01)
    assert stuck_p > 0.02 and stuck_est < stuck_p / 5
    assert worst_est < worst_p


def test_lugre_observer_removes_the_B1_hunting():
    """§exp-hunting: the paper's PID hunts on a LuGre mass; adding the observer's Fhat (Sec. V.B) stops it."""

    def run(compensators):
        law = CompensatedLaw(PID(H, K=3.0, Ti=0.75, Td=2.0, derivative="velocity"), compensators)
        return simulate(law, LuGreMass(), lambda t: 1.0, 40000)["x"][-15000:]  # the last 15 of 40 s

    hunting = run([])
    assert np.ptp(hunting) > 0.05
    with_observer = run([LuGreObserver(H, k=10.0)])
    assert np.max(np.abs(with_observer - 1.0)) < 1e-3


def test_adaptive_coulomb_with_wrong_mass_follows_the_bias_formula():
    """C1b: with mhat != m, e(n+1) = (1 - k h) e(n) - k (m - mhat) sgn(v) (v(n+1) - v(n))."""
    a, k, m, mhat = 1.0, 20.0, 1.0, 1.2
    law = CompensatedLaw(PID(H, K=3.0, feedback="velocity"), [AdaptiveCoulomb(H, k=k, mass=mhat)])
    out = simulate(law, DoubleIntegrator(mass=m, coulomb=a, v0=0.2), lambda t: 1 + 0.5 * math.sin(t), 3000)
    assert np.all(out["v"] > 0)
    e, v = a - out["sig.adaptive_coulomb.a_hat"], out["v"]
    predicted = (1 - k * H) * e[:-1] - k * (m - mhat) * np.diff(v)
    np.testing.assert_allclose(e[1:], predicted, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "compensator",
    [
        Knocker(0.002, a=0.5, tau=0.004, hk=0.02),
        Dither(0.002, amplitude=1.0, frequency=50.0, waveform="square"),
    ],
    ids=["knocker", "dither"],
)
def test_knocker_and_dither_reduce_the_stick_slip_amplitude(compensator):
    """K3 / §comp-dither on the §exp-hunting loop with stiction (model c, Fs = 1.5 > Fc = 1)."""
    assert stick_slip_amplitude((compensator,)) < 0.5 * stick_slip_amplitude(())


@functools.cache
def stick_slip_amplitude(compensators: tuple) -> float:
    law = CompensatedLaw(PID(0.002, K=3.0, Ti=0.75, Td=2.0, derivative="velocity"), compensators)
    x = simulate(law, DoubleIntegrator(coulomb=1.0, stiction=1.5), lambda t: 1.0, 35000)["x"]
    return np.ptp(x[-15000:]) / 2  # over the last 30 of 70 s (the hunting period is several s)
