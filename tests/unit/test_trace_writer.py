"""Trace.writer: the loop's positional row writes store exactly what put() of the same dict stores."""

from __future__ import annotations

import pickle

import numpy as np

from hil.log.trace import Trace
from hil.wire.frames import DriveState

COLUMNS = ("t", "x", "v", "flag")


def test_writer_stores_what_put_stores() -> None:
    a, b = Trace(COLUMNS, capacity=4), Trace(COLUMNS, capacity=4)
    write = b.writer(("v", "t"))
    for row in range(10):  # past the capacity: both grow
        a.put(row, {"v": row * 0.5, "t": float(row)})
        write(row, row * 0.5, float(row))
    b.writer(("flag",))(3, True)
    a.put(3, {"flag": True})
    assert a.length == b.length == 10
    for c in COLUMNS:
        np.testing.assert_array_equal(a.column(c), b.column(c))
    assert np.isnan(b.column("x")).all()  # never written


def test_writer_refuses_rows_outside_the_limit_like_put() -> None:
    tr = Trace(COLUMNS, capacity=2, limit=5)
    write = tr.writer(("x",))
    write(4, 1.0)
    write(5, 2.0)
    write(0xFFFFFFFF, 3.0)  # a cycle number from the bus: no allocation of 4e9 rows
    assert tr.beyond == 2
    assert tr.length == 5
    assert tr.get(4, "x") == 1.0


def test_trace_pickles_and_its_writers_follow_growth() -> None:
    tr = Trace(COLUMNS, capacity=1)
    write = tr.writer(("t",))
    write(0, 1.0)
    write(100, 2.0)  # grows: the writer must store into the new array
    assert tr.get(100, "t") == 2.0
    back = pickle.loads(pickle.dumps(tr))
    back.writer(("t",))(101, 3.0)
    assert back.get(0, "t") == 1.0 and back.get(101, "t") == 3.0


def test_a_trace_with_writers_is_freed_with_its_owner_not_at_the_next_cyclic_gc() -> None:
    """A writer is a compiled function; left in its own globals it made a reference cycle that kept its
    trace (a run's rows) alive until the cyclic GC: a process serving variant after variant, or the
    fuzz benchmark starting thousands of runs, held dozens of dead traces at a time."""
    import gc
    import weakref

    from hil.log.trace import Trace

    was = gc.isenabled()
    gc.disable()
    try:
        tr = Trace(("t", "x"), capacity=1000)
        write = tr.writer(("t", "x"))
        write(3, 1.0, 2.0)
        assert tr.get(3, "x") == 2.0
        alive = weakref.ref(tr)
        del tr, write
        assert alive() is None, "the trace outlived every reference to it"
    finally:
        if was:
            gc.enable()


def test_adjacent_columns_stored_in_one_piece_keep_every_bit() -> None:
    """A run of adjacent columns goes in with one struct.pack_into: the same float64 bits as put() stores
    one by one (negative zero, a NaN payload, the largest and smallest numbers, ints, bools, an IntEnum),
    around and between columns the writer leaves alone."""
    columns = tuple(f"c{i}" for i in range(9))
    a, b = Trace(columns, capacity=2), Trace(columns, capacity=2)
    order = ("c1", "c2", "c3", "c4", "c6", "c0", "c7", "c8")  # runs c1..c4, c6, c0, c7..c8
    write = b.writer(order)
    payload_nan = np.frombuffer(bytes.fromhex("0100000000f8ff7f"), dtype=np.float64)[0]
    values = (-0.0, float(payload_nan), 1.7976931348623157e308, 5e-324, 3, True, DriveState.FAULT, -1.5)
    for row in range(5):
        a.put(row, dict(zip(order, values, strict=True)))
        write(row, *values)
    for c in columns:
        assert a.column(c).tobytes() == b.column(c).tobytes(), c
    assert np.isnan(b.column("c5")).all()  # between the runs: never written


def _same(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Equal bit for bit (NaN where both are NaN)."""
    return np.array(a, dtype=np.float64).tobytes() == np.array(b, dtype=np.float64).tobytes()


def test_reader_reads_what_get_reads_in_memory_on_disk_and_beyond(tmp_path) -> None:  # type: ignore[no-untyped-def]
    tr = Trace(COLUMNS, capacity=4)
    tr.spill_to(tmp_path / "t.rows", window=8)
    write = tr.writer(COLUMNS)
    for row in range(40):  # most rows go to disk
        if row % 5:
            write(row, row * 0.25, -row / 3, row / 7, float(row % 2))
    read = tr.reader(("v", "t"))
    for row in range(-2, 60):
        assert _same(read(row), (tr.get(row, "v"), tr.get(row, "t"))), row
    assert tr.reader(("flag",))(39) == (1.0,)
    assert tr.reader(())(3) == ()


def test_layout_row_reader_is_row_values_side_by_side() -> None:
    from hil.log.layout import controller_layout, plant_layout, row_reader, row_values
    from plant_emulator.node import PLANT_COLUMNS

    timing = Trace(("wake_late_us", "rtt_us", "cmd_to_fb_us", "overrun"), capacity=8)
    ctrl = Trace(("reference", "position", "velocity", "command", "applied", "law_p", "law_i"), capacity=8)
    plant = Trace(PLANT_COLUMNS, capacity=8)
    rng = np.random.default_rng(3)
    for tr in (timing, ctrl, plant):
        for row in range(6):
            tr.put(row, {c: float(rng.normal()) for c in tr.columns if rng.random() < 0.8})
    cases = [
        (controller_layout(("p", "i")), ctrl, timing),
        (controller_layout(("p", "i"), realtime=True), ctrl, timing),
        (controller_layout((), realtime=True), ctrl, None),  # no timing trace: NaN; no law signal: 0
        (plant_layout(), plant, None),
    ]
    for layout, tr, tm in cases:
        read = row_reader(layout, tr, tm)
        for row in range(8):
            flat = tuple(x for group in row_values(layout, tr, row, tm) for x in group)
            assert _same(read(row), flat), (layout, row)
