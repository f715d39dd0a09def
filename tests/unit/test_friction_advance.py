"""FrictionModel.advance (n steps of the body in one call) is n calls of step, bit for bit.

The plant's per-period path runs the substeps of a period through ``advance``; LuGre and the frictionless
model override it with the step's arithmetic written out in one loop. Any difference in the order of an
operation would change the offline (and lockstep) runs: here it must show as an inequality.
"""

from __future__ import annotations

import math

import pytest

from plant_emulator.friction import FRICTION_MODELS, LuGre, LuGreParams, make_friction
from plant_emulator.friction.base import FrictionModel
from plant_emulator.friction.static import NoFriction
from plant_emulator.mechanics import Axis, MechanicsParams

H = 1e-4
STEPS = 10


def _forces(periods: int) -> list[float]:
    # a slow push past break-away and back: stick, slip, reversal, stick again
    return [2.0 * math.sin(2 * math.pi * k / periods) for k in range(periods)]


def _by_step(model: FrictionModel, periods: int) -> list[tuple[float, float, float, float]]:
    x = v = 0.0
    out = []
    for f_ext in _forces(periods):
        f_sum, f = 0.0, math.nan
        for _ in range(STEPS):
            v, f = model.step(v, f_ext, 1.0, H)
            x += H * v
            f_sum += f
        out.append((x, v, f, f_sum))
    return out


def _by_advance(model: FrictionModel, periods: int) -> list[tuple[float, float, float, float]]:
    x = v = 0.0
    out = []
    for f_ext in _forces(periods):
        x, v, f, f_sum = model.advance(x, v, f_ext, 1.0, H, STEPS, 0.0)
        out.append((x, v, f, f_sum))
    return out


@pytest.mark.parametrize("name", FRICTION_MODELS)
def test_advance_is_n_steps_bit_for_bit(name: str) -> None:
    periods = 400
    expected = _by_step(make_friction(name), periods)
    got = _by_advance(make_friction(name), periods)
    assert got == expected
    assert any(v != 0.0 for _, v, _, _ in got)  # the body really moved


def test_lugre_advance_keeps_its_state_like_step() -> None:
    a, b = LuGre(LuGreParams(vd=0.002, d=1.5)), LuGre(LuGreParams(vd=0.002, d=1.5))
    _by_step(a, 300)
    _by_advance(b, 300)
    assert (b.z, b.zdot) == (a.z, a.zdot)
    assert b.z != 0.0


@pytest.mark.parametrize("model", [LuGre(), NoFriction()])
def test_advance_refuses_a_bad_step_as_step_does(model: FrictionModel) -> None:
    with pytest.raises(ValueError):
        model.step(0.0, 1.0, 1.0, 0.0)
    with pytest.raises(ValueError):
        model.advance(0.0, 0.0, 1.0, 1.0, 0.0, 3, 0.0)


@pytest.mark.parametrize("spring", [0.0, 50.0])
def test_axis_advance_is_n_axis_steps(spring: float) -> None:
    """With or without a spring (the external force then changes every step) and with time summed step
    by step."""
    params = MechanicsParams(spring_stiffness=spring, anchor_velocity=0.01)
    a, b = Axis(params, make_friction("lugre")), Axis(params, make_friction("lugre"))
    f_sum_a = f_sum_b = 0.0
    for torque in _forces(200):
        for _ in range(STEPS):
            a.step(torque, H)
            f_sum_a += a.friction_force
        f_sum_b = b.advance(torque, H, STEPS, f_sum_b)
    assert (b.x, b.v, b.t, b.friction_force, f_sum_b) == (a.x, a.v, a.t, a.friction_force, f_sum_a)
    assert b.advance(1.0, H, 0, f_sum_b) == f_sum_b  # no steps: nothing moves
    assert (b.x, b.t) == (a.x, a.t)


@pytest.mark.parametrize("name", FRICTION_MODELS)
def test_state_values_are_the_state_in_its_order(name: str) -> None:
    """The plant's per-period row takes the friction state as values (no dict): the same numbers in
    the order of the state's names, before and after the model has moved."""
    model = make_friction(name)
    names = tuple(model.state())
    for f_ext in (0.0, 2.0, -3.0):
        model.advance(0.0, 0.0, f_ext, 1.0, H, STEPS, 0.0)
        state = model.state()
        assert tuple(state) == names
        assert model.state_values() == tuple(state[n] for n in names)
