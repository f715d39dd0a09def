"""The friction compensators are their equations in docs/theory.md §compensation, sample by sample.

Coulomb feed-forward u = Fc sgn(w) with w the measured velocity, the reference, or the reference's
backward difference, 0 within the deadband (§comp-coulomb-ff). Adaptive Coulomb (Friedland & Park
1992, §comp-adaptive): ahat = z - k m |v|, z += h k u_PID sgn v; on a sliding Euler-stepped plant the
estimation error shrinks by exactly (1 - k h) per sample. The Knocker (Hägglund 2002, §comp-knocker):
a pulse of a sgn(u_c(t_p) - u_c(t_p - hk)) for tau of every hk. Dither (§comp-dither): A sin(2 pi f t +
phase) or its square wave, at most at the Nyquist frequency. The LuGre observer (Canudas de Wit et al.
1995, §comp-lugre-observer): the exact solution of dzhat/dt = v - sigma0 |v| zhat / g(v) - k e over a
step, and at constant velocity Fhat settles on the LuGre curve g(v) sgn v + sigma2 v.
"""

from __future__ import annotations

import math

import pytest

from controller.laws.base import Measurement
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import LuGreObserver

H = 0.01


def meas(t: float = 0.0, y: float = 0.0, v: float = 0.0) -> Measurement:
    return Measurement(t=t, position=y, velocity=v, applied_torque=0.0, saturated=False)


def test_coulomb_feedforward_takes_the_sign_of_its_signal_outside_the_deadband() -> None:
    c = CoulombFeedforward(H, 0.8, "velocity", deadband=0.1)
    for v, u in ((0.5, 0.8), (-0.5, -0.8), (0.1, 0.0), (-0.1, 0.0), (0.05, 0.0), (0.1001, 0.8)):
        assert c.update(0.0, meas(v=v), 0.0) == u, v
        assert c.signals() == {"w": v}
    r = CoulombFeedforward(H, 0.8, "reference")
    assert r.update(-2.0, meas(v=5.0), 0.0) == -0.8 and r.update(0.0, meas(), 0.0) == 0.0
    d = CoulombFeedforward(H, 0.8, "reference_velocity", deadband=1.0)
    assert d.update(5.0, meas(), 0.0) == 0.0  # no previous reference: w = 0
    assert d.update(5.02, meas(), 0.0) == 0.8 and d.signals()["w"] == pytest.approx(2.0)  # (5.02 - 5)/h
    assert d.update(5.015, meas(), 0.0) == 0.0  # w = -0.5: inside the deadband
    assert d.update(4.9, meas(), 0.0) == -0.8
    d.reset()
    assert d.update(100.0, meas(), 0.0) == 0.0


def test_adaptive_coulomb_error_shrinks_by_one_minus_kh_per_sliding_sample() -> None:
    k, m, a, h = 20.0, 1.5, 0.9, 0.005
    comp = AdaptiveCoulomb(h, k, m, a0=0.1)
    v, u_pid = 0.2, 2.0  # accelerating: v stays > 0
    e_prev = None
    for _ in range(50):
        u = comp.update(0.0, meas(v=v), u_pid)
        assert u == pytest.approx(comp.a_hat)  # sgn v = 1
        e = a - comp.a_hat
        if e_prev is not None:
            assert e == pytest.approx((1 - k * h) * e_prev, rel=1e-9)
        e_prev = e
        v += h / m * (u_pid + u - a)  # m dv/dt = u - F, F = a sgn v, Euler
    assert comp.signals()["a_hat"] == comp.a_hat


def test_adaptive_coulomb_is_its_discrete_equations_and_frozen_in_the_deadband() -> None:
    k, m, h = 10.0, 2.0, 0.01
    comp = AdaptiveCoulomb(h, k, m, v_eps=0.05, a0=0.3)
    u = comp.update(0.0, meas(v=-0.2), 1.0)
    assert comp.a_hat == pytest.approx(0.3 - k * m * 0.2) and u == pytest.approx(-comp.a_hat)
    assert comp.z == pytest.approx(0.3 + h * k * 1.0 * -1.0)
    z = comp.z
    assert comp.update(0.0, meas(v=0.05), 4.0) == 0.0 and comp.z == z  # |v| <= v_eps: no compensation, z frozen
    assert comp.a_hat == pytest.approx(z - k * m * 0.05)
    comp.reset()
    assert comp.z == comp.a_hat == 0.3


