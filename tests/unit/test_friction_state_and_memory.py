"""Friction model state that only shows over time: Dahl's exact update, Armstrong's frictional memory,
the travelled path, resets, and what the parameter blocks promise (frozen, slotted dataclasses).

Dahl (1968; docs/theory.md §dahl): dF/dx = sigma |1 - F sgn(dx)/Fc|^alpha sgn(1 - F sgn(dx)/Fc); the
update over a displacement is its exact solution, so it agrees with a fine numerical integration and
two displacements in one direction compose (rate independence). Armstrong's Stribeck term sees
v(t - tauL) (§armstrong), interpolated linearly, so on a velocity ramp it is exactly the ramp delayed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_emulator.drive import DriveParams
from plant_emulator.friction.armstrong import Armstrong, ArmstrongParams
from plant_emulator.friction.bliman_sorine import BlimanSorine1, BlimanSorine2
from plant_emulator.friction.dahl import BatchDahl, Dahl, DahlParams, dahl_update
from plant_emulator.friction.experiments import frictional_lag, simulate_force
from plant_emulator.friction.lugre import LuGre, LuGreParams
from plant_emulator.friction.reference import lugre_spring_pull_reference
from plant_emulator.friction.registry import FRICTION_MODELS, params_class
from plant_emulator.friction.sliding import SlidingCoefficients
from plant_emulator.friction.static import NoFriction, Viscous, ViscousParams


def dahl_ode(F0: float, dx: float, sigma: float, Fc: float, alpha: float) -> float:
    s = math.copysign(1.0, dx)

    def rhs(x: float, F: np.ndarray) -> list[float]:
        u = 1.0 - F[0] * s / Fc
        return [sigma * abs(u) ** alpha * math.copysign(1.0, u) * s]

    sol = solve_ivp(rhs, (0.0, abs(dx)), [F0], rtol=1e-11, atol=1e-13, method="LSODA")
    return float(sol.y[0, -1])


@pytest.mark.parametrize("alpha", [0.5, 1.0, 2.0])
@pytest.mark.parametrize(("F0", "dx"), [(0.0, 3e-6), (0.4, -5e-6), (-0.9, 8e-6), (0.9, 1e-6)])
def test_dahl_update_is_the_exact_solution(alpha: float, F0: float, dx: float) -> None:
    sigma, Fc = 2e5, 1.2
    got = dahl_update(F0, dx, sigma, Fc, alpha)
    assert got == pytest.approx(dahl_ode(F0, dx, sigma, Fc, alpha), rel=1e-6, abs=1e-9)
    # rate independence: two moves in one direction are one move
    assert dahl_update(dahl_update(F0, dx / 3, sigma, Fc, alpha), 2 * dx / 3, sigma, Fc, alpha) == pytest.approx(
        got, rel=1e-9, abs=1e-12
    )
    assert dahl_update(F0, 0.0, sigma, Fc, alpha) == F0


def test_dahl_below_alpha_one_reaches_the_coulomb_level_in_a_finite_travel() -> None:
    # alpha < 1: u^(1 - alpha) falls linearly in the path and hits 0; alpha >= 1 only approaches Fc
    assert dahl_update(-0.9, 1e-3, 2e5, 1.2, 0.5) == 1.2
    assert dahl_update(0.9, -1e-3, 2e5, 1.2, 0.5) == -1.2
    assert dahl_update(1.2, 1e-6, 2e5, 1.2, 0.5) == 1.2  # at the level: stays
    assert 1.19 < dahl_update(0.0, 1e-3, 2e5, 1.2, 2.0) < 1.2


def test_dahl_step_is_the_update_and_batch_dahl_resets_to_the_sliding_level() -> None:
    p = DahlParams(sigma=2e5, Fc=1.2, alpha=2.0)
    d = Dahl(p)
    _, F = d.step(1e-3, 0.0, math.inf, 1e-3)
    assert pytest.approx(dahl_update(0.0, 1e-6, 2e5, 1.2, 2.0)) == F and d.state()["z"] == pytest.approx(F / 2e5)
    b = BatchDahl({"sigma": np.full(3, 2e5), "Fc": np.array([0.5, 1.2, 3.0]), "alpha": np.ones(3)}, 3)
    b.reset(np.array([1.0, -2.0, 0.0]))
    assert b.F.tolist() == [0.5, -1.2, 0.0]
    d1 = Dahl(DahlParams(Fc=3.0))
    d1.reset(-0.1)
    assert d1.F == -3.0


def test_armstrong_stribeck_term_sees_the_delayed_velocity() -> None:
    dt, tauL, a = 1e-3, 2.5e-3, 0.5  # tauL is not a whole number of steps: interpolated
    p = ArmstrongParams(Fc=0.6, Fv=0.2, Fs_inf=0.8, vs=2e-3, tauL=tauL, gamma=0.5)
    arm = Armstrong(p)
    v0 = 1e-3
    arm.reset(v0)
    for k in range(40):
        v = v0 + a * k * dt
        _, F = arm.step(v, 0.0, math.inf, dt)
        lag = v0 + a * max(k * dt - tauL, 0.0) if k * dt - tauL > -1e-12 else v0  # before the history: v0
        expected = p.Fc + p.Fs_inf / (1 + (lag / p.vs) ** 2) + p.Fv * v
        assert pytest.approx(expected, rel=1e-9) == F, k
    assert arm.state()["stuck"] == 0.0


def test_the_travelled_path_and_reset_states() -> None:
    for model in (BlimanSorine1(), BlimanSorine2()):
        model.reset(0.0)
        for v in (1e-3, -2e-3, 0.0, 5e-4):
            model.step(v, 0.0, math.inf, 1e-3)
        assert model.state()["s"] == pytest.approx((1e-3 + 2e-3 + 0.0 + 5e-4) * 1e-3)
    lugre = LuGre(LuGreParams())
    lugre.step(0.1, 0.0, math.inf, 1e-3)
    assert lugre.state()["zdot"] != 0.0
    lugre.reset(0.2)
    assert lugre.state() == {"z": pytest.approx(LuGreParams().g(0.2) / 1e5), "zdot": 0.0}


def test_a_viscous_body_under_a_reversing_force_passes_through_zero() -> None:
    # no Coulomb level (cm = 0): nothing holds the body at v = 0, the implicit viscous step just crosses
    vis = Viscous(ViscousParams(Fv=0.5))
    v1, F = vis.step(0.1, -1000.0, 1.0, 1e-3)
    assert v1 == pytest.approx((0.1 - 1e-3 * 1000.0) / (1 + 1e-3 * 0.5)) and v1 < 0
    assert pytest.approx(0.5 * v1) == F


def test_experiment_defaults() -> None:
    tr = simulate_force(NoFriction(), lambda t: 1.0, t_end=0.01, dt=1e-3)
    assert tr.x[0] == 0.0 and tr.v[0] == 0.0  # from rest at the origin
    # frictional_lag starts from the steady state of v0 unless told otherwise: F is at Fc from the start
    _, F = frictional_lag(Dahl(DahlParams(Fc=0.8)), v0=0.01, a=0.005, w=20 * math.pi, dt=1e-4, periods=1)
    assert F[0] == pytest.approx(0.8)
    _, F_rest = frictional_lag(
        Dahl(DahlParams(Fc=0.8)), v0=0.01, a=0.005, w=20 * math.pi, dt=1e-4, periods=1, reset_v=0.0
    )
    assert F_rest[0] < 0.8 * (1 - 1e-3)


def test_the_lugre_reference_returns_consistent_states() -> None:
    t = np.linspace(0.0, 0.3, 301)
    ref = lugre_spring_pull_reference(LuGreParams(), t)
    assert np.allclose(ref["t"], t)
    assert np.allclose(np.gradient(ref["x"], t), ref["v"], atol=2e-3)  # v is dx/dt
    assert np.max(np.abs(ref["z"])) <= 1.5 / 1e5 * (1 + 1e-6)  # |z| <= Fs/sigma0
    assert int(ref["nfev"]) > 0


def test_parameter_blocks_are_frozen_and_slotted() -> None:
    # docs/parameters.md: "a frozen dataclass": a model cannot change its parameters behind the schema
    classes = [params_class(m) for m in FRICTION_MODELS] + [DriveParams, SlidingCoefficients]
    for cls in classes:
        obj = cls() if cls is not SlidingCoefficients else cls(1.0, 1.0, 1e-3, 2.0, False, 0.0, 1.0, 0.0, False)
        assert dataclasses.is_dataclass(obj) and "__slots__" in vars(cls) and not hasattr(obj, "__dict__"), cls
        for f in dataclasses.fields(obj)[:1]:
            with pytest.raises(dataclasses.FrozenInstanceError):
                setattr(obj, f.name, getattr(obj, f.name))


@pytest.mark.parametrize("v", [2e-4, -5e-4])
def test_bliman_sorine_from_rest_is_exponential_in_the_path(v: float) -> None:
    # §bliman-sorine: each element is a first-order Dahl in the travelled path s: X = X_ss (1 - e^(-s/L))
    dt, sg = 1e-3, math.copysign(1.0, v)
    one = BlimanSorine1(BlimanSorine1.Params(f1=0.7, eps_f=2e-5))
    two = BlimanSorine2(BlimanSorine2.Params(f1=1.9, f2=0.4, eps_f=1e-4, eta=0.2))
    for k in range(1, 60):
        s = k * abs(v) * dt
        _, F1 = one.step(v, 0.0, math.inf, dt)
        _, F2 = two.step(v, 0.0, math.inf, dt)
        assert pytest.approx(sg * 0.7 * (1 - math.exp(-s / 2e-5)), rel=1e-9, abs=1e-12) == F1
        expected = sg * (1.9 * (1 - math.exp(-s / (0.2 * 1e-4))) - 0.4 * (1 - math.exp(-s / 1e-4)))
        assert pytest.approx(expected, rel=1e-9, abs=1e-12) == F2
    assert two.state()["X1"] == pytest.approx(sg * 1.9 * (1 - math.exp(-59 * abs(v) * dt / 2e-5)))


def test_armstrong_stuck_is_the_implicit_spring_damper() -> None:
    # §armstrong: stuck, m x'' = f - sigma0 xp - sigma1 v, integrated implicitly (backward Euler)
    m, dt, f = 0.5, 1e-3, 0.3
    p = ArmstrongParams(Fc=1.0, Fs_inf=0.5, sigma0=1e4, sigma1=20.0, tauL=0.0)
    arm = Armstrong(p)
    v = xp = 0.0
    for _ in range(200):
        v_new = (v + dt / m * (f - p.sigma0 * xp)) / (1 + dt / m * p.sigma1 + dt / m * dt * p.sigma0)
        xp += dt * v_new
        got_v, F = arm.step(v, f, m, dt)
        assert got_v == pytest.approx(v_new, rel=1e-12, abs=1e-15)
        assert pytest.approx(p.sigma0 * xp + p.sigma1 * v_new, rel=1e-12, abs=1e-15) == F
        v = v_new
    assert arm.state()["stuck"] == 1.0 and arm.state()["xp"] == pytest.approx(f / p.sigma0, rel=0.01)  # ringing down
