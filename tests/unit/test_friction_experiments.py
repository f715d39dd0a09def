"""The friction experiments (plant_emulator/friction/experiments.py) on models whose answer is exact.

With no friction, a viscous or a Coulomb contact, each experiment's trace is a closed form: a mass
under a held force integrates by the scheme the docstring states (v1 = v + dt u/m, x1 = x + dt v1); a
prescribed velocity through a viscous contact gives F = Fv v; a frictionless mass on a spring pulled
at constant speed follows the discrete oscillator; the pre-sliding profile is the 1995 paper's Fig. 2
ramp-hold sequence at 0.95 Fs; the shoelace area of a square is its area with the orientation's sign.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.friction import experiments as ex
from plant_emulator.friction.dahl import Dahl, DahlParams
from plant_emulator.friction.static import Coulomb, CoulombParams, NoFriction, Viscous, ViscousParams


def test_a_held_force_on_a_free_mass_integrates_by_the_stated_scheme() -> None:
    m, dt, u, v0, x0 = 2.0, 0.01, 3.0, 0.5, -1.0
    tr = ex.simulate_force(NoFriction(), lambda t: u * (t >= 0.05), t_end=0.2, dt=dt, mass=m, v0=v0, x0=x0)
    n = 20
    assert tr.t.shape == (n + 1,) and tr.t[-1] == pytest.approx(0.2)
    v, x = v0, x0
    vs, xs = [v], [x]
    for k in range(n):
        v += dt * u * (k * dt >= 0.05) / m
        x += dt * v
        vs.append(v)
        xs.append(x)
    assert np.allclose(tr.v, vs, rtol=1e-12) and np.allclose(tr.x, xs, rtol=1e-12)
    assert tr.u[0] == tr.u[1] == 0.0 and tr.u[-1] == u  # entry 0 repeats entry 1
    assert np.all(tr.F == 0.0)


def test_simulate_force_resets_the_model_unless_told_not_to() -> None:
    c = Coulomb(CoulombParams(Fc=1.0))
    tr = ex.simulate_force(c, lambda t: 0.5, t_end=0.1, dt=0.01, v0=0.0)
    assert np.all(tr.v == 0.0) and tr.F[0] == tr.F[1] == 0.5  # stuck: friction cancels the force
    # keep the state: a model left sliding keeps sliding
    tr = ex.simulate_force(c, lambda t: 0.0, t_end=0.05, dt=0.01, v0=1.0, reset=False)
    assert tr.v[1] == pytest.approx(1.0 - 0.01 * 1.0)


def test_the_step_counts_and_their_errors() -> None:
    tr = ex.simulate_force(NoFriction(), lambda t: 1.0, t_end=0.1, dt=0.03)  # round(3.33) = 3 steps
    assert tr.t.size == 4
    for kwargs, name in (({"t_end": 0.1, "dt": 0.0}, "dt"), ({"t_end": 0.0, "dt": 0.01}, "t_end")):
        with pytest.raises(ValueError, match=name):
            ex.simulate_force(NoFriction(), lambda t: 1.0, t_end=kwargs["t_end"], dt=kwargs["dt"])


PROFILE = [(0.0, 0.0), (5.0, 0.5), (10.0, 1.0), (14.9, 1.0), (15.0, 1.0), (25.0, 0.0), (35.0, -1.0), (39.0, -1.0)]
PROFILE += [(40.0, -1.0), (50.0, 0.0), (60.0, 1.0), (70.0, 1.0)]  # (t, share of the peak)


@pytest.mark.parametrize(("t", "share"), PROFILE)
def test_the_presliding_profile_is_the_papers_ramps_and_holds(t: float, share: float) -> None:
    assert ex.presliding_force_profile(t) == pytest.approx(0.95 * 1.5 * share)
    assert ex.presliding_force_profile(t, peak=2.0) == pytest.approx(2.0 * share)


def test_a_prescribed_velocity_through_a_viscous_contact() -> None:
    dt, Fv = 0.01, 0.7
    vel = np.array([0.1, 0.3, -0.2, 0.0, 0.5])
    tr = ex.simulate_velocity(Viscous(ViscousParams(Fv=Fv)), vel, dt=dt)
    assert np.allclose(tr.F[1:], Fv * vel) and tr.F[0] == tr.F[1]
    assert np.allclose(tr.x, np.r_[0.0, np.cumsum(vel) * dt])
    assert list(tr.v) == [0.1, *vel]
    assert np.all(tr.u == 0.0) and tr.t.size == vel.size + 1


def test_reset_velocity_of_a_prescribed_velocity_run() -> None:
    dahl = Dahl(DahlParams(sigma=1e5, Fc=1.0))
    slide = ex.simulate_velocity(dahl, np.full(2000, 0.01), dt=1e-3)
    assert slide.F[-1] == pytest.approx(1.0, abs=1e-6)  # slid 2 cm: at the Coulomb level
    # a tiny further move (sigma dx = 0.01 Fc): from the kept state F stays at Fc, from rest it is ~0.01
    kept = ex.simulate_velocity(dahl, np.array([1e-4]), dt=1e-3, reset_v=None)
    fresh = ex.simulate_velocity(dahl, np.array([1e-4]), dt=1e-3)
    assert kept.F[-1] == pytest.approx(1.0, abs=1e-6)
    assert fresh.F[-1] == pytest.approx(0.01, rel=0.02)


def test_a_frictionless_spring_pull_is_the_discrete_oscillator() -> None:
    m, k, vy, dt = 1.5, 2.0, 0.1, 1e-3
    tr = ex.simulate_spring_pull(NoFriction(), m=m, k=k, vy=vy, t_end=3.0, dt=dt)
    x = v = 0.0
    xs = [x]
    for i in range(3000):
        v += dt * k * (vy * i * dt - x) / m
        x += dt * v
        xs.append(x)
    assert np.allclose(tr.x, xs, rtol=1e-10, atol=1e-15)
    w = math.sqrt(k / m)  # and that is close to the continuous x = vy t - vy/w sin(w t)
    assert np.allclose(tr.x, vy * tr.t - vy / w * np.sin(w * tr.t), atol=2e-4)
    assert np.allclose(tr.extra["y"], vy * tr.t) and np.allclose(tr.extra["spring"], k * (vy * tr.t - tr.x))
    assert np.allclose(tr.u[1:], k * (vy * tr.t[:-1] - tr.x[:-1]))


def test_slip_onsets_interpolate_the_upward_crossings() -> None:
    t = np.arange(6.0)
    v = np.array([0.0, 0.5, 1.5, 0.2, 2.0, 3.0])
    assert np.allclose(ex.slip_onsets(t, v, 1.0), [1.5, 3 + 0.8 / 1.8])
    assert ex.slip_onsets(t, np.array([1.0, 1.0, 2.0, 0.0, 1.0, 1.0]), 1.0).tolist() == [1.0]  # 1 is not above 1


def test_frictional_lag_of_a_viscous_contact_has_no_loop() -> None:
    w, dt = 2 * math.pi, 0.01
    v, F = ex.frictional_lag(Viscous(ViscousParams(Fv=0.5)), v0=1.0, a=0.5, w=w, dt=dt, periods=2)
    assert v.size == F.size == 100  # one period of 1 s
    assert np.allclose(F, 0.5 * v) and np.allclose(v, 1.0 + 0.5 * np.sin(w * np.arange(100, 200) * dt))
    assert ex.loop_area(v, F) == pytest.approx(0.0, abs=1e-12)
    v, _ = ex.frictional_lag(NoFriction(), v0=1.0, a=0.5, w=1000.0, dt=0.01, periods=3)
    assert v.size == 8  # at least 8 samples a period
    with pytest.raises(ValueError, match="a: must satisfy"):
        ex.frictional_lag(NoFriction(), v0=1.0, a=1.0, w=w, dt=dt)
    with pytest.raises(ValueError, match="a: must satisfy"):
        ex.frictional_lag(NoFriction(), v0=1.0, a=-1.5, w=w, dt=dt)


def test_loop_area_is_signed_by_orientation() -> None:
    v = np.array([0.0, 2.0, 2.0, 0.0])
    F = np.array([0.0, 0.0, 3.0, 3.0])
    assert ex.loop_area(v, F) == 6.0  # counter-clockwise
    assert ex.loop_area(v[::-1], F[::-1]) == -6.0


def test_breakaway_of_a_coulomb_contact_is_just_above_fc() -> None:
    Fc, rate, dt, m, v_detect = 2.0, 1.0, 1e-3, 1.0, 1e-3
    u = ex.breakaway_force(Coulomb(CoulombParams(Fc=Fc)), rate, dt=dt, mass=m, v_detect=v_detect)
    # sliding from u = Fc, v grows like rate (t - t_c)^2 / (2 m): past v_detect within sqrt(2 m v_detect / rate)
    assert Fc < u <= Fc + rate * (math.sqrt(2 * m * v_detect / rate) + 2 * dt)
    assert u == pytest.approx(round(u / (rate * dt)) * rate * dt)  # u = rate k dt at a step
    heavy = ex.breakaway_force(Coulomb(CoulombParams(Fc=Fc)), rate, dt=dt, mass=4 * m, v_detect=v_detect)
    assert heavy > u  # the heavier body needs longer to reach v_detect
    assert math.isnan(ex.breakaway_force(Coulomb(CoulombParams(Fc=Fc)), rate, dt=dt, t_max=Fc / rate))
    with pytest.raises(ValueError, match="rate"):
        ex.breakaway_force(NoFriction(), 0.0, dt=dt)


def test_steady_state_sweep_of_a_viscous_contact() -> None:
    vel = np.array([-0.2, 0.0, 1e-3, 0.4])
    out = ex.steady_state_sweep(Viscous(ViscousParams(Fv=0.3)), vel, dt=1e-3)
    assert np.allclose(out, 0.3 * vel)
    out = ex.steady_state_sweep(Coulomb(CoulombParams(Fc=1.0)), vel, dt=1e-3)
    assert out.tolist() == [-1.0, 0.0, 1.0, 1.0]
