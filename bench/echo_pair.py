"""The barest closed loop on a bus: the floor every realtime figure of the rig is a ratio to.

Two python-can processes on one bus. The *master* sends SYNC(k) at the absolute deadline
t0 + k * period and waits for the echo; the *echo* answers each SYNC with one frame. Nothing else:
no codec, no law, no physics, no logging.

The master counts exactly as the rig's ``hil.process.loop.MasterLoop`` does, on the same clock
(``hil.process.loop.WallClock``, so the same clock_nanosleep/hybrid wait and timer slack):

- period k opens at ``wait(k)``; woken a whole period late or more: those periods are overruns and
  are skipped (no catching up);
- RTT = arrival of the echo of k - the moment just before SYNC(k) was sent;
- no echo of k before deadline k + 1: an overrun (a late echo of k is dropped when it comes).

python -m bench.echo_pair [--seconds 20] [--rate 1000] [--bus SPEC] [--rt-priority N]
                          [--cpu master=0,echo=1] [--gc on|freeze|off] [--wait sleep|hybrid]
                          [--spin-us 200] [--poll-us 0]

Default bus: a private unixcan channel of this run. Prints one JSON line (``--json``) or a summary.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field

import can
import numpy as np

from hil.bus.spec import FALLBACK_SPEC, open_bus
from hil.clock import percentiles
from hil.process.loop import WallClock
from hil.process.realtime import Knobs, loop_section

SYNC_ID = 0x080
ECHO_ID = 0x181
HELLO_ID = 0x700  # master -> echo: are you there? (answered with HELLO_ID + 1)
DONE_ID = 0x7F0  # master -> echo: the run is over
_K = struct.Struct("<I")


@dataclass
class EchoPairResult:
    bus: str
    rate_hz: float
    cycles: int
    overruns: int
    rtt_us: dict = field(default_factory=dict)
    wake_late_us: dict = field(default_factory=dict)
    knobs: str = ""
    echoed: int = 0
    error: str = ""

    @property
    def overrun_pct(self) -> float:
        return 100.0 * self.overruns / max(1, self.cycles)


def private_bus() -> str:
    return f"{FALLBACK_SPEC}-echo-{secrets.token_hex(4)}"


# -- the two roles ----------------------------------------------------------------------------------
def _recv_until(bus: can.BusABC, end_ns: int, poll_ns: int) -> can.Message | None:
    """The next frame before ``end_ns``; with ``poll_ns`` first poll without sleeping for that long."""
    if poll_ns:
        stop = min(end_ns, time.monotonic_ns() + poll_ns)
        while time.monotonic_ns() < stop:
            msg = bus.recv(0.0)
            if msg is not None:
                return msg
    remaining = (end_ns - time.monotonic_ns()) / 1e9
    return bus.recv(remaining) if remaining > 0 else None


def run_master(
    bus: can.BusABC, cycles: int, period: float, knobs: Knobs, *, spin_us: float = 0.0, poll_us: float = 0.0
) -> dict:
    """The master's loop (see the module docstring); the figures as a dict."""
    deadline = time.monotonic() + 20.0
    while True:  # handshake: the echo is up and answering
        bus.send(can.Message(arbitration_id=HELLO_ID, data=b"", is_extended_id=False))
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id == HELLO_ID + 1:
            break
        if time.monotonic() > deadline:
            raise RuntimeError("no echo process answered on the bus within 20 s")
    while bus.recv(0.0) is not None:  # late answers of the handshake
        pass
    clock = WallClock(period, 0.2, spin_us)
    wake = np.full(cycles, np.nan)
    rtt = np.full(cycles, np.nan)
    overruns = 0
    poll_ns = int(poll_us * 1000)
    with loop_section(knobs, "master") as got:
        clock.begin()
        k = 0
        while k < cycles:
            late = clock.wait(k)
            if late >= clock.period_ns:  # as MasterLoop: whole periods missed are overruns, skipped
                missed = min(late // clock.period_ns, cycles - k)
                wake[k : k + missed] = [(late - j * clock.period_ns) / 1e3 for j in range(missed)]
                overruns += missed
                k += missed
                late -= missed * clock.period_ns
                if k >= cycles:
                    break
            t_open = time.monotonic_ns()
            bus.send(can.Message(arbitration_id=SYNC_ID, data=_K.pack(k), is_extended_id=False))
            end = clock.clock.deadline(k + 1)  # type: ignore[union-attr]
            t_rx = None
            while True:
                msg = _recv_until(bus, end, poll_ns)
                if msg is None:
                    break
                if msg.arbitration_id == ECHO_ID and len(msg.data) == 4 and _K.unpack(msg.data)[0] == k:
                    t_rx = time.monotonic_ns()
                    break
            wake[k] = late / 1e3
            if t_rx is None:
                overruns += 1
            else:
                rtt[k] = (t_rx - t_open) / 1e3
            k += 1
    for _ in range(3):
        bus.send(can.Message(arbitration_id=DONE_ID, data=b"", is_extended_id=False))
    return {
        "cycles": cycles,
        "overruns": overruns,
        "rtt_us": percentiles(rtt),
        "wake_late_us": percentiles(wake),
        "knobs": str(got),
    }


def run_echo(bus: can.BusABC, knobs: Knobs, idle_timeout: float = 30.0) -> int:
    """Answer every SYNC with one frame until the master says it is done; the number of echoes."""
    n = 0
    with loop_section(knobs, "echo"):
        while True:
            msg = bus.recv(idle_timeout)
            if msg is None or msg.arbitration_id == DONE_ID:
                return n
            if msg.arbitration_id == SYNC_ID:
                bus.send(can.Message(arbitration_id=ECHO_ID, data=msg.data, is_extended_id=False))
                n += 1
            elif msg.arbitration_id == HELLO_ID:
                bus.send(can.Message(arbitration_id=HELLO_ID + 1, data=b"", is_extended_id=False))


# -- the pair, as two processes ----------------------------------------------------------------------
def run_pair(
    seconds: float = 20.0,
    rate_hz: float = 1000.0,
    bus: str | None = None,
    knobs: Knobs | None = None,
    *,
    wait: str = "sleep",
    spin_us: float = 200.0,
    poll_us: float = 0.0,
) -> EchoPairResult:
    """Start the echo and the master as two processes on ``bus`` (default: a private unixcan channel)."""
    knobs = knobs or Knobs()
    bus = bus or private_bus()
    common = [
        "--bus",
        bus,
        "--seconds",
        repr(seconds),
        "--rate",
        repr(rate_hz),
        "--wait",
        wait,
        "--spin-us",
        repr(spin_us),
        "--poll-us",
        repr(poll_us),
        *knobs.args(),
    ]
    me = [sys.executable, "-m", "bench.echo_pair"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    echo = subprocess.Popen([*me, "--role", "echo", *common], env=env, stdout=subprocess.PIPE, text=True)
    try:
        master = subprocess.run(
            [*me, "--role", "master", *common], env=env, capture_output=True, text=True, timeout=seconds * 3 + 60
        )
        echo_out, _ = echo.communicate(timeout=10)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    cycles = round(seconds * rate_hz)
    if master.returncode != 0:
        last = (master.stderr.strip().splitlines() or [f"exit {master.returncode}"])[-1]
        return EchoPairResult(bus, rate_hz, cycles, cycles, error=last)
    fig = json.loads(master.stdout.strip().splitlines()[-1])
    echoed = int(echo_out.strip().splitlines()[-1]) if echo_out.strip() else 0
    return EchoPairResult(
        bus, rate_hz, fig["cycles"], fig["overruns"], fig["rtt_us"], fig["wake_late_us"], fig["knobs"], echoed
    )


def _role_main(args: argparse.Namespace, knobs: Knobs) -> int:
    bus = open_bus(args.bus)
    try:
        if args.role == "echo":
            print(run_echo(bus, knobs), flush=True)
            return 0
        fig = run_master(
            bus,
            round(args.seconds * args.rate),
            1.0 / args.rate,
            knobs,
            spin_us=args.spin_us if args.wait == "hybrid" else 0.0,
            poll_us=args.poll_us,
        )
        print(json.dumps(fig), flush=True)
        return 0
    finally:
        bus.shutdown()


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m bench.echo_pair", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="Hz")
    ap.add_argument("--bus", help="bus spec (default: a private unixcan channel of this run)")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority for both (0: off)")
    ap.add_argument("--cpu", default="", help="pin the loops: master=CPUS,echo=CPUS (e.g. master=0,echo=1)")
    ap.add_argument("--gc", default="on", help="on | freeze | off (in the loop)")
    ap.add_argument("--gil-switch-us", type=float, default=0.0, help="GIL switch interval (0: Python's)")
    ap.add_argument("--wait", choices=("sleep", "hybrid"), default="sleep", help="how the master waits for a deadline")
    ap.add_argument("--spin-us", type=float, default=200.0, help="hybrid: spin this long before the deadline")
    ap.add_argument("--poll-us", type=float, default=0.0, help="master: poll the socket this long before sleeping")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON line")
    ap.add_argument("--role", choices=("master", "echo"), help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    from hil.config import ConfigError

    args = parser().parse_args(argv)
    try:
        knobs = Knobs(args.rt_priority, args.cpu, args.gc, args.gil_switch_us)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from hil.bus.spec import BusError

    try:
        if args.role:
            return _role_main(args, knobs)
        if args.bus:
            open_bus(args.bus).shutdown()  # a bad or missing bus: one line here, not two tracebacks
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res = run_pair(
        args.seconds,
        args.rate,
        args.bus,
        knobs,
        wait=args.wait,
        spin_us=args.spin_us,
        poll_us=args.poll_us,
    )
    if args.json:
        print(json.dumps({**res.__dict__, "overrun_pct": res.overrun_pct}))
    elif res.error:
        print(f"echo pair failed on {res.bus}: {res.error}")
        return 1
    else:
        r = res.rtt_us
        print(
            f"echo pair on {res.bus}, {res.rate_hz:g} Hz x {res.cycles} cycles: overruns {res.overruns} "
            f"({res.overrun_pct:.2f} %), RTT p50/p99/max {r['p50']:.0f}/{r['p99']:.0f}/{r['max']:.0f} µs"
            + (f" [{res.knobs}]" if res.knobs else "")
        )
    return 0 if not res.error else 1


if __name__ == "__main__":
    sys.exit(main())
