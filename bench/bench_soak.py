"""Soak benchmark: a long realtime run at 500 Hz with logging on, watched from outside.

    python -m bench soak --minutes N [--rate 500] [--bus SPEC] [--sample 10]

Runs ``hil run`` (realtime, recording on, bus log on) on the 1 kHz bench scenario at ``--rate`` for
N minutes and prints, every ``--sample`` seconds, the resident memory of the runner and of both node
processes and the load average; at the end the frames lost (bus log, both nodes' interfaces), overruns,
watchdog trips and, per process, the memory growth as a slope: MiB per hour, a least-squares line through
the samples after ``--warmup`` (start-up, first allocations and the recorder's first blocks are not
growth), with a verdict against ``--budget`` (MiB/hour per process: a shift of 8 h at the default budget
adds under 40 MiB to any process). Baseline in the same run: the first sample after warm-up.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "bench_1khz.toml"


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> dict[str, int]:
    """The runner's node processes by role (from /proc: their command lines name the role)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        for role in ("plant", "controller"):
            if role.encode() in argv:
                found[role] = int(entry.name)
    return found


def fifo(pid: int, priority: int) -> str:
    """SCHED_FIFO for every thread of a process: the loop thread at ``priority``, the others (recorder,
    bus) one below, so that a thread holding the GIL is never preempted by the machine's other work
    while the loop waits for it."""
    done, refused = 0, ""
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority if tid == pid else priority - 1))
            done += 1
        except OSError as exc:
            refused = f"; refused for {tid} ({exc.strerror})"
    return f"pid {pid}: {done} thread(s) SCHED_FIFO {priority} (loop) / {priority - 1}{refused}"


def soak_scenario(folder: Path, rate: float, seconds: float) -> Path:
    text = SCENARIO.read_text()
    lines = []
    for line in text.splitlines():
        if line.startswith("rate_hz ="):
            line = f"rate_hz = {rate:g}"
        elif line.startswith("duration ="):
            line = f"duration = {seconds:g}"
        lines.append(line)
    path = folder / "soak.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=500.0, help="control rate [Hz]")
    ap.add_argument("--bus", help="bus spec (default: the run's own unixcan channel)")
    ap.add_argument("--sample", type=float, default=10.0, help="s between memory samples")
    ap.add_argument("--out", type=Path, help="run folder (default: a temporary one)")
    ap.add_argument("--warmup", type=float, default=120.0, help="s before memory growth counts")
    ap.add_argument("--budget", type=float, default=5.0, help="MiB/hour each process may grow after warm-up")
    ap.add_argument(
        "--liveness-timeout",
        type=float,
        help="hil run --liveness-timeout: a node stalled longer than the default 2 s ends the run, and "
        "a soak for memory should outlive a stall (it is still counted: overruns, watchdog trips)",
    )
    ap.add_argument(
        "--fifo",
        type=int,
        default=0,
        help="put both nodes' threads under SCHED_FIFO (the loop at this priority, the others one below), "
        "without the mlockall of hil run --rt-priority (RSS stays comparable); for a loaded machine",
    )
    ap.add_argument(
        "--rerun", default="save", help="logging of the run (hil run --rerun; 'off' isolates the recorder's share)"
    )
    args = ap.parse_args(sys.argv[1:])
    seconds = args.minutes * 60.0
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        folder = Path(tmp)
        out = args.out or folder / "run"
        scenario = soak_scenario(folder, args.rate, seconds)
        cmd = [sys.executable, "-m", "hil.cli", "run", str(scenario), "--mode", "realtime", "--out", str(out)]
        cmd += ["--rerun", args.rerun]
        if args.liveness_timeout is not None:
            cmd += ["--liveness-timeout", repr(args.liveness_timeout)]
        if "[[variant]]" in scenario.read_text():
            cmd += ["--variant", _first_variant(scenario)]
        if args.bus:
            cmd += ["--bus", args.bus]
        print(f"soak: realtime {args.rate:g} Hz for {args.minutes:g} min, logging on -> {out}", flush=True)
        proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        samples: list[tuple[float, dict[str, int | None]]] = []
        loads: list[float] = []
        boosted: set[int] = set()
        t0 = time.monotonic()
        print(f"{'t s':>7} {'runner MiB':>11} {'plant MiB':>10} {'controller MiB':>15} {'load 1 min':>11}", flush=True)
        while proc.poll() is None:
            time.sleep(args.sample if len(boosted) >= 2 or not args.fifo else 1.0)  # boost at once
            kids = children(proc.pid)
            if args.fifo:
                # every sample: threads started later (the recorder's) too; the runner as well, which
                # drains the nodes' output pipes (a node printing into a full pipe waits for it)
                for pid in (*kids.values(), proc.pid):
                    note = fifo(pid, args.fifo if pid != proc.pid else args.fifo - 1)
                    if pid not in boosted:
                        boosted.add(pid)
                        print(f"soak: {note}", flush=True)
            row = {"runner": rss_kib(proc.pid), **{r: rss_kib(p) for r, p in kids.items()}}
            if len(kids) == 2:
                samples.append((time.monotonic() - t0, row))
                loads.append(os.getloadavg()[0])
                print(
                    f"{samples[-1][0]:7.0f} "
                    + " ".join(
                        f"{(row.get(k) or 0) / 1024:{w}.1f}"
                        for k, w in (("runner", 11), ("plant", 10), ("controller", 15))
                    )
                    + f" {loads[-1]:11.2f}",
                    flush=True,
                )
        output = proc.stdout.read() if proc.stdout else ""
        summary_path = out / "summary.json"
        if not summary_path.exists():
            print(output)
            print("soak: no summary.json")
            return
        summary = json.loads(summary_path.read_text())
        report(summary, samples, loads, args.warmup, args.budget)
        if proc.returncode:
            print(f"soak: hil run exited {proc.returncode}: {summary.get('reason')}")


