"""``hil compare RUN...``: finished runs side by side in one table, a row per run × variant.

A folder without a readable ``summary.json`` (a run that failed before it started, or an empty
folder) gets a row that says so instead of stopping the comparison; ``--check`` turns failed runs
and variants into a non-zero exit code, for scripts and CI.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from hil.metrics import METRICS, STEP_COLUMNS, format_figure


@dataclass
class RunRow:
    run: str
    where: str = ""  # "offline" or "lockstep on unixcan:..."
    variant: str = ""
    metrics: dict = field(default_factory=dict)
    ok: bool = True
    note: str = ""  # why a run has no figures


def where(summary: dict) -> str:
    """The mode, and the bus where there was one (an offline run has none: no "bus None")."""
    mode = summary.get("mode", "?")
    bus = summary.get("bus")
    return f"{mode} on {bus}" if bus else str(mode)


def read_rows(paths: list[Path]) -> tuple[list[RunRow], list[str]]:
    """Rows of every run and the metric keys in first-seen order."""
    rows: list[RunRow] = []
    keys: list[str] = []
    for path in paths:
        path = Path(path)
        summary_path = path / "summary.json" if path.is_dir() else path
        name = str(summary_path.parent if summary_path.name == "summary.json" else path)
        if not summary_path.exists():
            why = "empty folder" if path.is_dir() and not any(path.iterdir()) else "no summary.json"
            if not path.exists():
                why = "does not exist"
            rows.append(RunRow(name, ok=False, note=f"{why}: failed or never ran"))
            continue
        try:
            summary = json.loads(summary_path.read_text())
            problem = _not_a_summary(summary)
        except (OSError, ValueError) as exc:
            problem = f"{type(exc).__name__}: {exc}"
        if problem:
            rows.append(RunRow(name, ok=False, note=f"{summary_path}: not a summary.json of hil run ({problem})"))
            continue
        variants = summary["variants"]
        for k in summary.get("columns") or STEP_COLUMNS:
            if k in METRICS and k not in keys:
                keys.append(k)
        if not variants:
            rows.append(RunRow(name, where(summary), ok=False, note="no variant finished"))
        for v in variants:
            note = "interrupted" if summary.get("interrupted") else ("; ".join(v.get("problems", []))[:60])
            rows.append(
                RunRow(name, where(summary), v.get("name", "?"), v.get("metrics") or {}, bool(v.get("ok", False)), note)
            )
    return rows, keys


def _not_a_summary(summary: object) -> str | None:
    """What makes this JSON not a summary of `hil run`; None if it is one."""
    if not isinstance(summary, dict):
        return f"a {type(summary).__name__}, not an object"
    if not isinstance(summary.get("variants"), list):
        return "no 'variants' list"
    for i, v in enumerate(summary["variants"]):
        if not isinstance(v, dict) or not isinstance(v.get("name"), str):
            return f"variants[{i}] has no name"
        if not isinstance(v.get("metrics", {}), dict):
            return f"variants[{i}].metrics is not an object"
    return None


def format_rows(rows: list[RunRow], keys: list[str]) -> str:
    header = ["run", "mode", "variant"] + [METRICS[k][0] for k in keys] + ["note"]
    table = []
    for r in rows:
        # a run without variants says why where the variant would be: visible on a narrow terminal
        cells = [r.run, r.where, (r.variant + ("" if r.ok else " (!)")) if r.variant else f"({r.note})"]
        for k in keys:
            x = r.metrics.get(k) if r.variant else None
            cells.append(format_figure(math.nan if x is None else x * METRICS[k][1]) if r.variant else "")
        cells.append(r.note if r.variant else "")
        table.append(cells)
    # a column nobody filled (e.g. no notes) is dropped
    used = [i for i, _ in enumerate(header) if i < 3 or any(row[i] not in ("", "-") for row in table)]
    header = [header[i] for i in used]
    table = [[row[i] for i in used] for row in table]
    widths = [max([len(h)] + [len(row[i]) for row in table]) for i, h in enumerate(header)]
    lines = [
        "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip(),
        "  ".join("-" * w for w in widths),
    ]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in table]
    return "\n".join(lines)


def compare(paths: list[Path], check: bool = False, echo=print) -> int:
    rows, keys = read_rows(paths)
    echo(format_rows(rows, keys))
    failed = [r for r in rows if not r.ok]
    if failed:
        runs = sorted({r.run for r in failed})
        echo(f"\n{len(failed)} row(s) failed or empty (marked (!) or with a note), in: {', '.join(runs)}")
    return 1 if check and failed else 0
