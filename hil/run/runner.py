"""``hil run``: every variant of a scenario, offline (one process) or as two processes on a bus.

For bus modes the emulator and the controller are started as two OS processes (``hil plant`` and
``hil controller``) sharing one Rerun recording id; this process watches the bus and writes the
frame log (can-utils ``candump -l`` format), waits for both, merges their recordings into one
``recording.rrd`` and writes ``summary.json``. Ctrl-C stops the children cleanly (they zero the
torque and flush), and everything up to that point is kept.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import math
import os
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import can
import numpy as np

from hil.bus.spec import FALLBACK_SPEC, default_bus_spec, open_bus
from hil.config import ConfigError
from hil.log.layout import (
    blueprint_groups,
    controller_groups,
    controller_row,
    plant_groups,
    plant_row,
    prefixed,
)
from hil.log.live_spec import LiveSpec, new_recording_id
from hil.log.trace import LazyTrace
from hil.metrics import format_figure, summarize
from hil.process import timeline
from hil.process.lifeline import child_env
from hil.process.realtime import Knobs, tune_log_thread
from hil.process.runtime import read_json, slug, write_json
from hil.run.interrupts import Interrupts
from hil.run.node_pool import NodePool, ServedNode
from hil.run.offline import run_offline
from hil.run.report_ahead import NoReport, ReportAhead
from hil.scenario import Scenario, load_scenarios, profile_options
from hil.wire.profile import ProfileError, ProfileSettings, get_profile

if TYPE_CHECKING:
    from hil.log.rerun_log import LiveServer

MODES = ("offline", "lockstep", "realtime")
FRESH_NODES = "CANHIL_FRESH_NODES"  # "1": new node processes for every variant (bench startup's baseline)


class Process(Protocol):
    """A node process as the runner waits for it (a served node, per variant; see hil.run.node_pool)."""

    def poll(self) -> int | None: ...
    def send_signal(self, sig: int) -> None: ...


@dataclass
class RunRequest:
    scenario: Path
    mode: str = "lockstep"
    bus: str | None = None  # None: the default bus
    variants: list[str] | None = None
    out_dir: Path | None = None  # None: runs/<scenario>-<mode>-<time>
    rerun: LiveSpec = field(default_factory=LiveSpec)
    dbc: Path | None = None  # None: the profile's own DBC
    profile: str = "canhil"
    node: int | None = None  # the drive's node id; None: the profile's default
    bus_log: bool = True
    rt_priority: int = 0
    cpu: str = ""  # --cpu ROLE=CPUS,... for both nodes (hil.process.realtime)
    gc: str = "on"  # --gc on|freeze|off for both nodes
    switch_us: float = 0.0  # --gil-switch-us for both nodes
    duration: float | None = None  # override the scenario's duration
    liveness_timeout: float | None = None  # None: the nodes' default
    report: bool = True  # OUT/report.html and PNG figures at the end
    emulator: bool = True  # False: only the controller, against a real drive on the bus
    faults: str | None = None  # --faults SPEC for both nodes (hil.bus.faults)


@dataclass
class VariantOutcome:
    name: str
    folder: Path
    metrics: dict
    plant: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    ok: bool = True
    problems: list[str] = field(default_factory=list)
    interrupted: bool = False


@dataclass
class RunOutcome:
    scenario: str
    mode: str
    bus: str | None
    bus_reason: str
    out_dir: Path
    recording: Path | None
    variants: list[VariantOutcome]
    interrupted: bool = False
    bus_log: dict | None = None
    columns: tuple[str, ...] = ()
    units: dict = field(default_factory=dict)
    signal: str = "position"  # the controlled quantity (the figures' y)
    report: Path | None = None
    error: str | None = None  # what ended the run early (an exception), if anything
    planned: int | None = None  # variants the run was asked for (None: as many as ran)
    stopped_by: str = ""  # the signal that interrupted it

    @property
    def ok(self) -> bool:
        return self.reason is None

    @property
    def reason(self) -> str | None:
        """Why the run is not a success; None if it is. A run that did not run all it was asked to
        (interrupted, crashed, a variant missing or failed) is never a success."""
        if self.error:
            return f"crashed: {self.error}"
        if self.interrupted:
            return f"interrupted ({self.stopped_by or 'Ctrl-C'})"
        planned = len(self.variants) if self.planned is None else self.planned
        if len(self.variants) < planned or not self.variants:
            return f"{len(self.variants)} of {planned} variant(s) ran"
        bad = [v for v in self.variants if not v.ok]
        if bad:
            return "; ".join(f"{v.name}: {'; '.join(v.problems) or 'failed'}" for v in bad)
        return None


def default_out_dir(scn_name: str, mode: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{scn_name}-{mode}-{stamp}"


def _override_duration(scenarios: list[Scenario], duration: float | None) -> list[Scenario]:
    if duration is None:
        return scenarios
    check_duration(duration)
    return [replace(s, duration=duration) for s in scenarios]


def check_duration(duration: float) -> None:
    if not (duration > 0 and math.isfinite(duration)):
        raise ConfigError(f"--duration: must be a finite number > 0, got {duration!r}")


def run(req: RunRequest, echo=print) -> RunOutcome:
    if req.mode not in MODES:
        raise ConfigError(f"--mode: expected one of {', '.join(MODES)}, got {req.mode!r}")
    scenarios = _override_duration(load_scenarios(req.scenario, req.variants), req.duration)
    name = scenarios[0].name
    out = Path(req.out_dir) if req.out_dir else default_out_dir(name, req.mode)
    check_out_dir(out)
    timeline.mark("run", "start")
    knobs = Knobs(req.rt_priority, req.cpu, req.gc, req.switch_us)  # a bad --cpu/--gc fails here, before anything runs
    if req.faults:
        from hil.bus.faults import FaultSpec

        FaultSpec.parse(req.faults)  # a bad spec fails here, before any folder or process
        if req.mode == "offline":
            raise ConfigError("--faults: offline runs have no bus to inject faults into; use lockstep or realtime")
    # an unknown profile, a bad [profile.NAME] option, or a DBC that lacks what it needs, fails here,
    # before any folder or process
    prof = get_profile(req.profile)
    for scn in scenarios:
        try:
            prof.make_master(ProfileSettings(node=req.node, dbc=req.dbc, options=profile_options(scn, req.profile)))
        except ProfileError as exc:
            raise ConfigError(f"{scn.source} [profile.{req.profile}] (variant {scn.variant!r}): {exc}") from None
    recording_id = new_recording_id()
    bus, reason = (None, "offline: no bus")
    if req.mode != "offline":
        if req.bus:
            bus, reason = req.bus, "given with --bus"
        else:
            bus, reason = default_bus_spec()
            if bus == FALLBACK_SPEC:
                # a channel of this run alone: another run on the same host cannot mix in
                bus = f"{FALLBACK_SPEC}-{recording_id[:8]}"
                reason += "; a unixcan channel of this run alone"
        echo(f"bus: {bus} ({reason})")
    else:
        echo("offline: plant and controller in this process, no bus")
    names = [s.variant for s in scenarios]
    created = _make_out_dir(out)
    monitor = BusMonitor(bus, out / "bus.log", lossless=req.mode == "lockstep") if bus and req.bus_log else None
    if monitor:
        try:
            monitor.start()  # also proves that the bus opens, with a clear error if it does not
            if monitor._thread is not None:
                tune_log_thread(knobs, monitor._thread.native_id)
        except BaseException:
            _remove_if_empty(out, created)  # nothing ran: leave no empty run folder behind
            raise
    server = None
    if req.rerun.mode == "serve":
        from hil.log.rerun_log import LiveServer

        # one endpoint for the whole run: node processes come and go per variant, the viewer stays
        server = LiveServer(req.rerun, recording_id)
        req = replace(req, rerun=server.peer_spec)
    outcomes: list[VariantOutcome] = []
    interrupted = False
    error: str | None = None
    # one plant and one controller process for every variant (a new one only after a failed variant);
    # they die with this process (hil.process.lifeline)
    # What the end of the run needs is imported while variants run: matplotlib (the report's helper
    # process) and Rerun (for the merge; ~0.4 s). Over a bus the first second belongs to the nodes'
    # own start-up (two processes importing on a machine of perhaps two cores), so with more variants
    # to come both start once the first variant is done.
    ahead: ReportAhead = NoReport()

    def prepare_the_end() -> None:
        nonlocal ahead
        if req.report:
            ahead = ReportAhead(out)
        if req.rerun.writes_file:
            import_in_background("rerun.chunk")

    early = req.mode == "offline" or len(scenarios) == 1
    if early:
        prepare_the_end()
    pool = NodePool(child_env({**os.environ, "PYTHONUNBUFFERED": "1"}), reuse=os.environ.get(FRESH_NODES) != "1")
    with Interrupts() as stop:
        try:
            for i, scn in enumerate(scenarios):
                if stop.requested:
                    break
                folder = out / slug(scn.variant)
                folder.mkdir(parents=True, exist_ok=True)
                u = scn.units
                echo(
                    f"[{i + 1}/{len(scenarios)}] {scn.label}: {req.mode}, {scn.cycles} cycles at "
                    f"{scn.rate_hz:g} Hz ({u['position']}, {u['velocity']}, {u['force']})"
                )
                if req.mode == "offline":
                    outcome = _run_offline_variant(scn, folder, recording_id, req, names, i == 0, stop)
                else:
                    assert bus is not None  # chosen above for every mode but offline
                    outcome = _run_bus_variant(scn, folder, recording_id, req, bus, names, i == 0, stop, pool)
                outcomes.append(outcome)
                timeline.mark("run", "variant done", variant=scn.variant)
                if i == 0 and not early:
                    prepare_the_end()
                if outcome.interrupted:
                    break
                if not outcome.ok:
                    echo(f"    problem: {'; '.join(outcome.problems)}")
        except KeyboardInterrupt:
            pass  # stop.requested says so
        except BaseException as exc:
            error = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            pool.close()
            timeline.mark("run", "nodes closed")
            interrupted = stop.requested
            if interrupted:
                echo(f"interrupted ({stop.name}): keeping what was recorded so far")
            bus_log = None
            if monitor:
                monitor.stop()
                bus_log = {
                    "path": str(monitor.path),
                    "frames": monitor.frames,
                    "lost": monitor.lost,
                    "error": monitor.error,
                }
                if monitor.lost:
                    echo(f"bus log: {monitor.lost} frame(s) lost (the logger fell behind; the rig did not wait)")
            drawing = req.report and bool(outcomes)
            result = RunOutcome(
                name,
                req.mode,
                bus,
                reason,
                out,
                _recording_target(out, outcomes),  # what the merge will write; corrected below if not
                outcomes,
                interrupted,
                bus_log,
                scenarios[0].metrics.table,
                scenarios[0].units,
                scenarios[0].metrics.signal,
                error=error,
                planned=len(scenarios),
                stopped_by=stop.name,
            )
            if drawing:
                write_summary(result)  # the report is drawn from it, while the recordings merge
                ahead.draw()
            else:
                ahead.cancel()
            recording = _merge(out, outcomes, echo)
            timeline.mark("run", "merged")
            if drawing:
                result.report = ahead.result()
            if recording != result.recording:  # the merge failed: the summary and the report say so
                result.recording = recording
                result.report = None
            write_summary(result)
            if drawing and result.report is None:
                result.report = _report(out, echo)  # the report process failed (or was stale): draw here
            timeline.mark("run", "reported")
            if server is not None:
                _linger(server, echo, stop)
    return result


def _report(out: Path, echo) -> Path | None:
    from hil.run.report import write_report

    try:
        return write_report(out)
    except Exception as exc:  # the figures are a side product: never lose the run over them
        echo(f"could not draw the report ({type(exc).__name__}: {exc})")
        return None


def check_out_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {str(out)!r} exists and is not a folder")


def _make_out_dir(out: Path) -> bool:
    """Create the run folder; True if this run created it (so it may remove it again if empty)."""
    existed = out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create folder {str(out)!r}: {exc.strerror}") from exc
    return not existed


def _remove_if_empty(out: Path, created: bool) -> None:
    if created:
        with contextlib.suppress(OSError):
            out.rmdir()  # fails, as it should, if anything was written


# -- offline ---------------------------------------------------------------------------------------
def _run_offline_variant(
    scn: Scenario, folder: Path, recording_id: str, req: RunRequest, names: list[str], first: bool, stop: Interrupts
) -> VariantOutcome:
    from hil.log.rerun_log import RigRecorder, rig_blueprint

    with stop.raising():  # a computation with no loop to poll: the first Ctrl-C raises here, only here
        res = run_offline(scn, req.profile, node=req.node, dbc=req.dbc)
    res.plant.trace.save(folder / "plant.npz")
    res.controller.trace.save(folder / "controller.npz")
    prefix = slug(scn.variant)
    fs = res.plant.friction_state_names
    law = res.controller.signal_names
    groups = {**prefixed(prefix, controller_groups(law)), **prefixed(prefix, plant_groups(fs))}
    blueprint = (
        rig_blueprint([slug(n) for n in names], blueprint_groups(law, fs), scn.name, scn.metrics.signal, scn.duration)
        if first
        else None
    )
    # after the fact, as fast as it goes: big blocks, no latency bound
    rec = RigRecorder(
        "offline",
        recording_id,
        folder / "offline.rrd",
        req.rerun,
        groups,
        scn.dt,
        block=5000,
        max_latency_s=float("inf"),
        blueprint=blueprint,
        log_prefix=prefix,
    )
    try:
        keys = list(groups)
        ctr, ptr = res.controller.trace, res.plant.trace
        for r in range(ctr.length):
            values = controller_row(ctr, None, r, law, False)
            if r < ptr.length:
                values += plant_row(ptr, r, fs)
            rec.append(r, dict(zip(keys, values, strict=True)))
        for err in res.plant.errors[:20]:
            rec.event(err, "WARN")
    finally:
        rec.close()
    metrics = _metrics(scn, folder)
    return VariantOutcome(scn.variant, folder, metrics, {"exit": "completed"}, {"exit": "completed"})


# -- two processes on a bus ------------------------------------------------------------------------
def node_command(
    role: str, scn: Scenario, req: RunRequest, bus: str, folder: Path, recording_id: str, names: list[str], first: bool
) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "hil.cli",
        role,
        str(scn.source),
        "--variant",
        scn.variant,
        "--mode",
        req.mode,
        "--bus",
        bus,
        "--out",
        str(folder),
        "--recording-id",
        recording_id,
        "--prefix",
        slug(scn.variant),
        "--rerun",
        str(req.rerun),
        "--profile",
        req.profile,
    ]
    if req.dbc is not None:
        cmd += ["--dbc", str(req.dbc)]
    if req.node is not None:
        cmd += ["--node", str(req.node)]
    if req.duration is not None:
        cmd += ["--duration", repr(req.duration)]
    if req.liveness_timeout is not None:
        cmd += ["--liveness-timeout", repr(req.liveness_timeout)]
    if req.faults:
        # the same faults on both nodes' transmissions, from different seeds (no mirrored losses)
        cmd += ["--faults", req.faults, "--faults-seed-offset", "1" if role == "controller" else "0"]
    if role == "controller" and first:
        cmd += ["--send-blueprint", "--blueprint-variants", ",".join(slug(n) for n in names)]
    return cmd + Knobs(req.rt_priority, req.cpu, req.gc, req.switch_us).args()


def _run_bus_variant(
    scn: Scenario,
    folder: Path,
    recording_id: str,
    req: RunRequest,
    bus: str,
    names: list[str],
    first: bool,
    stop: Interrupts,
    pool: NodePool,
) -> VariantOutcome:
    procs: dict[str, ServedNode] = {}
    problems: list[str] = []
    interrupted = False
    try:
        roles = ("plant", "controller") if req.emulator else ("controller",)
        for role in roles:  # the drive first: the controller waits for its heartbeat
            log = folder / f"{role}.log"
            log.write_text("")  # this variant's log, from empty: the node appends to it
            # the arguments of `hil plant|controller`, without `python -m hil.cli`
            argv = node_command(role, scn, req, bus, folder, recording_id, names, first)[3:]
            procs[role] = pool.start(role, argv, log, scn.variant)
        budget = 60.0 + (scn.duration * 3 if req.mode == "realtime" else scn.cycles * 0.05)
        from hil.process.talk import VariantProgress

        progress = VariantProgress(folder / "controller.log", scn.cycles, scn.variant)
        try:
            _wait_all(procs, budget, problems, stop, progress.update, pool.signal)
        finally:
            progress.close()
        if stop.requested:
            # Ctrl-C / SIGTERM: the children stop cleanly (zero torque, flush) and their results are
            # still collected; further signals are ignored meanwhile (see hil.run.interrupts)
            interrupted = True
            _stop_all(procs, problems, pool.signal)
    except BaseException:
        _stop_all(procs, problems, pool.signal)  # anything else: nothing is left running
        raise
    problems += recover_spills(folder)
    results = {}
    for role, proc in procs.items():
        path = folder / f"{role}.json"
        results[role] = read_json(path) if path.exists() else {"exit": "no result file"}
        if proc.returncode not in (0, None) and not interrupted:
            tail = (folder / f"{role}.log").read_text()[-800:].strip()
            problems.append(
                f"{role} exited with {proc.returncode}: {results[role].get('exit', '')}"
                + (f"\n{tail}" if tail and not (folder / f"{role}.json").exists() else "")
            )
    if not interrupted:
        trips = results.get("plant", {}).get("watchdog_trips", 0)
        if trips and not problems:
            problems.append(f"the drive's watchdog tripped {trips} time(s): torque was zero after that")
        problems += [f for f in results.get("controller", {}).get("drive_faults", []) if not trips]
        problems += _incomplete(scn, results, req.mode, emulator=req.emulator)
    metrics = {}
    if (folder / "controller.npz").exists():
        try:
            metrics = _metrics(scn, folder)
        except Exception as exc:  # e.g. a trace cut short by a killed process: report, keep the rest
            problems.append(f"metrics: cannot read the traces: {type(exc).__name__}: {exc}")
    ok = not problems and not interrupted and all(p.returncode == 0 for p in procs.values())
    return VariantOutcome(
        scn.variant, folder, metrics, results.get("plant", {}), results.get("controller", {}), ok, problems, interrupted
    )


def recover_spills(folder: Path) -> list[str]:
    """A node killed before it saved its traces left their spill files (``NAME.rows``, see
    hil.log.trace): what reached them becomes ``NAME.npz``, and no spill file stays behind. Returns a
    line per trace recovered, for the variant's problems."""
    from hil.log.trace import recover_spill

    notes = []
    for rows in sorted(folder.glob("*.rows")):
        try:
            npz, n = recover_spill(rows)
        except (OSError, ValueError) as exc:  # not ours, or unreadable: left as it is, and said so
            notes.append(f"{rows.name}: left as it is ({exc})")
            continue
        if npz is not None:
            notes.append(
                f"{npz.name}: recovered from {rows.name} ({n} rows that reached the disk; the rows its "
                "process still held in memory when it was killed are lost)"
            )
    return notes


