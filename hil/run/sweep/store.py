"""Where a sweep's results go: one part file per finished batch, merged into OUT/sweep.parquet (and
OUT/sweep.csv) once every batch is in. Parts make a sweep resumable: an interrupted sweep run again
with the same arguments and --out skips the batches whose part exists."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq


class SweepStoreError(ValueError):
    """OUT holds a different sweep, or cannot be written."""


class SweepStore:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.parts = out / "parts"

    def open(self, plan: dict[str, Any], fresh: bool = False) -> set[int]:
        """Prepare OUT for this plan; returns the batch starts already done (resume)."""
        if self.out.exists() and not self.out.is_dir():
            raise SweepStoreError(f"--out {self.out}: exists and is not a folder")
        plan_file = self.out / "sweep.json"
        if plan_file.exists() and not fresh:
            try:
                old = json.loads(plan_file.read_text())
            except (OSError, ValueError) as exc:
                raise SweepStoreError(f"{plan_file}: unreadable ({exc}); use another --out or --fresh") from exc
            if old.get("plan") != plan:
                raise SweepStoreError(
                    f"--out {self.out} holds a different sweep (sweep.json); "
                    f"use another --out, or --fresh to start over"
                )
        elif fresh and self.parts.exists():
            for p in self.parts.glob("part-*.parquet"):
                p.unlink()
        self.parts.mkdir(parents=True, exist_ok=True)
        self._write_json(plan_file, {"plan": plan})
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("part-*.parquet")}

    def write_part(self, start: int, rows: list[dict[str, Any]]) -> None:
        table = pa.Table.from_pylist(rows)
        tmp = self.parts / f".part-{start:09d}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.parts / f"part-{start:09d}.parquet")  # a part is there whole or not at all

    def merge(self) -> Path:
        files = sorted(self.parts.glob("part-*.parquet"))
        tables = [pq.read_table(f) for f in files]
        table = pa.concat_tables(tables, promote_options="permissive").sort_by("point")
        target = self.out / "sweep.parquet"
        pq.write_table(table, target)
        pacsv.write_csv(table, self.out / "sweep.csv")
        return target

    def write_summary(self, summary: dict[str, Any]) -> Path:
        path = self.out / "summary.json"
        self._write_json(path, summary)
        return path

    @staticmethod
    def _write_json(path: Path, data: Any) -> None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=2, allow_nan=True, default=str))
        os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, Any]]:
    return pq.read_table(path).to_pylist()


def batches(n: int, size: int) -> Iterable[tuple[int, int]]:
    for start in range(0, n, size):
        yield start, min(start + size, n)
