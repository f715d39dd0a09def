"""Lockstep cost benchmark: CPU time per cycle of every process and thread of ``hil run``, and wall.

Wall time per lockstep cycle depends on what else the machine runs; CPU time per cycle much less.
This runs ``hil run SCENARIO --mode lockstep`` (default: the demo, ``scenarios/windup.toml``) with
``$CANHIL_TIMELINE`` set, samples ``/proc/PID/task/TID/stat`` of the runner and every descendant every
few milliseconds, and reports, over the cycle windows only (controller marks ``drive found`` ->
``ran`` of each variant), the CPU time per cycle of each thread, summed by process role, next to the
wall time per cycle and the start-up handshake per variant. Figures only: nothing passes or fails.

python -m bench lockstep [--scenario FILE] [--duration S] [--variant NAME ...] [--rerun MODE]
                         [--no-bus-log] [--repeat N] [--cpu ROLE=CPUS,...]
"""

from __future__ import annotations

import argparse
import bisect
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from hil.process import timeline

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "scenarios" / "windup.toml"
TICK = os.sysconf("SC_CLK_TCK")
SAMPLE_S = 0.01


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def _thread_cpu(pid: int) -> dict[tuple[int, int, str], tuple[float, float, float, float]]:
    """(pid, tid, thread name) -> (user s, system s, voluntary and involuntary context switches) of
    every thread of ``pid``."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                raw = f.read()
        except OSError:
            continue
        name = raw[raw.index("(") + 1 : raw.rindex(")")]
        fields = raw[raw.rindex(")") + 2 :].split()
        switches = [0.0, 0.0]
        try:
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                for line in f:
                    if line.startswith("voluntary_ctxt_switches"):
                        switches[0] = float(line.split()[1])
                    elif line.startswith("nonvoluntary_ctxt_switches"):
                        switches[1] = float(line.split()[1])
        except OSError:
            continue
        out[(pid, int(tid), name)] = (int(fields[11]) / TICK, int(fields[12]) / TICK, *switches)
    return out


@dataclass
class Samples:
    """Cumulative CPU time of each thread over time."""

    times: list[float] = field(default_factory=list)
    cpu: dict[tuple[int, int, str, int], list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))

    def at(self, key: tuple[int, int, str, int], t: float) -> float:
        """Kind 0: user s, 1: system s, 2: voluntary, 3: involuntary context switches of thread ``key``
        at wall time ``t`` (linear between samples)."""
        series = self.cpu[key]
        if not series:
            return 0.0
        i = bisect.bisect_left(series, (t, -1.0))
        if i == 0:
            return 0.0 if t < series[0][0] - 2 * SAMPLE_S else series[0][1]
        if i >= len(series):
            return series[-1][1]
        (t0, c0), (t1, c1) = series[i - 1], series[i]
        return c0 + (c1 - c0) * (t - t0) / (t1 - t0) if t1 > t0 else c1


def _sample(root: int, samples: Samples, stop: threading.Event) -> None:
    while not stop.is_set():
        now = time.time()
        pids, todo = [], [root]
        while todo:
            p = todo.pop()
            pids.append(p)
            todo += _children(p)
        for p in pids:
            for key, cpu in _thread_cpu(p).items():
                for kind in (0, 1, 2, 3):
                    samples.cpu[(*key, kind)].append((now, cpu[kind]))
        time.sleep(SAMPLE_S)


def run_once(scenario: Path, extra: list[str]) -> tuple[list[dict], Samples, float, int]:
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp:
        marks = Path(tmp) / "timeline.jsonl"
        env = {**os.environ, timeline.ENV: str(marks)}
        env.pop("CANHIL_PARENT_PID", None)
        cmd = [sys.executable, "-m", "hil.cli", "run", str(scenario), "--mode", "lockstep"]
        cmd += ["--out", str(Path(tmp) / "run"), *extra]
        t0 = time.time()
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        samples, stop = Samples(), threading.Event()
        sampler = threading.Thread(target=_sample, args=(proc.pid, samples, stop), daemon=True)
        sampler.start()
        _, err = proc.communicate()
        stop.set()
        sampler.join()
        wall = time.time() - t0
        if proc.returncode != 0:
            print(f"    (exit {proc.returncode}: {err.strip()[-300:]})")
        rows = timeline.read(marks) if marks.exists() else []
        return rows, samples, wall, proc.returncode


def windows(rows: list[dict]) -> list[tuple[float, float]]:
    """The cycle windows (drive found -> ran) of the controller, one per variant."""
    out, start = [], None
    for r in rows:
        if r["role"] != "controller":
            continue
        if r["what"] == "drive found":
            start = r["t"]
        elif r["what"] == "ran" and start is not None:
            out.append((start, r["t"]))
            start = None
    return out


def handshakes(rows: list[dict]) -> list[float]:
    out, start = [], None
    for r in rows:
        if r["role"] == "controller" and r["what"] == "running":
            start = r["t"]
        elif r["role"] == "controller" and r["what"] == "drive found" and start is not None:
            out.append(r["t"] - start)
            start = None
    return out


def roles(rows: list[dict], root: int) -> dict[int, str]:
    out = {root: "runner"}
    for r in rows:
        if r["role"] in ("plant", "controller"):
            out[r["pid"]] = r["role"]
    return out


def report(rows: list[dict], samples: Samples, root: int, cycles: int, wall: float) -> None:
    wins = windows(rows)
    cyc_wall = sum(b - a for a, b in wins)
    who = roles(rows, root)
    per_thread: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
    per_role: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
    others: dict[int, list[int]] = defaultdict(list)  # pid -> its other threads, in order of tid
    for pid, tid, _name, _kind in samples.cpu:
        if tid != pid and tid not in others[pid]:
            others[pid].append(tid)
    for key in samples.cpu:
        pid, tid, _name, kind = key
        role = who.get(pid, "other")
        used = sum(samples.at(key, b) - samples.at(key, a) for a, b in wins)
        name = "main" if tid == pid else f"thread {sorted(others[pid]).index(tid) + 1}"
        per_thread[(role, name)][kind] += used
        per_role[role][kind] += used
    hs = handshakes(rows)
    print(f"  run wall {wall:.2f} s; {len(wins)} variant(s), {cycles} cycles in {cyc_wall:.2f} s of cycles")
    print(f"  wall per cycle: {cyc_wall / cycles * 1e6:7.1f} µs   (load {load()})")
    if hs:
        print(f"  start-up handshake per variant: {sum(hs) / len(hs) * 1e3:.0f} ms (min {min(hs) * 1e3:.0f})")

    def us(x: float) -> str:
        return f"{x / cycles * 1e6:7.1f}"

    def per(x: float) -> str:
        return f"{x / cycles:6.2f}"

    total = sum(v[0] + v[1] for v in per_role.values())
    print(f"  CPU per cycle (µs), all processes: {us(total)}      user  system   switches per cycle (vol/invol)")
    for role in ("controller", "plant", "runner", "other"):
        if role in per_role and per_role[role][0] + per_role[role][1]:
            u, s, vol, inv = per_role[role]
            print(f"    {role:<26} {us(u + s)}  {us(u)} {us(s)}   {per(vol)} {per(inv)}")
            for (r, name), (u, s, vol, inv) in sorted(per_thread.items(), key=lambda kv: -kv[1][0] - kv[1][1]):
                if r == role and (u + s) / cycles * 1e6 >= 0.5:
                    print(f"        {name:<22} {us(u + s)}  {us(u)} {us(s)}   {per(vol)} {per(inv)}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench lockstep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=DEMO)
    ap.add_argument("--duration", type=float, default=None, help="override the scenario's duration [s]")
    ap.add_argument("--variant", action="append", default=[], help="run only this variant (repeatable)")
    ap.add_argument("--rerun", default="save", help="save (default) | off")
    ap.add_argument("--no-bus-log", action="store_true")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cpu", default="", help="hil run's --cpu (pin the loop threads)")
    args = ap.parse_args(argv if argv is not None else sys.argv[1:])
    from hil.scenario import load_scenarios

    scns = load_scenarios(args.scenario, args.variant or None)
    dur = args.duration
    cycles = sum(round((dur or s.duration) * s.rate_hz) for s in scns)
    extra = ["--rerun", args.rerun]
    if dur:
        extra += ["--duration", str(dur)]
    for v in args.variant:
        extra += ["--variant", v]
    if args.no_bus_log:
        extra.append("--no-bus-log")
    if args.cpu:
        extra += ["--cpu", args.cpu]
    print(f"lockstep: hil run {args.scenario.name} {' '.join(extra)}; {os.cpu_count()} CPUs, load {load()}")
    for i in range(args.repeat):
        rows, samples, wall, _ = run_once(args.scenario, extra)
        print(f"round {i + 1}:")
        root = next((r["pid"] for r in rows if r["role"] == "run"), -1)
        report(rows, samples, root, cycles, wall)


if __name__ == "__main__":
    main()
