"""Per-cycle signal traces of one process, kept in numpy columns and saved as .npz.

The run's summary, the lockstep-equals-offline comparison and the tests read these files; the
Rerun recording is for people. Appending is a few array stores, cheap enough for the loop.

A trace of a long run (a shift of realtime at 500 Hz is ~10^7 rows) must not live in memory:
:meth:`Trace.spill_to` keeps only a window of recent rows and appends finished rows to a raw file,
which :meth:`Trace.save` turns into the same .npz as before without loading it whole.

The spill file names its columns in a short text header (:data:`SPILL_MAGIC`), so the rows of a
process that was killed before it could save are not lost: :func:`recover_spill` turns what reached
the file into the .npz the process would have written (``hil run`` does so for its nodes).
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SPILL_WINDOW = 8192  # rows kept in memory once spilling: 16 s at 500 Hz, far more than any look-back
# rows allocated up front at most: a long run's capacity would otherwise be touched (NaN-filled) at
# start-up, hundreds of MB before spilling begins; past it a trace grows by doubling
PREALLOCATE_MAX = 1 << 16
RowWriter = Callable[..., None]  # (row, value, value, ...) -> None
SPILL_MAGIC = b"canhil-trace-rows 1 "  # then the columns as JSON, padded to 8 bytes, "\n", the rows


def spill_header(columns: Sequence[str]) -> bytes:
    """The spill file's header: magic, columns, padding to a whole float64 (the rows stay aligned)."""
    text = SPILL_MAGIC + json.dumps(list(columns)).encode()
    return text + b" " * (-(len(text) + 1) % 8) + b"\n"


_WRITER_CODE: dict[str, Any] = {}  # a row writer's source -> its compiled code


