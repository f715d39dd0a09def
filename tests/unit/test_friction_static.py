"""Static maps, model c and Karnopp: formulas, exact stick, break-away direction, and model c against
its exact piecewise-analytic solution on the spring-pulled mass (docs/theory.md §exp-stick-slip)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from plant_emulator.friction import (
    Coulomb,
    CoulombViscous,
    Karnopp,
    KarnoppParams,
    ModelC,
    ModelCParams,
    NoFriction,
    Stribeck,
    StribeckParams,
    Viscous,
    ViscousParams,
)
from plant_emulator.friction.experiments import simulate_force, simulate_spring_pull, slip_onsets

DT = 1e-3


def test_static_maps_equal_their_formulas() -> None:
    p = StribeckParams(Fc=1.0, Fs=1.5, Fv=0.4, vs=0.01, d=1.5)
    lor = StribeckParams(Fc=1.0, Fs=1.5, Fv=0.4, vs=0.01, d=2.0, form="lorentzian")
    for v in (-0.3, -0.01, -1e-4, 1e-4, 0.004, 0.02, 1.0):
        s = math.copysign(1.0, v)
        assert Coulomb().steady_state_force(v) == s * 1.0
        assert Viscous(ViscousParams(Fv=0.7)).steady_state_force(v) == pytest.approx(0.7 * v)
        assert CoulombViscous().steady_state_force(v) == pytest.approx(s + 0.4 * v)
        expo = (1.0 + 0.5 * math.exp(-(abs(v / 0.01) ** 1.5))) * s + 0.4 * v
        assert Stribeck(p).steady_state_force(v) == pytest.approx(expo, rel=1e-12)
        lorentz = (1.0 + 0.5 / (1.0 + (v / 0.01) ** 2)) * s + 0.4 * v
        assert Stribeck(lor).steady_state_force(v) == pytest.approx(lorentz, rel=1e-12)
        assert ModelC().steady_state_force(v) == s * 1.0
    assert NoFriction().steady_state_force(1.0) == 0.0


def test_frictionless_body_accelerates_freely() -> None:
    tr = simulate_force(NoFriction(), lambda t: 2.0, t_end=1.0, dt=DT, mass=4.0)
    assert tr.v[-1] == pytest.approx(0.5, rel=1e-12)
    assert np.all(tr.F == 0.0)


@pytest.mark.parametrize(
    "model",
    [
        ModelC(ModelCParams(Fc=1.0, Fs=1.5, Fv=0.1)),
        Karnopp(KarnoppParams(Fc=1.0, Fs=1.5, DV=1e-3)),
        Coulomb(),
        Stribeck(),
    ],
)
def test_sticks_exactly_below_breakaway(model) -> None:
    fs = 1.0 if isinstance(model, Coulomb) else 1.5
    for fe in (0.0, 0.3 * fs, -0.99 * fs, 0.999 * fs):
        model.reset(0.0)
        v = 0.0
        for _ in range(500):
            v, force = model.step(v, fe, 1.0, DT)
            assert v == 0.0
            assert force == fe


@pytest.mark.parametrize("model", [ModelC(), Karnopp(KarnoppParams(DV=1e-3)), Stribeck()])
@pytest.mark.parametrize("fe", [2.0, -2.0])
def test_breaks_away_in_direction_of_external_force(model, fe: float) -> None:
    model.reset(0.0)
    v = 0.0
    for _ in range(200):
        v, F = model.step(v, fe, 1.0, DT)
        assert math.copysign(1.0, F) == math.copysign(1.0, fe)  # friction opposes the push
    assert math.copysign(1.0, v) == math.copysign(1.0, fe) and abs(v) > 0.05


def test_karnopp_resets_velocity_inside_window() -> None:
    m = Karnopp(KarnoppParams(DV=1e-3))
    v, F = m.step(0.5e-3, 0.7, 1.0, DT)
    assert v == 0.0 and F == 0.7


def test_coulomb_stops_without_chatter() -> None:
    # sliding to rest with no external force: v must land on exactly 0 and stay there
    tr = simulate_force(CoulombViscous(), lambda t: 0.0, t_end=1.0, dt=DT, v0=0.3)
    stop = np.argmax(tr.v == 0.0)
    assert stop > 0
    assert np.all(tr.v[stop:] == 0.0)
    assert np.all(tr.v[:stop] > 0.0)


def test_viscous_step_is_stable_for_stiff_damping() -> None:
    # Fv*dt/m = 50: explicit Euler would blow up; the implicit viscous step decays monotonically
    tr = simulate_force(Viscous(ViscousParams(Fv=50.0)), lambda t: 0.0, t_end=0.1, dt=DT, v0=1.0)
    assert np.all(np.diff(tr.v) <= 0.0) and np.all(tr.v >= 0.0)


# --- model c against its exact solution (m x'' = k (y - x) - F, y = vy t) -------------------------


def exact_model_c_stick_slip(
    m: float, k: float, vy: float, Fc: float, Fs: float, Fv: float, t_end: float
) -> tuple[list[float], list[float], list[float]]:
    """Slip start times, slip end times and the stick positions, from the piecewise-analytic solution.

    Stick: x constant until the spring force k (y - x) reaches Fs. Slip (v > 0): with w = x - y,
    w'' + (Fv/m) w' + (k/m) w = -(Fc + Fv vy)/m, so q = w - w* (w* = -(Fc + Fv vy)/k) is a damped
    oscillator starting at q0 = -Fs/k - w*, q0' = -vy. The slip ends when v = q' + vy returns to 0;
    then it sticks again if |k w| <= Fs.
    """
    c, w2 = Fv / m, k / m
    alpha = c / 2.0
    wd = math.sqrt(w2 - alpha * alpha)  # underdamped for the parameters used here
    wstar = -(Fc + Fv * vy) / k
    q0, dq0 = -Fs / k - wstar, -vy
    B = (dq0 + alpha * q0) / wd

    def q(tau: float) -> float:
        return math.exp(-alpha * tau) * (q0 * math.cos(wd * tau) + B * math.sin(wd * tau))

    def v(tau: float) -> float:
        e = math.exp(-alpha * tau)
        dq = e * ((-alpha * q0 + B * wd) * math.cos(wd * tau) + (-alpha * B - q0 * wd) * math.sin(wd * tau))
        return dq + vy

    # first return of v to zero: bracket on a fine grid (v > 0 right after break-away)
    grid = np.linspace(1e-6, 2 * math.pi / wd, 4001)
    vals = [v(g) for g in grid]
    i = next(j for j in range(1, len(grid)) if vals[j] <= 0.0 < vals[j - 1])
    tau_slip = brentq(v, grid[i - 1], grid[i], xtol=1e-14)
    w_end = wstar + q(tau_slip)
    assert abs(k * w_end) <= Fs, "parameters must give stick after the slip"
    stick = (w_end + Fs / k) / vy  # w falls at rate vy from w_end to -Fs/k

    starts, ends, xs = [], [], []
    t = Fs / (k * vy)  # first break-away from rest at x = 0
    while t < t_end:
        starts.append(t)
        ends.append(t + tau_slip)
        xs.append(vy * (t + tau_slip) + w_end)
        t += tau_slip + stick
    return starts, ends, xs


@pytest.mark.parametrize("Fv", [0.0, 0.3])
@pytest.mark.parametrize("dt", [1e-3, 1e-4])
def test_model_c_matches_exact_stick_slip(Fv: float, dt: float) -> None:
    m, k, vy, Fc, Fs, t_end = 1.0, 2.0, 0.1, 1.0, 1.5, 30.0
    starts, ends, xs = exact_model_c_stick_slip(m, k, vy, Fc, Fs, Fv, t_end - 3.0)
    if Fv == 0.0:  # undamped closed form: tan(w tau / 2) = q0 w / vy on the second branch
        w = math.sqrt(k / m)
        tau = 2.0 / w * (math.pi - math.atan((Fs - Fc) / k * w / vy))
        assert ends[0] - starts[0] == pytest.approx(tau, rel=1e-10)
    tr = simulate_spring_pull(ModelC(ModelCParams(Fc=Fc, Fs=Fs, Fv=Fv)), m=m, k=k, vy=vy, t_end=t_end, dt=dt)
    moving = tr.v != 0.0
    sim_starts = tr.t[1:][moving[1:] & ~moving[:-1]] - dt  # last stuck grid point
    sim_ends = tr.t[1:][~moving[1:] & moving[:-1]]
    n = len(starts)
    assert len(sim_starts) >= n and len(sim_ends) >= n
    tol = 4 * dt * n  # one-step quantisation of each event, accumulating per cycle
    np.testing.assert_allclose(sim_starts[:n], starts, atol=tol)
    np.testing.assert_allclose(sim_ends[:n], ends, atol=tol)
    for t_stop, x_stop in zip(ends, xs, strict=True):  # stick plateaus
        i = np.searchsorted(tr.t, t_stop + 1.0)
        assert tr.v[i] == 0.0
        assert tr.x[i] == pytest.approx(x_stop, abs=10 * vy * dt)


def test_karnopp_period_converges_to_model_c() -> None:
    m, k, vy = 1.0, 2.0, 0.1
    starts, _, _ = exact_model_c_stick_slip(m, k, vy, 1.0, 1.5, 0.0, 25.0)
    period = starts[1] - starts[0]
    errors = []
    for dt, DV in ((1e-3, 1e-2), (1e-3, 1e-3), (1e-4, 1e-4), (1e-4, 1e-5)):
        tr = simulate_spring_pull(Karnopp(KarnoppParams(Fc=1.0, Fs=1.5, DV=DV)), t_end=25.0, dt=dt)
        on = slip_onsets(tr.t, tr.v, 2 * DV)
        errors.append(abs((on[2] - on[1]) - period))
    # inside the window F = Fs, so leaving it after break-away takes ~sqrt(2 DV m / (k vy)):
    # the period bias shrinks like sqrt(DV)
    for coarse, fine in itertools.pairwise(errors):
        assert fine < 0.5 * coarse
    assert errors[-1] < 0.01 * period
