"""``hil identify SCENARIO``: identify the inertia and LuGre friction of an axis, and hand them to the emulator.

The programme (controller.identification.programme) runs as scenario variants through the ordinary
runner (hil.run.runner.run): offline, or lockstep/realtime over a bus against the scenario's emulated
drive (started here, as ``hil run`` does) or against a real drive (``--no-emulator``). Two stages: the
relay and the break-away ramps first (their inertia and break-away force set the velocity loop's gain and
the pre-sliding torques), then the velocity staircase and the pre-sliding steps. Each stage is a run
folder OUT/stage1, OUT/stage2 with its programme.toml, traces and bus.log; OUT/bus.log is both logs in
order. The fit reads only what the controller saw on the bus (encoder position and velocity, the
applied torque the drive reports), so ``--from-log OUT/bus.log`` (or a ``candump -l`` of the same
programme on a real bus) gives the same parameters without touching a bus.

Writes OUT/identified.toml (the input scenario with [plant] replaced by the identified axis),
OUT/summary.json (every parameter with its 95 % interval) and OUT/*.png (data against the fit).
"""

from __future__ import annotations

import argparse
import copy
import math
import shutil
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.programme import Experiment, Stage, describe, feed_forward, periods, plan, stages
from controller.identification.resolution import Quanta
from controller.identification.settings import IdentifySettings, read_settings
from hil.config import ConfigError, Section
from hil.log.live_spec import LiveSpec, add_rerun_argument
from hil.run.identify_fit import Identified, IdentifyError, fit_programme, fit_stage_one
from hil.scenario import Scenario, load_scenarios
from hil.wire.profile import Clocking, get_profile, registered_profiles
from hil.wire.profiles.canhil import DBC as CANHIL_DBC

MODES = ("offline", "lockstep", "realtime")
ABORT_REASONS = {1: "it would leave identify.travel", 2: "it would exceed identify.torque_ceiling"}


@dataclass
class IdentifyRequest:
    scenario: Path
    mode: str = "lockstep"
    bus: str | None = None
    out_dir: Path | None = None
    dry_run: bool = False
    emulator: bool = True
    from_log: Path | None = None
    profile: str | None = None
    node: int | None = None
    rerun: LiveSpec = field(default_factory=lambda: LiveSpec(mode="off"))
    dbc: Path | None = None  # None: the profile's own
    rt_priority: int = 0


@dataclass
class IdentifyOutcome:
    out_dir: Path | None
    settings: IdentifySettings
    experiments: list[Experiment]
    identified: Identified | None = None
    truth: dict[str, float] | None = None
    data: dict[str, Series] = field(default_factory=dict)
    quanta: dict[str, Any] | None = None  #: the profile's feedback resolution (summary.json)


def load_programme_scenario(path: Path) -> tuple[dict[str, Any], Scenario, IdentifySettings]:
    """The raw file, its base configuration as a Scenario and its [identify] settings."""
    scn = load_scenarios(path)[0]  # validates the whole file first
    raw = tomllib.loads(path.read_text())
    base = {k: v for k, v in raw.items() if k != "variant"}
    from hil.scenario import scenarios_from_dict

    base_scn = scenarios_from_dict(base, source=path)[0]
    settings = read_settings(raw.get("identify"), f"{path}: identify")
    del scn
    return raw, base_scn, settings


def programme_dict(raw: dict[str, Any], stage: Stage) -> dict[str, Any]:
    """A scenario file whose one variant is the stage (the base's plant, drive and rate stay)."""
    base = copy.deepcopy({k: v for k, v in raw.items() if k != "variant"})
    base["scenario"] = {**base["scenario"], "duration": stage.duration}
    base["scenario"]["description"] = "identification programme (written by hil identify)"
    base["controller"] = stage.law
    base["reference"] = {"kind": "constant", "value": 0.0}
    base["metrics"] = {"signal": "velocity", "table": ["rms_error", "saturated_frac"]}
    purposes = "; ".join(f"{e.name}: {e.purpose}" for e in stage.experiments)
    base["variant"] = [{"name": stage.name, "description": purposes}]
    return base


def split_stage(series: Series, stage: Stage) -> dict[str, Series]:
    """The stage's trace cut into its experiments (each from its own first period, time from zero)."""
    out = {}
    for e, k0 in zip(stage.experiments, stage.offsets, strict=True):
        n = periods(e.duration, stage.dt)
        out[e.name] = Series(series.dt, series.x[k0 : k0 + n], series.v[k0 : k0 + n], series.u[k0 : k0 + n - 1])
    return out


