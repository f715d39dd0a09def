"""Common plumbing of the two rig processes: options, the bus, the recorder, the result file.

Everything here is at the edge (bus, clock, Rerun, files); the nodes themselves stay pure.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from hil.bus.spec import open_bus
from hil.log.live_spec import LiveSpec
from hil.process import timeline
from hil.process.realtime import Knobs
from hil.process.runtime import write_json
from hil.wire.profile import BusBusy, ProfileSettings

if TYPE_CHECKING:
    from hil.log.rerun_log import RigRecorder

__all__ = [
    "BusBusy",
    "NodeOptions",
    "fault_groups",
    "make_recorder",
    "open_node_bus",
    "profile_settings",
    "run_all",
    "run_node",
    "write_result",
]


@dataclass
class NodeOptions:
    """What ``hil plant`` / ``hil controller`` (or ``hil run`` for them) were asked to do."""

    mode: str  # "lockstep" | "realtime"
    bus: str  # bus spec
    out_dir: Path  # this variant's folder
    recording_id: str
    rerun: LiveSpec = field(default_factory=LiveSpec)
    prefix: str = ""  # entity path prefix (scenario/variant)
    profile: str = "canhil"  # drive profile (hil profiles lists them)
    node: int | None = None  # the drive's node id; None: the profile's default
    dbc: Path | None = None  # None: the profile's own DBC
    startup_timeout: float = 20.0  # s to wait for the other side
    liveness_timeout: float = 2.0  # s of silence after which the peer counts as gone
    send_blueprint: bool = False
    blueprint_variants: list[str] = field(default_factory=list)
    rt_priority: int = 0  # >0: try SCHED_FIFO with this priority
    cpu: str = ""  # --cpu ROLE=CPUS,... (hil.process.realtime)
    gc: str = "on"  # --gc on|freeze|off
    switch_us: float = 0.0  # --gil-switch-us
    faults: str | None = None  # --faults SPEC (hil.bus.faults): injected on this node's bus
    faults_seed_offset: int = 0  # hil run gives its two nodes different seeds


def knobs(opts: NodeOptions) -> Knobs:
    """The realtime knobs of these options (a bad --cpu/--gc is a one-line ConfigError)."""
    return Knobs(opts.rt_priority, opts.cpu, opts.gc, opts.switch_us)


def open_node_bus(opts: NodeOptions, filters: list[Any] | None) -> can.BusABC:
    """The bus, unfiltered: ``filters`` name the frames this node consumes, but a driver filter would
    hide what arrives for nobody, which the node counts instead (hil.wire.census). With --faults, the
    bus injects them (hil.bus.faults)."""
    bus = open_bus(opts.bus)
    if opts.faults:
        from hil.bus.faults import FaultSpec, FaultyBus

        try:
            spec = FaultSpec.parse(opts.faults).derive(opts.faults_seed_offset)
        except BaseException:
            bus.shutdown()
            raise
        bus = FaultyBus(bus, spec)
    return bus


def fault_groups(faults: str | None, prefix: str, *roles: str) -> dict[str, list[str]]:
    """With --faults: per role, the recording group of what was injected on its bus so far, one
    series per kind (``hil.bus.faults.FAULT_KINDS``) on the cycle timeline; {} without."""
    if not faults:
        return {}
    from hil.bus.faults import FAULT_KINDS

    return {f"{prefix}/faults/{r}" if prefix else f"faults/{r}": list(FAULT_KINDS) for r in roles}


def bus_counters(bus: can.BusABC) -> dict[str, int]:
    """The interface's own counters where it has them (unixcan: FD frames a classical bus ignored,
    frames lost for a full queue...); {} where it cannot tell."""
    out: dict = {}
    stats = getattr(bus, "stats", None)
    if stats is not None and hasattr(stats, "__dataclass_fields__"):
        out = {k: int(getattr(stats, k)) for k in stats.__dataclass_fields__}
    faults = getattr(bus, "counts", None)
    if isinstance(faults, dict):
        out["faults"] = faults  # what --faults injected, per direction
    return out


def profile_settings(scn: Any, opts: NodeOptions) -> ProfileSettings:
    """What a profile's sides are built from, for this scenario and these options."""
    from hil.scenario import profile_options

    return ProfileSettings(
        mode=opts.mode,
        node=opts.node,
        dbc=opts.dbc,
        period=scn.dt,
        counts_per_unit=scn.drive.encoder_counts_per_unit,
        bus=opts.bus,
        options=profile_options(scn, opts.profile),
    )


