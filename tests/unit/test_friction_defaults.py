"""The friction models' defaults are one standard set, and their bounds are where the physics puts them.

Defaults: Table I of Canudas de Wit, Olsson, Åström & Lischinsky (1995), "A new model for control of
systems with friction" (docs/theory.md §lugre): sigma0 = 1e5 N/m, sigma1 = sqrt(1e5) N s/m,
sigma2 = 0.4 N s/m, Fc = 1 N, Fs = 1.5 N, vs = 1e-3 m/s, with d = 2 (the paper's Gaussian). Every model
states that contact in its own parameters (docs/theory.md §friction), so a scenario that swaps the
model keeps the same contact: Armstrong's Fs_inf is Fs - Fc; Dahl's rest stiffness is sigma0; the
reset integrator slides at sigma0 z0 = Fc and holds (1 + a) sigma0 z0 = Fs; Bliman-Sorine's first
order is Dahl (f1 = Fc, f1/eps_f = sigma0) and its second order peaks near f1 = Fs and slides at
f1 - f2 = Fc; N bristles of stiffness sigma0/N that break at delta_s give the first peak
N (sigma0/N) delta_s = Fs. Model c (and Karnopp's window around it) is the stick-slip oracle of
§exp-stick-slip, without viscous friction (Fv = 0). The extensions default to the original models
(LuGre vd = 0: constant sigma1; bristle sigma1 = 0; Armstrong's tauL and gamma are not in Table I).

Bounds: a friction parameter is a physical magnitude. Zero is allowed where the model is defined at
zero (a force level, a damping, a time lag, a boost); it is refused where the model divides by it (a
velocity scale, a stiffness, a travel, an exponent, LuGre's and Dahl's Fc in g(v) and F/Fc). Any
small positive value is allowed.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from plant_emulator.friction.registry import FRICTION_MODELS, params_class
from plant_emulator.params import ParameterError

SIGMA0, SIGMA1, SIGMA2, FC, FS, VS = 1e5, math.sqrt(1e5), 0.4, 1.0, 1.5, 1e-3


def defaults(model: str):
    return params_class(model)()


def test_the_sliding_maps_default_to_table_one() -> None:
    for model in ("coulomb", "coulomb_viscous", "stribeck", "model_c", "karnopp", "armstrong"):
        assert defaults(model).Fc == FC, model
    for model in ("viscous", "coulomb_viscous", "stribeck", "armstrong"):
        assert defaults(model).Fv == SIGMA2, model
    for model in ("stribeck", "model_c", "karnopp"):
        assert defaults(model).Fs == FS, model
    for model in ("stribeck", "karnopp", "armstrong"):
        assert defaults(model).vs == VS, model
    for model in ("stribeck", "karnopp", "lugre"):
        assert defaults(model).d == 2.0, model  # Gaussian
    assert defaults("stribeck").form == "exponential"
    # the stick-slip oracle: model c without viscous friction, and Karnopp's window around model c
    assert defaults("model_c").Fv == 0.0
    assert defaults("karnopp").Fv == 0.0 and defaults("karnopp").sliding == "coulomb_viscous"


def test_lugre_defaults_are_table_one() -> None:
    p = defaults("lugre")
    assert (p.sigma0, p.sigma1, p.sigma2, p.Fc, p.Fs, p.vs, p.d) == (SIGMA0, SIGMA1, SIGMA2, FC, FS, VS, 2.0)
    assert p.vd == 0.0  # constant sigma1, as in the paper
    # why sigma1 = sqrt(1e5): the stuck unit mass is damped at zeta = 1/2
    assert (p.sigma1 + p.sigma2) / (2 * math.sqrt(p.sigma0 * 1.0)) == pytest.approx(0.5, abs=1e-3)


def test_the_dynamic_models_state_the_same_contact() -> None:
    a = defaults("armstrong")
    assert a.Fc + a.Fs_inf == FS and a.sigma0 == SIGMA0 and a.sigma1 == pytest.approx(SIGMA1, abs=5e-3)
    dahl = defaults("dahl")
    assert (dahl.sigma, dahl.Fc, dahl.alpha) == (SIGMA0, FC, 1.0)
    r = defaults("reset_integrator")
    assert r.sigma0 == SIGMA0 and r.sigma1 == pytest.approx(SIGMA1, abs=5e-3)
    assert r.sigma0 * r.z0 == pytest.approx(FC) and (1 + r.a) * r.sigma0 * r.z0 == pytest.approx(FS)
    b1 = defaults("bliman_sorine1")
    assert b1.f1 == FC and b1.f1 / b1.eps_f == pytest.approx(SIGMA0)
    b2 = defaults("bliman_sorine2")
    assert b2.f1 == FS and b2.f1 - b2.f2 == FC
    assert 0 < b2.eta < 1
    br = defaults("bristle")
    assert br.n * br.sigma0 == SIGMA0  # the bristles together are the contact's stiffness
    assert br.n * br.sigma0 * br.delta_s == pytest.approx(FS)  # the first break-away peak
    assert br.sigma1 == 0.0 and br.seed == 0


#: parameters that may be zero (the model is defined there); every other numeric one must be > 0
ZERO_ALLOWED = {
    "coulomb": {"Fc"},
    "viscous": {"Fv"},
    "coulomb_viscous": {"Fc", "Fv"},
    "stribeck": {"Fc", "Fv"},
    "model_c": {"Fc", "Fv"},
    "karnopp": {"Fc", "Fv"},
    "armstrong": {"Fc", "Fv", "Fs_inf", "tauL", "gamma", "sigma1"},
    "dahl": set(),
    "bristle": {"sigma1"},
    "reset_integrator": {"sigma1", "a"},
    "bliman_sorine1": set(),
    "bliman_sorine2": {"f2"},
    "lugre": {"sigma1", "sigma2", "vd"},
}


def numeric_fields(model: str) -> list[str]:
    return [
        f.name
        for f in dataclasses.fields(params_class(model))
        if isinstance(f.default, float) and f.name not in ("Fs",)  # Fs is bounded by Fc, below
    ]


def with_value(model: str, name: str, value: float):
    cls = params_class(model)
    kwargs = {name: value}
    names = {f.name for f in dataclasses.fields(cls)}
    if name == "Fc" and "Fs" in names:
        kwargs["Fs"] = max(value, 0.0)  # Fs >= Fc: the smallest allowed stiction
    if name == "f1" and "f2" in names:
        kwargs["f2"] = 0.0  # f2 < f1
    return cls(**kwargs)


@pytest.mark.parametrize("model", [m for m in FRICTION_MODELS if m != "none"])
def test_zero_only_where_the_model_is_defined_and_any_small_positive_value(model: str) -> None:
    assert set(ZERO_ALLOWED) == set(FRICTION_MODELS) - {"none"}
    for name in numeric_fields(model):
        p = with_value(model, name, 1e-9)
        assert getattr(p, name) == 1e-9
        if name in ZERO_ALLOWED[model]:
            assert getattr(with_value(model, name, 0.0), name) == 0.0
        else:
            with pytest.raises(ParameterError, match=name):
                with_value(model, name, 0.0)
        with pytest.raises(ParameterError, match=name):
            with_value(model, name, -1e-9)


def test_the_rules_across_parameters() -> None:
    for model in ("stribeck", "model_c", "karnopp", "lugre"):
        cls = params_class(model)
        assert cls(Fc=1.0, Fs=1.0).Fs == 1.0  # stiction equal to Coulomb: allowed
        with pytest.raises(ParameterError, match="Fs"):
            cls(Fc=1.0, Fs=0.999)
    cls = params_class("bristle")
    assert cls(n=1).n == 1
    with pytest.raises(ParameterError, match="n"):
        cls(n=0)
    cls = params_class("bliman_sorine2")
    assert cls(eta=0.999).eta == 0.999
    with pytest.raises(ParameterError, match="eta"):
        cls(eta=1.0)
    assert cls(f1=1.0, f2=0.999).f2 == 0.999
    with pytest.raises(ParameterError, match="f2"):
        cls(f1=1.0, f2=1.0)