def _series_from_folder(folder: Path, stage: Stage, name: str, max_missing: float, echo=print) -> Series:
    from hil.log.trace import load_trace

    path = folder / "controller.npz"
    if not path.exists():
        raise IdentifyError(f"experiment {name}: no controller trace in {folder}")
    tr = load_trace(path)
    dt = stage.dt
    aborted = tr.get("law_aborted")
    if aborted is not None and np.any(aborted > 0):
        k = int(np.argmax(aborted > 0))
        reason = ABORT_REASONS.get(int(aborted[k]), "of the safety envelope")
        part = int(np.searchsorted(stage.offsets, k, side="right")) - 1
        name = f"{stage.experiments[part].name} ({name})"
        raise IdentifyError(
            f"experiment {name} was aborted to zero torque at t = {k * dt:.3f} s because "
            f"{reason} (position {tr['position'][k]:.6g}); adjust [identify] and run again"
        )
    position, velocity, applied = (np.array(tr[c], dtype=float) for c in ("position", "velocity", "applied"))
    missing = ~np.isfinite(position)
    if missing.any():
        # realtime: a period whose answer came late has no sample; the drive kept the previous command
        share = float(missing.mean())
        if share > max_missing:
            raise IdentifyError(
                f"experiment {name}: {100 * share:.0f} % of the samples are missing (overruns or "
                f"lost feedback); lower scenario.rate_hz or fit from a complete run"
            )
        # the fits skip what is missing; the force is the drive's, which holds its last command
        echo(f"note: {name}: {int(missing.sum())} missing sample(s) ({100 * share:.1f} %) left out of the fits")
        applied = _hold(applied)
    return Series.from_samples(dt, position, velocity, applied)