class NoRecorder:
    """``--rerun off``: what RigRecorder does then (nothing), without importing Rerun for it."""

    def append(self, cycle: int, values: Any) -> None:
        pass

    def append_row(self, cycle: int, row: Any) -> None:
        pass

    def event(self, text: str, level: str = "INFO", cycle: int | None = None, prefix: str | None = None) -> None:
        pass

    def close(self) -> None:
        pass


def make_recorder(
    role: str, opts: NodeOptions, groups: dict[str, list[str]], period_s: float, blueprint=None
) -> RigRecorder | NoRecorder:
    if opts.rerun.mode == "off":
        return NoRecorder()
    from hil.log.rerun_log import RigRecorder  # Rerun only where a recording is made

    return RigRecorder(
        role,
        opts.recording_id,
        opts.out_dir / f"{role}.rrd",
        opts.rerun,
        groups,
        period_s,
        blueprint=blueprint,
        log_prefix=opts.prefix,
        isolate=isolated_logging(opts.mode),
        # a node streams for as long as the run lasts: an RRD footer would keep every chunk's metadata
        # in memory until exit (~80 B per cycle at 500 Hz); the runner's merged recording has one
        footer=False,
    )


def isolated_logging(mode: str) -> bool:
    """Realtime: Rerun's work in a logging process of its own, off the loop's GIL
    (hil.log.log_process); lockstep keeps the worker thread (no extra process start per variant).
    ``CANHIL_REC_ISOLATE=1`` or ``=0`` forces either way (for benchmarks)."""
    forced = os.environ.get("CANHIL_REC_ISOLATE")
    if forced in ("0", "1"):
        return forced == "1"
    return mode == "realtime"


def write_result(opts: NodeOptions, role: str, result: dict) -> None:
    write_json(opts.out_dir / f"{role}.json", result)


def run_all(steps) -> None:
    """Run every shutdown step even if earlier ones fail; re-raise the first failure at the end."""
    first: BaseException | None = None
    for step in steps:
        try:
            step()
        except BaseException as exc:
            first = first or exc
    if first is not None:
        raise first


def run_node(role: str, opts: NodeOptions, make_run, expected: tuple[type[BaseException], ...] = ()) -> int:
    """The life of one rig process: signals, the loop of its mode, and a clean end on every path.

    ``make_run()`` builds the process's run object, which has ``run()`` (the loop of its mode),
    ``finished() -> int`` (exit code after a normal end), ``stop(reason)`` (safe state, e.g. zero
    torque) and ``close()`` (flush everything). Exit codes: 0 clean, 3 peer gone, 4 an ``expected``
    error (printed as one line), 130 Ctrl-C/SIGTERM; anything else is a bug and propagates.
    """
    import sys

    from hil.process.runtime import install_stop_handlers

    install_stop_handlers()
    if opts.mode == "realtime":
        sys.setswitchinterval(1e-4)  # the loop gets the GIL back quickly from the Rerun worker thread
    created = not opts.out_dir.exists()
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    timeline.mark(role, "building")
    try:
        run = make_run()
    except BaseException:
        if created:  # the bus or the DBC did not open: leave no folder with an empty recording behind
            shutil.rmtree(opts.out_dir, ignore_errors=True)
        raise
    from hil.process.talk import node_talk

    talk = node_talk(role, opts, run)  # bus, profile, what it waits for, progress, how it ended
    talk.start()
    code = 1
    timeline.mark(role, "running")
    try:
        run.run()
        timeline.mark(role, "ran")
        code = run.finished()
    except KeyboardInterrupt as exc:
        shield_from_stop_signals()
        run.stop(f"interrupted ({exc or 'Ctrl-C'})")
        code = 130
    except expected as exc:
        shield_from_stop_signals()
        run.stop(f"error: {exc}")
        print(f"hil {role}: error: {exc}", file=sys.stderr)
        code = 4
    except Exception as exc:
        shield_from_stop_signals()
        run.stop(f"error: {type(exc).__name__}: {exc}")
        raise
    finally:
        shield_from_stop_signals()  # a second Ctrl-C / SIGTERM must not cut the flush short
        run.close()
        talk.end(code)
        timeline.mark(role, "closed")
    return code


def shield_from_stop_signals() -> None:
    """From here on SIGINT and SIGTERM are ignored: the process is already stopping (zero torque,
    flush). A supervisor that cannot wait any longer still has SIGKILL."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
