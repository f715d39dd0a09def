"""Rig benchmark: the whole loop, in each of the three modes, with a baseline from the same run.

* realtime at 1 kHz for 10 s over the bus: wake-up lateness, SYNC->feedback round trip and
  command->feedback latency (p50/p99/max), overruns; baseline: a bare loop on the same clock
  with no bus and no work (what this machine's scheduler gives anyway).
* lockstep over the bus: control cycles per second; baseline: the same scenario offline.
* offline: physics substeps and control cycles per second.

Figures only: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hil.bus.spec import default_bus_spec
from hil.clock import PeriodicClock
from hil.log.rerun_log import LiveSpec
from hil.run.offline import run_offline
from hil.run.runner import RunRequest, run
from hil.scenario import load_scenarios

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "bench_1khz.toml"


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (
        f"{platform.node()} | {platform.system()} {platform.release()} | {os.cpu_count()} CPUs | "
        f"Python {platform.python_version()} | load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )


def _pct(a: np.ndarray) -> str:
    a = a[np.isfinite(a)]
    if not a.size:
        return "-"
    return f"{np.percentile(a, 50):8.1f} {np.percentile(a, 99):9.1f} {a.max():9.1f}"


def bare_loop_lateness(seconds: float, period_s: float = 1e-3, spin_us: float = 200.0) -> np.ndarray:
    """Lateness (µs) of an empty loop on the rig's scheduler: the floor any rig loop sits on."""
    n = int(seconds / period_s)
    clock = PeriodicClock(period_s, time.monotonic_ns() + 10_000_000, spin_us)
    out = np.empty(n)
    for k in range(n):
        out[k] = clock.wait(k) / 1e3
    return out


def offline_rate(scn) -> tuple[float, float]:
    t0 = time.perf_counter()
    run_offline(scn)
    el = time.perf_counter() - t0
    return scn.cycles / el, scn.cycles * scn.substeps / el


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_rig")
    ap.add_argument("--bus", help="bus spec (default: the rig's default bus)")
    ap.add_argument("--seconds", type=float, default=10.0, help="realtime run length [s]")
    ap.add_argument("--lockstep-seconds", type=float, default=5.0, help="simulated time of the lockstep run")
    args = ap.parse_args(argv)
    bus, why = (args.bus, "given") if args.bus else default_bus_spec()
    (scn,) = load_scenarios(SCENARIO)
    print("== rig benchmark ==")
    print(f"machine: {machine()}")
    print(f"bus:     {bus} ({why})")
    if os.environ.get("CANHIL_IN_UML"):
        print("NOTE: inside the user-mode Linux guest: timing is NOT representative (slow clock, slow syscalls)")

    # offline
    cyc, steps = offline_rate(replace(scn, duration=5.0))
    print(
        f"\noffline: {cyc:10.0f} control cycles/s, {steps:10.0f} physics substeps/s "
        f"({scn.substeps} substeps/cycle, {scn.friction['model']} friction)"
    )

    with tempfile.TemporaryDirectory(prefix="canhil-bench-") as tmp:
        # lockstep
        t0 = time.perf_counter()
        res = run(
            RunRequest(
                SCENARIO,
                mode="lockstep",
                bus=bus,
                out_dir=Path(tmp) / "lockstep",
                rerun=LiveSpec("off"),
                bus_log=False,
                duration=args.lockstep_seconds,
            ),
            echo=lambda *_: None,
        )
        wall = time.perf_counter() - t0
        v = res.variants[0]
        n = v.controller.get("cycles_done", 0)
        rtt = v.controller.get("timing", {}).get("rtt_us", {})
        loop_s = n / max(1e-9, wall)
        print(
            f"lockstep over {bus}: {n} cycles in {wall:.1f} s wall incl. process start-up = "
            f"{loop_s:.0f} cycles/s; SYNC->feedback p50 {rtt.get('p50', float('nan')):.0f} µs "
            f"(=> {1e6 / max(1.0, rtt.get('p50', 1e9)):.0f} cycles/s in the loop itself); "
            f"offline baseline {cyc:.0f} cycles/s"
        )

        # realtime: the rig as users run it (Rerun file + bus log), and bare (no logging at all)
        base = bare_loop_lateness(min(args.seconds, 5.0))
        rows = {}
        for label, rerun_mode, bus_log in (("rig, logging on", "save", True), ("rig, no logging", "off", False)):
            folder = Path(tmp) / f"realtime-{rerun_mode}"
            res = run(
                RunRequest(
                    SCENARIO,
                    mode="realtime",
                    bus=bus,
                    out_dir=folder,
                    rerun=LiveSpec(rerun_mode),
                    bus_log=bus_log,
                    duration=args.seconds,
                ),
                echo=lambda *_: None,
            )
            rows[label] = (res, dict(np.load(folder / "base" / "timing.npz")))
        print(
            f"\nrealtime at {scn.rate_hz:g} Hz for {args.seconds:g} s over {bus} "
            "('logging on': Rerun .rrd of both processes and the candump -l bus log):"
        )
        print(f"  {'figure [µs]':44s} {'p50':>8s} {'p99':>9s} {'max':>9s}")
        print(f"  {'baseline: bare loop lateness, no bus':44s} {_pct(base)}")
        for label, (_, timing) in rows.items():
            print(f"  {label + ': controller wake-up lateness':44s} {_pct(timing['wake_late_us'])}")
            print(f"  {label + ': SYNC -> feedback (RTT)':44s} {_pct(timing['rtt_us'])}")
            print(f"  {label + ': command -> feedback echo':44s} {_pct(timing['cmd_to_fb_us'])}")
        for label, (res, timing) in rows.items():
            v = res.variants[0]
            over = int(np.nansum(timing["overrun"]))
            lost = (res.bus_log or {}).get("lost", 0)
            print(
                f"  {label}: overruns {over} of {scn.rate_hz * args.seconds:.0f} cycles; stale frames "
                f"dropped {v.controller.get('stale_frames')}; bus-log frames lost {lost}; ok={v.ok}"
            )
        print("  (command -> feedback includes one control period: the echo rides on the next SYNC's answer)")


if __name__ == "__main__":
    main()
