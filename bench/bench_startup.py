"""Start-up benchmark: where the wall time of ``./dev demo`` goes, phase by phase.

Runs ``hil run scenarios/windup.toml`` (what ``./dev demo`` runs) with ``$CANHIL_TIMELINE`` set, so
the runner and its node processes mark their phases (hil.process.timeline), and prints:

* the demo's wall time, with the recording and with ``--rerun off``;
* per phase: runner set-up, node process start and imports, per variant its start-up, cycles and
  flush, the merge of the recordings, the report, the exit;
* the import time of each process (runner, plant, controller; wall time of the imports in a fresh
  interpreter, against the bare interpreter's start) and its heaviest top-level imports;
* with ``--baseline``: the same demo with a fresh pair of processes per variant (as before node
  reuse), in the same minute.

Figures only: nothing here passes or fails. The machine's load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from hil.process import timeline

ROOT = Path(__file__).resolve().parent.parent
OURS = ("hil", "plant_emulator", "controller", "bench")
DEMO = ROOT / "scenarios" / "windup.toml"
IMPORTS = {
    "interpreter": "pass",
    "runner (hil run)": "import hil.cli, hil.run.runner",
    "plant (hil serve plant)": "import hil.cli, plant_emulator.process",
    "controller (hil serve controller)": "import hil.cli, controller.process",
    "report (matplotlib)": "import hil.run.report, matplotlib.pyplot",
}

# a variant's phases, from the controller's marks: mark -> (the mark the phase runs from, its name)
VARIANT_START = "variant start"
VARIANT_PHASES = {
    "building": (VARIANT_START, "per-variant: request -> building (scenario, options)"),
    "running": ("building", "per-variant: recorder + bus + codec set-up"),
    "drive found": ("running", "per-variant: start-up handshake (finding the drive)"),
    "ran": ("drive found", "per-variant: cycles"),
    "closed": ("ran", "per-variant: flush (trace, result, recording)"),
}


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def import_times(repeat: int = 3) -> dict[str, float]:
    """Best-of wall time (s) of each process's imports in a fresh interpreter."""
    out = {}
    for name, code in IMPORTS.items():
        best = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)
            best = min(best, time.perf_counter() - t)
        out[name] = best
    return out


def heaviest_imports(code: str, n: int = 6) -> list[tuple[str, float]]:
    """The third-party packages that cost most to import (s, cumulative, ``python -X importtime``)."""
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", code], cwd=ROOT, capture_output=True, text=True)
    tops: dict[str, float] = defaultdict(float)
    for line in res.stderr.splitlines():
        parts = line.split("|")
        if not line.startswith("import time:") or len(parts) != 3 or not parts[1].strip().isdigit():
            continue
        package = parts[2].strip().split(".")[0]
        if package not in OURS:
            tops[package] = max(tops[package], int(parts[1]) / 1e6)
    return sorted(tops.items(), key=lambda kv: -kv[1])[:n]


def run_demo(extra: list[str], fresh: bool = False) -> tuple[float, list[dict], int]:
    """Wall time, timeline marks and exit code of one demo run (its folder is removed after)."""
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        marks = Path(tmp) / "timeline.jsonl"
        env = {**os.environ, timeline.ENV: str(marks)}
        env.pop("CANHIL_PARENT_PID", None)
        if fresh:
            env["CANHIL_FRESH_NODES"] = "1"
        cmd = [sys.executable, "-m", "hil.cli", "run", str(DEMO), "--out", str(Path(tmp) / "demo"), *extra]
        t0 = time.time()
        res = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall = time.time() - t0
        rows = timeline.read(marks) if marks.exists() else []
        for r in rows:
            r["t"] -= t0
        if res.returncode != 0:
            print(f"    (exit {res.returncode}: {res.stderr.strip()[-300:]})")
        return wall, rows, res.returncode


