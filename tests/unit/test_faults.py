"""Fault injection (hil.bus.faults): the spec parses with clear errors, faults are what they say, seeded."""

from __future__ import annotations

import math
from collections.abc import Iterator

import can
import pytest

from hil.bus.faults import FaultInjector, FaultSpec, FaultSpecError, FaultyBus


def msg(i: int, data: bytes | None = None) -> can.Message:
    return can.Message(
        arbitration_id=0x100, is_extended_id=False, data=data if data is not None else i.to_bytes(4, "little")
    )


def test_the_issue_example_parses() -> None:
    s = FaultSpec.parse(
        "drop=0.01,delay=2ms,jitter=1ms,duplicate=0.001,corrupt=0.001,burst=5@0.0005,busoff=3s@20s,seed=7"
    )
    assert (s.drop, s.delay, s.jitter, s.duplicate, s.corrupt) == (0.01, 0.002, 0.001, 0.001, 0.001)
    assert (s.burst_len, s.burst_p, s.busoff_for, s.busoff_at, s.seed, s.on) == (5, 0.0005, 3.0, 20.0, 7, "tx")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("drop=2", "drop=2: expected a probability between 0 and 1"),
        ("drop=x", "drop=x: expected a probability"),
        ("delay=2", "delay: '2' needs a unit"),
        ("delay=fast ms", "not a duration"),
        ("burst=5", "burst=5: expected N@P"),
        ("burst=0@0.1", "length '0' must be an integer >= 1"),
        ("burst=\u00b2@0.1", "length '\u00b2' must be an integer >= 1"),
        ("busoff=3s", "busoff=3s: expected D@T"),
        ("dorp=0.1", "unknown key 'dorp'"),
        ("drop", "'drop': expected key=value"),
        ("drop=0.1,drop=0.2", "drop given twice"),
        ("on=sideways", "on=sideways: expected tx, rx or both"),
        ("seed=abc", "seed=abc: expected an integer"),
    ],
)
def test_bad_specs_name_key_and_value(text: str, needle: str) -> None:
    with pytest.raises(FaultSpecError, match=None) as info:
        FaultSpec.parse(text)
    assert needle in str(info.value) and str(info.value).startswith("--faults:")


def run(spec: str, n: int = 20_000) -> tuple[FaultInjector, list[list[tuple[float, can.Message]]]]:
    inj = FaultInjector(FaultSpec.parse(spec))
    return inj, [inj.plan(msg(i), 100.0) for i in range(n)]


def within(count: int, n: int, p: float) -> bool:
    """A binomial count within 5 standard deviations of n p."""
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_drop_loses_the_given_share_and_nothing_else() -> None:
    inj, plans = run("drop=0.05,seed=1")
    lost = sum(1 for p in plans if not p)
    assert within(lost, len(plans), 0.05) and lost == inj.counts["dropped"]
    assert all(p == [] or (len(p) == 1 and p[0][0] == 100.0) for p in plans)  # no delay asked: none


def test_same_seed_same_faults_other_seed_other_faults() -> None:
    _, a = run("drop=0.1,duplicate=0.1,flip=0.1,jitter=1ms,seed=3", 2000)
    _, b = run("drop=0.1,duplicate=0.1,flip=0.1,jitter=1ms,seed=3", 2000)
    _, c = run("drop=0.1,duplicate=0.1,flip=0.1,jitter=1ms,seed=4", 2000)
    key = lambda plans: [[(t, bytes(m.data)) for t, m in p] for p in plans]  # noqa: E731
    assert key(a) == key(b) and key(a) != key(c)


def test_bursts_lose_exactly_n_frames_in_a_row() -> None:
    inj, plans = run("burst=5@0.01,seed=2")
    lost = [not p for p in plans]
    runs, length = [], 0
    for x in [*lost, False]:
        if x:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    assert runs and all(r % 5 == 0 for r in runs)  # bursts back to back merge, never shorter
    assert sum(runs) == inj.counts["burst_dropped"] == 5 * inj.counts["bursts"]


def test_duplicate_delivers_the_same_frame_twice() -> None:
    inj, plans = run("duplicate=0.02,seed=5")
    twice = [p for p in plans if len(p) == 2]
    assert within(len(twice), len(plans), 0.02) and len(twice) == inj.counts["duplicated"]
    assert all(p[0][1] is p[1][1] for p in twice)