def test_knocker_pulses_in_the_direction_the_controller_output_moved() -> None:
    a, tau, hk = 0.4, 2 * H, 5 * H
    kn = Knocker(H, a, tau, hk, deadband=0.05)
    assert (kn.tau, kn.hk) == (pytest.approx(tau), pytest.approx(hk))
    u_c = [0.0] * 5 + [1.0] * 5 + [0.5] * 5 + [0.52] * 5  # pulse starts at samples 0, 5, 10, 15
    out = [kn.update(0.0, meas(), uc) for uc in u_c]
    assert out[:5] == [0.0] * 5  # the first pulse has nothing to compare with
    assert out[5:10] == [a, a, 0.0, 0.0, 0.0]  # 1.0 - 0.0 > 0: up, for tau = 2 samples
    assert out[10:15] == [-a, -a, 0.0, 0.0, 0.0]  # 0.5 - 1.0 < 0: down
    assert out[15:20] == [0.0] * 5  # 0.52 - 0.5 within the deadband
    assert kn.signals() == {"sign": 0.0}
    kn.reset()
    assert kn.update(0.0, meas(), 3.0) == 0.0


def test_knocker_needs_whole_samples_with_tau_shorter_than_hk() -> None:
    Knocker(H, 1.0, H, 2 * H)
    for tau, hk in ((0.4 * H, 2 * H), (2 * H, 2 * H), (3 * H, 2 * H)):
        with pytest.raises(ValueError, match="tau"):
            Knocker(H, 1.0, tau, hk)


@pytest.mark.parametrize("phase", [0.0, 0.7])
def test_dither_is_a_sine_or_its_square_wave(phase: float) -> None:
    A, f = 0.3, 7.0
    s = Dither(H, A, f, "sine", phase)
    q = Dither(H, A, f, "square", phase)
    for k in range(200):
        t = k * H
        angle = 2 * math.pi * f * t + phase
        assert s.update(0.0, meas(t=t), 0.0) == pytest.approx(A * math.sin(angle), abs=1e-12)
        frac = (angle / (2 * math.pi)) % 1.0
        if abs(frac - 0.5) > 1e-9 and min(frac, 1 - frac) > 1e-9:
            assert q.update(0.0, meas(t=t), 0.0) == (A if frac < 0.5 else -A)


def test_dither_up_to_the_nyquist_frequency() -> None:
    Dither(H, 1.0, 0.5 / H)
    with pytest.raises(ValueError, match="Nyquist"):
        Dither(H, 1.0, 0.5 / H * 1.001)


def test_the_lugre_observer_settles_on_the_lugre_curve_at_constant_velocity() -> None:
    obs = LuGreObserver(H, sigma0=1e5, sigma1=300.0, sigma2=0.4, Fc=1.0, Fs=1.5, vs=1e-3)
    for v in (2e-3, -5e-4, 0.1):
        obs.reset()
        for _ in range(400):
            F = obs.update(0.0, meas(v=v), 0.0)
        g = 1.0 + 0.5 * math.exp(-((v / 1e-3) ** 2))
        assert pytest.approx(math.copysign(g, v) + 0.4 * v, rel=1e-9) == F
        assert obs.z_hat == pytest.approx(math.copysign(g, v) / 1e5, rel=1e-9)
        assert obs.signals()["F_hat"] == F


def test_the_lugre_observer_step_is_the_exact_solution() -> None:
    s0, s1, s2, k = 1e5, 300.0, 0.4, 50.0
    obs = LuGreObserver(H, sigma0=s0, sigma1=s1, sigma2=s2, Fc=1.0, Fs=1.5, vs=1e-3, k=k)
    v, y, r = 1e-4, 0.02, 0.0
    g = 1.0 + 0.5 * math.exp(-((v / 1e-3) ** 2))
    rate = s0 * abs(v) / g
    drive = v - k * (y - r)  # e = y - r
    z1 = drive / rate + (0.0 - drive / rate) * math.exp(-rate * H)
    F = obs.update(r, meas(y=y, v=v), 0.0)
    assert obs.z_hat == pytest.approx(z1, rel=1e-12)
    assert obs.z_rate == pytest.approx(z1 / H, rel=1e-12)
    assert pytest.approx(s0 * 0.0 + s1 * z1 / H + s2 * v, rel=1e-12) == F
    # at rest the observer integrates the position correction only
    obs.reset()
    obs.update(r, meas(y=y, v=0.0), 0.0)
    assert obs.z_hat == pytest.approx(-H * k * y)
    obs.update(r, meas(y=y, v=0.0), 0.0)
    assert obs.F_hat == pytest.approx(s0 * -H * k * y + s1 * -k * y)
