"""Parameter schemas: a default and a bound are written once, in the declaration, and both the direct
constructor and a scenario table get exactly that default and that bound."""

from __future__ import annotations

from dataclasses import fields
from typing import Annotated

import pytest

from controller.laws import COMPENSATORS, PID, build_law
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import LuGreObserver
from controller.laws.open_loop import OpenLoop
from controller.laws.registry import LAWS
from controller.reference import build_reference, ramp, step
from hil.config import ConfigError, Section
from plant_emulator.drive import DriveParams
from plant_emulator.friction import FRICTION_MODELS, build_friction, params_class
from plant_emulator.mechanics import MechanicsParams
from plant_emulator.params import ParameterError, Spec, number, schema, validated

H = 0.01

# the smallest valid table of each compensator (its required keys)
REQUIRED = {
    "dither": {"amplitude": 0.1, "frequency": 5.0},
    "coulomb": {"Fc": 1.0},
    "adaptive_coulomb": {"k": 5.0, "mass": 1.0},
    "knocker": {"a": 0.1, "tau": 0.02, "hk": 0.1},
    "lugre_observer": {},
}
COMPENSATOR_CLASSES = {cls.name: cls for cls in (Dither, CoulombFeedforward, AdaptiveCoulomb, Knocker, LuGreObserver)}


def _just_outside(spec: Spec) -> float | None:
    """A value that breaks the spec's lower or upper bound by the smallest step the rule can see."""
    if spec.gt is not None:
        return spec.gt
    if spec.ge is not None:
        return spec.ge - 1.0
    if spec.le is not None:
        return spec.le + 1.0
    return None


def _rule(spec: Spec) -> str:
    if spec.gt is not None:
        return f"must be > {spec.gt:g}"
    if spec.ge is not None:
        return f"must be >= {spec.ge:g}"
    return f"must be <= {spec.le:g}"


def _bounded(target: object) -> list[tuple[str, Spec]]:
    return [(e.name, e.spec) for e in schema(target) if e.spec.kind == "number" and _just_outside(e.spec) is not None]


def test_every_compensator_is_built_from_its_constructors_schema() -> None:
    assert set(COMPENSATOR_CLASSES) == set(COMPENSATORS) == set(REQUIRED)
    for name, cls in COMPENSATOR_CLASSES.items():
        entries = schema(cls)
        assert entries, name
        assert all(e.spec.doc and e.spec.unit for e in entries), name
        # the required keys of the table are exactly the parameters without a default
        assert {e.name for e in entries if e.required} == set(REQUIRED[name]), name


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_compensator_bounds_come_from_the_schema(name: str) -> None:
    cls = COMPENSATOR_CLASSES[name]
    bounded = _bounded(cls)
    assert bounded, name
    for key, spec in bounded:
        table = {"law": "pid", "K": 1.0, "compensation": {name: REQUIRED[name] | {key: _just_outside(spec)}}}
        with pytest.raises(ConfigError) as err:
            build_law(Section(table, "controller"), H)
        assert str(err.value).startswith(f"controller.compensation.{name}.{key}: {_rule(spec)}, got "), err.value


def test_pid_bounds_and_defaults_come_from_the_schema() -> None:
    entries = {e.name: e for e in schema(PID)}
    # the table's defaults are the signature's: Ti = inf, Td = 0, N = 10, b = 1, c = 0, ...
    law = build_law(Section({"law": "pid", "K": 2.0}, "controller"), H)
    direct = PID(H, K=2.0)
    for key in ("Ti", "Td", "N", "b", "c", "antiwindup", "source", "u_min", "u_max", "u_ff", "feedback", "derivative"):
        assert getattr(law, key) == getattr(direct, key) == entries[key].default, key
    for key, spec in _bounded(PID):
        bad = _just_outside(spec)
        with pytest.raises(ConfigError, match=rf"^controller\.{key}: {_rule(spec)}, got "):
            build_law(Section({"law": "pid", "K": 1.0, key: bad}, "controller"), H)
        with pytest.raises(ParameterError, match=rf"^{key}: {_rule(spec)}, got "):
            PID(H, **({"K": 1.0} | {key: bad}))


@pytest.mark.parametrize("model", FRICTION_MODELS)
def test_friction_defaults_and_bounds_come_from_the_fields(model: str) -> None:
    pcls = params_class(model)
    assert build_friction(Section({"model": model}, "plant.friction")).params == pcls()
    for f in fields(pcls):
        spec = f.metadata["spec"]
        bad = _just_outside(spec) if spec.kind == "number" else None
        if bad is None:
            continue
        with pytest.raises(ConfigError) as err:
            build_friction(Section({"model": model, f.name: bad}, "plant.friction"))
        assert str(err.value).startswith(f"plant.friction.{f.name}: {_rule(spec)}, got "), err.value


def test_drive_and_mechanics_tables_take_the_dataclass_defaults() -> None:
    from hil.scenario import scenarios_from_dict

    (scn,) = scenarios_from_dict({"scenario": {"name": "t", "duration": 0.1}})
    assert scn.drive == DriveParams() and scn.mechanics == MechanicsParams()
    for key, spec in _bounded(DriveParams):
        raw = {"scenario": {"name": "t", "duration": 0.1}, "drive": {key: _just_outside(spec)}}
        with pytest.raises(ConfigError, match=rf"drive\.{key}: {_rule(spec)}, got "):
            scenarios_from_dict(raw)


def test_reference_defaults_are_the_functions_own() -> None:
    r = build_reference(Section({"kind": "step"}, "reference"))
    assert [r(t) for t in (-1.0, 0.0, 1.0)] == [step()(t) for t in (-1.0, 0.0, 1.0)]
    with pytest.raises(ParameterError, match="slope: expected a number"):
        ramp("steep")


class Gain(OpenLoop):
    """A law declared only by its signature: u = k r."""

    name = "gain"

    def __init__(self, dt: float, k: Annotated[float, number("-", "gain", gt=0, le=5)] = 2.0) -> None:
        super().__init__(dt, "reference")
        self.k = validated(Gain, locals())["k"]


def test_a_new_law_gets_its_table_keys_defaults_and_bounds_from_its_signature(monkeypatch) -> None:
    """The mechanism itself: the builder states nothing, yet the table is read, defaulted and bounded."""
    monkeypatch.setitem(LAWS, "gain", lambda s, dt: s.build(Gain, dt))
    assert build_law(Section({"law": "gain"}, "controller"), H).k == 2.0
    law = build_law(Section({"law": "gain", "k": 3}, "controller"), H)
    assert law.k == 3.0 and isinstance(law.k, float)
    with pytest.raises(ConfigError, match=r"^unknown key\(s\): controller\.kk$"):
        build_law(Section({"law": "gain", "kk": 3}, "controller"), H)
    with pytest.raises(ConfigError, match=r"^controller\.k: must be <= 5, got 6\.0$"):
        build_law(Section({"law": "gain", "k": 6}, "controller"), H)
    with pytest.raises(ParameterError, match=r"^k: must be > 0, got 0\.0$"):
        Gain(H, k=0)
