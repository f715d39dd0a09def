"""Rig benchmark: the rig side by side with the barest closed loop on the same bus, in one run.

Every figure is a ratio to the echo pair (bench/echo_pair.py) run first on the same bus and machine:

- the echo pair: overruns, SYNC->echo RTT p50/p99 (the floor);
- the rig in realtime with ``--rerun off --no-bus-log``;
- the rig in realtime as users run it (the Rerun recording and the bus log on): also the bus log's
  losses and order (``hil.log.bus_order.check_bus_log`` where it exists) and the recording's size;
- lockstep with ``--rerun off`` and with the recording: wall time, SYNC->feedback p50;
- the figures of ``bench.bench_startup`` and ``bench.bench_offline`` where those exist.

The "must hold" column checks the figures against issue 10's targets; it is a report, not a test (no
stopwatch in tests). Realtime figures depend on the machine's load: the load average is printed
before and after, and ``--repeat N`` interleaves N rounds (echo pair, bare rig, users' rig) so a
burst of load hits all three alike.

python -m bench rig [--seconds 60] [--bus SPEC] [--repeat N] [--lockstep-seconds 8]
                    [--rt-priority N] [--cpu ROLE=CPUS,...] [--gc on|freeze|off]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from bench.echo_pair import EchoPairResult, private_bus, run_pair
from hil.log.rerun_log import LiveSpec
from hil.process.realtime import Knobs
from hil.run.offline import run_offline
from hil.run.runner import RunRequest, run
from hil.scenario import load_scenarios

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "bench_1khz.toml"
NAN = float("nan")


def load() -> str:
    a, b, c = os.getloadavg() if hasattr(os, "getloadavg") else (NAN, NAN, NAN)
    return f"{a:.2f} {b:.2f} {c:.2f}"


def machine() -> str:
    return (
        f"{platform.node()} | {platform.system()} {platform.release()} | {os.cpu_count()} CPUs | "
        f"Python {platform.python_version()} | load {load()}"
    )


@dataclass
class Row:
    """One line of the side-by-side table."""

    label: str
    overruns: float = NAN
    cycles: int = 0
    rtt_p50: float = NAN
    rtt_p99: float = NAN
    wall_s: float = NAN
    extra: str = ""
    lost: int | None = None  # bus-log frames the monitor lost (None: no bus log, or it cannot tell)
    order_lost: int | None = None  # ... and what the bus-order check counts as lost (None: n/a)


def ratio(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return "    -"
    return f"{a / b:5.2f}"


def _num(x: float, fmt: str = ".0f") -> str:
    return format(x, fmt) if math.isfinite(x) else "-"


# -- the runs ------------------------------------------------------------------------------------------
def pair_knobs(knobs: Knobs) -> Knobs:
    """The rig's knobs for the echo pair: its master is the controller, its echo the plant."""
    cpu = knobs.cpu.replace("controller=", "master=").replace("plant=", "echo=")
    return replace(knobs, cpu=cpu)


def echo_row(res: EchoPairResult) -> Row:
    extra = f"error: {res.error}" if res.error else f"echoed {res.echoed}"
    return Row(
        "echo pair (floor)",
        res.overruns,
        res.cycles,
        res.rtt_us.get("p50", NAN),
        res.rtt_us.get("p99", NAN),
        extra=extra,
    )


def bus_order(path: Path) -> str:
    """The bus log's order figures from hil.log.bus_order where it exists; 'n/a' otherwise."""
    if importlib.util.find_spec("hil.log.bus_order") is None:
        return "order n/a"
    mod = importlib.import_module("hil.log.bus_order")
    o = mod.check_bus_log(path)
    return (
        f"{o.frames} frames, backwards {o.backwards} (max {o.max_backwards_s * 1e3:.1f} ms), "
        f"SYNC overtakes {o.sync_overtakes}, lost {o.lost}"
    )


