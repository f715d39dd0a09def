"""One batch of sweep points: build each point's scenario, step the batchable ones together, score all.

A task is plain data (the scenario file's tables, the variant, the points) and ``run_task`` a
top-level function, so local worker processes and Dask workers run the very same code.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.config import ConfigError
from hil.metrics import summarize
from hil.run.batch import Unbatchable, run_batch
from hil.run.offline import run_offline
from hil.run.sweep.spec import Value
from hil.scenario import Scenario, scenarios_from_dict


@dataclass(frozen=True)
class Task:
    raw: dict[str, Any]  # the scenario file's tables
    source: str | None
    variant: str
    start: int  # index of the first point
    points: tuple[dict[str, Value], ...]


def point_scenario(raw: dict[str, Any], variant: str, point: dict[str, Value], source: str | None) -> Scenario:
    """The variant with the point's values set (dotted keys below the variant's tables).

    Only the chosen variant goes into the scenario built, and only the tables on a swept key's path
    are copied (the scenario's merge copies the rest): building a point costs a fraction of
    stepping it, not a deep copy of every variant of the file."""
    variants = raw.get("variant") or [{"name": "base"}]
    table = next((v for v in variants if isinstance(v, dict) and v.get("name") == variant), None)
    if table is None:
        names = [v.get("name") for v in variants if isinstance(v, dict)]
        raise ConfigError(f"no variant named {variant!r} (has: {', '.join(map(repr, names))})")
    table = dict(table)
    for key, value in point.items():
        *path, leaf = key.split(".")
        node = table
        for part in path:
            nxt = node.get(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{key}: {part!r} is {nxt!r}, not a table")
            node[part] = nxt = dict(nxt)  # copied on the way down: raw stays as it was
            node = nxt
        node[leaf] = value
    one = {k: v for k, v in raw.items() if k != "variant"}
    one["variant"] = [table]
    return scenarios_from_dict(one, [variant], source=Path(source) if source else None)[0]


def _scalar_figures(scn: Scenario) -> dict[str, float]:
    res = run_offline(scn)
    m = scn.metrics
    return summarize(
        res.controller.trace.as_dict(),
        res.plant.trace.as_dict(),
        signal=m.signal,
        settle_band=m.settle_band,
        steady_window=m.steady_window,
        stuck_velocity=m.rest_velocity,
        torque_limit=scn.drive.torque_limit,
        resolution=1.0 / scn.drive.encoder_counts_per_unit,
    )


def _group_key(point: dict[str, Value]) -> tuple:
    """Points that differ only in finite numbers can share a batch; words and infinities are structure."""
    return tuple(
        (k, v)
        for k, v in sorted(point.items())
        if isinstance(v, str | bool) or (isinstance(v, float) and not math.isfinite(v))
    )


def run_task(task: Task) -> list[dict[str, Any]]:
    """Rows (point index, swept values, ok/error, batched, figures) for every point of the task."""
    rows: list[dict[str, Any]] = []
    scenarios: dict[int, Scenario] = {}
    for j, point in enumerate(task.points):
        index = task.start + j
        row: dict[str, Any] = {"point": index, **point, "ok": False, "error": "", "batched": False}
        rows.append(row)
        try:
            scenarios[j] = point_scenario(task.raw, task.variant, point, task.source)
        except (ConfigError, ValueError) as exc:
            row["error"] = str(exc)
    groups: dict[tuple, list[int]] = {}
    for j in scenarios:
        groups.setdefault(_group_key(task.points[j]), []).append(j)
    for members in groups.values():
        figures: Sequence[dict[str, float]] | None = None
        failures: dict[int, str] = {}
        try:
            result = run_batch([scenarios[j] for j in members])
            figures, failures = result.metrics(), result.failures
        except Unbatchable:
            figures = None
        for pos, j in enumerate(members):
            row = rows[j]
            if figures is not None:
                row["batched"] = True
                if pos in failures:
                    row["error"] = failures[pos]
                else:
                    row.update(figures[pos], ok=True)
                continue
            try:
                row.update(_scalar_figures(scenarios[j]), ok=True)
            except Exception as exc:  # one bad point must not lose the batch
                row["error"] = f"{type(exc).__name__}: {exc}"
                if not isinstance(exc, ValueError | ArithmeticError):
                    row["error"] += " | " + traceback.format_exc(limit=2).replace("\n", " ")
    return rows