def test_corrupt_is_an_error_frame_then_the_retransmitted_frame() -> None:
    inj, plans = run("corrupt=0.02,seed=6")
    hit = [p for p in plans if len(p) == 2]
    assert hit and len(hit) == inj.counts["corrupted"]
    for (t0, err), (t1, frame) in hit:
        assert err.is_error_frame and not frame.is_error_frame and t0 <= t1


def test_flip_changes_exactly_one_bit() -> None:
    inj = FaultInjector(FaultSpec.parse("flip=1,seed=8"))
    for i in range(500):
        original = bytes([i & 0xFF, 0x55, 0xAA, 0, 0xFF, 1, 2, 3])
        ((_, out),) = inj.plan(msg(i, original), 0.0)
        diff = int.from_bytes(original, "little") ^ int.from_bytes(bytes(out.data), "little")
        assert diff and diff & (diff - 1) == 0
    ((_, empty),) = inj.plan(msg(0, b""), 0.0)
    assert bytes(empty.data) == b""  # nothing to flip


def test_delay_and_jitter_bound_the_arrival() -> None:
    _, plans = run("delay=2ms,jitter=1ms,seed=9", 5000)
    dues = [p[0][0] - 100.0 for p in plans]
    assert min(dues) >= 0.002 and max(dues) <= 0.003 + 1e-12
    assert max(dues) - min(dues) > 0.0009  # the jitter spans its range


@pytest.fixture
def pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    a = can.Bus(interface="virtual", channel="faults-test", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="faults-test", receive_own_messages=False)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_wrapper_over_a_real_python_can_bus_both_sides(pair) -> None:
    a, b = pair
    tx = FaultyBus(a, FaultSpec.parse("drop=1"))
    tx.send(msg(1))
    assert b.recv(0.05) is None and tx.counts["tx"]["dropped"] == 1
    rx = FaultyBus(b, FaultSpec.parse("on=rx,duplicate=1"))
    a2 = tx.inner
    a2.send(msg(2))
    got = [rx.recv(0.2), rx.recv(0.2)]
    assert [int.from_bytes(m.data, "little") for m in got] == [2, 2] and rx.counts["rx"]["duplicated"] == 1
    tx.shutdown()
    rx.shutdown()


def test_bus_off_silences_both_directions_for_its_duration(pair) -> None:
    a, b = pair
    bus = FaultyBus(a, FaultSpec.parse("busoff=3s@20s"))
    t0 = bus._opened
    assert not bus.bus_off(t0 + 19.999) and bus.bus_off(t0 + 20.0) and bus.bus_off(t0 + 22.999)
    assert not bus.bus_off(t0 + 23.0)
    bus._opened -= 21.0  # 21 s into the run: off
    bus.send(msg(1))
    assert b.recv(0.05) is None
    b.send(msg(2))
    assert bus.recv(0.05) is None
    assert bus.counts["tx"]["busoff_dropped"] == 1 and bus.counts["rx"]["busoff_dropped"] == 1
    bus._opened -= 5.0  # 26 s: back on the bus
    bus.send(msg(3))
    assert int.from_bytes(b.recv(0.5).data, "little") == 3
    bus.shutdown()


def test_delayed_frames_arrive_in_due_order(pair) -> None:
    a, b = pair
    bus = FaultyBus(a, FaultSpec.parse("delay=5ms,jitter=20ms,seed=1"))
    inj = FaultInjector(FaultSpec.parse("delay=5ms,jitter=20ms,seed=1"))
    expected = sorted(range(20), key=lambda i: (inj.plan(msg(i), 0.0)[0][0], i))
    for i in range(20):
        bus.send(msg(i))
    got = [int.from_bytes(b.recv(1.0).data, "little") for _ in range(20)]
    # the sender thread sends each frame at its due time: the order is the order of due times, up to
    # frames whose due times lie closer together than the scheduler's resolution
    assert sorted(got) == list(range(20))
    assert sum(g == e for g, e in zip(got, expected, strict=True)) >= 10
    bus.shutdown()