def rig_run(
    label: str,
    mode: str,
    seconds: float,
    bus: str,
    out: Path,
    knobs: Knobs,
    *,
    recording: bool,
    bus_log: bool,
    scenario: Path = SCENARIO,
) -> Row:
    t0 = time.perf_counter()
    res = run(
        RunRequest(
            scenario,
            mode=mode,
            bus=bus,
            out_dir=out,
            rerun=LiveSpec("save" if recording else "off"),
            bus_log=bus_log,
            duration=seconds,
            report=False,
            rt_priority=knobs.rt_priority,
            cpu=knobs.cpu,
            gc=knobs.gc,
            switch_us=knobs.switch_us,
        ),
        echo=lambda *_: None,
    )
    wall = time.perf_counter() - t0
    v = res.variants[0] if res.variants else None
    ctrl = v.controller if v else {}
    rtt = ctrl.get("timing", {}).get("rtt_us", {})
    row = Row(
        label,
        ctrl.get("overruns", NAN) if mode == "realtime" else NAN,
        ctrl.get("cycles_planned", 0),
        rtt.get("p50", NAN),
        rtt.get("p99", NAN),
        wall,
    )
    notes = []
    if not res.ok:
        notes.append(f"NOT OK: {res.reason}")
    if bus_log:
        log = res.bus_log or {}
        notes.append(f"bus log lost {log.get('lost')}")
        path = out / "bus.log"
        if path.exists():
            notes.append(bus_order(path))
    if recording and res.recording and Path(res.recording).exists():
        notes.append(f"recording {Path(res.recording).stat().st_size / 1e6:.1f} MB")
    row.extra = "; ".join(notes)
    row.lost = (res.bus_log or {}).get("lost")
    row.order_lost = _order_lost(out / "bus.log") if bus_log else None
    return row


def _order_lost(path: Path) -> int | None:
    if not path.exists() or importlib.util.find_spec("hil.log.bus_order") is None:
        return None
    return int(importlib.import_module("hil.log.bus_order").check_bus_log(path).lost)


# -- the table -------------------------------------------------------------------------------------------
def print_table(rows: list[Row], floor: Row, out: Callable[[str], None] = print) -> None:
    out(
        f"  {'':34s} {'overruns':>9s} {'%':>6s} {'x pair':>6s}  {'RTT p50':>7s} {'x pair':>6s}  "
        f"{'RTT p99':>7s} {'x pair':>6s}  {'wall s':>6s}  notes"
    )
    for r in rows:
        pct = 100.0 * r.overruns / r.cycles if r.cycles and math.isfinite(r.overruns) else NAN
        out(
            f"  {r.label:34s} {_num(r.overruns):>9s} {_num(pct, '.2f'):>6s} "
            f"{ratio(r.overruns, max(floor.overruns, 1.0)):>6s}  {_num(r.rtt_p50):>7s} "
            f"{ratio(r.rtt_p50, floor.rtt_p50):>6s}  {_num(r.rtt_p99):>7s} {ratio(r.rtt_p99, floor.rtt_p99):>6s}  "
            f"{_num(r.wall_s, '.1f'):>6s}  {r.extra}"
        )


def must_hold(floor: Row, users: Row, lock_off: Row | None, lock_rec: Row | None) -> list[tuple[str, bool | None]]:
    """Issue 10's targets that this bench measures; None where the figure is missing."""

    def le(a: float, b: float) -> bool | None:
        return None if not (math.isfinite(a) and math.isfinite(b)) else a <= b

    lost, order_lost = users.lost, users.order_lost
    checks: list[tuple[str, bool | None]] = [
        (
            f"realtime, recording + bus log: overruns {_num(users.overruns)} <= 1.5 x pair's {_num(floor.overruns)}",
            le(users.overruns, 1.5 * max(floor.overruns, 1.0)),
        ),
        (
            f"realtime, recording + bus log: RTT p99 {_num(users.rtt_p99)} <= 1.5 x pair's {_num(floor.rtt_p99)} µs",
            le(users.rtt_p99, 1.5 * floor.rtt_p99),
        ),
        (
            f"realtime: bus-log frames lost {lost} (order check: {'n/a' if order_lost is None else order_lost}) == 0",
            None if lost is None and order_lost is None else not (lost or order_lost),
        ),
    ]
    if lock_off and lock_rec:
        checks += [
            (
                f"lockstep: wall with recording {lock_rec.wall_s:.1f} s <= 1.2 x --rerun off {lock_off.wall_s:.1f} s",
                le(lock_rec.wall_s, 1.2 * lock_off.wall_s),
            ),
            (
                f"lockstep: SYNC->feedback p50 {_num(lock_rec.rtt_p50)} <= 1.3 x pair's RTT p50 "
                f"{_num(floor.rtt_p50)} µs",
                le(lock_rec.rtt_p50, 1.3 * floor.rtt_p50),
            ),
        ]
    return checks


