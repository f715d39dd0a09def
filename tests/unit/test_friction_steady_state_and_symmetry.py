"""Every friction model: its steady state is its documented curve, it is reached by sliding, and the
model is odd (a mirrored input gives the mirrored motion and force).

docs/theory.md §friction: "The steady-state force of every dynamic model below is such a curve,
F_ss(v) = C(|v|) sgn v + Fv v" with each model's own C (§static-maps, §karnopp, §armstrong, §dahl,
§reset-integrator, §bliman-sorine, §bristle, §lugre). Here the curve is written out per model from
those formulas, on parameters away from the defaults (so no coincidence of 1 N and 1.5 N hides a swapped
term); a model reset to velocity v (docstrings: "at its steady state for v0") and slid at v stays on it;
and friction has no preferred direction (Olsson et al. 1998), so driving the body with -f(t) from rest
gives -x(t), -v(t) and -F(t) exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.friction.experiments import simulate_force, simulate_velocity
from plant_emulator.friction.registry import FRICTION_MODELS, make_friction
from plant_emulator.friction.stribeck import stribeck_magnitude

FC, FS, FV, VS, D = 0.7, 1.9, 0.3, 2e-3, 1.5
PARAMS: dict[str, dict[str, object]] = {
    "none": {},
    "coulomb": {"Fc": FC},
    "viscous": {"Fv": FV},
    "coulomb_viscous": {"Fc": FC, "Fv": FV},
    "stribeck": {"Fc": FC, "Fs": FS, "Fv": FV, "vs": VS, "d": D},
    "model_c": {"Fc": FC, "Fs": FS, "Fv": FV},
    "karnopp": {"Fc": FC, "Fs": FS, "Fv": FV, "DV": 1e-5},
    "armstrong": {"Fc": FC, "Fv": FV, "Fs_inf": FS - FC, "vs": VS, "tauL": 0.0, "gamma": 0.5},
    "dahl": {"sigma": 3e4, "Fc": FC, "alpha": 1.0},
    "bristle": {"n": 12, "sigma0": 4e3, "delta_s": 2e-5, "sigma1": 0.2},
    "reset_integrator": {"sigma0": 5e4, "sigma1": 100.0, "a": 0.7, "z0": 2e-5},
    "bliman_sorine1": {"f1": FC, "eps_f": 2e-5},
    "bliman_sorine2": {"f1": FS, "f2": 0.4, "eps_f": 1e-4, "eta": 0.2},
    "lugre": {"sigma0": 5e4, "sigma1": 200.0, "sigma2": FV, "Fc": FC, "Fs": FS, "vs": VS, "d": D},
}


def curve(model: str, v: float) -> float:
    """F_ss(v) of docs/theory.md, per model."""
    if v == 0.0:
        return 0.0
    s, a = math.copysign(1.0, v), abs(v)
    gauss = FC + (FS - FC) * math.exp(-((a / VS) ** D))
    return {
        "none": 0.0,
        "coulomb": FC * s,
        "viscous": FV * v,
        "coulomb_viscous": FC * s + FV * v,
        "stribeck": gauss * s + FV * v,
        "model_c": FC * s + FV * v,
        "karnopp": FC * s + FV * v,
        "armstrong": (FC + (FS - FC) / (1 + (a / VS) ** 2)) * s + FV * v,
        "dahl": FC * s,
        "bristle": 12 * 4e3 * 2e-5 / 3 * s + 0.2 * v,
        "reset_integrator": 5e4 * 2e-5 * s,
        "bliman_sorine1": FC * s,
        "bliman_sorine2": (FS - 0.4) * s,
        "lugre": gauss * s + FV * v,
    }[model]


VELOCITIES = [1e-4, 5e-4, 2e-3, 6e-3, 0.05, 1.0]


@pytest.mark.parametrize("model", FRICTION_MODELS)
def test_the_steady_state_force_is_the_documented_curve(model: str) -> None:
    assert set(PARAMS) == set(FRICTION_MODELS)
    f = make_friction(model, **PARAMS[model])
    assert f.steady_state_force(0.0) == 0.0
    for v in VELOCITIES:
        for w in (v, -v):
            assert f.steady_state_force(w) == pytest.approx(curve(model, w), rel=1e-12, abs=1e-15), (model, w)


def test_the_stribeck_shapes() -> None:
    lor = make_friction("stribeck", Fc=FC, Fs=FS, Fv=FV, vs=VS, d=D, form="lorentzian")
    for v in VELOCITIES:
        assert lor.steady_state_force(v) == pytest.approx(FC + (FS - FC) / (1 + (v / VS) ** D) + FV * v)
        assert lor.steady_state_force(-v) == -lor.steady_state_force(v)
    for sliding, shape in (("exponential", lambda r: math.exp(-(r**D))), ("lorentzian", lambda r: 1 / (1 + r**D))):
        k = make_friction("karnopp", Fc=FC, Fs=FS, Fv=FV, vs=VS, d=D, sliding=sliding, DV=1e-5)
        for v in VELOCITIES:
            assert k.steady_state_force(v) == pytest.approx(FC + (FS - FC) * shape(v / VS) + FV * v)
    # the Gaussian special case d = 2 (a fast path)
    g = make_friction("stribeck", Fc=FC, Fs=FS, vs=VS, d=2.0, Fv=0.0)
    assert g.steady_state_force(VS) == pytest.approx(FC + (FS - FC) / math.e)


@pytest.mark.parametrize("model", [m for m in FRICTION_MODELS if m not in ("bristle",)])
def test_reset_to_a_velocity_and_sliding_there_stays_on_the_curve(model: str) -> None:
    # (the bristle model's steady state is a mean over random re-bonding, not a sample value)
    for v in (3e-3, -0.05, 0.4):
        f = make_friction(model, **PARAMS[model])
        tr = simulate_velocity(f, np.full(400, v), dt=1e-4, reset_v=v)
        assert tr.F[-1] == pytest.approx(curve(model, v), rel=1e-6, abs=1e-9), (model, v)
        assert tr.F[1] == pytest.approx(curve(model, v), rel=1e-6, abs=1e-9), (model, v)  # from the first step


@pytest.mark.parametrize("model", [m for m in FRICTION_MODELS if m != "bristle"])
def test_friction_is_odd(model: str) -> None:
    # (the bristle model re-bonds at seeded random deflections, which a mirrored run does not mirror)
    def push(t: float) -> float:
        return 2.5 * math.sin(2 * math.pi * t / 0.3) + (1.5 if t > 0.4 else 0.0)

    a = simulate_force(make_friction(model, **PARAMS[model]), push, t_end=0.8, dt=1e-4, mass=0.5)
    b = simulate_force(make_friction(model, **PARAMS[model]), lambda t: -push(t), t_end=0.8, dt=1e-4, mass=0.5)
    assert np.max(np.abs(a.v)) > 1e-3  # it moved
    assert np.array_equal(b.x, -a.x) and np.array_equal(b.v, -a.v) and np.array_equal(b.F, -a.F), model


@pytest.mark.parametrize("model", FRICTION_MODELS)
def test_a_step_needs_a_positive_mass_and_step(model: str) -> None:
    f = make_friction(model, **PARAMS[model])
    for mass, dt, name in ((1.0, 0.0, "dt"), (1.0, -1e-3, "dt"), (0.0, 1e-3, "mass"), (-1.0, 1e-3, "mass")):
        with pytest.raises(ValueError, match=name):
            f.step(0.1, 0.0, mass, dt)
    with pytest.raises(ValueError, match="dt"):
        f.step(0.1, 0.0, 1.0, math.nan)
    assert all(isinstance(x, float) for x in f.state().values())


def test_the_stribeck_magnitude_is_exponential_unless_asked() -> None:
    # §static-maps: C(|v|) = Fc + (Fs - Fc) exp(-(|v|/vs)^d), the Lorentzian 1/(1 + r^d) only when asked
    for speed in (0.0, 5e-4, 2e-3, 0.1):
        r = speed / VS
        assert stribeck_magnitude(speed, FC, FS, VS, D) == pytest.approx(FC + (FS - FC) * math.exp(-(r**D)))
        assert stribeck_magnitude(speed, FC, FS, VS, 2.0) == pytest.approx(FC + (FS - FC) * math.exp(-(r**2)))
        assert stribeck_magnitude(speed, FC, FS, VS, D, True) == pytest.approx(FC + (FS - FC) / (1 + r**D))
