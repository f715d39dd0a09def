"""Encoder noise, load disturbances and friction drift: pure pieces, scenario tables, the plant node."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.config import ConfigError
from hil.run.offline import run_offline
from hil.scenario import scenarios_from_dict
from plant_emulator.disturbance import FrictionLevel, LevelParams, LoadDisturbance, LoadTerm
from plant_emulator.friction.registry import make_friction
from plant_emulator.noise import EncoderNoise, NoiseParams


def _scenario(**plant) -> dict:
    return {
        "scenario": {"name": "inputs", "duration": 2.0, "rate_hz": 100, "substeps": 10},
        "plant": {"inertia": 1.0, **plant},
        "drive": {"torque_limit": 1.0, "encoder_counts_per_unit": 1e4, "watchdog_timeout": 0.1},
        "controller": {"law": "pid", "K": 2.0, "Td": 1.0, "derivative": "velocity"},
        "reference": {"kind": "constant", "value": 0.0},
    }


def test_noise_is_a_function_of_the_seed_and_the_sync_only() -> None:
    a = EncoderNoise(NoiseParams(position_sigma=1e-3, seed=7), 1000)
    b = EncoderNoise(NoiseParams(position_sigma=1e-3, seed=7), 1000)
    assert [b(k) for k in (5, 5, 3)] == [a(5), a(5), a(3)]  # reading order and repeats do not matter
    assert a(2000) == b(2000)  # past the planned run, still reproducible
    c = EncoderNoise(NoiseParams(position_sigma=1e-3, seed=8), 1000)
    assert a(5) != c(5)
    x = np.array([a(k)[0] for k in range(1000)])
    assert np.std(x) == pytest.approx(1e-3, rel=0.1) and abs(np.mean(x)) < 2e-4


def test_noise_reaches_the_encoder_before_quantisation() -> None:
    sigma, cpu = 3e-4, 1e4  # 3 counts
    (scn,) = scenarios_from_dict(_scenario(noise={"position_sigma": sigma, "seed": 1}))
    plant = run_offline(scn).plant.trace.as_dict()
    meas, x, noise = plant["x_meas"], plant["x"], plant["noise"]
    n = min(len(x), len(meas))
    counts = meas[:n] * cpu
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # still whole counts
    # the encoder counted the noisy position: floor((x + n) cpu + 1/2)
    np.testing.assert_array_equal(np.floor((x[:n] + noise[:n]) * cpu + 0.5), np.round(counts))
    assert np.std(noise[:n]) == pytest.approx(sigma, rel=0.2)
    (clean,) = scenarios_from_dict(_scenario())
    assert np.all(run_offline(clean).plant.trace.column("noise")[:n] == 0.0)


def test_load_terms_sum_and_act_on_the_body() -> None:
    d = LoadDisturbance(
        [
            LoadTerm("step", amplitude=0.5, t0=1.0),
            LoadTerm("ramp", slope=0.2, t0=0.0, t1=2.0),
            LoadTerm("sine", amplitude=0.1, frequency=1.0, t0=0.0),
        ]
    )
    assert d(0.5) == pytest.approx(0.1 + 0.1 * math.sin(math.pi))
    assert d(3.0) == pytest.approx(0.5 + 0.4 + 0.1 * math.sin(6 * math.pi), abs=1e-12)
    # open loop, no friction: a step load F from t0 gives v = F (t - t0) / m
    raw = _scenario(disturbance={"load": [{"kind": "step", "amplitude": 0.3, "t0": 0.5}]})
    raw["controller"] = {"law": "open_loop"}
    (scn,) = scenarios_from_dict(raw)
    plant = run_offline(scn).plant.trace.as_dict()
    t, v = plant["t"], plant["v"]
    np.testing.assert_allclose(v, 0.3 * np.clip(t - 0.5, 0, None), atol=1e-9)
    assert plant["disturbance"][np.searchsorted(t, 1.0)] == 0.3


def test_friction_level_scales_fc_and_fs() -> None:
    model = make_friction("model_c", Fc=1.0, Fs=1.5)
    lvl = FrictionLevel(LevelParams(kind="ramp", slope=-0.1), model)
    lvl.at(5.0, 0.0, 0.01)
    assert lvl.level == pytest.approx(0.5)
    assert model.step(0.0, 0.7, 1.0, 1e-3) == (0.0, 0.7)  # held below 0.75 = 0.5 Fs
    v1, force = model.step(0.0, 0.8, 1.0, 1e-3)
    assert v1 > 0.0 and force == pytest.approx(0.5)  # breaks away, then slides on 0.5 Fc
    lugre = make_friction("lugre")
    lvl = FrictionLevel(LevelParams(kind="sine", amplitude=0.5, frequency=0.25), lugre)
    lvl.at(1.0, 0.0, 0.01)  # quarter period: s = 1.5
    assert lugre.steady_state_force(1.0) == pytest.approx(1.5 * 1.0 + 0.4, rel=1e-9)
    with pytest.raises(ValueError, match="dahl"):
        FrictionLevel(LevelParams(kind="ramp", slope=0.1), make_friction("dahl"))


def test_temperature_model_reaches_its_steady_state() -> None:
    """C dT/dt = P - T/R: with P held, T -> P R; the level follows 1 + alpha T."""
    model = make_friction("coulomb", Fc=1.0)
    p = LevelParams(kind="temperature", heat_capacity=2.0, thermal_resistance=5.0, coefficient=-0.01)
    lvl = FrictionLevel(p, model)
    P, h = 3.0, 0.01
    for _ in range(20000):  # 200 s = 20 time constants
        lvl.at(0.0, P * h, h)
    assert lvl.temperature == pytest.approx(P * 5.0, rel=1e-6)
    assert lvl.level == pytest.approx(1 - 0.01 * 15.0, rel=1e-6)
    one = FrictionLevel(p, make_friction("coulomb", Fc=1.0))
    one.at(0.0, P * 1.0, 1.0)
    assert one.temperature == pytest.approx(P * 5.0 * (1 - math.exp(-1.0 / 10.0)), rel=1e-12)


@pytest.mark.parametrize(
    ("plant", "message"),
    [
        ({"noise": {"position_sigma": -1.0}}, r"plant\.noise\.position_sigma: must be >= 0"),
        ({"noise": {"sigma": 1.0}}, r"unknown key\(s\): plant\.noise\.sigma"),
        ({"noise": {"seed": 1.5}}, r"plant\.noise\.seed: expected an integer"),
        ({"disturbance": {"load": [{"kind": "pulse"}]}}, r"plant\.disturbance\.load\[0\]\.kind: expected one of"),
        (
            {"disturbance": {"load": [{"kind": "sine", "amplitude": 1.0}]}},
            r"plant\.disturbance\.load\[0\]\.frequency: required",
        ),
        (
            {"disturbance": {"load": [{"kind": "step", "amplitude": 1.0, "t0": 2.0, "t1": 1.0}]}},
            r"plant\.disturbance\.load\[0\]\.t1: must be > t0",
        ),
        (
            {
                "disturbance": {"friction_level": {"kind": "sine", "amplitude": 1.2, "frequency": 1.0}},
                "friction": {"model": "coulomb"},
            },
            r"plant\.disturbance\.friction_level\.amplitude",
        ),
        (
            {"disturbance": {"friction_level": {"kind": "ramp", "slope": 0.1}}, "friction": {"model": "dahl"}},
            r"plant\.disturbance\.friction_level: .*'dahl'",
        ),
        ({"disturbance": 3}, r"plant\.disturbance: expected a table"),
    ],
)
def test_bad_input_tables_name_the_key(plant: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        scenarios_from_dict(_scenario(**plant))
