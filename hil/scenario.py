"""Scenario files (TOML): one experiment, its plant, drive, controller, reference, and its variants.

A file describes a base configuration plus ``[[variant]]`` tables that override parts of it (e.g.
the same windup experiment without anti-windup and with four tracking times). Everything is
validated before any process starts; errors name the file, the variant and the dotted key.

Layout::

    [scenario]   name, description, duration [s], rate_hz (control rate), substeps (physics steps
                 per control period), position_unit ("m" or "rad")
    [plant]      inertia, x0, v0, load_force; [plant.spring] stiffness, anchor_position,
                 anchor_velocity; [plant.friction] model = "...", model parameters
    [drive]      torque_limit, encoder_counts_per_unit, watchdog_timeout, velocity_estimate
    [controller] law = "...", law parameters (see controller.laws)
    [reference]  kind = "step" | ..., its parameters (see controller.reference)
    [metrics]    signal ("position" | "velocity"), settle_band, steady_window, rest_velocity,
                 table (the figures of the comparison table, names as in hil.metrics.METRICS)
    [realtime]   wait ("sleep" | "hybrid"), spin_us, start_delay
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

_TOP_LEVEL = ("scenario", "plant", "drive", "controller", "reference", "metrics", "realtime", "variant")
_VARIANT_NAME = re.compile(r"^[A-Za-z0-9_.=+\- ]{1,64}$")
# Traces are preallocated per cycle (a few hundred bytes each, in both processes): beyond this a run
# would ask for gigabytes and die with MemoryError after the checks said "ok". Two hours at 500 Hz.
MAX_CYCLES = 3_600_000
# Magnitudes beyond these are typos (1e308 N), and they overflow the physics to inf mid-run.
_BIG = 1e9


@dataclass(frozen=True)
class RealtimeConfig:
    wait: str = "sleep"           #: "sleep": clock_nanosleep only; "hybrid": sleep then spin the rest
    spin_us: float = 200.0        #: how long before a deadline the hybrid wait starts spinning
    start_delay: float = 0.2      #: s between the handshake and cycle 0 (lets both sides settle)


@dataclass(frozen=True)
class MetricsConfig:
    signal: str = "position"      #: which measured signal the step metrics are computed on
    settle_band: float = 0.02     #: settling band, relative to the step size
    steady_window: float = 0.25   #: fraction of the run (at the end) used for limit-cycle figures
    table: tuple[str, ...] = ()   #: figures printed in the comparison table (default: by reference kind)
    rest_velocity: float = 1e-6   #: |v| below this counts as at rest (LuGre creeps: use ~1e-4 there)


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
            raise ConfigError(f"scenario.duration: {self.duration!r} s at {self.rate_hz:g} Hz is {cycles:.3g} "
                              f"cycles, more than {MAX_CYCLES:,} (the traces are kept in memory)")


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
        name = v.pop("name", None)
        if not isinstance(name, str) or not _VARIANT_NAME.match(name):
            raise ConfigError(f"{where}: {key}.name: expected 1-64 characters of letters, digits, "
                              f"space and _.=+-, got {name!r}")
        if name in seen:
            raise ConfigError(f"{where}: {key}.name: duplicate variant name {name!r}")
        seen.add(name)
        description = v.pop("description", "")
        unknown = sorted(set(v) - set(_TOP_LEVEL) - {"variant"})
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) in {key}: {', '.join(unknown)}")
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
    mech_kwargs = dict(
        inertia=p.number("inertia", 1.0, min=0, min_exclusive=True, max=_BIG),
        x0=p.number("x0", 0.0, min=-_BIG, max=_BIG),
        v0=p.number("v0", 0.0, min=-_BIG, max=_BIG),
        load_force=p.number("load_force", 0.0, min=-_BIG, max=_BIG),
        spring_stiffness=spring.number("stiffness", 0.0, min=0, max=_BIG * 1e3),
        anchor_position=spring.number("anchor_position", 0.0, min=-_BIG, max=_BIG),
        anchor_velocity=spring.number("anchor_velocity", 0.0, min=-_BIG, max=_BIG),
    )
    spring.done()
    friction = p.raw("friction", {"model": "none"})
    if not isinstance(friction, dict):
        raise ConfigError(f"plant.friction: expected a table, got {friction!r}")
    p.done()

    d = root.section("drive")
    drive = DriveParams(
        torque_limit=d.number("torque_limit", 1.0, min=0, min_exclusive=True, max=_BIG),
        encoder_counts_per_unit=d.number("encoder_counts_per_unit", 1e5, min=0, min_exclusive=True, max=_BIG),
        watchdog_timeout=d.number("watchdog_timeout", 0.05, min=0, min_exclusive=True, max=3600),
        velocity_estimate=d.choice("velocity_estimate", ["true", "difference"], "true"),
    )
    d.check(drive.watchdog_timeout >= 2 / rate_hz, "watchdog_timeout",
            f"must be at least two control periods (2 / scenario.rate_hz = {2 / rate_hz:g} s), "
            f"got {drive.watchdog_timeout!r}: the watchdog would trip between two commands")
    d.done()

    controller = root.raw("controller", {"law": "open_loop"})
    reference = root.raw("reference", {"kind": "constant", "value": 0.0})
    for key, table in (("controller", controller), ("reference", reference)):
        if not isinstance(table, dict):
            raise ConfigError(f"{key}: expected a table, got {table!r}")

    m = root.section("metrics")
    metrics = MetricsConfig(
        signal=m.choice("signal", ["position", "velocity"], "position"),
        settle_band=m.number("settle_band", 0.02, min=0, min_exclusive=True, max=1),
        steady_window=m.number("steady_window", 0.25, min=0, min_exclusive=True, max=1),
        table=_table_columns(m, reference),
        rest_velocity=m.number("rest_velocity", 1e-6, min=0, min_exclusive=True),
    )
    m.done()

    r = root.section("realtime")
    realtime = RealtimeConfig(
        wait=r.choice("wait", ["sleep", "hybrid"], "sleep"),
        spin_us=r.number("spin_us", 200.0, min=0, max=5000),
        start_delay=r.number("start_delay", 0.2, min=0, max=10),
    )
    r.done()
    root.done(ignore=["variant"])

    scn = Scenario(
        name=name, variant=variant, description=vdesc or description, duration=duration,
        rate_hz=rate_hz, substeps=substeps, position_unit=position_unit,
        mechanics=MechanicsParams(**mech_kwargs), drive=drive, friction=friction,
        controller=controller, reference=reference, metrics=metrics, realtime=realtime,
        source=source, raw=raw,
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
        raise ConfigError(f"metrics.table: unknown figure(s) {', '.join(map(repr, unknown))} "
                          f"(known: {', '.join(METRICS)})")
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
        raise ConfigError(f"{path}: line {line}: not UTF-8 text (byte 0x{exc.object[exc.start]:02X}); "
                          "TOML files are UTF-8") from exc
    except OSError as exc:
        raise ConfigError(f"scenario file {path}: cannot read: {exc.strerror}") from exc
    return scenarios_from_dict(raw, variants, source=path)


def scenarios_from_dict(raw: dict[str, Any], variants: list[str] | None = None,
                        source: Path | None = None) -> list[Scenario]:
    where = str(source) if source else "<scenario>"
    unknown = sorted(set(raw) - set(_TOP_LEVEL))
    if unknown:
        raise ConfigError(f"{where}: unknown top-level table(s): {', '.join(unknown)} "
                          f"(expected {', '.join(_TOP_LEVEL)})")
    base = {k: v for k, v in raw.items() if k != "variant"}
    tables = _variant_tables(raw, where)
    if not tables:
        tables = [("base", "", {})]
    if variants:
        names = [t[0] for t in tables]
        missing = [v for v in variants if v not in names]
        if missing:
            raise ConfigError(f"{where}: no variant named {', '.join(map(repr, missing))} "
                              f"(has: {', '.join(map(repr, names))})")
        tables = [t for t in tables if t[0] in variants]
    out = []
    for name, desc, over in tables:
        try:
            out.append(_build(_deep_merge(base, over), name, desc, source))
        except (ConfigError, ValueError) as exc:
            raise ConfigError(f"{where} [variant {name!r}]: {exc}") from exc
    return out
