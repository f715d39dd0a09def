"""Issue 10: ``bus.log`` of a two-process ``hil run`` on unixcan is the bus in one order, every frame kept.

Before the wire lock and the tap, the logger was an ordinary member: at 1 kHz its 10-frame socket queue
overflowed into the senders' backlogs, which handed frames over late and interleaved, so timestamps ran
backwards and drive answers were logged before the SYNC they answer.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.log.bus_order import check_bus_log
from hil.process.runtime import read_json
from tests.rigutil import SCENARIOS, hil

pytestmark = pytest.mark.bus


def _run(tmp_path: Path, bus: str, mode: str, seconds: str, check: bool = True) -> tuple[dict, Path]:
    out = tmp_path / mode
    hil(
        "run",
        str(SCENARIOS / "bench_1khz.toml"),
        "--mode",
        mode,
        "--duration",
        seconds,
        "--rerun",
        "off",
        "--bus",
        bus,
        "--out",
        str(out),
        check=check,
    )
    return read_json(out / "summary.json"), out / "bus.log"


def _sent(summary: dict) -> int:
    """Frames both nodes handed to the bus (nobody else is on a private channel)."""
    (variant,) = summary["variants"]
    return sum(variant[role]["bus_counters"]["sent"] for role in ("controller", "plant"))


def test_lockstep_bus_log_on_unixcan_is_in_bus_order_and_complete(tmp_path: Path, private_bus: str) -> None:
    summary, log = _run(tmp_path, private_bus, "lockstep", "3")
    bus_log = summary["bus_log"]
    order = check_bus_log(log, lost=bus_log["lost"])
    assert order.backwards == 0, order.summary()
    assert order.sync_overtakes == 0 and order.unanswered == 0 and order.orphan_answers == 0, order.summary()
    assert order.in_order and not order.bad_lines
    # complete: every frame either node sent is in the log, every SYNC (one per period and the
    # final one) among them, and the logger reports no loss
    (variant,) = summary["variants"]
    assert order.frames == _sent(summary) == bus_log["frames"]
    assert order.syncs == variant["controller"]["cycles_done"] + 1 == 3001
    assert order.sync_repeats == variant["controller"]["periods_reopened"]
    assert order.sync_gaps == 0 and order.lost == 0


def test_realtime_bus_log_on_unixcan_never_runs_backwards_and_loses_nothing(tmp_path: Path, private_bus: str) -> None:
    """Realtime: a drive answer after the next SYNC is something the bus really did when the answer
    came after its deadline, and then the controller counted an overrun; timestamps that fall,
    answers before their SYNC, or lost frames never are."""
    # a loaded machine may fail the run itself (overruns, a watchdog trip): the log must still hold
    summary, log = _run(tmp_path, private_bus, "realtime", "2", check=False)
    order = check_bus_log(log, lost=summary["bus_log"]["lost"])
    assert order.backwards == 0 and order.orphan_answers == 0, order.summary()
    (variant,) = summary["variants"]
    assert order.sync_overtakes <= variant["controller"]["overruns"], order.summary()
    # (SYNC gaps are periods the controller skipped after an overrun: real, not a logging artefact)
    assert order.lost == 0 and order.frames == _sent(summary) == summary["bus_log"]["frames"]