def _first_variant(scenario: Path) -> str:
    from hil.scenario import load_scenarios

    return load_scenarios(scenario)[0].variant


def slope_mib_per_hour(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of (seconds, KiB) points, in MiB per hour."""
    n = len(points)
    mt = sum(t for t, _ in points) / n
    mv = sum(v for _, v in points) / n
    var = sum((t - mt) ** 2 for t, _ in points)
    if var == 0:
        return 0.0
    return sum((t - mt) * (v - mv) for t, v in points) / var * 3600.0 / 1024.0


def report(
    summary: dict,
    samples: list[tuple[float, dict[str, int | None]]],
    loads: list[float] | None = None,
    warmup: float = 120.0,
    budget: float = 5.0,
) -> None:
    (variant,) = summary["variants"] or [{}]
    plant, ctrl = variant.get("plant", {}), variant.get("controller", {})
    bus_log = summary.get("bus_log") or {}
    print()
    print(f"cycles done       {ctrl.get('cycles_done')} of {ctrl.get('cycles_planned')}")
    print(f"overruns          {ctrl.get('overruns')}")
    print(f"watchdog trips    {plant.get('watchdog_trips')}")
    print(
        f"frames lost       bus log {bus_log.get('lost')} of {bus_log.get('frames')}; "
        f"plant rx {plant.get('bus_counters', {}).get('rx_lost')}, "
        f"controller rx {ctrl.get('bus_counters', {}).get('rx_lost')}; "
        f"dropped for full queues: plant {plant.get('bus_counters', {}).get('dropped_full')}, "
        f"controller {ctrl.get('bus_counters', {}).get('dropped_full')}"
    )
    print(f"stale answers     {ctrl.get('stale_frames')}")
    timing = ctrl.get("timing", {})
    for key in ("wake_late_us", "rtt_us"):
        s = timing.get(key, {})
        print(f"{key:17s} p50 {s.get('p50')}  p99 {s.get('p99')}  max {s.get('max')}")
    if loads:
        print(
            f"load average      1 min: min {min(loads):.2f}  mean {sum(loads) / len(loads):.2f}  max {max(loads):.2f}"
        )
    steady = [(t, row) for t, row in samples if t >= warmup]
    if len(steady) < 3:
        print(f"RSS growth        too few samples after the {warmup:g} s warm-up for a slope ({len(steady)})")
    else:
        (ta, first), (tb, last) = steady[0], steady[-1]
        verdicts = []
        for role in ("runner", "plant", "controller"):
            points = [(t, float(v)) for t, row in steady if (v := row.get(role))]
            a, b = first.get(role), last.get(role)
            if len(points) < 3 or not a or not b:
                continue
            slope = slope_mib_per_hour(points)
            within = slope <= budget
            verdicts.append(within)
            print(
                f"RSS {role:11s}   {a / 1024:.1f} MiB at {ta:.0f} s -> {b / 1024:.1f} MiB at {tb:.0f} s "
                f"({(b - a) / 1024:+.1f} MiB); slope {slope:+.2f} MiB/h "
                f"({'within' if within else 'OVER'} the budget of {budget:g} MiB/h)"
            )
        if verdicts:
            print(f"memory verdict    {'flat: every process within' if all(verdicts) else 'GROWS: over'} the budget")
    print(f"ok                {summary.get('ok')}  {summary.get('reason') or ''}")


if __name__ == "__main__":
    main()