def _incomplete(scn: Scenario, results: dict, mode: str = "lockstep", emulator: bool = True) -> list[str]:
    """A variant whose processes did not complete every period is not a success, whatever they say.

    lockstep: the drive advances exactly one period per SYNC, so it must reach every one. realtime: its
    periods follow the wall clock from SYNC 0 to the Done heartbeat, which arrives about one period
    after the last SYNC was answered, and SYNC 0 reached it a little after the controller's cycle 0: up to
    two periods short is complete."""
    problems = []
    slack = 2 if mode == "realtime" else 0
    ctrl, plant = results.get("controller", {}), results.get("plant", {})
    done = ctrl.get("cycles_done")
    if done is None or done < scn.cycles:
        problems.append(
            f"the controller completed {done if done is not None else 'no'} of {scn.cycles} cycles"
            f" ({ctrl.get('exit', 'no result')})"
        )
    periods = plant.get("periods")
    if emulator and (periods is None or periods < scn.cycles - slack):  # a real drive writes no result
        problems.append(
            f"the drive completed {periods if periods is not None else 'no'} of {scn.cycles} "
            f"periods ({plant.get('exit', 'no result')})"
        )
    return problems


def _wait_all(
    procs: Mapping[str, Process], budget: float, problems: list[str], stop: Interrupts, tick=None, signal_all=None
) -> None:
    end = time.monotonic() + budget
    while any(p.poll() is None for p in procs.values()):
        if stop.requested:
            return
        if tick is not None:
            tick(time.monotonic())
        if time.monotonic() > end:
            problems.append(f"timeout: still running after {budget:.0f} s, stopped")
            _stop_all(procs, problems, signal_all)
            return
        _nap(procs, 0.05)


