"""Scenario-table parsing and parameter validation: errors name the parameter and the bad value."""

from __future__ import annotations

import math

import pytest

from hil.config import ConfigError, Section
from plant_emulator.friction import (
    FRICTION_MODELS,
    FrictionModel,
    LuGre,
    LuGreParams,
    ModelCParams,
    ParameterError,
    build_friction,
    make_friction,
    params_class,
)


def table(**kw: object) -> Section:
    return Section(kw, "plant.friction")


def test_every_model_builds_with_defaults_and_steps() -> None:
    assert len(FRICTION_MODELS) == 14
    for name in FRICTION_MODELS:
        model = build_friction(table(model=name))
        assert isinstance(model, FrictionModel) and model.name == name
        v, F = model.step(0.0, 0.5, 1.0, 1e-3)
        assert math.isfinite(v) and math.isfinite(F)
        assert all(math.isfinite(x) for x in model.state().values())


def test_parameters_are_read_by_name() -> None:
    model = build_friction(table(model="lugre", sigma0=2e5, Fs=2, vs=0.002))
    assert isinstance(model, LuGre)
    assert model.params == LuGreParams(sigma0=2e5, Fs=2.0, vs=0.002)
    s = build_friction(table(model="stribeck", form="lorentzian", d=1))
    assert s.params.form == "lorentzian"
    b = build_friction(table(model="bristle", n=5, seed=3))
    assert b.params.n == 5


@pytest.mark.parametrize(
    ("kw", "key", "value"),
    [
        ({"model": "lugre", "Fs": 0.5}, "plant.friction.Fs", "0.5"),
        ({"model": "lugre", "vs": 0.0}, "plant.friction.vs", "0.0"),
        ({"model": "lugre", "sigma0": -1.0}, "plant.friction.sigma0", "-1.0"),
        ({"model": "model_c", "Fc": 2.0, "Fs": 1.0}, "plant.friction.Fs", "1.0"),
        ({"model": "karnopp", "DV": -1e-3}, "plant.friction.DV", "-0.001"),
        ({"model": "dahl", "alpha": 0}, "plant.friction.alpha", "0"),
        ({"model": "bliman_sorine2", "eta": 1.5}, "plant.friction.eta", "1.5"),
        ({"model": "reset_integrator", "z0": 0}, "plant.friction.z0", "0"),
        ({"model": "bristle", "n": 0}, "plant.friction.n", "0"),
        ({"model": "stribeck", "form": "gauss"}, "plant.friction.form", "gauss"),
        ({"model": "lugre", "Fz": 1.0}, "plant.friction.Fz", ""),
        ({"model": "lugre", "Fs": "big"}, "plant.friction.Fs", "big"),
        ({"model": "lugre", "Fs": math.nan}, "plant.friction.Fs", "nan"),
        ({"model": "lugri"}, "plant.friction.model", "lugri"),
    ],
)
def test_bad_values_name_the_key_and_value(kw: dict, key: str, value: str) -> None:
    with pytest.raises(ConfigError) as err:
        build_friction(table(**kw))
    assert key in str(err.value) and value in str(err.value)


def test_dataclass_validation_names_parameter() -> None:
    with pytest.raises(ParameterError, match=r"LuGreParams\.vs.*> 0.*-1"):
        LuGreParams(vs=-1.0)
    with pytest.raises(ValueError, match=r"ModelCParams\.Fs.*Fc"):
        ModelCParams(Fc=1.0, Fs=0.9)
    with pytest.raises(ValueError, match="unknown parameter"):
        make_friction("lugre", sigma3=1.0)
    with pytest.raises(ValueError, match="lugri"):
        params_class("lugri")


def test_params_document_units() -> None:
    from dataclasses import fields

    for name in FRICTION_MODELS:
        for f in fields(params_class(name)):
            assert f.metadata.get("unit") and f.metadata.get("doc"), (name, f.name)