def phases(rows: list[dict], wall: float) -> list[tuple[str, float]]:
    """Phase durations (s) of one run from its marks."""
    first: dict[tuple[str, str], float] = {}
    for r in rows:
        first.setdefault((r["role"], r["what"]), r["t"])
    out: list[tuple[str, float]] = []

    def span(name: str, a: tuple[str, str], b: tuple[str, str]) -> None:
        if a in first and b in first:
            out.append((name, first[b] - first[a]))

    span("runner set-up (until the first node is spawned)", ("run", "start"), ("run", "spawn"))
    out.insert(0, ("interpreter + imports of hil run", first.get(("run", "start"), 0.0)))
    for role in ("plant", "controller"):
        spawns = [r["t"] for r in rows if r["role"] == "run" and r["what"] == "spawn" and r.get("node") == role]
        serving = [r["t"] for r in rows if r["role"] == role and r["what"] == "serving"]
        if spawns and serving:
            total = sum(b - a for a, b in zip(spawns, serving, strict=False))
            out.append((f"{role}: process start + imports ({len(spawns)} process(es), sum)", total))
    # per variant, from the controller's marks: start-up (recorder, bus, finding the drive), cycles, flush
    sums: dict[str, float] = defaultdict(float)
    last: dict[str, float] = {}  # the latest time of each mark of VARIANT_PHASES seen so far
    for r in rows:
        if r["role"] != "controller":
            continue
        if r["what"] == VARIANT_START:
            last[VARIANT_START] = r["t"]
        elif r["what"] in VARIANT_PHASES:
            since, name = VARIANT_PHASES[r["what"]]
            if since in last:
                sums[name] += r["t"] - last[since]
                last[r["what"]] = r["t"]
    out += sorted(sums.items())
    done = [r["t"] for r in rows if r["role"] == "run" and r["what"] == "variant done"]
    if done:
        out.append((f"all {len(done)} variants (first spawn -> last variant done)", done[-1] - first[("run", "spawn")]))
    if ("run", "nodes closed") in first and done:
        out.append(("closing the node processes", first[("run", "nodes closed")] - done[-1]))
    span("merge of the recordings", ("run", "nodes closed"), ("run", "merged"))
    span("summary + report (matplotlib)", ("run", "merged"), ("run", "reported"))
    if ("run", "reported") in first:
        out.append(("table, exit of hil run", wall - first[("run", "reported")]))
    return out


def show(title: str, wall: float, rows: list[dict]) -> None:
    print(f"\n{title}: {wall:.2f} s wall   (load {load()})")
    for name, seconds in phases(rows, wall):
        print(f"    {name:<62} {seconds:7.2f} s")
    cycles = dict(phases(rows, wall)).get("per-variant: cycles")
    if cycles:
        from hil.scenario import load_scenarios

        n = sum(scn.cycles for scn in load_scenarios(DEMO))
        print(f"    lockstep cycles: {n} in {cycles:.2f} s = {cycles / n * 1e6:.0f} µs per cycle")
    pids = defaultdict(set)
    for r in rows:
        if r["what"] == "variant start":
            pids[r["role"]].add(r["pid"])
    if pids:
        print("    processes: " + ", ".join(f"{role} {len(p)}" for role, p in sorted(pids.items())))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench startup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", action="store_true", help="also the demo with fresh processes per variant")
    ap.add_argument("--no-rerun-off", action="store_true", help="skip the run with --rerun off")
    ap.add_argument("--no-imports", action="store_true", help="skip the import times")
    args = ap.parse_args(argv if argv is not None else sys.argv[1:])
    print(f"startup: ./dev demo = hil run {DEMO.relative_to(ROOT)}; {os.cpu_count()} CPUs, load {load()}")
    if not args.no_imports:
        times = import_times()
        floor = times.pop("interpreter")
        print(f"\nimport time per process (best of 3, fresh interpreter; the bare interpreter: {floor:.2f} s)")
        for name, seconds in times.items():
            code = IMPORTS[name]
            top = ", ".join(f"{m} {s:.2f}" for m, s in heaviest_imports(code)[:5])
            print(f"    {name:<36} {seconds - floor:5.2f} s   heaviest: {top}")
    wall, rows, _ = run_demo([])
    show("demo (recording on, as ./dev demo)", wall, rows)
    if not args.no_rerun_off:
        wall, rows, _ = run_demo(["--rerun", "off"])
        show("demo --rerun off", wall, rows)
    if args.baseline:
        wall, rows, _ = run_demo([], fresh=True)
        show("baseline: a fresh process pair per variant (recording on)", wall, rows)


if __name__ == "__main__":
    main()