def import_in_background(module: str) -> None:
    """Import ``module`` in a thread of its own (what a later step needs, while this one waits on
    others); a failure is left to that step, which imports it again and reports."""

    def load() -> None:
        with contextlib.suppress(Exception):
            importlib.import_module(module)

    threading.Thread(target=load, name=f"import {module}", daemon=True).start()


def _nap(procs: Mapping[str, Process], timeout: float) -> None:
    """Wait ``timeout`` s, or less: a served node's answer (hil.run.node_pool) ends the wait at once, so
    the next variant does not start up to a poll period late."""
    fds = []
    for p in procs.values():
        if p.poll() is not None:
            continue
        fileno = getattr(p, "reply_fileno", None)
        if fileno is None:
            time.sleep(timeout)
            return
        fds.append(fileno())
    if fds:
        select.select(fds, [], [], timeout)


def _stop_all(
    procs: Mapping[str, Process], problems: list[str], signal_all: Callable[[int], None] | None = None
) -> None:
    """SIGINT first (they flush and zero the torque), then SIGTERM, then SIGKILL.

    ``signal_all(sig)`` delivers a stop signal to every node at the same instant (the pool's process
    group, hil.run.node_pool): one after the other, the first to stop could tell the other on the bus
    before that one's own signal landed. SIGKILL goes to each process still alive on its own."""
    for sig, grace in ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        if signal_all is not None and sig != signal.SIGKILL:
            signal_all(sig)
        else:
            for p in alive:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)
        end = time.monotonic() + grace
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.05)
    problems.append("a process did not stop and was killed")


