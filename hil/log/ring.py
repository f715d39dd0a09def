"""The shared ring between a loop process and its logging process (hil.log.log_process), and the
pipe messages between them: numpy only, so the loop side imports nothing of Rerun for it.

The ring is a file in /dev/shm (memory) mapped by both sides, then unlinked: a header (rows
written by the loop side, rows shipped by the logging side), a cycle column and a (rows, width)
float64 array per group.  Row r lives at r % rows; the loop side stores the row, then the
written-count (a reader never sees half a row), and waits only if the logging side is a whole
ring behind.  Messages: length-prefixed pickles over a pipe.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

LEN = struct.Struct("<I")
_HEADER = 8  # int64 slots: [0] rows written (loop side), [1] rows shipped (this side)
RING_ROWS = 1 << 15  # 32 s at 1 kHz: the loop never waits for a logger that is merely busy
MAX_SEND_ROWS = 8192  # rows per send_columns (a chunk); the file is compacted at merge anyway


class Ring:
    """Rows of one recorder in a shared file: a cycle column and a (rows, width) array per group."""

    def __init__(self, path: Path, widths: Mapping[str, int], rows: int, create: bool) -> None:
        self.rows = rows
        size = 8 * (_HEADER + rows + rows * sum(widths.values()))
        with open(path, "w+b" if create else "r+b") as f:
            if create:
                f.truncate(size)
            self._mm = mmap.mmap(f.fileno(), size)
        buf = memoryview(self._mm)
        self.header = np.frombuffer(buf, np.int64, _HEADER, 0)
        off = 8 * _HEADER
        self.cycles = np.frombuffer(buf, np.int64, rows, off)
        off += 8 * rows
        self.values: dict[str, np.ndarray] = {}
        for key, w in widths.items():
            self.values[key] = np.frombuffer(buf, np.float64, rows * w, off).reshape(rows, w)
            off += 8 * rows * w
        del buf

    def take(self, start: int, stop: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Copies of rows [start, stop) (stop - start <= rows), unwrapped."""
        idx = np.arange(start, stop) % self.rows
        return self.cycles[idx], {k: v[idx] for k, v in self.values.items()}

    def close(self) -> None:
        self.header = self.cycles = None  # type: ignore[assignment]
        self.values = {}
        with contextlib.suppress(BufferError):  # a view still alive: the mapping goes with the process
            self._mm.close()


def ring_file(role: str) -> Path:
    """A fresh file for a ring: in /dev/shm where there is one (memory, never the disk)."""
    import tempfile

    where = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
    fd, name = tempfile.mkstemp(prefix=f"canhil-rec-{role}-", suffix=".ring", dir=where)
    os.close(fd)
    return Path(name)


def send_message(fd: int, msg: object) -> None:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    payload = LEN.pack(len(data)) + data
    view = memoryview(payload)
    while view:
        view = view[os.write(fd, view) :]


def read_exact(f: BinaryIO, n: int) -> bytes:
    data = f.read(n)
    if data is None or len(data) < n:
        raise EOFError
    return data


def messages(buf: bytearray) -> list[tuple[Any, ...]]:
    out = []
    while len(buf) >= LEN.size:
        (n,) = LEN.unpack_from(buf)
        if len(buf) < LEN.size + n:
            break
        out.append(pickle.loads(bytes(buf[LEN.size : LEN.size + n])))
        del buf[: LEN.size + n]
    return out


def unlink_quietly(path: Path) -> None:
    """Both sides have the ring mapped: the name is no longer needed (nothing is left behind)."""
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