def other_benches(out: Callable[[str], None] = print) -> None:
    """The other benches of issue 10 (start-up: the demo's wall time per phase; offline: against the
    bare loop), each run through its own ``main`` with its defaults, where they exist."""
    for name in ("bench.bench_startup", "bench.bench_offline"):
        if importlib.util.find_spec(name) is None:
            out(f"  {name}: n/a (not in this tree)")
            continue
        out(f"  -- {name} --")
        importlib.import_module(name).main([])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench rig", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bus", help="bus spec (default: a private unixcan channel per run)")
    ap.add_argument("--seconds", type=float, default=60.0, help="realtime run length [s] (each run)")
    ap.add_argument("--repeat", type=int, default=1, help="interleaved rounds of the realtime trio")
    ap.add_argument("--lockstep-seconds", type=float, default=8.0, help="simulated time of the lockstep runs")
    ap.add_argument("--no-others", action="store_true", help="skip the start-up/offline benches")
    ap.add_argument("--rt-priority", type=int, default=0, help="for the rig and the echo pair alike")
    ap.add_argument("--cpu", default="", help="ROLE=CPUS,... (controller/plant for the rig, master/echo for the pair)")
    ap.add_argument("--gc", default="on", choices=("on", "freeze", "off"))
    ap.add_argument("--gil-switch-us", type=float, default=0.0)
    args = ap.parse_args(argv)
    from hil.bus.spec import BusError, open_bus
    from hil.config import ConfigError

    try:
        knobs = Knobs(args.rt_priority, args.cpu, args.gc, args.gil_switch_us)
        if args.bus:
            open_bus(args.bus).shutdown()  # a bad or missing bus fails here, in one line
    except (BusError, ConfigError) as exc:
        raise SystemExit(f"error: {exc}") from None
    (scn,) = load_scenarios(SCENARIO)
    print("== rig benchmark: side by side with the echo pair ==")
    print(f"machine: {machine()}")
    print(f"bus:     {args.bus or 'a private unixcan channel per run'}; knobs: {knobs.args() or 'none'}")
    if os.environ.get("CANHIL_IN_UML"):
        print("NOTE: inside the user-mode Linux guest: timing is NOT representative (slow clock, slow syscalls)")

    t0 = time.perf_counter()
    run_offline(replace(scn, duration=5.0))
    offline_s = time.perf_counter() - t0
    print(f"offline: {scn.cycles // 2} cycles in {offline_s:.2f} s = {scn.cycles / 2 / offline_s:.0f} cycles/s")

    verdicts: list[tuple[str, bool | None]] = []
    with tempfile.TemporaryDirectory(prefix="canhil-bench-") as tmp:
        base = Path(tmp)

        def rig(label: str, mode: str, seconds: float, folder: str, *, as_users: bool) -> Row:
            """One rig run on a bus of its own: bare (no recording, no bus log) or as users run it (both)."""
            bus = args.bus or private_bus()
            return rig_run(label, mode, seconds, bus, base / folder, knobs, recording=as_users, bus_log=as_users)

        floors: list[Row] = []
        users_rows: list[Row] = []
        for rep in range(args.repeat):
            tag = f" #{rep + 1}" if args.repeat > 1 else ""
            print(
                f"\nrealtime {scn.rate_hz:g} Hz x {args.seconds:g} s{tag} (load before {load()}):",
                flush=True,
            )
            bus = args.bus or private_bus()
            floor = echo_row(run_pair(args.seconds, scn.rate_hz, bus, pair_knobs(knobs)))
            bare = rig("rig --rerun off --no-bus-log", "realtime", args.seconds, f"rt-bare-{rep}", as_users=False)
            users = rig(
                "rig as users run it (rrd + bus log)", "realtime", args.seconds, f"rt-users-{rep}", as_users=True
            )
            print_table([floor, bare, users], floor)
            print(f"  (load after {load()})")
            floors.append(floor)
            users_rows.append(users)

        print(f"\nlockstep, {args.lockstep_seconds * scn.rate_hz:.0f} cycles (wall incl. process start-up and merge):")
        lock_off = rig("lockstep --rerun off --no-bus-log", "lockstep", args.lockstep_seconds, "ls-off", as_users=False)
        lock_rec = rig("lockstep as users run it", "lockstep", args.lockstep_seconds, "ls-users", as_users=True)
        print_table([floors[-1], lock_off, lock_rec], floors[-1])
        print(f"  (load after {load()})")

        if not args.no_others:
            print("\nthe other benches of issue 10:")
            other_benches()

        for rep, (floor, users) in enumerate(zip(floors, users_rows, strict=True)):
            last = rep == len(floors) - 1
            tag = f"#{rep + 1} " if len(floors) > 1 else ""
            verdicts += [
                (tag + text, ok)
                for text, ok in must_hold(floor, users, lock_off if last else None, lock_rec if last else None)
            ]
    print(f"\nmust hold (issue 10; realtime figures against the echo pair of the same round; load {load()}):")
    for text, ok in verdicts:
        mark = "n/a " if ok is None else ("PASS" if ok else "FAIL")
        print(f"  {mark}  {text}")
    if args.seconds < 60:
        print(f"  (realtime runs of {args.seconds:g} s: the target is stated for 60 s)")


if __name__ == "__main__":
    main()