# -- results ---------------------------------------------------------------------------------------
def _metrics(scn: Scenario, folder: Path) -> dict:
    # the columns the figures need, read from the files: a long run's traces are never loaded whole
    ctrl = LazyTrace(folder / "controller.npz")
    plant: Mapping[str, np.ndarray] = LazyTrace(folder / "plant.npz") if (folder / "plant.npz").exists() else {}
    m = scn.metrics
    out = summarize(
        ctrl,
        plant,
        signal=m.signal,
        settle_band=m.settle_band,
        steady_window=m.steady_window,
        stuck_velocity=m.rest_velocity,
        torque_limit=scn.drive.torque_limit,
        resolution=1.0 / scn.drive.encoder_counts_per_unit,
    )
    timing_path = folder / "timing.npz"
    if timing_path.exists():
        timing = LazyTrace(timing_path)
        out["overruns"] = int(np.nansum(timing["overrun"])) if "overrun" in timing else 0
    return out


def _linger(server: LiveServer, echo, stop: Interrupts) -> None:
    """Keep the live endpoint up for the viewer after the run, until Ctrl-C (interactive only)."""
    try:
        if sys.stdin is not None and sys.stdin.isatty() and not stop.requested:
            echo(f"run finished; still serving {server.url} for the viewer: Ctrl-C to stop")
            while not stop.requested:
                time.sleep(0.2)
    finally:
        server.close()


