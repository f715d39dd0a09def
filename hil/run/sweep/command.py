"""``hil sweep SCENARIO``: one variant over a grid or random draws of its parameters.

    hil sweep scenarios/windup.toml --variant Tt=1 --grid controller.Tt=0.05:5:40:log --minimize overshoot_pct
    hil sweep scenarios/control_hunting.toml --variant "coulomb ff" \\
        --random plant.friction.Fc=U(0.7,1.3) --samples 2000 --seed 7 --engine dask
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from hil.config import ConfigError
from hil.metrics import METRICS
from hil.run.sweep.spec import SweepSpec, SweepSpecError, parse_grid, parse_random

DEFAULT_BATCH = 512
ENGINES = ("local", "dask")  # see hil/run/sweep/engine.py


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help="run one variant over a grid / random draws of its parameters (batched)",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description=__doc__,
        epilog="Points that differ only in numbers are stepped together with numpy (batched); "
        "others run one by one. An interrupted sweep resumes from OUT/parts.",
    )
    p.add_argument("scenario", type=Path)
    p.add_argument("--variant", help="variant to sweep (default: the first)")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=SPEC",
        help="grid axis: a:b:n, a:b:n:log or v1,v2,... (repeat for more axes)",
    )
    p.add_argument(
        "--random", action="append", default=[], metavar="KEY=DIST", help="random key: U(a,b), N(mu,sigma) or LogU(a,b)"
    )
    p.add_argument("--samples", type=int, default=0, help="random draws (per grid point)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--minimize", metavar="METRIC", help=f"report the best point by this figure ({', '.join(METRICS)})")
    p.add_argument("--engine", choices=ENGINES, default="local")
    p.add_argument("--address", help="Dask scheduler address (tcp://host:8786) of a running cluster")
    p.add_argument("--workers", type=int, help="worker processes (default: the local cores)")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH, help="points per batch")
    p.add_argument("--retries", type=int, default=2, help="retries of a failed batch")
    p.add_argument("--out", type=Path, help="output folder (default: runs/sweep-<scenario>-<variant>)")
    p.add_argument("--fresh", action="store_true", help="discard what --out holds instead of resuming")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    # the engine, the batch loop and pyarrow load only when a sweep runs, not for every `hil` command
    from hil.run.sweep.engine import EngineError
    from hil.run.sweep.store import SweepStoreError

    try:
        return _sweep(args)
    except (ConfigError, SweepSpecError, SweepStoreError, EngineError) as exc:
        print(f"hil sweep: {exc}", file=sys.stderr)
        return 2


def _sweep(args: argparse.Namespace) -> int:
    from hil.run.sweep.engine import run_batches
    from hil.run.sweep.report import format_summary, plot_sweep, summarize_sweep, write_html
    from hil.run.sweep.store import SweepStore, batches, read_rows
    from hil.run.sweep.task import Task, point_scenario
    from hil.scenario import load_scenarios

    scenarios = load_scenarios(args.scenario)
    variant = args.variant or scenarios[0].variant
    if variant not in [s.variant for s in scenarios]:
        raise ConfigError(
            f"{args.scenario}: no variant named {variant!r} (has: {', '.join(repr(s.variant) for s in scenarios)})"
        )
    if args.minimize and args.minimize not in METRICS:
        raise ConfigError(f"--minimize: unknown figure {args.minimize!r} (known: {', '.join(METRICS)})")
    if args.batch < 1 or args.retries < 0 or (args.workers is not None and args.workers < 1):
        raise ConfigError("--batch and --workers must be >= 1, --retries >= 0")
    spec = SweepSpec(
        grid=tuple(parse_grid(g) for g in args.grid),
        random=tuple(parse_random(r) for r in args.random),
        samples=args.samples,
        seed=args.seed,
    )
    text = args.scenario.read_text()
    raw = tomllib.loads(text)
    points = spec.points()
    point_scenario(raw, variant, points[0], str(args.scenario))  # a bad key fails now, named, not per point
    base = next(s for s in scenarios if s.variant == variant)
    figures = list(base.metrics.table)
    out = args.out or Path("runs") / f"sweep-{base.name}-{variant}".replace(" ", "_").replace("/", "_")
    plan = {
        "scenario": str(args.scenario),
        "sha256": hashlib.sha256(text.encode()).hexdigest(),
        "variant": variant,
        "spec": spec.describe(),
        "points": len(points),
        "batch": args.batch,
    }
    store = SweepStore(out)
    done = store.open(plan, fresh=args.fresh)
    tasks = [
        Task(raw, str(args.scenario), variant, a, tuple(points[a:b]))
        for a, b in batches(len(points), args.batch)
        if a not in done
    ]
    cycles = base.cycles
    print(
        f"hil sweep: {len(points)} points of {base.label} ({', '.join(spec.keys)}), {cycles} cycles each, "
        f"{len(tasks)} batch(es) to run{f', {len(done)} already done' if done else ''}; "
        f"engine {args.engine}; out {out}",
        flush=True,
    )
    failed: list[dict[str, Any]] = []
    t0 = time.monotonic()
    finished = points_done = 0
    try:
        for outcome in run_batches(tasks, args.engine, args.workers, args.address, args.retries):
            finished += 1
            if outcome.rows is None:
                failed.append(
                    {
                        "start": outcome.task.start,
                        "points": len(outcome.task.points),
                        "attempts": outcome.attempts,
                        "error": outcome.error,
                    }
                )
                print(
                    f"  batch at point {outcome.task.start} failed after {outcome.attempts} attempt(s): "
                    f"{outcome.error}",
                    file=sys.stderr,
                    flush=True,
                )
                continue
            store.write_part(outcome.task.start, outcome.rows)
            points_done += len(outcome.rows)
            rate = points_done * cycles / max(time.monotonic() - t0, 1e-9)
            print(f"  {finished}/{len(tasks)} batches, {points_done} points ({rate:.3g} run-steps/s)", flush=True)
    except KeyboardInterrupt:
        print(
            f"hil sweep: interrupted; {finished} of {len(tasks)} batches written to {out}/parts; "
            f"run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    if failed:
        store.write_summary({"complete": False, "failed_batches": failed})
        print(
            f"hil sweep: {len(failed)} batch(es) failed (see {out}/summary.json); run again to retry them",
            file=sys.stderr,
        )
        return 1
    table = store.merge()
    rows = read_rows(table)
    summary = summarize_sweep(rows, spec.keys, figures, args.minimize)
    summary.update(complete=True, scenario=base.label, seconds=round(time.monotonic() - t0, 3))
    text_summary = format_summary(summary)
    images = plot_sweep(rows, [k for k, _ in spec.grid], [k for k, _ in spec.random], figures, out)
    write_html(summary, text_summary, images, out / "report.html")
    store.write_summary(summary)
    print(text_summary)
    print(f"hil sweep: done; {table} ({len(rows)} rows), {out / 'report.html'}")
    return 0
