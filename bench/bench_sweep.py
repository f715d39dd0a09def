"""``python -m bench sweep``: run-steps per second of a sweep, scalar vs batched vs engine, in one run.

A run-step is one control period of one point. The scalar figure is the offline path a single
`hil run` takes, point after point; the batched figure steps all points together on one core; the
engine figures spread batches over worker processes (local pool, Dask LocalCluster on loopback).

    python -m bench sweep [--points 2048] [--duration 20] [--workers 2] [--batch 512]
"""

from __future__ import annotations

import argparse
import os
import time
import tomllib
from pathlib import Path

from hil.run.batch import run_batch
from hil.run.offline import run_offline
from hil.run.sweep.engine import run_batches
from hil.run.sweep.spec import SweepSpec, parse_grid
from hil.run.sweep.task import Task, point_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "windup.toml"
VARIANT = "Tt=1"


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench sweep")
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of the windup experiment per point")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch", type=int, default=512)
    args = ap.parse_args()
    raw = tomllib.loads(SCENARIO.read_text())
    spec = SweepSpec(
        grid=(parse_grid(f"controller.Tt=0.05:5:{args.points}:log"), parse_grid(f"scenario.duration={args.duration}"))
    )
    points = spec.points()
    scenarios = [point_scenario(raw, VARIANT, p, str(SCENARIO)) for p in points[: args.batch]]
    cycles = scenarios[0].cycles
    print(f"windup/{VARIANT}, {cycles} periods per point; load average {os.getloadavg()[0]:.2f}")
    print(f"{'path':<34}{'points':>8}{'wall s':>9}{'run-steps/s':>14}{'x scalar':>10}")

    def row(name: str, n: int, wall: float, base: float | None) -> float:
        rate = n * cycles / wall
        print(f"{name:<34}{n:>8}{wall:>9.2f}{rate:>14.3g}{'' if base is None else f'{rate / base:>10.1f}'}", flush=True)
        return rate

    run_offline(scenarios[0])  # warm-up: imports, codec compilation, first allocations
    run_batch(scenarios[:8]).metrics()
    t0 = time.perf_counter()
    for scn in scenarios[:4]:
        run_offline(scn)
    scalar = row("scalar offline (1 core)", 4, time.perf_counter() - t0, None)
    t0 = time.perf_counter()
    run_batch(scenarios).metrics()
    row("batched, one batch (1 core)", len(scenarios), time.perf_counter() - t0, scalar)
    tasks = [
        Task(raw, str(SCENARIO), VARIANT, a, tuple(points[a : a + args.batch]))
        for a in range(0, len(points), args.batch)
    ]
    for engine, workers in (("local", 1), ("local", args.workers), ("dask", args.workers)):
        t0 = time.perf_counter()
        try:
            outcomes = list(run_batches(tasks, engine, workers))
        except Exception as exc:  # Dask not installed: say so, keep the other figures
            print(f"{engine} engine: not run ({exc})")
            continue
        assert all(o.rows is not None for o in outcomes)
        row(f"engine {engine}, {workers} worker(s)", len(points), time.perf_counter() - t0, scalar)


if __name__ == "__main__":
    main()
