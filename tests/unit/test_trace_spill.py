"""A spilling trace keeps a bounded window in memory and saves exactly what an in-memory one saves."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import LazyTrace, Trace, load_trace, recover_spill, spill_header

COLUMNS = ("t", "x", "u")


def _fill(tr: Trace, rows: range, rng: np.random.Generator) -> None:
    for r in rows:
        tr.put(r, {"t": r * 0.002, "x": float(rng.standard_normal())})
        tr.set(r, "u", float(rng.standard_normal()))


def test_spilled_trace_saves_the_same_bits_as_one_in_memory(tmp_path: Path) -> None:
    plain, spilled = Trace(COLUMNS), Trace(COLUMNS)
    spilled.spill_to(tmp_path / "x.rows", window=64)
    rows = range(1000)
    _fill(plain, rows, np.random.default_rng(3))
    _fill(spilled, rows, np.random.default_rng(3))
    # a jump over never-written rows (a cycle number from the bus) is NaN there, as in memory
    for tr in (plain, spilled):
        tr.put(1500, {"t": 3.0})
    assert spilled._data.shape[0] == 64  # the window, however many rows were written
    assert spilled.length == plain.length == 1501
    plain.save(tmp_path / "plain.npz")
    spilled.save(tmp_path / "spilled.npz")
    a, b = load_trace(tmp_path / "plain.npz"), load_trace(tmp_path / "spilled.npz")
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key
    assert math.isnan(b["x"][1200]) and b["t"][1500] == 3.0


def test_rows_on_disk_read_back_and_late_writes_are_counted(tmp_path: Path) -> None:
    tr = Trace(COLUMNS)
    tr.spill_to(tmp_path / "x.rows", window=16)
    for r in range(100):
        tr.put(r, {"t": float(r)})
    assert tr.get(3, "t") == 3.0  # on disk by now
    assert tr.get(99, "t") == 99.0
    assert math.isnan(tr.get(500, "t"))
    tr.put(2, {"t": -1.0})  # its row is on disk already: refused, counted, not changed
    assert tr.late == 1 and tr.get(2, "t") == 2.0
    np.testing.assert_array_equal(tr.column("t"), np.arange(100.0))


def test_rows_written_before_spilling_are_kept(tmp_path: Path) -> None:
    tr = Trace(COLUMNS)
    for r in range(40):
        tr.put(r, {"t": float(r)})
    tr.spill_to(tmp_path / "x.rows", window=8)
    for r in range(40, 50):
        tr.put(r, {"t": float(r)})
    np.testing.assert_array_equal(tr.column("t"), np.arange(50.0))


def test_trim_and_close(tmp_path: Path) -> None:
    tr = Trace(COLUMNS)
    spill = tmp_path / "x.rows"
    tr.spill_to(spill, window=8)
    for r in range(30):
        tr.put(r, {"t": float(r)})
    tr.set(30, "x", 1.0)  # a last sample with no period: no "t"
    tr.trim("t")
    assert tr.length == 30
    tr.close()
    assert spill.exists()  # never saved: the rows stay on disk
    tr = Trace(COLUMNS)
    tr.spill_to(spill, window=8)
    tr.put(20, {"t": 1.0})
    tr.save(tmp_path / "t.npz")
    tr.close()
    assert not spill.exists()  # saved: the .npz has it all


def test_the_limit_still_refuses_rows_from_the_bus(tmp_path: Path) -> None:
    tr = Trace(COLUMNS, limit=100)
    tr.spill_to(tmp_path / "x.rows", window=8)
    tr.put(0xFFFFFFFF, {"t": 1.0})  # SYNC 0xFFFFFFFF must not make a file of 2^32 rows either
    assert tr.beyond == 1 and tr.length == 0
    assert (tmp_path / "x.rows").stat().st_size == len(spill_header(COLUMNS))  # the header, no row


def test_lazy_trace_loads_only_what_is_asked(tmp_path: Path) -> None:
    tr = Trace(COLUMNS)
    for r in range(10):
        tr.put(r, {"t": float(r), "x": 2.0 * r})
    tr.save(tmp_path / "t.npz")
    lazy = LazyTrace(tmp_path / "t.npz")
    assert set(lazy) == set(COLUMNS) and len(lazy) == 3 and "x" in lazy
    np.testing.assert_array_equal(lazy["x"], 2.0 * np.arange(10))
    assert set(lazy._loaded) == {"x"}


def test_row_writers_on_a_spilled_window_save_what_they_save_in_memory(tmp_path: Path) -> None:
    """The loop's row writers (Trace.writer) on a spilling trace: same bits as in memory, rows past
    the window moved to disk, a row already on disk refused and counted as late, the limit kept."""
    plain, spilled = Trace(COLUMNS, limit=900), Trace(COLUMNS, limit=900)
    spilled.spill_to(tmp_path / "w.rows", window=32)
    rng = np.random.default_rng(5)
    values = rng.standard_normal((1000, 2))
    for tr in (plain, spilled):
        write = tr.writer(("x", "t"))
        for r in range(1000):  # 100 rows past the limit: refused by both
            write(r, float(values[r, 0]), float(values[r, 1]))
    assert spilled._data.shape[0] == 32
    assert plain.beyond == spilled.beyond == 100
    spilled.writer(("x",))(3, 1.0)  # long on disk: refused, and row 3 keeps its value
    assert spilled.late == 1
    plain.save(tmp_path / "plain.npz")
    spilled.save(tmp_path / "spilled.npz")
    a, b = load_trace(tmp_path / "plain.npz"), load_trace(tmp_path / "spilled.npz")
    for c in COLUMNS:
        np.testing.assert_array_equal(a[c], b[c])
    np.testing.assert_array_equal(b["x"], values[:900, 0])


def _killed(tr: Trace) -> None:
    """What a SIGKILL leaves: the file as written so far, no save, no close."""
    assert tr._fd is not None
    os.close(tr._fd)
    tr._fd = None


def test_the_rows_of_a_killed_process_are_recovered_bit_for_bit(tmp_path: Path) -> None:
    plain, spilled = Trace(COLUMNS), Trace(COLUMNS)
    spill = tmp_path / "controller.rows"
    spilled.spill_to(spill, window=64)
    _fill(plain, range(1000), np.random.default_rng(5))
    _fill(spilled, range(1000), np.random.default_rng(5))
    on_disk = spilled._base  # what reached the file; the window in memory dies with the process
    assert 0 < on_disk < 1000
    _killed(spilled)
    with open(spill, "ab") as f:
        f.write(b"\x00" * 12)  # a row the kill cut short
    npz, n = recover_spill(spill)
    assert npz == tmp_path / "controller.npz" and n == on_disk and not spill.exists()
    got = load_trace(npz)
    assert tuple(got) == COLUMNS
    for c in COLUMNS:
        assert got[c].tobytes() == plain.column(c)[:on_disk].tobytes(), c


def test_recovery_leaves_no_file_where_there_was_nothing_to_recover(tmp_path: Path) -> None:
    short = Trace(COLUMNS)
    short.spill_to(tmp_path / "a.rows", window=64)
    _fill(short, range(10), np.random.default_rng(1))  # all still in the window
    _killed(short)
    assert recover_spill(tmp_path / "a.rows") == (None, 0)
    assert not (tmp_path / "a.rows").exists() and not (tmp_path / "a.npz").exists()
    saved = Trace(COLUMNS)
    saved.spill_to(tmp_path / "b.rows", window=8)
    _fill(saved, range(100), np.random.default_rng(1))
    saved.save(tmp_path / "b.npz")  # saved, then killed before close: the .npz is the whole trace
    before = (tmp_path / "b.npz").read_bytes()
    _killed(saved)
    assert recover_spill(tmp_path / "b.rows") == (None, 0)
    assert not (tmp_path / "b.rows").exists() and (tmp_path / "b.npz").read_bytes() == before


def test_a_file_that_is_not_a_spill_file_is_left_alone(tmp_path: Path) -> None:
    other = tmp_path / "notes.rows"
    other.write_bytes(b"something else\n")
    with pytest.raises(ValueError, match="not a trace spill file"):
        recover_spill(other)
    assert other.read_bytes() == b"something else\n"