def _recording_target(out: Path, outcomes: list[VariantOutcome]) -> Path | None:
    """Where the merged recording goes, if there is anything to merge."""
    return out / "recording.rrd" if any(True for v in outcomes for _ in v.folder.glob("*.rrd")) else None


def _merge(out: Path, outcomes: list[VariantOutcome], echo) -> Path | None:
    parts = sorted(p for v in outcomes for p in v.folder.glob("*.rrd"))
    if not parts:
        return None
    target = out / "recording.rrd"
    try:
        from hil.log.rerun_log import merge_recordings

        merge_recordings(parts, target)
    except Exception as exc:  # a merge problem must not lose the per-process files
        echo(f"could not merge recordings ({exc}); per-process .rrd files are kept in {out}")
        return None
    return target


def write_summary(result: RunOutcome) -> None:
    data = {
        "scenario": result.scenario,
        "mode": result.mode,
        "bus": result.bus,
        "bus_reason": result.bus_reason,
        "recording": str(result.recording) if result.recording else None,
        "interrupted": result.interrupted,
        "bus_log": result.bus_log,
        "columns": list(result.columns),
        "units": result.units,
        "ok": result.ok,
        "reason": result.reason,
        "variants_planned": result.planned,
        "signal": result.signal,
        "variants": [
            {
                "name": v.name,
                "ok": v.ok,
                "problems": v.problems,
                "metrics": v.metrics,
                "timing": v.controller.get("timing", {}),
                "plant": v.plant,
                "controller": v.controller,
            }
            for v in result.variants
        ],
    }
    write_json(result.out_dir / "summary.json", data)