def _hold(a: np.ndarray) -> np.ndarray:
    """Forward-fill NaN (the drive holds its last command when a period's command is missing)."""
    idx = np.where(np.isfinite(a), np.arange(len(a)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = a[idx]
    return np.where(np.isfinite(out), out, 0.0)


def _run_stage(
    req: IdentifyRequest, raw: dict, stage: Stage, folder: Path, max_missing: float, echo
) -> dict[str, Series]:
    from hil.process.runtime import slug
    from hil.run.runner import RunRequest, format_table, run
    from hil.run.toml_out import dumps

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "programme.toml"
    path.write_text(dumps(programme_dict(raw, stage), f"{stage.name} of the identification programme (hil identify)"))
    request = RunRequest(
        scenario=path,
        mode=req.mode,
        bus=req.bus,
        out_dir=folder,
        rerun=req.rerun,
        dbc=req.dbc,
        profile=req.profile or "canhil",
        node=req.node,
        emulator=req.emulator,
        rt_priority=req.rt_priority,
    )
    result = run(request, echo=echo)
    echo(format_table(result))
    if result.interrupted:
        raise KeyboardInterrupt
    if not result.ok:
        problems = "; ".join(p for v in result.variants for p in v.problems)
        raise IdentifyError(f"the programme's run in {folder} failed: {problems}")
    series = _series_from_folder(folder / slug(stage.name), stage, stage.name, max_missing, echo)
    return split_stage(series, stage)


def series_from_log(log: Path, dbc: Path, programme: list[Stage], scn: Scenario) -> dict[str, Series]:
    """Cut a bus log of the programme into its stages (each run starts at SYNC 0), decode them and cut
    each into its experiments."""
    from hil.log.replay import ReplayError, decode_log

    try:
        msgs, _, _ = decode_log(log, dbc)
    except ReplayError as exc:
        raise ConfigError(f"--from-log: {exc}") from exc
    for name in ("Sync", "EncoderFb", "DriveStatus"):
        if name not in msgs:
            raise ConfigError(f"--from-log: {log} holds no {name} frames of {dbc.name}")
    sync = msgs["Sync"]
    cycle = np.asarray(sync["values"], dtype=float)[:, sync["signals"].index("Sync_Cycle")]
    starts = np.asarray(sync["frame"])[cycle == 0]
    if len(starts) != len(programme):
        raise ConfigError(
            f"--from-log: {log} holds {len(starts)} run(s) (SYNC 0); the programme of {scn.source} "
            f"has {len(programme)} stages ({', '.join(s.name for s in programme)})"
        )
    bounds = [*starts.tolist(), math.inf]
    cpu = scn.drive.encoder_counts_per_unit

    def cut(name: str, signal: str, i: int) -> np.ndarray:
        m = msgs[name]
        frames = np.asarray(m["frame"])
        col = np.asarray(m["values"], dtype=float)[:, m["signals"].index(signal)]
        return col[(frames > bounds[i]) & (frames < bounds[i + 1])]

    out: dict[str, Series] = {}
    for i, stage in enumerate(programme):
        n = stage.periods
        pos, vel = cut("EncoderFb", "Position_Cnt", i), cut("EncoderFb", "Velocity_Cnt", i)
        applied = cut("DriveStatus", "Applied_Torque", i)
        have = min(len(pos), len(vel), len(applied))
        if have < n:
            raise ConfigError(
                f"--from-log: {stage.name} (run {i + 1} of {log}) has {have} samples, the programme needs {n}"
            )
        series = Series.from_samples(scn.dt, pos[:n] / cpu, vel[:n] / cpu, applied[:n])
        out.update(split_stage(series, stage))
    return out


def _concat_logs(parts: list[Path], target: Path) -> None:
    with target.open("wb") as dst:
        for p in parts:
            if p.exists():
                with p.open("rb") as src:
                    shutil.copyfileobj(src, dst)


def loop_delay(clocking: Clocking, mode: str) -> int:
    """Periods of transport delay the staircase's velocity loop is designed for (programme.loop_gain).

    A protocol whose torque acts one SYNC later (CiA 402's synchronous RPDO) has a period more, in
    every mode. In realtime a command lands somewhere in the drive's period instead of at its start:
    through canhil (the drive answers each SYNC) one period more; through a profile without that echo
    (ODrive's RTR polls, MIT's replies, CiA 402's RPDO waiting for the next SYNC on the wall clock) the
    sample it shows in is late by up to a period besides, so two more. The dead-beat gain has no margin
    for either: on a loaded host it rang up to the torque ceiling and the staircase aborted (seen through
    canhil, cia402 and odrive-0.5 at 100 Hz, the applied torque 3 to 4 periods behind the command)."""
    delay = 1 if clocking == Clocking.SYNC_PDO else 0
    if mode == "realtime":
        delay += 1 if clocking == Clocking.SYNC_ECHO else 2
    return delay


def profile_quanta(req: IdentifyRequest, scn: Scenario, st: IdentifySettings) -> Quanta:
    """The feedback's resolution on the profile's wire (read from the profile's master side, which knows
    its fields' scaling and the scenario's ``[profile.NAME]`` ranges), and the settings it constrains:
    the travel must lie inside the position field, the break-away threshold above the velocity quantum."""
    from hil.scenario import profile_options
    from hil.wire.profile import ProfileError, ProfileSettings

    name = req.profile or "canhil"
    try:
        master = get_profile(name).make_master(
            ProfileSettings(node=req.node, dbc=req.dbc, options=profile_options(scn, name))
        )
    except ProfileError as exc:
        raise ConfigError(f"{req.scenario} [profile.{name}]: {exc}") from None
    fq = master.feedback_quanta(scn.drive.encoder_counts_per_unit)
    q = Quanta(fq.position, fq.velocity, fq.torque, fq.position_range)
    where = f"{req.scenario}: identify"
    if q.position_range is not None:
        lo, hi = q.position_range
        if not (lo <= st.travel[0] and st.travel[1] <= hi):
            raise ConfigError(
                f"{where}.travel: {list(st.travel)!r} leaves the position range [{lo:g}, {hi:g}] that profile "
                f"{name} carries; keep the programme inside it"
            )
    if st.breakaway_velocity < 2 * q.velocity:
        raise ConfigError(
            f"{where}.breakaway_velocity: {st.breakaway_velocity:g} is below two velocity quanta "
            f"({2 * q.velocity:.3g}) of profile {name}: an axis at rest would count as sliding; raise it"
        )
    return q


def identify(req: IdentifyRequest, echo=print) -> IdentifyOutcome:
    if req.mode not in MODES:
        raise ConfigError(f"--mode: expected one of {', '.join(MODES)}, got {req.mode!r}")
    if req.profile is not None and req.profile not in registered_profiles():
        raise ConfigError(
            f"--profile: no drive profile {req.profile!r} (registered: {', '.join(sorted(registered_profiles()))})"
        )
    if req.from_log is not None and (req.profile or "canhil") != "canhil":
        raise ConfigError(f"--from-log: decodes canhil bus logs only, not {req.profile!r} ones")
    if not req.emulator and req.mode == "offline":
        raise ConfigError("--no-emulator: needs a bus (--mode lockstep or realtime)")
    raw, scn, st = load_programme_scenario(req.scenario)
    delay = loop_delay(get_profile(req.profile or "canhil").clocking, req.mode)
    quanta = profile_quanta(req, scn, st)
    experiments = plan(st, scn.dt, delay=delay, quanta=quanta)
    if req.dry_run:
        echo(
            f"{req.scenario}: identification programme at {scn.rate_hz:g} Hz "
            f"({scn.units['position']}, {scn.units['velocity']}, {scn.units['force']})"
        )
        echo(describe(experiments, st))
        return IdentifyOutcome(None, st, experiments)
    out = Path(req.out_dir) if req.out_dir else Path("runs") / f"{scn.name}-identify-{time.strftime('%Y%m%d-%H%M%S')}"
    if req.from_log is not None:
        # stage 2's timing does not depend on stage 1's results: the log is cut by the programme alone
        data = series_from_log(req.from_log, req.dbc or CANHIL_DBC, stages(experiments, scn.dt), scn)
        one = fit_stage_one(data, experiments, st, quanta)
    else:
        echo(describe(experiments, st))
        data = _run_stage(req, raw, stages(experiments, scn.dt)[0], out / "stage1", st.max_missing, echo)
        one = fit_stage_one(data, experiments, st, quanta)
        echo(
            f"stage 1: inertia {one.inertia.values[0]:.5g} {scn.units['inertia']}, smallest break-away "
            f"{one.breakaway_min:.4g} {scn.units['force']}"
        )
    experiments = plan(
        st,
        scn.dt,
        inertia=float(one.inertia.values[0]),
        breakaway_force=one.breakaway_min,
        delay=delay,
        quanta=quanta,
        friction=feed_forward(float(one.inertia.values[2]), one.breakaway_min),
    )
    if req.from_log is None:
        data.update(_run_stage(req, raw, stages(experiments, scn.dt)[1], out / "stage2", st.max_missing, echo))
        if req.mode != "offline":
            _concat_logs([out / "stage1" / "bus.log", out / "stage2" / "bus.log"], out / "bus.log")
    from hil.run.identify_fit import truth_of
    from plant_emulator.friction.registry import build_friction

    truth = truth_of(raw.get("plant", {}), build_friction(Section(scn.friction, "plant.friction")))
    assumed = truth or {}  # the input scenario's values stand in for what the wire cannot resolve
    ident = fit_programme(
        data, experiments, st, 1.0 / scn.drive.encoder_counts_per_unit, scn.units, quanta, assumed or {}
    )
    emulated = req.emulator and req.from_log is None  # a log may come from a real drive: no "true" column
    outcome = IdentifyOutcome(out, st, experiments, ident, truth if emulated else None, data, asdict(quanta))
    from hil.run.identify_report import write_outputs

    out.mkdir(parents=True, exist_ok=True)

    write_outputs(outcome, raw, req, scn)
    return outcome


# -- command line ----------------------------------------------------------------------------------
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="identify inertia and LuGre friction of an axis; write a scenario of it",
        description="Run the identification programme of SCENARIO's [identify] table against its emulated "
        "drive (or a real drive with --no-emulator), fit inertia, the static map, pre-sliding stiffness and "
        "damping with 95 %% intervals, and write OUT/identified.toml, OUT/summary.json and figures. "
        "--dry-run prints the programme and exits; --from-log fits a recorded bus log of it.",
    )
    p.add_argument("scenario", type=Path, help="scenario file with an [identify] table, e.g. scenarios/identify.toml")
    p.add_argument("--bus", help="bus spec (default: socketcan:vcan0 if up, else unixcan:canhil)")
    p.add_argument("--profile", help="drive profile (hil profiles lists them; default canhil)")
    p.add_argument("--node", type=int, help="node id of the drive on the bus (profiles with node ids)")
    p.add_argument("--mode", choices=MODES, default="lockstep")
    p.add_argument("--out", type=Path, help="output folder (default: runs/SCENARIO-identify-TIME)")
    p.add_argument("--dry-run", action="store_true", help="print the programme (torques, speeds, durations) and exit")
    p.add_argument("--no-emulator", action="store_true", help="do not start the emulated drive: a real drive answers")
    p.add_argument("--from-log", type=Path, help="fit a recorded bus log (candump -l) of the programme; no bus")
    p.add_argument("--dbc", type=Path, help="DBC of the drive protocol (default: the profile's own)")
    p.add_argument("--rt-priority", type=int, default=0, help="try SCHED_FIFO with this priority for the controller")
    add_rerun_argument(p)
    p.set_defaults(func=cmd_identify, rerun=LiveSpec(mode="off"))


def cmd_identify(args: argparse.Namespace) -> int:
    from hil.process.runtime import install_stop_handlers
    from hil.run.identify_report import format_parameters

    install_stop_handlers()
    req = IdentifyRequest(
        scenario=args.scenario,
        mode=args.mode,
        bus=args.bus,
        out_dir=args.out,
        dry_run=args.dry_run,
        emulator=not args.no_emulator,
        from_log=args.from_log,
        profile=args.profile,
        node=args.node,
        rerun=args.rerun,
        dbc=args.dbc,
        rt_priority=args.rt_priority,
    )
    try:
        outcome = identify(req)
    except IdentifyError as exc:
        print(f"hil identify: {exc}", file=sys.stderr)
        return 3
    if outcome.identified is None or outcome.out_dir is None:
        return 0
    print()
    print(format_parameters(outcome.identified, outcome.truth))
    print()
    print(f"identified scenario: {outcome.out_dir / 'identified.toml'}")
    print(f"summary:             {outcome.out_dir / 'summary.json'}")
    return 0


__all__ = ["IdentifyRequest", "identify", "register"]
