"""``python -m bench sweep``: run-steps per second of a sweep, scalar vs batched vs engines, in one run.

A run-step is one control period of one point. Rows, all in this run:

- scalar offline: the path a single `hil run` takes, point after point;
- batched, one batch: ``run_batch`` of prebuilt scenarios on one core (stepping and metrics only);
- sweep tasks in process: the engine's task (build every point's scenario, step the batch, score)
  batch after batch on one core -- **the one-core baseline** of the engine rows (``x 1 core``);
- machine floor: that same task loop in N plain processes at once (forked, no engine, the tasks split
  evenly): what this machine gives any N processes of this work, so ``x floor`` = an engine's
  throughput over the floor's is the engine's own loss;
- local pool and Dask LocalCluster (loopback) with 1 and N workers.

``x 1 core`` divides by the in-process row's wall-clock throughput, ``x 1c cpu`` by one core's
throughput computed from that row's CPU per point (points x periods per CPU-second): on a shared
machine the in-process row is crowded as often as the engine rows, and ``x 1c cpu`` is the ratio only
the engine row's own wall clock can spoil (a quiet machine gives both the same).

Engines are started and warmed (imports done) before their clock runs: their start is its own
column (``start s``), and the throughput is measured on running workers, best of ``--repeat``.
``--setup`` says how the workers are set up before their first task, one set of rows each (comma list):
``tuned`` (what the engines do: freed memory kept, hil/run/sweep/heap.py; BLAS on the task's thread
alone, blas.py), ``defaults`` (the libraries' own, Dask's worker environment included), ``heap`` or
``blas`` (one of the two). ``--setup defaults,tuned`` shows what the setup is worth, in one run.

Wall-clock ratios are only as good as the machine is quiet (``load`` is the 1-minute load average at
the row's end), so a second table says where each row's time went, per point:

- ``cpu ms``: CPU of every process involved (this one -- client and, for a LocalCluster, the
  scheduler and nannies -- plus the workers);
- ``task ms``: CPU of the threads that ran the tasks; ``sys ms`` its kernel part (page faults);
  ``faults``: their minor page faults;
- ``delay ms``: the task threads' run-queue delay (runnable, no core free: neighbours, the engine's own
  processes); ``asleep ms``: task wall - CPU - delay (the GIL held elsewhere, I/O);
- ``idle s/w``: mean time a worker had no task while the sweep ran; ``tail s``: from the first worker
  running out of tasks to the end;
- ``cpu-bound x`` = workers x (one core's CPU per point) / (the row's CPU per point): the ratio a quiet
  machine gives when the workers never wait.

A third table closes the books of each row on the whole machine (/proc/stat), in cores: ``ours`` (this
row's processes), ``others`` (other processes: the neighbours), ``kernel`` (the kernel's own threads:
reclaim, compaction, workqueues), ``idle`` and ``steal`` (the hypervisor ran something else). On a
quiet machine an N-worker row shows ours ~N; where it does not, the other columns say where it went.

    python -m bench sweep [--points 12288] [--batch 1024] [--duration 20] [--workers 2] [--repeat 1]
                          [--setup tuned|defaults|heap|blas[,...]]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import resource
import tempfile
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from hil.run.batch import run_batch
from hil.run.offline import run_offline
from hil.run.sweep.engine import (
    TUNED,
    BatchOutcome,
    BatchTiming,
    Engine,
    EngineError,
    WorkerSetup,
    open_engine,
    timed_run_task,
    warm_worker,
)
from hil.run.sweep.heap import release_freed_memory
from hil.run.sweep.spec import SweepSpec, parse_grid
from hil.run.sweep.task import Task, point_scenario, run_task

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "windup.toml"
VARIANT = "Tt=1"
# the order the rows run in: each keeps what the one before could not put back (the heap setting)
SETUPS = {
    "defaults": WorkerSetup(keep_heap=False, one_blas_thread=False),
    "blas": WorkerSetup(keep_heap=False, one_blas_thread=True),
    "heap": WorkerSetup(keep_heap=True, one_blas_thread=False),
    "tuned": WorkerSetup(),
}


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


def _kernel_threads() -> float:
    """CPU seconds so far of the kernel's own threads (children of kthreadd: reclaim, compaction, workers)."""
    total = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == "2":  # ppid: kthreadd
            total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / os.sysconf("SC_CLK_TCK")