class BusMonitor:
    """Logs every frame on the bus to a can-utils ``candump -l`` file (replay with canplayer)."""

    def __init__(self, spec: str, path: Path, lossless: bool = True) -> None:
        self.spec, self.path = spec, path
        # the log never holds up the rig: on unixcan it is a tap (nobody waits for it, in either mode;
        # ``lossless`` is kept for callers), SocketCAN drops on its own when its buffer is full
        self.lossless = lossless
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.error: str | None = None

    def start(self) -> None:
        from hil.bus.spec import parse_bus_spec

        spec = parse_bus_spec(self.spec)
        if spec.interface == "unixcan":
            # a tap reads the bus's own record: every frame in bus order, nobody waits for it, and
            # what it could not keep is counted (hil.bus.arbiter)
            spec = type(spec)(spec.interface, spec.channel, {**spec.options, "tap": True})
            # losses are counted and reported once in the summary, not warned about per frame
            logging.getLogger("hil.bus.unixcan").setLevel(logging.ERROR)
        self.bus = open_bus(spec)
        _widen_receive_buffer(self.bus)
        try:
            self.writer = can.CanutilsLogWriter(self.path, channel=self._channel())
        except Exception:
            self.bus.shutdown()
            raise
        self._thread = threading.Thread(target=self._run, name="bus-monitor", daemon=True)
        self._thread.start()

    def _channel(self) -> str:
        return self.spec.split(":", 1)[-1].split(",", 1)[0] or "can0"

    def _run(self) -> None:
        try:
            if hasattr(self.bus, "recv_record"):
                self._run_tap()
                return
            while not self._stop.is_set():
                msg = self.bus.recv(timeout=0.1)
                if msg is not None:
                    self.writer.on_message_received(msg)
                    self.frames += 1
            # the nodes have finished: what is still queued (the last periods, Done heartbeats) belongs
            # in the log too
            while (msg := self.bus.recv(timeout=0)) is not None:
                self.writer.on_message_received(msg)
                self.frames += 1
        except Exception as exc:  # the log is a side product: never take the run down
            self.error = f"{type(exc).__name__}: {exc}"

    def _run_tap(self) -> None:
        """A unixcan tap: the wire record in batches, formatted without a can.Message per frame."""
        from hil.log.candump import write_frames

        read, channel = self.bus.recv_record, self.bus.channel  # type: ignore[attr-defined]
        while not self._stop.is_set():
            self.frames += write_frames(self.writer, read(0.1), channel)
        while frames := read(0):  # what is still in the record once the nodes have finished
            self.frames += write_frames(self.writer, frames, channel)

    @property
    def lost(self) -> int | None:
        """Frames the logger missed; None where the interface cannot tell (SocketCAN drops silently)."""
        stats = getattr(self.bus, "stats", None)
        return int(stats.rx_lost) if stats is not None and hasattr(stats, "rx_lost") else None

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=10)  # it drains what is left first
        try:
            self.writer.stop()
        finally:
            self.bus.shutdown()


