"""``hil``: the rig's command line. ``hil --help`` and ``hil COMMAND --help`` are the manual."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from hil.bus.spec import BusError
from hil.config import ConfigError
from hil.log.live_spec import add_rerun_argument
from hil.wire.codec import DbcError, FrameError
from hil.wire.profile import ProfileError

EPILOG = """\
examples:
  hil run scenarios/windup.toml                      lockstep over the default bus, all variants
  hil run scenarios/windup.toml --mode realtime --variant Tt=1
  hil run scenarios/windup.toml --mode offline --rerun serve   watch live in a Rerun viewer
  hil plant scenarios/windup.toml --bus socketcan:vcan0 --mode realtime   emulator alone
  hil controller scenarios/windup.toml --bus pcan:PCAN_USBBUS1 --mode realtime   against a drive
  hil vcan exec -- pytest -m vcan                    SocketCAN even where the kernel has none
  hil identify scenarios/identify.toml --dry-run     the identification programme, nothing moves
  hil monitor --profile odrive-0.6 --node 0 --bus socketcan:can0   watch a drive; sends nothing
  hil compare runs/*/                                finished runs in one table (--check: rc 1 on failures)
  hil report runs/RUN ; hil view runs/RUN            redraw report.html and its PNGs; open the viewer

bus specs: INTERFACE:CHANNEL[,key=value...], e.g. socketcan:vcan0, unixcan:rig, virtual:x,
  pcan:PCAN_USBBUS1,bitrate=500000. Default: socketcan:vcan0 where it is up, otherwise unixcan (a
  loopback bus between processes that needs neither kernel CAN nor root): `hil run` takes a channel of
  its own (unixcan:canhil-ID), hil plant / hil controller meet on unixcan:canhil; $CANHIL_BUS overrides.
"""


class DefaultsHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's default in ``--help`` (argparse's own formatter also prints "default: None"
    for options that have none, and would reflow the descriptions)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS, []):
            return text
        if action.option_strings or action.nargs in ("?", "*"):
            return f"{text} (default: %(default)s)"
        return text


DEFAULTS = DefaultsHelpFormatter


class _SubcommandParser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", DEFAULTS)
        super().__init__(*args, **kwargs)


def _common_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario file (TOML), e.g. scenarios/windup.toml")
    p.add_argument("--bus", help="bus spec (default: socketcan:vcan0 if up, else unixcan:canhil)")
    p.add_argument("--profile", default="canhil", help="drive profile (default: canhil; see hil profiles)")
    p.add_argument("--node", type=int, help="the drive's node id on the bus (default: the profile's)")
    p.add_argument("--dbc", type=Path, help="DBC of the drive protocol (default: the profile's own)")
    p.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    p.add_argument(
        "--faults",
        metavar="SPEC",
        help="inject bus faults, e.g. drop=0.01,delay=2ms,jitter=1ms,duplicate=0.001,corrupt=0.001,"
        "burst=5@0.0005,busoff=3s@20s,seed=7 (see hil/bus/faults.py; seeded, reproducible)",
    )
    p.add_argument("--faults-seed-offset", type=int, default=0, help=argparse.SUPPRESS)
    add_rerun_argument(p)


def _node_args(p: argparse.ArgumentParser) -> None:
    _common_run_args(p)
    p.add_argument("--variant", help="which variant of the scenario (default: the first)")
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: time advances by SYNC, as in `hil run`; realtime: the wall clock; both sides must use the same",
    )
    p.add_argument("--out", type=Path, help="folder for trace, recording and result (default: runs/...)")
    p.add_argument("--recording-id", help="Rerun recording id shared with the other process")
    p.add_argument("--prefix", help="entity path prefix in the recording (default: the variant name)")
    p.add_argument("--startup-timeout", type=float, default=20.0, help="s to wait for the other side")
    p.add_argument(
        "--liveness-timeout", type=float, default=2.0, help="s of silence after which the other side counts as gone"
    )
    _knob_args(p)


def _knob_args(p: argparse.ArgumentParser) -> None:
    """The realtime knobs (hil.process.realtime; what they bought: docs/realtime.md)."""
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="try SCHED_FIFO with this priority for both nodes' loops, realtime and lockstep (needs privileges)",
    )
    p.add_argument(
        "--cpu",
        default="",
        metavar="ROLE=CPUS,...",
        help="pin the loop threads: controller=0,plant=1 (log=CPUS: every other thread and the bus log)",
    )
    p.add_argument(
        "--gc",
        default="on",
        choices=["on", "freeze", "off"],
        help="the collector in the loop: on; freeze (gc.freeze() after set-up); off (also disabled in the loop)",
    )
    p.add_argument(
        "--gil-switch-us",
        type=float,
        default=0.0,
        metavar="US",
        help="the nodes' GIL switch interval (0: Python's 5000 µs): how long the loop may wait for the GIL",
    )


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="hil",
        description="canhil: CAN-bus HIL rig for servo axes with friction (emulated drive + "
        "controller over python-can, DBC frames, Rerun logging).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_SubcommandParser)

    p = sub.add_parser(
        "run",
        help="run a scenario (all its variants) and print the comparison table",
        description="Run every variant of a scenario: offline in this process, or as two "
        "processes (hil plant + hil controller) over a CAN bus in lockstep or realtime. "
        "Writes OUT/summary.json, OUT/recording.rrd (unless --rerun off) and, on a bus, "
        "OUT/bus.log (candump -l; unless --no-bus-log).",
    )
    _common_run_args(p)
    p.add_argument(
        "--mode",
        choices=["offline", "lockstep", "realtime"],
        default="lockstep",
        help="offline: no bus; lockstep: bus, time advances by SYNC (deterministic); "
        "realtime: bus, wall clock (default: lockstep)",
    )
    p.add_argument("--variant", action="append", help="run only this variant (repeatable)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/SCENARIO-MODE-TIME)")
    p.add_argument("--no-bus-log", action="store_true", help="do not write OUT/bus.log")
    _knob_args(p)
    p.add_argument(
        "--liveness-timeout",
        type=float,
        help="s of silence after which either node counts the other as gone (default: the nodes' 2 s)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "plant",
        help="run the emulated drive alone on a bus",
        description="The plant emulator (drive + mechanics + friction) as one process. "
        "It answers SYNC from any controller speaking the DBC protocol.",
    )
    _node_args(p)
    p.set_defaults(func=cmd_node, role="plant")

    p = sub.add_parser(
        "controller",
        help="run the controller alone (against an emulator or a real drive)",
        description="The controller as one process: SYNC master, control law, torque "
        "commands. Point --bus at a real CAN interface to drive real hardware.",
    )
    _node_args(p)
    p.add_argument("--send-blueprint", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--blueprint-variants", default="", help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_node, role="controller")

    # hil run's own: one node process serving every variant of a run (requests on stdin)
    p = sub.add_parser("serve", help="(used by hil run) one plant or controller process for every variant of a run")
    p.add_argument("role", choices=["plant", "controller"])
    p.add_argument("--reply-fd", type=int, required=True)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("check", help="validate scenario files without running them")
    p.add_argument("scenarios", type=Path, nargs="+", help="scenario files (TOML)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("scenarios", help="list the scenario files with their variants")
    p.add_argument("folder", type=Path, nargs="?", default=Path("scenarios"), help="folder (or one file) of scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("profiles", help="list the registered drive profiles, one line each")
    p.set_defaults(func=cmd_profiles)

    p = sub.add_parser(
        "compare",
        help="finished runs side by side: one table, a row per run and variant",
        description="Put finished runs side by side (their summary.json). A folder without "
        "one (a failed or empty run) gets a row that says so.",
        formatter_class=DEFAULTS,
    )
    p.add_argument("runs", type=Path, nargs="+", help="run folders or their summary.json")
    p.add_argument(
        "--check", action="store_true", help="exit 1 when a run failed, is empty or has a variant that is not ok"
    )
    p.set_defaults(func=cmd_compare)

    from hil.run.sweep import command as sweep_command

    sweep_command.add_parser(sub)
    try:
        from hil.vcan import cli as cli_vcan

        cli_vcan.register(sub)
    except ImportError:  # pragma: no cover - the vcan tool is optional at import time
        pass
    try:
        from hil.log import replay

        replay.register(sub)
    except ImportError:  # pragma: no cover
        pass
    from hil.run import identify

    identify.register(sub)
    from hil.run import monitor

    monitor.register(sub)
    from hil.run import commands

    commands.register(sub)
    return ap


def cmd_run(args: argparse.Namespace) -> int:
    from hil.process.runtime import install_stop_handlers
    from hil.run.runner import RunRequest, format_table, run

    install_stop_handlers()  # SIGTERM stops the children and keeps the results, like Ctrl-C
    req = RunRequest(
        scenario=args.scenario,
        mode=args.mode,
        bus=args.bus,
        variants=args.variant,
        out_dir=args.out,
        rerun=args.rerun,
        dbc=args.dbc,
        profile=args.profile,
        node=args.node,
        bus_log=not args.no_bus_log,
        rt_priority=args.rt_priority,
        cpu=args.cpu,
        gc=args.gc,
        switch_us=args.gil_switch_us,
        duration=args.duration,
        faults=args.faults,
        liveness_timeout=args.liveness_timeout,
    )
    result = run(req)
    print()
    print(format_table(result))
    print()
    from hil.run.commands import view_hint

    if result.recording:
        print(f"recording: {result.recording}   (view: {view_hint(result.out_dir)})")
    if result.report:
        figures = ", ".join(p.name for p in sorted(result.out_dir.glob("*.png")))
        print(f"report:    {result.report}   (figures: {figures})")
    print(f"summary:   {result.out_dir / 'summary.json'}")
    if (result.out_dir / "bus.log").exists():
        print(f"bus log:   {result.out_dir / 'bus.log'}   (candump -l format)")
    if result.interrupted:
        return 130
    return 0 if result.ok else 1


def cmd_node(args: argparse.Namespace) -> int:
    from hil.log.rust_log import quiet_footer_notice
    from hil.process.lifeline import bind_to_parent

    quiet_footer_notice()  # node recordings have no footer, by choice: no WARN saying so
    supervised = bind_to_parent()  # started by hil run: die with it (SIGTERM: zero torque, flush)
    return _leave(node_main(args), supervised)


def cmd_serve(args: argparse.Namespace) -> int:
    """``hil serve ROLE``: one node process for every variant of a ``hil run`` (hil.process.serve)."""
    from hil.log.rust_log import quiet_footer_notice
    from hil.process.lifeline import bind_to_parent
    from hil.process.serve import serve

    quiet_footer_notice()  # before Rerun is imported (its filter is read once)
    supervised = bind_to_parent()
    if args.role == "controller":  # the imports of a variant, paid while hil run sets up
        import controller.process  # noqa: F401
    else:
        import plant_emulator.process  # noqa: F401
    parser = build_parser()

    def run_variant(argv: list[str]) -> int:
        node_args = parser.parse_args(argv)
        if node_args.func is not cmd_node or node_args.role != args.role:
            raise ConfigError(f"hil serve {args.role}: not a {args.role} request: {argv[:1]}")
        return _dispatch(node_main, node_args)

    return _leave(serve(args.role, run_variant, args.reply_fd), supervised)


def node_main(args: argparse.Namespace) -> int:
    """One variant of ``hil plant`` / ``hil controller`` (also one request of ``hil serve``)."""
    from dataclasses import replace

    from hil.bus.spec import default_bus_spec
    from hil.log.live_spec import new_recording_id
    from hil.process.node_io import NodeOptions, knobs
    from hil.process.runtime import slug
    from hil.run.runner import check_duration, check_out_dir, default_out_dir
    from hil.scenario import load_scenarios
    from hil.wire.profile import get_profile

    get_profile(args.profile)  # an unknown profile: one line naming the registered ones
    scenarios = load_scenarios(args.scenario, [args.variant] if args.variant else None)
    scn = scenarios[0]
    if args.duration is not None:
        check_duration(args.duration)
        scn = replace(scn, duration=args.duration)
    if args.out is not None:
        check_out_dir(args.out)
    bus = args.bus
    if not bus:
        bus, reason = default_bus_spec()
        print(f"bus: {bus} ({reason})", flush=True)
    opts = NodeOptions(
        mode=args.mode,
        bus=bus,
        out_dir=args.out or default_out_dir(f"{scn.name}-{args.role}", args.mode),
        recording_id=args.recording_id or new_recording_id(),
        rerun=args.rerun,
        prefix=args.prefix if args.prefix is not None else slug(scn.variant),
        dbc=args.dbc,
        profile=args.profile,
        node=args.node,
        startup_timeout=args.startup_timeout,
        liveness_timeout=args.liveness_timeout,
        faults=args.faults,
        faults_seed_offset=args.faults_seed_offset,
        rt_priority=args.rt_priority,
        cpu=args.cpu,
        gc=args.gc,
        switch_us=args.gil_switch_us,
    )
    knobs(opts)  # a bad --cpu/--gc/--rt-priority: one line, before anything opens
    if opts.faults:
        from hil.bus.faults import FaultSpec

        FaultSpec.parse(opts.faults)  # a bad spec is a one-line error before anything opens
    if args.role == "controller":
        from controller.process import run_controller

        opts.send_blueprint = args.send_blueprint or args.recording_id is None
        opts.blueprint_variants = [v for v in args.blueprint_variants.split(",") if v]
        return run_controller(scn, opts)
    from plant_emulator.process import run_plant

    return run_plant(scn, opts)


def _leave(code: int, supervised: bool) -> int:
    """A node started by hil run has flushed everything when its run returns (trace, result, the .rrd
    footer): it leaves at once instead of spending a second or more in interpreter teardown (Rerun's
    and numpy's exit hooks), so a supervisor that died is followed within a second."""
    if not supervised:
        return code
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def cmd_profiles(args: argparse.Namespace) -> int:
    from hil.wire.profile import get_profile, registered_profiles

    broken = 0
    for name, target in registered_profiles().items():
        try:
            prof = get_profile(name)
        except ProfileError as exc:
            print(f"{name:<12} BROKEN: {exc}")
            broken += 1
            continue
        node = f"node {prof.default_node}" if prof.default_node is not None else "no node id"
        dbc = f", {prof.dbc.name}" if prof.dbc is not None else ""
        print(f"{name:<12} {prof.clocking.value:<10} {prof.summary} ({node}{dbc}; {target})")
    return 1 if broken else 0


def cmd_check(args: argparse.Namespace) -> int:
    from hil.scenario import load_scenarios

    for path in args.scenarios:
        scns = load_scenarios(path)
        print(f"{path}: ok ({len(scns)} variant(s): {', '.join(s.variant for s in scns)})")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from hil.scenario import load_scenarios

    if not args.folder.exists():
        raise ConfigError(f"scenario folder {args.folder} does not exist")
    files = [args.folder] if args.folder.is_file() else sorted(args.folder.glob("*.toml"))
    if not files:
        print(f"no scenario files in {args.folder}", file=sys.stderr)
        return 1
    for path in files:
        try:
            scns = load_scenarios(path)
        except ConfigError as exc:
            print(f"{path}: INVALID: {exc}")
            continue
        print(f"{path}  ({scns[0].duration:g} s at {scns[0].rate_hz:g} Hz)")
        print(f"    {scns[0].raw.get('scenario', {}).get('description', '')}")
        print(f"    variants: {', '.join(s.variant for s in scns)}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hil.run.compare import compare

    return compare(args.runs, check=args.check)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return _dispatch(args.func, args)


def _dispatch(func, args: argparse.Namespace) -> int:
    """Run a command; bad input is one line on stderr and exit 2 (no traceback)."""
    try:
        return int(func(args) or 0)
    except (ConfigError, DbcError, FrameError, BusError, ProfileError) as exc:
        print(f"hil: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from controller.node import ControlError

        if not isinstance(exc, ControlError):
            raise
        print(f"hil: error: {exc}", file=sys.stderr)
        return 4
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hil ... | head`: the reader left, nothing to report
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