def _machine() -> tuple[float, float, float, float]:
    """(busy, idle, steal, kernel threads) CPU seconds of the whole machine so far, all cores (/proc/stat);
    zeros elsewhere."""
    try:
        with open("/proc/stat") as f:
            user, nice, system, idle, iowait, irq, softirq, steal = (int(x) for x in f.readline().split()[1:9])
    except (OSError, ValueError):
        return 0.0, 0.0, 0.0, 0.0
    tick = os.sysconf("SC_CLK_TCK")
    return (user + nice + system + irq + softirq) / tick, (idle + iowait) / tick, steal / tick, _kernel_threads()


@dataclass
class Measured:
    wall: float
    cpu: float  # every process involved
    timings: list[BatchTiming]
    idle_per_worker: float
    tail: float  # from the first worker out of tasks to the end
    machine: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)  # busy, idle, steal, kernel threads: all cores meanwhile

    def cores(self) -> dict[str, float]:
        """The machine during the row, in cores: this row's processes, other processes, the kernel's
        threads, idle, stolen."""
        busy, idle, steal, kernel = (x / self.wall for x in self.machine)
        ours = self.cpu / self.wall
        others = max(busy - ours - kernel, 0.0)
        return {"ours": ours, "others": others, "kernel": kernel, "idle": idle, "steal": steal}

    def per_point(self, points: int) -> dict[str, float]:
        t = self.timings
        cpu = sum(x.cpu_s for x in t)
        delay = sum(x.run_delay_s for x in t)
        asleep = sum(x.finished - x.started for x in t) - cpu - delay
        ms = 1e3 / points
        return {
            "cpu": self.cpu * ms,
            "task": cpu * ms,
            "sys": sum(x.sys_s for x in t) * ms,
            "faults": sum(x.minflt for x in t) / points,
            "delay": delay * ms,
            "asleep": max(asleep, 0.0) * ms,
        }


def _account(wall: float, cpu: float, timings: list[BatchTiming], t_submit: float, t_end: float, n: int) -> Measured:
    busy: dict[str, float] = {}
    last: dict[str, float] = {}
    for t in timings:
        busy[t.worker] = busy.get(t.worker, 0.0) + t.finished - t.started
        last[t.worker] = max(last.get(t.worker, t_submit), t.finished)
    workers = max(n, len(busy))
    never = workers - len(busy)  # workers that got no task were idle throughout
    idle = (sum(t_end - t_submit - b for b in busy.values()) + never * (t_end - t_submit)) / workers
    first_out = t_submit if never else min(last.values())
    return Measured(wall, cpu, timings, idle, max(t_end - first_out, 0.0))


def measure(engine: Engine, tasks: Sequence[Task], workers: int) -> Measured:
    cpu0, m0 = _cpu_self() + _cpu_children(), _machine()
    t_submit, w0 = time.time(), time.perf_counter()
    outcomes: list[BatchOutcome] = list(engine.run(tasks, retries=0))
    wall, t_end = time.perf_counter() - w0, time.time()
    cpu, m1 = _cpu_self() + _cpu_children() - cpu0, _machine()
    bad = [o for o in outcomes if o.rows is None or o.timing is None]
    if bad:
        raise RuntimeError(f"batch at point {bad[0].task.start} failed: {bad[0].error}")
    timings = [o.timing for o in outcomes if o.timing is not None]
    out = _account(wall, cpu, timings, t_submit, t_end, workers)
    out.machine = tuple(b - a for a, b in zip(m0, m1, strict=True))  # type: ignore[assignment]
    return out


def _floor_child(conn: Connection, tasks: Sequence[Task], setup: WorkerSetup) -> None:
    warm_worker(setup)
    conn.send("ready")
    conn.recv()
    cpu0 = _cpu_self()
    timings = [timed_run_task(t)[1] for t in tasks]
    conn.send((timings, _cpu_self() - cpu0))


def _one_batch_child(conn: Connection, scenarios: list[Any], repeat: int) -> None:
    warm_worker(TUNED)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        run_batch(scenarios).metrics()
        best = min(best, time.perf_counter() - t0)
    conn.send(best)


def one_batch_tuned(scenarios: list[Any], repeat: int = 3) -> float:
    """Wall of one batch of prebuilt scenarios as a sweep's worker steps it after its first batch: in a
    forked process with the engines' setup (freed memory kept, BLAS on one thread), best of ``repeat``.
    A child, because this process's malloc settings cannot be put back for the ``defaults`` rows."""
    release_freed_memory()
    ctx = multiprocessing.get_context("fork")
    mine, theirs = ctx.Pipe()
    proc = ctx.Process(target=_one_batch_child, args=(theirs, scenarios, repeat), daemon=True)
    proc.start()
    try:
        return float(mine.recv())
    finally:
        proc.join(timeout=30)


