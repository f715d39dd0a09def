"""Per-cycle signal traces of one process, kept in numpy columns and saved as .npz.

The run's summary, the lockstep-equals-offline comparison and the tests read these files; the
Rerun recording is for people. Appending is a few array stores, cheap enough for the loop.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

RowWriter = Callable[..., None]  # (row, value, value, ...) -> None


class Trace:
    """Rows indexed by cycle; columns are float64 (NaN where a row was never written).

    ``limit``: rows at or beyond it are not kept (counted in ``beyond``). A row index comes from the
    bus (a SYNC's cycle number); without a limit one frame saying 0xFFFFFFFF would make the trace
    allocate hundreds of GiB."""

    def __init__(self, columns: Iterable[str], capacity: int = 1024, limit: int | None = None) -> None:
        self.columns = tuple(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._data = np.full((max(capacity, 1), len(self.columns)), np.nan)
        self.length = 0
        self.limit = limit
        self.beyond = 0  # writes refused because the row was at or past the limit
        self._view()

    def _view(self) -> None:
        # the loop's writers store through a flat memoryview of the array: a few times cheaper per
        # value than numpy's scalar assignment; rows below ``_fast`` need neither a grow nor a check
        self._flat = self._data.data.cast("B").cast("d")
        rows = self._data.shape[0]
        self._fast = rows if self.limit is None else min(rows, self.limit)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_flat"]  # a memoryview does not pickle; rebuilt on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._view()

    def _grow(self, need: int) -> None:
        new = np.full((max(need, 2 * self._data.shape[0]), len(self.columns)), np.nan)
        new[: self._data.shape[0]] = self._data
        self._flat.release()
        self._data = new
        self._view()

    def _admit(self, row: int) -> bool:
        """Slow path of a writer: a row past the allocation (grow) or outside the limit (refuse)."""
        if self.limit is not None and not 0 <= row < self.limit:
            self.beyond += 1
            return False
        if row < 0:
            raise IndexError(f"trace row {row} < 0")
        if row >= self._data.shape[0]:
            self._grow(row + 1)
        return True

    def writer(self, columns: Sequence[str]) -> RowWriter:
        """A function ``write(row, v0, v1, ...)`` storing values of these columns, in this order, into
        one row: the loop's per-period path (``put`` of a dict costs a dict and a lookup per value).
        Same semantics as ``put``: rows outside the limit are refused and counted."""
        slots = [self._index[c] for c in columns]  # KeyError: a column this trace does not have
        args = ", ".join(f"v{i}" for i in range(len(slots)))
        width = len(self.columns)
        body = "".join(f"    flat[base + {s}] = v{i}\n" for i, s in enumerate(slots))
        src = (
            f"def write(row, {args}):\n"
            "    if not 0 <= row < trace._fast and not trace._admit(row):\n"
            "        return\n"
            "    flat = trace._flat\n"
            f"    base = row * {width}\n"
            f"{body}"
            "    if row >= trace.length:\n"
            "        trace.length = row + 1\n"
        )
        namespace: dict[str, Any] = {"trace": self, "__builtins__": {}}
        exec(compile(src, f"<trace writer {', '.join(columns)}>", "exec"), namespace)
        return namespace["write"]

    def set(self, row: int, column: str, value: float) -> None:
        if self.limit is not None and not 0 <= row < self.limit:
            self.beyond += 1
            return
        if row >= self._data.shape[0]:
            self._grow(row + 1)
        self._data[row, self._index[column]] = value
        if row >= self.length:
            self.length = row + 1

    def put(self, row: int, values: dict[str, float]) -> None:
        if self.limit is not None and not 0 <= row < self.limit:
            self.beyond += 1
            return
        if row >= self._data.shape[0]:
            self._grow(row + 1)
        r = self._data[row]
        idx = self._index
        for k, v in values.items():
            r[idx[k]] = v
        if row >= self.length:
            self.length = row + 1

    def get(self, row: int, column: str) -> float:
        if not 0 <= row < self._data.shape[0]:
            return float("nan")
        return float(self._data[row, self._index[column]])

    def column(self, name: str) -> np.ndarray:
        return self._data[: self.length, self._index[name]].copy()

    def as_dict(self) -> dict[str, np.ndarray]:
        return {c: self.column(c) for c in self.columns}

    def trim(self, column: str) -> None:
        """Drop trailing rows where ``column`` was never written (e.g. a last sample with no period)."""
        c = self._index[column]
        while self.length and np.isnan(self._data[self.length - 1, c]):
            self.length -= 1

    def save(self, path: str | Path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".tmp.npz")
        arrays: dict[str, Any] = self.as_dict()  # numpy's stub types **kwds like its keyword flags
        np.savez(tmp, **arrays)
        tmp.replace(path)  # atomic: a reader never sees half a file


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(Path(path)) as data:
        return {k: data[k] for k in data.files}
