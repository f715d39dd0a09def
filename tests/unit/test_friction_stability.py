"""Step-size bounds of the friction models: the linearised bound matches each model's actual step,
LuGre comes to rest just below max_stable_step and keeps oscillating 3x above it (the fake
oscillation of a light body), and check_step / min_substeps give the scenario advice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.friction import LuGre, make_friction
from plant_emulator.friction.registry import FRICTION_MODELS
from plant_emulator.friction.stability import (
    SAFETY,
    check_step,
    critical_step,
    max_stable_step,
    min_substeps,
    rest_stiffness_damping,
)

MASSES = [0.01, 1.0]


def tail_speed(model: LuGre, m: float, h: float, *, v0: float = 0.0, push: float = 0.0) -> float:
    """max |v| over the last 20 % of a run under zero force after a start at v0 or a 3 N push."""
    t_end = 0.1 if m < 0.1 else 1.0  # many stuck periods 2 pi sqrt(m/sigma0) after the stop
    t_push = 0.01 if push else 0.0
    model.reset(v0)
    v, n = v0, round(t_end / h)
    tail = 0.0
    for i in range(n):
        v, _ = model.step(v, push if i * h < t_push else 0.0, m, h)
        if not math.isfinite(v):
            return math.inf
        if i >= 0.8 * n:
            tail = max(tail, abs(v))
    return tail


@pytest.mark.parametrize("m", MASSES)
@pytest.mark.parametrize(("v0", "push"), [(0.05, 0.0), (0.0, 3.0)])
def test_lugre_comes_to_rest_just_below_the_bound(m: float, v0: float, push: float) -> None:
    h = 0.99 * max_stable_step(LuGre(), m)
    assert tail_speed(LuGre(), m, h, v0=v0, push=push) < 1e-4


@pytest.mark.parametrize("m", MASSES)
@pytest.mark.parametrize(("v0", "push"), [(0.05, 0.0), (0.0, 3.0)])
def test_lugre_keeps_moving_three_times_above_the_bound(m: float, v0: float, push: float) -> None:
    h = 3.0 * max_stable_step(LuGre(), m)
    assert tail_speed(LuGre(), m, h, v0=v0, push=push) > 1e-3  # limit cycle (or divergence)


def test_lugre_bound_at_the_review_cases() -> None:
    # review: m = 0.01 swings at h = 2 ms and 0.1 ms and rests at 2e-5 s
    h_max = max_stable_step(LuGre(), 0.01)
    assert 2e-5 < h_max < 1e-4
    assert h_max / SAFETY == pytest.approx(6.25e-5, rel=0.01)
    assert max_stable_step(LuGre(), 1.0) / SAFETY == pytest.approx(3.91e-3, rel=0.01)


@pytest.mark.parametrize("m", MASSES)
def test_critical_step_is_where_the_lugre_step_jacobian_leaves_the_unit_circle(m: float) -> None:
    # the bound must describe the model's own update: finite-difference Jacobian of (z, v) at rest
    k, c = rest_stiffness_damping(LuGre())
    h_crit = critical_step(k, c, m)

    def radius(h: float) -> float:
        eps = 1e-12  # |v| tiny: the exp-z term sigma0 |v| z / g is second order
        cols = []
        for z, v in ((eps, 0.0), (0.0, eps)):
            model = LuGre()
            model.z = z
            v1, _ = model.step(v, 0.0, m, h)
            cols.append([model.z / eps, v1 / eps])
        return float(max(abs(np.linalg.eigvals(np.array(cols).T))))

    assert radius(0.98 * h_crit) < 1.0 < radius(1.02 * h_crit)


def test_check_step_accepts_the_lecture_setups() -> None:
    assert check_step(LuGre(), 1.0, 1e-3 / 10, substeps=10) is None  # 1 kHz, 10 substeps
    for name in ("lugre", "dahl", "reset_integrator", "bliman_sorine2", "armstrong", "model_c"):
        assert check_step(make_friction(name), 1.0, 1e-3, substeps=1) is None, name


def test_check_step_names_the_model_and_the_substeps() -> None:
    m, dt, substeps = 0.01, 1e-3, 10
    msg = check_step(LuGre(), m, dt / substeps, substeps=substeps)
    assert msg is not None
    n = min_substeps(LuGre(), m, dt)
    assert "plant.friction (lugre)" in msg and f"scenario.substeps to at least {n}" in msg
    assert dt / n <= max_stable_step(LuGre(), m) < dt / (n - 1)
    assert check_step(LuGre(), m, dt / n, substeps=n) is None


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 1e-2, 3.9e-3, 4e-3])
def test_min_substeps_is_the_smallest_stable_split(dt: float) -> None:
    h_max = max_stable_step(LuGre(), 1.0)
    n = min_substeps(LuGre(), 1.0, dt)
    assert dt / n <= h_max
    assert n == 1 or dt / (n - 1) > h_max


STATIC = [
    ("none", {}),
    ("coulomb", {}),
    ("model_c", {}),
    ("model_c", {"Fv": 100.0}),
    ("karnopp", {"Fv": 100.0}),
    ("viscous", {"Fv": 100.0}),
    ("coulomb_viscous", {"Fv": 100.0}),
    ("stribeck", {"Fv": 100.0}),
    ("armstrong", {"Fv": 100.0}),
]


@pytest.mark.parametrize(("name", "kw"), STATIC)
def test_implicit_models_never_limit_the_step(name: str, kw: dict[str, float]) -> None:
    model = make_friction(name, **kw)
    assert max_stable_step(model, 1e-3) == math.inf
    assert min_substeps(model, 1e-3, 0.1) == 1 and check_step(model, 1e-3, 0.1) is None
    # why inf: Fv is implicit (and Armstrong's stick too), so h Fv/m = 1e3 still decays to rest
    model.reset(0.5)
    v = 0.5
    for _ in range(200):
        v, _ = model.step(v, 0.0, 0.01, 0.1)
    assert abs(v) <= (0.5 if name == "none" else 1e-12)  # frictionless: v is simply kept


@pytest.mark.parametrize("name", FRICTION_MODELS)
def test_every_registered_model_has_a_bound(name: str) -> None:
    assert max_stable_step(make_friction(name), 1.0) > 0.0
    assert max_stable_step(make_friction(name), math.inf) == math.inf  # prescribed velocity


def test_invalid_inputs() -> None:
    with pytest.raises(ValueError, match="mass"):
        max_stable_step(LuGre(), 0.0)
    with pytest.raises(ValueError, match="dt"):
        min_substeps(LuGre(), 1.0, 0.0)
    with pytest.raises(ValueError, match="h"):
        check_step(LuGre(), 1.0, -1e-3)
