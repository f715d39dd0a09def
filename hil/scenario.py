"""Scenario files (TOML): one experiment, its plant, drive, controller, reference, and its variants.

A file describes a base configuration plus ``[[variant]]`` tables that override parts of it (e.g.
the same windup experiment without anti-windup and with four tracking times). Everything is
validated before any process starts; errors name the file, the variant and the dotted key.

Layout::

    [scenario]   name, description, duration [s], rate_hz (control rate), substeps (physics steps
                 per control period), position_unit ("m" or "rad")
    [plant]      inertia, x0, v0, load_force; [plant.spring] stiffness, anchor_position,
                 anchor_velocity; [plant.friction] model = "...", model parameters;
                 [plant.noise], [plant.disturbance] (encoder noise, load, friction drift: plant_emulator.inputs)
    [drive]      torque_limit, encoder_counts_per_unit, watchdog_timeout, velocity_estimate
    [controller] law = "...", law parameters (see controller.laws)
    [reference]  kind = "step" | ..., its parameters (see controller.reference)
    [metrics]    signal ("position" | "velocity"), settle_band, steady_window, rest_velocity,
                 table (the figures of the comparison table, names as in hil.metrics.METRICS)
    [realtime]   wait ("sleep" | "hybrid"), spin_us, start_delay
    [identify]   the identification programme and its safety envelope (controller.identification.settings)
    [[variant]]  name = "...", then any of the tables above, overriding the base
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.config import ConfigError, Section
from plant_emulator.drive import DriveParams
from plant_emulator.mechanics import MechanicsParams
from plant_emulator.params import check_fields, param

_TOP_LEVEL = (
    "scenario",
    "plant",
    "drive",
    "controller",
    "reference",
    "metrics",
    "realtime",
    "identify",
    "profile",
    "variant",
)
_VARIANT_NAME = re.compile(r"^[A-Za-z0-9_.=+\- ]{1,64}$")
# Traces are preallocated per cycle (a few hundred bytes each, in both processes): beyond this a run
# would ask for gigabytes and die with MemoryError after the checks said "ok". Two hours at 500 Hz.
MAX_CYCLES = 3_600_000
# Magnitudes beyond these are typos (1e308 N), and they overflow the physics to inf mid-run.


@dataclass(frozen=True)
class RealtimeConfig:
    wait: str = param(
        "sleep", "-", "'sleep': clock_nanosleep only; 'hybrid': sleep, then spin the rest", ("sleep", "hybrid")
    )
    spin_us: float = param(200.0, "us", "how long before a deadline the hybrid wait starts spinning", ge=0, le=5000)
    start_delay: float = param(0.2, "s", "between the handshake and cycle 0 (lets both sides settle)", ge=0, le=10)

    def __post_init__(self) -> None:
        check_fields(self, owner="realtime")


@dataclass(frozen=True)
class MetricsConfig:
    signal: str = param(
        "position", "-", "which measured signal the step metrics are computed on", ("position", "velocity")
    )
    settle_band: float = param(0.02, "-", "settling band, relative to the step size", gt=0, le=1)
    steady_window: float = param(0.25, "-", "fraction of the run (at the end) used for limit-cycle figures", gt=0, le=1)
    #: figures printed in the comparison table (default: by reference kind); read by _table_columns
    table: tuple[str, ...] = ()
    rest_velocity: float = param(1e-6, "m/s", "|v| below this counts as at rest (LuGre creeps: ~1e-4 there)", gt=0)

    def __post_init__(self) -> None:
        check_fields(self, owner="metrics")


@dataclass(frozen=True)
class Scenario:
    """One runnable variant of a scenario file, fully validated."""

    name: str
    variant: str
    description: str
    duration: float
    rate_hz: float
    substeps: int
    position_unit: str
    mechanics: MechanicsParams
    drive: DriveParams
    friction: dict[str, Any]
    controller: dict[str, Any]
    reference: dict[str, Any]
    metrics: MetricsConfig
    realtime: RealtimeConfig
    source: Path | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)
    noise: dict[str, Any] = field(default_factory=dict)  #: [plant.noise]
    disturbance: dict[str, Any] = field(default_factory=dict)  #: [plant.disturbance]

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def cycles(self) -> int:
        return round(self.duration * self.rate_hz)

    @property
    def units(self) -> dict[str, str]:
        """SI units of the axis: a linear one in m, m/s, N; a rotary one in rad, rad/s, Nm."""
        if self.position_unit == "rad":
            return {"position": "rad", "velocity": "rad/s", "force": "Nm", "inertia": "kg m^2"}
        return {"position": "m", "velocity": "m/s", "force": "N", "inertia": "kg"}

    @property
    def label(self) -> str:
        return f"{self.name}/{self.variant}"

    def __post_init__(self) -> None:
        # here, not only in the file reader: ``--duration`` replaces the duration after loading
        cycles = self.duration * self.rate_hz
        if not cycles <= MAX_CYCLES:
            raise ConfigError(
                f"scenario.duration: {self.duration!r} s at {self.rate_hz:g} Hz is {cycles:.3g} "
                f"cycles, more than {MAX_CYCLES:,} (the traces are kept in memory)"
            )


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _variant_tables(raw: dict[str, Any], where: str) -> list[tuple[str, str, dict[str, Any]]]:
    variants = raw.get("variant", [])
    if not isinstance(variants, list):
        raise ConfigError(f"{where}: 'variant' must be an array of tables ([[variant]]), got {variants!r}")
    out: list[tuple[str, str, dict[str, Any]]] = []
    seen: set[str] = set()
    for i, v in enumerate(variants):
        key = f"variant[{i}]"
        if not isinstance(v, dict):
            raise ConfigError(f"{where}: {key}: expected a table, got {v!r}")
        v = dict(v)
        # unknown keys first: a misspelled "name" is a typo, not a missing name
        unknown = sorted(set(v) - set(_TOP_LEVEL) - {"variant", "name", "description"})
        if unknown:
            raise ConfigError(
                f"{where}: unknown key(s) in {key}: {', '.join(unknown)}"
                + ("" if "name" in v else ' (and no name = "...")')
            )
        name = v.pop("name", None)
        if not isinstance(name, str) or not _VARIANT_NAME.match(name):
            raise ConfigError(
                f"{where}: {key}.name: expected 1-64 characters of letters, digits, space and _.=+-, got {name!r}"
            )
        if name in seen:
            raise ConfigError(f"{where}: {key}.name: duplicate variant name {name!r}")
        seen.add(name)
        description = v.pop("description", "")
        if "scenario" in v and "name" in v["scenario"]:
            raise ConfigError(f"{where}: {key}.scenario.name: a variant cannot rename the scenario")
        out.append((name, str(description), v))
    return out


def _build(raw: dict[str, Any], variant: str, vdesc: str, source: Path | None) -> Scenario:
    root = Section(raw)
    s = root.section("scenario", required=True)
    name = s.string("name")
    description = s.string("description", "")
    duration = s.number("duration", min=0, min_exclusive=True)
    rate_hz = s.number("rate_hz", 1000.0, min=1, max=20000)
    substeps = s.integer("substeps", 1, min=1, max=1000)
    position_unit = s.choice("position_unit", ["m", "rad"], "m")
    s.done()

    p = root.section("plant")
    spring = p.section("spring")
    # [plant.spring] stiffness, anchor_position, anchor_velocity are MechanicsParams' spring fields
    # [plant.spring] holds three of MechanicsParams' fields (stiffness is its spring_stiffness)
    spring_kwargs = {
        "spring_stiffness": spring.arg(MechanicsParams, "spring_stiffness", key="stiffness"),
        "anchor_position": spring.arg(MechanicsParams, "anchor_position"),
        "anchor_velocity": spring.arg(MechanicsParams, "anchor_velocity"),
    }
    spring.done()
    mechanics = p.build(MechanicsParams, **spring_kwargs)
    friction = p.raw("friction", {"model": "none"})
    if not isinstance(friction, dict):
        raise ConfigError(f"plant.friction: expected a table, got {friction!r}")
    inputs = {key: p.raw(key, {}) for key in ("noise", "disturbance")}
    for key, table in inputs.items():
        if not isinstance(table, dict):
            raise ConfigError(f"plant.{key}: expected a table, got {table!r}")
    p.done()

    d = root.section("drive")
    drive = d.build(DriveParams)
    d.check(
        drive.watchdog_timeout >= 2 / rate_hz,
        "watchdog_timeout",
        f"must be at least two control periods (2 / scenario.rate_hz = {2 / rate_hz:g} s), "
        f"got {drive.watchdog_timeout!r}: the watchdog would trip between two commands",
    )
    d.done()

    controller = root.raw("controller", {"law": "open_loop"})
    reference = root.raw("reference", {"kind": "constant", "value": 0.0})
    for key, table in (("controller", controller), ("reference", reference)):
        if not isinstance(table, dict):
            raise ConfigError(f"{key}: expected a table, got {table!r}")

    m = root.section("metrics")
    metrics = m.build(MetricsConfig, table=_table_columns(m, reference))
    m.done()

    r = root.section("realtime")
    realtime = r.build(RealtimeConfig)
    r.done()
    root.done(ignore=["variant", "identify", "profile"])  # [profile.NAME]: options of that drive profile
    if "identify" in raw:  # run by `hil identify` (hil/run/identify.py); checked here so `hil check` sees typos
        from controller.identification.settings import read_settings

        read_settings(raw["identify"])

    scn = Scenario(
        name=name,
        variant=variant,
        description=vdesc or description,
        duration=duration,
        rate_hz=rate_hz,
        substeps=substeps,
        position_unit=position_unit,
        mechanics=mechanics,
        drive=drive,
        friction=friction,
        controller=controller,
        reference=reference,
        metrics=metrics,
        realtime=realtime,
        source=source,
        raw=raw,
        noise=inputs["noise"],
        disturbance=inputs["disturbance"],
    )
    _check_buildable(scn)
    return scn


def _table_columns(m: Section, reference: dict[str, Any]) -> tuple[str, ...]:
    from hil.metrics import METRICS, STEP_COLUMNS, TRACKING_COLUMNS

    if not m.has("table"):
        # step metrics mean nothing for a sine; tracking errors say little about a step
        return STEP_COLUMNS if reference.get("kind", "step") in ("step", "constant") else TRACKING_COLUMNS
    value = m.raw("table")
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"metrics.table: expected a list of figure names, got {value!r}")
    unknown = [v for v in value if v not in METRICS]
    if unknown:
        raise ConfigError(
            f"metrics.table: unknown figure(s) {', '.join(map(repr, unknown))} (known: {', '.join(METRICS)})"
        )
    return tuple(value)


def _check_buildable(scn: Scenario) -> None:
    """Build friction model, control law and reference once, so their errors surface now."""
    from controller.laws.registry import build_law
    from controller.reference import build_reference
    from plant_emulator.friction.registry import build_friction
    from plant_emulator.friction.stability import check_step

    model = build_friction(Section(scn.friction, "plant.friction"))
    # a stiff contact stepped too coarsely rings or diverges: refuse it before anything runs
    problem = check_step(model, scn.mechanics.inertia, scn.dt / scn.substeps, substeps=scn.substeps)
    if problem:
        raise ConfigError(problem)
    from plant_emulator.inputs import PlantInputs

    PlantInputs(scn.noise, scn.disturbance, model, 1)
    build_law(Section(scn.controller, "controller"), scn.dt)
    ref = build_reference(Section(scn.reference, "reference"))
    value = ref(0.0)
    if not math.isfinite(value):
        raise ConfigError(f"reference: gives {value!r} at t = 0")


def load_scenarios(path: str | Path, variants: list[str] | None = None) -> list[Scenario]:
    """All variants of a scenario file (or the named ones), validated. Raises ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"scenario file {path} does not exist")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{exc.object[exc.start]:02X}); TOML files are UTF-8"
        ) from exc
    except OSError as exc:
        raise ConfigError(f"scenario file {path}: cannot read: {exc.strerror}") from exc
    return scenarios_from_dict(raw, variants, source=path)