class Trace:
    """Rows indexed by cycle; columns are float64 (NaN where a row was never written).

    ``limit``: rows at or beyond it are not kept (counted in ``beyond``). A row index comes from the
    bus (a SYNC's cycle number); without a limit one frame saying 0xFFFFFFFF would make the trace
    allocate hundreds of GiB."""

    def __init__(self, columns: Iterable[str], capacity: int = 1024, limit: int | None = None) -> None:
        self.columns = tuple(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._data = np.full((min(max(capacity, 1), PREALLOCATE_MAX), len(self.columns)), np.nan)
        self.length = 0
        self.limit = limit
        self.beyond = 0  # writes refused because the row was at or past the limit
        # spilling (off until spill_to): rows below _base are on disk, _data holds rows _base.._base+window
        self._base = 0
        self._fd: int | None = None
        self.spill_path: Path | None = None
        self._head = 0  # bytes of the spill file's header
        self.late = 0  # writes refused because their row was already on disk
        self._saved = False
        self._view()

    def _view(self) -> None:
        # the loop's writers store through a flat memoryview of the array: a few times cheaper per
        # value than numpy's scalar assignment; memory rows below ``_fast`` need neither room nor a
        # check. Called whenever the array or the window's base changes.
        self._flat = self._data.data.cast("B").cast("d")
        rows = self._data.shape[0]
        self._fast = rows if self.limit is None else max(0, min(rows, self.limit - self._base))

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_flat"]  # a memoryview does not pickle; rebuilt on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._view()

    # -- bounded memory ----------------------------------------------------------------------------
    def spill_to(self, path: str | Path, window: int = SPILL_WINDOW) -> None:
        """From now on keep at most ``window`` rows in memory; older rows go to ``path`` (raw float64,
        row-major, truncated here). Values are unchanged bit for bit: only where they are kept."""
        if window < 2:
            raise ValueError(f"Trace.spill_to: window must be >= 2 rows, got {window!r}")
        self.spill_path = Path(path)
        self._fd = os.open(self.spill_path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        header = spill_header(self.columns)
        self._head = len(header)
        self._write_bytes(header)
        old, base = self._data, self._base
        self._data = np.full((window, len(self.columns)), np.nan)
        keep_from = max(base, self.length - window // 2)
        self._write_rows(old[: keep_from - base])
        kept = old[keep_from - base : self.length - base]
        self._data[: len(kept)] = kept
        self._base = keep_from
        self._view()

    def _write_rows(self, rows: np.ndarray) -> None:
        if rows.size:
            self._write_bytes(np.ascontiguousarray(rows, dtype=np.float64).tobytes())

    def _write_bytes(self, data: bytes) -> None:
        assert self._fd is not None
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]

    def _make_room(self, row: int) -> None:
        """Writing ``row`` beyond the window: move the oldest rows to disk (whole gaps as NaN rows)."""
        if self._fd is None:
            self._grow(row + 1)
            return
        mem = self._data.shape[0]
        new_base = row + 1 - mem // 2  # keep half a window of look-back behind the new row
        k = new_base - self._base
        moved = min(k, mem)
        self._write_rows(self._data[:moved])
        gap = k - moved
        while gap > 0:  # rows never written in between (a jump of the cycle number)
            n = min(gap, mem)
            self._write_rows(np.full((n, len(self.columns)), np.nan))
            gap -= n
        if moved < mem:
            self._data[: mem - moved] = self._data[moved:]
        self._data[max(mem - moved, 0) :] = np.nan
        self._base = new_base
        self._view()

    def _grow(self, need: int) -> None:
        new = np.full((max(need, 2 * self._data.shape[0]), len(self.columns)), np.nan)
        new[: self._data.shape[0]] = self._data
        self._flat.release()
        self._data = new
        self._view()

    def _slot(self, row: int) -> int | None:
        """Where ``row`` lives in memory (making room if needed); None if it may not be written."""
        if self.limit is not None and not 0 <= row < self.limit:
            self.beyond += 1
            return None
        i = row - self._base
        if i < 0:
            self.late += 1
            return None
        if i >= self._data.shape[0]:
            self._make_room(row)
            i = row - self._base
        if row >= self.length:
            self.length = row + 1
        return i

    # -- writing -----------------------------------------------------------------------------------
    def writer(self, columns: Sequence[str]) -> RowWriter:
        """A function ``write(row, v0, v1, ...)`` storing values of these columns, in this order, into
        one row: the loop's per-period path (``put`` of a dict costs a dict and a lookup per value).
        Same semantics as ``put``: rows outside the limit are refused and counted, rows already
        spilled to disk are refused and counted as late."""
        slots = [self._index[c] for c in columns]  # KeyError: a column this trace does not have
        args = ", ".join(f"v{i}" for i in range(len(slots)))
        width = len(self.columns)
        # values for adjacent columns in one struct.pack_into (one C call, the same float64 bits as a
        # store through the memoryview), a lone one through the memoryview
        body = ""
        runs: list[list[int]] = []
        for i, slot in enumerate(slots):
            if runs and slot == slots[runs[-1][-1]] + 1:
                runs[-1].append(i)
            else:
                runs.append([i])
        for run in runs:
            first = slots[run[0]]
            if len(run) < 3:
                body += "".join(f"    flat[base + {slots[i]}] = v{i}\n" for i in run)
            else:
                values = ", ".join(f"v{i}" for i in run)
                body += f"    _pack{len(run)}(flat, (base + {first}) * 8, {values})\n"
        src = (
            f"def write(row, {args}):\n"
            "    i = row - trace._base\n"
            "    if 0 <= i < trace._fast:\n"
            "        if row >= trace.length:\n"
            "            trace.length = row + 1\n"
            "    else:\n"
            "        i = trace._slot(row)\n"
            "        if i is None:\n"
            "            return\n"
            "    flat = trace._flat\n"
            f"    base = i * {width}\n"
            f"{body}"
        )
        code = _WRITER_CODE.get(src)
        if code is None:  # compiled once per process and layout; every trace binds its own ``trace``
            code = _WRITER_CODE[src] = compile(src, f"<trace writer {', '.join(columns)}>", "exec")
        packs = {f"_pack{n}": struct.Struct(f"={n}d").pack_into for n in range(3, len(slots) + 1)}
        namespace: dict[str, Any] = {"trace": self, **packs, "__builtins__": {}}
        exec(code, namespace)
        # popped, not read: left in its own globals the function would be a reference cycle that keeps
        # this trace (a run's worth of rows) alive until the cyclic GC, long after its owner is gone
        return namespace.pop("write")

    def reader(self, columns: Sequence[str]) -> Callable[[int], tuple[float, ...]]:
        """A function ``read(row)`` returning the values of these columns in one row, as ``get`` reads
        them (NaN where never written): the loop's per-period path reads memory rows through the flat
        view, the rest (rows on disk, beyond the window) through ``get``."""
        slots = [self._index[c] for c in columns]  # KeyError: a column this trace does not have
        width = len(self.columns)
        cols = tuple(columns)
        values = ", ".join(f"flat[base + {s}]" for s in slots)
        src = (
            "def read(row):\n"
            "    i = row - trace._base\n"
            "    flat = trace._flat\n"
            f"    if 0 <= i and (i + 1) * {width} <= len(flat):\n"
            f"        base = i * {width}\n"
            f"        return ({values}{',' if len(slots) == 1 else ''})\n"
            "    return tuple([get(row, c) for c in cols])\n"
        )
        namespace: dict[str, Any] = {"trace": self, "get": self.get, "cols": cols, "tuple": tuple, "len": len}
        namespace["__builtins__"] = {}
        exec(compile(src, f"<trace reader {', '.join(columns)}>", "exec"), namespace)
        return namespace["read"]

    def set(self, row: int, column: str, value: float) -> None:
        i = self._slot(row)
        if i is not None:
            self._data[i, self._index[column]] = value

    def put(self, row: int, values: dict[str, float]) -> None:
        i = self._slot(row)
        if i is None:
            return
        r = self._data[i]
        idx = self._index
        for k, v in values.items():
            r[idx[k]] = v

    # -- reading -----------------------------------------------------------------------------------
    def get(self, row: int, column: str) -> float:
        i = row - self._base
        if 0 <= i < self._data.shape[0]:
            return float(self._data[i, self._index[column]])
        if 0 <= row < self._base and self._fd is not None:
            width = len(self.columns)
            raw = os.pread(self._fd, 8, self._head + (row * width + self._index[column]) * 8)
            return float(np.frombuffer(raw, dtype=np.float64)[0])
        return float("nan")

    def _spilled(self) -> np.ndarray:
        """The rows on disk as a read-only (rows, columns) array backed by the file."""
        if self._fd is None or self._base == 0:
            return np.empty((0, len(self.columns)))
        assert self.spill_path is not None
        return np.memmap(
            self.spill_path, dtype=np.float64, mode="r", offset=self._head, shape=(self._base, len(self.columns))
        )

    def column(self, name: str) -> np.ndarray:
        c = self._index[name]
        tail = self._data[: self.length - self._base, c]
        if self._base == 0:
            return tail.copy()
        return np.concatenate([self._spilled()[:, c], tail])

    def as_dict(self) -> dict[str, np.ndarray]:
        return {c: self.column(c) for c in self.columns}

    def trim(self, column: str) -> None:
        """Drop trailing rows where ``column`` was never written (e.g. a last sample with no period)."""
        c = self._index[column]
        while self.length > self._base and np.isnan(self._data[self.length - 1 - self._base, c]):
            self.length -= 1

    def save(self, path: str | Path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".tmp.npz")
        arrays: dict[str, Any]  # numpy's stub types **kwds like its keyword flags
        if self._fd is None:
            arrays = self.as_dict()
        else:
            # every row to disk, then stream the file's columns into the .npz (numpy writes a
            # non-contiguous array in buffered chunks): the whole trace is never in memory at once
            self._make_room_to(self.length)
            table = self._spilled()
            arrays = {c: table[:, i] for i, c in enumerate(self.columns)}
        np.savez(tmp, **arrays)
        tmp.replace(path)  # atomic: a reader never sees half a file
        self._saved = True

    def _make_room_to(self, row: int) -> None:
        """Move every row below ``row`` to disk (save: the file then holds the whole trace)."""
        if row > self._base:
            mem = self._data.shape[0]
            k = row - self._base
            self._write_rows(self._data[: min(k, mem)])
            if k < mem:
                self._data[: mem - k] = self._data[k:]
            self._data[max(mem - k, 0) :] = np.nan
            self._base = row
            self._view()

    def close(self) -> None:
        """Close the spill file; delete it once :meth:`save` has put everything it holds in the .npz
        (unsaved, it stays: the rows of a run that could not be saved)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
            if self._saved and self.spill_path is not None:
                self.spill_path.unlink(missing_ok=True)


def recover_spill(rows: str | Path) -> tuple[Path | None, int]:
    """What a killed process left in its spill file, kept: ``NAME.rows`` becomes ``NAME.npz`` with
    every whole row that reached the file (a row cut short by the kill is dropped; the rows still in
    the process's memory window are gone with it), then the spill file is removed. Returns the .npz
    (None: the process had saved one itself, or nothing had reached the file) and the rows recovered.
    A file without the header of a trace spill file is left alone (ValueError)."""
    rows = Path(rows)
    npz = rows.with_suffix(".npz")
    with open(rows, "rb") as f:
        line = f.readline(1 << 20)
    if not line.startswith(SPILL_MAGIC) or not line.endswith(b"\n"):
        raise ValueError(f"{rows}: not a trace spill file (no {SPILL_MAGIC.decode().strip()!r} header)")
    columns = json.loads(line[len(SPILL_MAGIC) :])
    n = (rows.stat().st_size - len(line)) // (8 * len(columns)) if columns else 0
    if npz.exists() or n == 0:  # saved before the end (or nothing spilled yet): the file holds nothing more
        rows.unlink()
        return None, 0
    table = np.memmap(rows, dtype=np.float64, mode="r", offset=len(line), shape=(n, len(columns)))
    tmp = npz.with_suffix(".tmp.npz")
    np.savez(tmp, **{c: table[:, i] for i, c in enumerate(columns)})  # type: ignore[arg-type]
    del table
    tmp.replace(npz)
    rows.unlink()
    return npz, n


class LazyTrace(Mapping[str, np.ndarray]):
    """A saved trace whose columns are read from the .npz only when asked for (and then kept): a
    summary of a long run needs a few of its columns, not all of them in memory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with np.load(self.path) as data:
            self._names = tuple(data.files)
        self._loaded: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._loaded:
            if key not in self._names:
                raise KeyError(key)
            with np.load(self.path) as data:
                self._loaded[key] = data[key]
        return self._loaded[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(Path(path)) as data:
        return {k: data[k] for k in data.files}
