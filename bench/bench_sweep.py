"""``python -m bench sweep``: run-steps per second of a sweep, scalar vs batched vs engines, in one run.

A run-step is one control period of one point. Rows, all in this run:

- scalar offline: the path a single `hil run` takes, point after point;
- batched, one batch: ``run_batch`` of prebuilt scenarios on one core (stepping and metrics only);
- sweep tasks in process: the engine's task (build every point's scenario, step the batch, score)
  batch after batch on one core -- **the one-core baseline** of the engine rows (``x 1 core``);
- local pool and Dask LocalCluster (loopback) with 1 and 2 workers.

Engines are started and warmed (imports done) before their clock runs: their start is its own
column (``start s``), and the throughput is measured on running workers, best of ``--repeat``.
Wall-clock ratios are only as good as the machine is quiet, so every engine row also says where
its CPU went: ``cpu ms/pt`` is the CPU of every process involved (this one -- client and, for a
LocalCluster, the scheduler -- plus the workers and nannies) per point; ``task ms/pt`` the part spent
inside the tasks; ``idle s/w`` the mean time a worker had no task while the sweep ran (waiting for
the first one, between two, after its last). ``cpu-bound x`` = workers x (one core's CPU per point) /
(the engine's CPU per point): the ratio a quiet machine gives when the workers never wait.

    python -m bench sweep [--points 12288] [--batch 1024] [--duration 20] [--workers 2] [--repeat 1]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tomllib
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hil.run.batch import run_batch
from hil.run.offline import run_offline
from hil.run.sweep.engine import BatchOutcome, Engine, EngineError, open_engine
from hil.run.sweep.spec import SweepSpec, parse_grid
from hil.run.sweep.task import Task, point_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "windup.toml"
VARIANT = "Tt=1"


def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _cpu_children() -> float:
    """CPU of every live descendant (pool workers; Dask nannies and workers)."""
    try:
        import psutil  # type: ignore[import-untyped]
    except ImportError:  # psutil comes with Dask distributed; without it the children are not counted
        return 0.0
    total = 0.0
    for child in psutil.Process().children(recursive=True):
        try:
            t = child.cpu_times()
        except psutil.Error:
            continue
        total += t.user + t.system
    return total


@dataclass
class Measured:
    wall: float
    cpu: float  # every process involved
    task_cpu: float  # inside the tasks
    idle_per_worker: float
    workers_seen: int


def measure(engine: Engine, tasks: Sequence[Task]) -> Measured:
    cpu0 = _cpu_self() + _cpu_children()
    t_submit, w0 = time.time(), time.perf_counter()
    outcomes: list[BatchOutcome] = list(engine.run(tasks, retries=0))
    wall, t_end = time.perf_counter() - w0, time.time()
    cpu = _cpu_self() + _cpu_children() - cpu0
    bad = [o for o in outcomes if o.rows is None or o.timing is None]
    if bad:
        raise RuntimeError(f"batch at point {bad[0].task.start} failed: {bad[0].error}")
    busy: dict[str, float] = defaultdict(float)
    for o in outcomes:
        assert o.timing is not None
        busy[o.timing.worker] += o.timing.finished - o.timing.started
    n = max(engine.workers, len(busy))
    idle = sum(t_end - t_submit - busy.get(w, 0.0) for w in list(busy) + [""] * (n - len(busy))) / n
    task_cpu = sum(o.timing.cpu_s for o in outcomes if o.timing)
    return Measured(wall, cpu, task_cpu, idle, len(busy))


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench sweep")
    ap.add_argument("--points", type=int, default=12288)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of the windup experiment per point")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=1, help="runs per engine row on the same workers; the best counts")
    args = ap.parse_args()
    raw = tomllib.loads(SCENARIO.read_text())
    spec = SweepSpec(
        grid=(parse_grid(f"controller.Tt=0.05:5:{args.points}:log"), parse_grid(f"scenario.duration={args.duration}"))
    )
    points = spec.points()
    scenarios = [point_scenario(raw, VARIANT, p, str(SCENARIO)) for p in points[: args.batch]]
    cycles = scenarios[0].cycles
    tasks = [
        Task(raw, str(SCENARIO), VARIANT, a, tuple(points[a : a + args.batch]))
        for a in range(0, len(points), args.batch)
    ]
    print(
        f"windup/{VARIANT}, {cycles} periods per point, {len(points)} points in {len(tasks)} batches of "
        f"{args.batch}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    head = ("path", "points", "start s", "wall s", "run-steps/s", "x scalar", "x 1 core")
    head2 = ("cpu ms/pt", "task ms/pt", "idle s/w", "cpu-bound x")
    print(f"{head[0]:<30}{head[1]:>7}{head[2]:>8}{head[3]:>8}{head[4]:>12}{head[5]:>9}{head[6]:>9}", end="")
    print("".join(f"{h:>12}" for h in head2))

    def line(name: str, n: int, wall: float, start: float | None = None, extra: str = "") -> float:
        rate = n * cycles / wall
        x_scalar = f"{rate / scalar:>9.1f}" if scalar else f"{'':>9}"
        x_core = f"{rate / one_core:>9.2f}" if one_core else f"{'':>9}"
        started = f"{start:>8.2f}" if start is not None else f"{'':>8}"
        print(f"{name:<30}{n:>7}{started}{wall:>8.2f}{rate:>12.3g}{x_scalar}{x_core}{extra}", flush=True)
        return rate

    scalar = one_core = 0.0
    run_offline(scenarios[0])  # warm-up: imports, codec compilation, first allocations
    run_batch(scenarios[:8]).metrics()
    t0 = time.perf_counter()
    for scn in scenarios[:4]:
        run_offline(scn)
    scalar = line("scalar offline (1 core)", 4, time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_batch(scenarios).metrics()
    line("batched, one batch (1 core)", len(scenarios), time.perf_counter() - t0)
    core_cpu_per_point = 0.0
    for label, engine_name, workers in (
        ("sweep tasks in process", "local", 1),
        ("local pool", "local", args.workers),
        ("dask LocalCluster", "dask", 1),
        ("dask LocalCluster", "dask", args.workers),
    ):
        name = label if workers == 1 and engine_name == "local" else f"{label}, {workers} worker(s)"
        try:
            engine = open_engine(engine_name, workers)
        except EngineError as exc:  # Dask not installed: say so, keep the other figures
            print(f"{name}: not run ({exc})")
            continue
        with engine:
            best = min((measure(engine, tasks) for _ in range(max(args.repeat, 1))), key=lambda m: m.wall)
        per_point = best.cpu / len(points)
        if not core_cpu_per_point:
            core_cpu_per_point = per_point
        bound = engine.workers * core_cpu_per_point / per_point
        extra = (
            f"{per_point * 1e3:>12.3f}{best.task_cpu / len(points) * 1e3:>12.3f}"
            f"{best.idle_per_worker:>12.2f}{bound:>12.2f}"
        )
        rate = line(name, len(points), best.wall, engine.startup_s, extra)
        if not one_core:
            one_core = rate
            print(f"{'':<30}{'(the one-core baseline of x 1 core)':>}")


if __name__ == "__main__":
    main()
