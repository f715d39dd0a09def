"""The plant's external inputs of one scenario: encoder noise, load disturbance, friction drift.

Scenario tables (all optional; absent means none)::

    [plant.noise]                      encoder measurement noise (plant_emulator.noise)
    position_sigma = 1e-3              [m or rad], white Gaussian, added before quantisation
    velocity_sigma = 0.0               [m/s or rad/s], on the velocity reading
    seed = 1                           same seed, same noise in offline, lockstep and realtime

    [[plant.disturbance.load]]         load force/torque terms, summed (plant_emulator.disturbance)
    kind = "step"                      step: amplitude, t0, t1 | ramp: slope, t0, t1 | sine: amplitude,
    amplitude = 0.05                   frequency [Hz], phase [rad], t0, t1
    t0 = 20.0

    [plant.disturbance.friction_level] drift of Fc and Fs by a factor s
    kind = "sine"                      constant | ramp: slope, t0, t1 | sine: amplitude, frequency, phase,
    amplitude = 0.3                    t0, t1 | temperature: heat_capacity, thermal_resistance, coefficient
    frequency = 0.02                   (all: min_level = 0.05)

They act inside the emulator, so the bus carries their effect and the plant trace records them
(columns ``noise``, ``disturbance``, ``friction_level``, ``temperature``).
"""

from __future__ import annotations

import math
from typing import Any

from hil.config import ConfigError, Section
from plant_emulator.disturbance import LEVEL_KINDS, LOAD_KINDS, FrictionLevel, LevelParams, LoadDisturbance, LoadTerm
from plant_emulator.friction.base import FrictionModel
from plant_emulator.noise import EncoderNoise, NoiseParams

#: plant trace columns the inputs add (recorded in every mode, logged to Rerun)
INPUT_COLUMNS = ("noise", "disturbance", "friction_level", "temperature")
#: of them, written at each period start (``noise`` is written when the encoder samples)
INPUT_ROW_COLUMNS = ("disturbance", "friction_level", "temperature")


def _named(section: Section, build):
    try:
        return build()
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{section.path}.{exc}") from exc


def noise_params(section: Section) -> NoiseParams:
    position_sigma = section.number("position_sigma", 0.0, min=0.0)
    velocity_sigma = section.number("velocity_sigma", 0.0, min=0.0)
    seed = section.integer("seed", 0, min=0, max=2**63 - 1)
    section.done()
    return _named(section, lambda: NoiseParams(position_sigma, velocity_sigma, seed))


def load_terms(section: Section) -> list[LoadTerm]:
    raw = section.raw("load", [])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise ConfigError(f"{section.key('load')}: expected a list of tables ([[plant.disturbance.load]]), got {raw!r}")
    terms = []
    for i, item in enumerate(raw):
        s = Section(item, f"{section.key('load')}[{i}]")
        kind = s.choice("kind", LOAD_KINDS)
        kwargs: dict[str, Any] = dict(kind=kind, t0=s.number("t0", 0.0), t1=s.number("t1", math.inf, allow_inf=True))
        if kind == "ramp":
            kwargs["slope"] = s.number("slope")
        else:
            kwargs["amplitude"] = s.number("amplitude")
        if kind == "sine":
            kwargs["frequency"] = s.number("frequency", min=0.0, min_exclusive=True)
            kwargs["phase"] = s.number("phase", 0.0)
        s.done()
        terms.append(_named(s, lambda kw=kwargs: LoadTerm(**kw)))
    return terms


def level_params(section: Section) -> LevelParams:
    kind = section.choice("kind", LEVEL_KINDS, "constant")
    kwargs: dict[str, Any] = dict(
        kind=kind, min_level=section.number("min_level", 0.05, min=0.0, min_exclusive=True, max=1.0)
    )
    if kind in ("ramp", "sine"):
        kwargs.update(t0=section.number("t0", 0.0), t1=section.number("t1", math.inf, allow_inf=True))
        section.check(kwargs["t1"] > kwargs["t0"], "t1", f"must be > t0 = {kwargs['t0']!r}, got {kwargs['t1']!r}")
    if kind == "ramp":
        kwargs["slope"] = section.number("slope")
    elif kind == "sine":
        kwargs.update(
            amplitude=section.number("amplitude"),
            frequency=section.number("frequency", min=0.0, min_exclusive=True),
            phase=section.number("phase", 0.0),
        )
    elif kind == "temperature":
        kwargs.update(
            heat_capacity=section.number("heat_capacity", min=0.0, min_exclusive=True),
            thermal_resistance=section.number("thermal_resistance", min=0.0, min_exclusive=True),
            coefficient=section.number("coefficient"),
        )
    section.done()
    return _named(section, lambda: LevelParams(**kwargs))


class PlantInputs:
    """Everything from outside that acts on the axis or its sensor, for one run."""

    def __init__(
        self, noise: dict[str, Any] | None, disturbance: dict[str, Any] | None, friction: FrictionModel, samples: int
    ) -> None:
        n = Section(noise or {}, "plant.noise")
        self.noise_params = noise_params(n)
        self.noise = EncoderNoise(self.noise_params, samples) if self.noise_params.active else None
        d = Section(disturbance or {}, "plant.disturbance")
        terms = load_terms(d)
        self.load = LoadDisturbance(terms) if terms else None
        lp = level_params(d.section("friction_level"))
        d.done()
        level_section = "plant.disturbance.friction_level"
        try:
            self.level = FrictionLevel(lp, friction)
        except ValueError as exc:
            raise ConfigError(f"{level_section}: {exc}") from exc
        self.drifts = lp.kind != "constant"
        self.needs_power = self.level.needs_power

    def measure(self, sync: int, x: float, v: float) -> tuple[float, float, float]:
        """(x, v) as the encoder senses them at this SYNC (before counting), and the position noise."""
        if self.noise is None:
            return x, v, 0.0
        nx, nv = self.noise(sync)
        return x + nx, v + nv, nx

    def row(self, t: float) -> dict[str, float]:
        return dict(zip(INPUT_ROW_COLUMNS, self.row_values(t), strict=True))

    def row_values(self, t: float) -> tuple[float, float, float]:
        """The values of INPUT_ROW_COLUMNS at a period start (the loop's path: no dict)."""
        return (self.load(t) if self.load is not None else 0.0, self.level.level, self.level.temperature)

    def end_period(self, t: float, heat: float, period: float) -> None:
        if self.drifts:
            self.level.at(t, heat, period)
