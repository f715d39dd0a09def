"""Batch stepping over N parameter sets equals N independent scalar models."""

from __future__ import annotations

import numpy as np
import pytest

from plant_emulator.friction import BATCH_FRICTION_MODELS, build_batch_friction, make_friction

N = 6
PARAMS: dict[str, dict[str, object]] = {
    "none": {},
    "coulomb": {"Fc": np.linspace(0.5, 1.5, N)},
    "viscous": {"Fv": np.linspace(0.0, 30.0, N)},
    "coulomb_viscous": {"Fc": np.linspace(0.5, 1.5, N), "Fv": 0.3},
    "stribeck": {
        "Fs": np.linspace(1.0, 2.0, N),
        "d": np.array([1, 2, 0.5, 1.5, 2, 2.0]),
        "form": np.array(["exponential", "lorentzian"] * 3),
    },
    "model_c": {"Fs": np.linspace(1.0, 2.0, N), "Fv": np.linspace(0, 0.5, N)},
    "karnopp": {"DV": np.geomspace(1e-4, 1e-2, N), "sliding": "exponential", "vs": 0.01},
    "dahl": {"alpha": np.array([1.0, 2.0, 0.5, 1.0, 3.0, 0.8]), "sigma": np.geomspace(1e3, 1e5, N)},
    "lugre": {
        "sigma0": np.geomspace(1e4, 1e5, N),
        "vd": np.array([0, 0, 0.01, 0.1, 0, 0.001]),
        "Fs": np.linspace(1.0, 2.0, N),
    },
}


def test_every_batch_model_is_covered() -> None:
    assert set(PARAMS) == set(BATCH_FRICTION_MODELS)


@pytest.mark.parametrize("name", list(PARAMS))
def test_batch_step_equals_scalar_steps(name: str) -> None:
    params = PARAMS[name]
    batch = build_batch_friction(name, params, N)
    scalars = []
    for i in range(N):
        kw = {k: (np.asarray(v)[i].item() if np.ndim(v) else v) for k, v in params.items()}
        scalars.append(make_friction(name, **kw))
    rng = np.random.default_rng(11)
    mass = np.linspace(0.5, 2.0, N)
    v = np.zeros(N)
    v_s = [0.0] * N
    batch.reset(0.0)
    for model in scalars:
        model.reset(0.0)
    dt = 1e-3
    got, want = [], []
    for step in range(1500):
        f = rng.normal(0.0, 2.0, N) if step % 200 < 150 else np.zeros(N)  # pushes and rests
        v, F = batch.step(v, f, mass, dt)
        F_s = []
        for i, model in enumerate(scalars):
            v_s[i], F_i = model.step(v_s[i], float(f[i]), float(mass[i]), dt)
            F_s.append(F_i)
        got.append(np.concatenate([v, F]))
        want.append(v_s + F_s)
        v = np.array(v_s)  # re-synchronise so that ulp differences cannot grow
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-9, atol=1e-12)
    for key, values in batch.state().items():
        assert values.shape == (N,), key


def test_batch_steady_state_matches_scalar() -> None:
    batch = build_batch_friction("lugre", {"Fs": np.array([1.2, 1.5])}, 2)
    ss = batch.steady_state_force(np.array([1e-3, -2e-3]))
    assert ss[0] == pytest.approx(make_friction("lugre", Fs=1.2).steady_state_force(1e-3))
    assert ss[1] == pytest.approx(make_friction("lugre", Fs=1.5).steady_state_force(-2e-3))


def test_batch_parameter_errors_name_parameter_and_index() -> None:
    with pytest.raises(ValueError, match=r"Fs\[2\].*0\.5"):
        build_batch_friction("lugre", {"Fs": np.array([1.5, 1.5, 0.5])}, 3)
    with pytest.raises(ValueError, match="shape"):
        build_batch_friction("lugre", {"Fs": np.array([1.5, 1.5])}, 3)
    with pytest.raises(ValueError, match="Fz"):
        build_batch_friction("lugre", {"Fz": 1.0}, 3)
    with pytest.raises(ValueError, match="armstrong"):
        build_batch_friction("armstrong", {}, 3)