def machine_floor(tasks: Sequence[Task], n: int, setup: WorkerSetup) -> Measured:
    """The in-process task loop in n forked processes at once, tasks dealt out evenly, no engine."""
    release_freed_memory()  # as LocalPool does before it forks
    ctx = multiprocessing.get_context("fork")
    pipes, procs = [], []
    for i in range(n):
        mine, theirs = ctx.Pipe()
        proc = ctx.Process(target=_floor_child, args=(theirs, tasks[i::n], setup), daemon=True)
        proc.start()
        pipes.append(mine)
        procs.append(proc)
    try:
        for p in pipes:
            p.recv()
        cpu0, m0 = _cpu_self(), _machine()
        t_submit, w0 = time.time(), time.perf_counter()
        for p in pipes:
            p.send("go")
        results = [p.recv() for p in pipes]
        wall, t_end, m1 = time.perf_counter() - w0, time.time(), _machine()
    finally:
        for proc in procs:
            proc.join(timeout=30)
    timings = [t for ts, _ in results for t in ts]
    cpu = _cpu_self() - cpu0 + sum(c for _, c in results)
    out = _account(wall, cpu, timings, t_submit, t_end, n)
    out.machine = tuple(b - a for a, b in zip(m0, m1, strict=True))  # type: ignore[assignment]
    return out