def _widen_receive_buffer(bus: can.BusABC, size: int = 4 << 20) -> None:
    """SocketCAN: a larger receive buffer lets the logger thread fall behind longer without a drop.

    The kernel caps the request at net.core.rmem_max for an unprivileged process; best effort."""
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)


def format_table(result: RunOutcome) -> str:
    """The comparison table printed at the end of a run."""
    from hil.metrics import METRICS, STEP_COLUMNS

    cols = [("variant", None, 1.0)] + [(METRICS[k][0], k, METRICS[k][1]) for k in result.columns or STEP_COLUMNS]
    realtime = result.mode == "realtime"
    rows = []
    for v in result.variants:
        m = v.metrics
        row = [v.name + ("" if v.ok else " (!)")]
        for _, key, scale in cols[1:]:
            x = m.get(key, math.nan)
            row.append(_fmt(math.nan if x is None else x * scale))
        if realtime:
            t = v.controller.get("timing", {})
            for key in ("wake_late_us", "rtt_us", "cmd_to_fb_us"):
                s = t.get(key, {})
                row.append(f"{_fmt(s.get('p50'))}/{_fmt(s.get('p99'))}/{_fmt(s.get('max'))}")
            row.append(str(v.controller.get("overruns", "")))
        rows.append(row)
    header = [c[0] for c in cols]
    if realtime:
        header += ["late µs p50/p99/max", "RTT µs p50/p99/max", "cmd→fb µs p50/p99/max", "overruns"]
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    if "limit_cycle_period_s" in (result.columns or STEP_COLUMNS) and any(
        (v.metrics.get("limit_cycle_amp") or 0) > 0 and _missing(v.metrics.get("limit_cycle_period_s"))
        for v in result.variants
    ):
        lines.append("LC period -: fewer than two full cycles in the metrics window (steady_window), so left out")
    return "\n".join(lines)


def _missing(x) -> bool:
    return x is None or (isinstance(x, float) and not math.isfinite(x))


_fmt = format_figure  # the table's number format lives with the figures (hil.metrics)