def scenarios_from_dict(
    raw: dict[str, Any], variants: list[str] | None = None, source: Path | None = None
) -> list[Scenario]:
    where = str(source) if source else "<scenario>"
    unknown = sorted(set(raw) - set(_TOP_LEVEL))
    if unknown:
        raise ConfigError(
            f"{where}: unknown top-level table(s): {', '.join(unknown)} (expected {', '.join(_TOP_LEVEL)})"
        )
    base = {k: v for k, v in raw.items() if k != "variant"}
    tables = _variant_tables(raw, where)
    if not tables:
        tables = [("base", "", {})]
    if variants:
        names = [t[0] for t in tables]
        missing = [v for v in variants if v not in names]
        if missing:
            raise ConfigError(
                f"{where}: no variant named {', '.join(map(repr, missing))} (has: {', '.join(map(repr, names))})"
            )
        tables = [t for t in tables if t[0] in variants]
    out = []
    for name, desc, over in tables:
        try:
            out.append(_build(_deep_merge(base, over), name, desc, source))
        except (ConfigError, ValueError) as exc:
            raise ConfigError(f"{where} {_culprit(base, name, exc, source)}: {exc}") from exc
    return out


def _culprit(base: dict[str, Any], variant: str, exc: Exception, source: Path | None) -> str:
    """Where an error is: in the base tables when the base alone fails the same way, else the variant."""
    if variant != "base":
        try:
            _build(base, "base", "", source)
        except (ConfigError, ValueError) as base_exc:
            if str(base_exc) == str(exc):
                return "(base tables, every variant)"
    return f"[variant {variant!r}]"


def profile_options(scn: Scenario, profile: str) -> dict[str, Any]:
    """The scenario's ``[profile.NAME]`` table: options of drive profile NAME (the profile checks them)."""
    tables = scn.raw.get("profile", {})
    where = f"{scn.source or '<scenario>'} [variant {scn.variant!r}]"
    if not isinstance(tables, dict):
        raise ConfigError(f"{where}: profile must be a table of [profile.NAME] tables")
    from hil.wire.profile import registered_profiles

    known = registered_profiles()
    for name in tables:
        if name not in known:  # [profile.odrive-0.6] unquoted is profile -> odrive-0 -> 6: say so
            raise ConfigError(
                f"{where}: [profile.{name}]: no drive profile {name!r} (registered: "
                f'{", ".join(known)}); quote names with a dot: [profile."odrive-0.6"]'
            )
    options = tables.get(profile, {})
    if not isinstance(options, dict):
        raise ConfigError(f"{where}: profile.{profile} must be a table of options, got {options!r}")
    return dict(options)