def client_write_ms(task: Task) -> float:
    """What the client of ``hil sweep`` spends writing one finished batch (its part file)."""
    from hil.run.sweep.store import SweepStore

    rows = run_task(task)
    with tempfile.TemporaryDirectory() as tmp:
        store = SweepStore(Path(tmp))
        store.open({"bench": True})
        store.write_part(0, rows)  # warm: pyarrow's first use
        t0 = time.process_time()
        for k in range(1, 6):
            store.write_part(k, rows)
        return (time.process_time() - t0) / 5 * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench sweep")
    ap.add_argument("--points", type=int, default=12288)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of the windup experiment per point")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=1, help="runs per engine row on the same workers; the best counts")
    ap.add_argument("--setup", default="tuned", help="worker setups, comma list of " + ", ".join(SETUPS))
    args = ap.parse_args()
    wanted = [x.strip() for x in args.setup.split(",") if x.strip()]
    bad = [x for x in wanted if x not in SETUPS]
    if bad or not wanted:
        ap.error(f"--setup: expected a comma list of {', '.join(SETUPS)}, got {args.setup!r}")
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
    n_workers = args.workers
    print(
        f"windup/{VARIANT}, {cycles} periods per point, {len(points)} points in {len(tasks)} batches of "
        f"{args.batch}; {n_workers} workers; load average {'/'.join(f'{x:.2f}' for x in os.getloadavg())} "
        f"on {os.cpu_count()} cores"
    )
    head = ("path", "points", "start s", "wall s", "run-steps/s", "x scalar", "x 1 core", "x 1c cpu", "x floor", "load")
    print(f"{head[0]:<46}{head[1]:>7}{head[2]:>8}{head[3]:>8}{head[4]:>12}" + "".join(f"{h:>9}" for h in head[5:]))
    scalar = 0.0
    baseline: dict[str, float] = {}  # setup -> one core's rate
    floor: dict[str, float] = {}  # setup -> the floor's rate
    core_cpu_s: dict[str, float] = {}  # setup -> one core's CPU seconds per point (the in-process row)
    accounts: list[tuple[str, Measured, int, str]] = []

    def line(name: str, n: int, wall: float, start: float | None = None, mode: str = "", workers: int = 0) -> float:
        rate = n * cycles / wall
        x_scalar = f"{rate / scalar:>9.1f}" if scalar else f"{'':>9}"
        x_core = f"{rate / baseline[mode]:>9.2f}" if mode in baseline else f"{'':>9}"
        # one core's throughput from its CPU per point, not its wall: the neighbours cannot flatter this one
        x_cpu = f"{rate * core_cpu_s[mode] / cycles:>9.2f}" if mode in core_cpu_s else f"{'':>9}"
        x_floor = f"{rate / floor[mode]:>9.2f}" if mode in floor and workers == n_workers else f"{'':>9}"
        started = f"{start:>8.2f}" if start is not None else f"{'':>8}"
        load = f"{os.getloadavg()[0]:>9.2f}"
        print(f"{name:<46}{n:>7}{started}{wall:>8.2f}{rate:>12.3g}{x_scalar}{x_core}{x_cpu}{x_floor}{load}", flush=True)
        return rate

    run_offline(scenarios[0])  # warm-up: imports, codec compilation, first allocations
    run_batch(scenarios[:8]).metrics()
    t0 = time.perf_counter()
    for scn in scenarios[:4]:
        run_offline(scn)
    scalar = line("scalar offline (1 core)", 4, time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_batch(scenarios).metrics()
    line("batched, one batch (1 core)", len(scenarios), time.perf_counter() - t0)
    line("batched, one batch, worker setup (1 core)", len(scenarios), one_batch_tuned(scenarios))

    # in SETUPS' order: this process's malloc settings cannot be put back once changed, and the forked rows
    # inherit them. Dask's rows last: its client threads stay, and forking after them is unsafe.
    modes = [m for m in SETUPS if m in wanted]
    suffix = {m: (f" [{m}]" if len(modes) > 1 else "") for m in modes}
    rows: list[tuple[str, str, int]] = []
    for m in modes:
        rows += [(m, "local", 1), (m, "floor", n_workers), (m, "local", n_workers)]
    for m in modes:
        rows += [(m, "dask", 1), (m, "dask", n_workers)]
    for mode, kind, workers in rows:
        setup = SETUPS[mode]
        if kind == "floor":
            name = f"machine floor, {workers} processes{suffix[mode]}"
            best = min((machine_floor(tasks, workers, setup) for _ in range(max(args.repeat, 1))), key=lambda m: m.wall)
            floor[mode] = line(name, len(points), best.wall, 0.0, mode, workers)
            accounts.append((name, best, workers, mode))
            continue
        if kind == "local":
            label = "sweep tasks in process" if workers == 1 else f"local pool, {workers} worker(s)"
        else:
            label = f"dask LocalCluster, {workers} worker(s)"
        name = label + suffix[mode]
        try:
            engine = open_engine(kind, workers, setup=setup)
        except EngineError as exc:  # Dask not installed: say so, keep the other figures
            print(f"{name}: not run ({exc})")
            continue
        with engine:
            runs = [measure(engine, tasks, engine.workers) for _ in range(max(args.repeat, 1))]
            best = min(runs, key=lambda m: m.wall)
            startup = engine.startup_s
        if kind == "local" and workers == 1:
            core_cpu_s[mode] = best.cpu / len(points)
        rate = line(name, len(points), best.wall, startup, mode, workers)
        if kind == "local" and workers == 1:
            baseline[mode] = rate
        accounts.append((name, best, workers, mode))

    print("\nwhere the time went, per point (ms, faults) and per worker (s):")
    cols = ("cpu ms", "task ms", "sys ms", "faults", "delay ms", "asleep ms", "idle s/w", "tail s", "cpu-bound x")
    print(f"{'path':<46}" + "".join(f"{c:>11}" for c in cols))
    core_cpu: dict[str, float] = {}
    for name, m, workers, mode in accounts:
        pp = m.per_point(len(points))
        core_cpu.setdefault(mode, pp["cpu"])  # the in-process row of its mode comes first
        bound = workers * core_cpu[mode] / pp["cpu"]
        vals = (pp["cpu"], pp["task"], pp["sys"], pp["faults"], pp["delay"], pp["asleep"], m.idle_per_worker, m.tail)
        print(f"{name:<46}" + "".join(f"{v:>11.3f}" if i != 3 else f"{v:>11.1f}" for i, v in enumerate(vals)), end="")
        print(f"{bound:>11.2f}")
    print(
        f"\nthe machine during each row, in cores of {os.cpu_count()} (this row's processes, other processes, "
        f"the kernel's threads, idle, stolen):"
    )
    print(f"{'path':<46}" + "".join(f"{c:>11}" for c in ("ours", "others", "kernel", "idle", "steal")))
    for name, m, _, _ in accounts:
        print(f"{name:<46}" + "".join(f"{v:>11.2f}" for v in m.cores().values()))
    write = client_write_ms(tasks[0])
    print(
        f"\nclient (hil sweep) writing a batch's part file: {write:.1f} ms CPU per batch, "
        f"{write / args.batch:.4f} ms a point (not in the rows above: the benchmark keeps rows in memory)"
    )
    print(f"load average at the end {'/'.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
