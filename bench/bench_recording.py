"""Recording benchmark: what logging to Rerun costs a lockstep run, and how compact the file is.

``python -m bench recording [--reps N] [--variant V ...] [--all-variants]``

Runs ``hil run scenarios/windup.toml`` in lockstep with ``--rerun off`` and ``--rerun save``
alternately (so both see the same minute of a shared machine), ``--reps`` times each, and prints:

* wall time of ``hil run`` and CPU time of its processes, median of each, recording on / off;
* the merged recording's size, its chunk count, and whether ``rerun rrd stats`` calls it
  unoptimised.

``--all-variants`` runs every variant (the whole ``./dev demo``), the default is ``Tt=1`` only.
Figures only: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
WINDUP = ROOT / "scenarios" / "windup.toml"


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load {a:.2f} {b:.2f} {c:.2f} ({os.cpu_count()} CPUs)"


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_once(out: Path, rerun: str, variants: list[str]) -> tuple[float, float, float]:
    """One ``hil run`` (lockstep, default bus, no bus log): (wall s, CPU s of all its processes,
    median over variants of the controller's SYNC->feedback p50 in µs)."""
    cmd = [sys.executable, "-m", "hil.cli", "run", str(WINDUP), "--mode", "lockstep", "--rerun", rerun]
    cmd += ["--no-bus-log", "--out", str(out)]
    for v in variants:
        cmd += ["--variant", v]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env={**os.environ, "RERUN_ANALYTICS": "0"})
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if res.returncode != 0:
        raise SystemExit(f"bench recording: hil run --rerun {rerun} exited {res.returncode}: {res.stderr[-500:]}")
    summary = json.loads((out / "summary.json").read_text())
    rtt = [v["controller"]["timing"]["rtt_us"]["p50"] for v in summary["variants"] if v.get("controller")]
    return wall, cpu, float(np.median(rtt)) if rtt else float("nan")


def recording_figures(path: Path) -> tuple[float, int, bool | None]:
    """(size MB, chunks, rrd stats warns) of one recording."""
    from hil.log.recording import chunk_count
    from hil.log.rerun_log import rrd_stats_warns

    return path.stat().st_size / 1e6, chunk_count(path), rrd_stats_warns(path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench recording", description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=3, help="runs with the recording on, and as many off")
    ap.add_argument("--variant", action="append", default=None, help="variant to run (repeatable; default Tt=1)")
    ap.add_argument("--all-variants", action="store_true", help="every variant: the whole ./dev demo")
    args = ap.parse_args(argv)
    variants = [] if args.all_variants else (args.variant or ["Tt=1"])
    print(f"recording: windup lockstep, variants {variants or 'all'}, {args.reps} x on/off | {_load()}")
    walls: dict[str, list[float]] = {"off": [], "save": []}
    cpus: dict[str, list[float]] = {"off": [], "save": []}
    rtts: dict[str, list[float]] = {"off": [], "save": []}
    last: Path | None = None
    with tempfile.TemporaryDirectory(prefix="canhil-bench-rec-") as tmp:
        for i in range(args.reps):
            for mode in ("off", "save") if i % 2 == 0 else ("save", "off"):
                out = Path(tmp) / f"{mode}-{i}"
                wall, cpu, rtt = run_once(out, mode, variants)
                walls[mode].append(wall)
                cpus[mode].append(cpu)
                rtts[mode].append(rtt)
                print(
                    f"  run {i + 1} --rerun {mode:4s}: wall {wall:6.2f} s, CPU {cpu:6.2f} s, "
                    f"SYNC->feedback p50 {rtt:7.0f} us | {_load()}",
                    flush=True,
                )
                if mode == "save":
                    last = out / "recording.rrd"
        w_on, w_off = np.median(walls["save"]), np.median(walls["off"])
        c_on, c_off = np.median(cpus["save"]), np.median(cpus["off"])
        print(f"lockstep wall, recording on / off (median): {w_on:.2f} / {w_off:.2f} s = {w_on / w_off:.2f} x")
        print(f"CPU of all processes, on / off (median):    {c_on:.2f} / {c_off:.2f} s = {c_on / c_off:.2f} x")
        r_on, r_off = np.median(rtts["save"]), np.median(rtts["off"])
        print(f"SYNC->feedback p50, on / off (median):      {r_on:.0f} / {r_off:.0f} us = {r_on / r_off:.2f} x")
        if last is not None and last.exists():
            size, chunks, warns = recording_figures(last)
            verdict = {True: "warns: unoptimized", False: "no warning", None: "rerun CLI not found"}[warns]
            print(f"recording: {size:.2f} MB, {chunks} chunks, rerun rrd stats: {verdict}")
    print(f"done | {_load()}")


if __name__ == "__main__":
    main()
