"""The rig benchmark's verdicts follow issue 10's targets, ratios to the echo pair of the same round
(the figures themselves belong to the benchmark; this checks only the arithmetic of the verdicts)."""

from __future__ import annotations

import math

from bench.bench_rig import Row, must_hold, pair_knobs, ratio
from hil.process.realtime import Knobs


def _verdicts(users: Row, lock_off: Row | None = None, lock_rec: Row | None = None) -> list[bool | None]:
    floor = Row("pair", overruns=10, cycles=60000, rtt_p50=100.0, rtt_p99=300.0)
    return [ok for _, ok in must_hold(floor, users, lock_off, lock_rec)]


def test_realtime_targets_are_one_and_a_half_times_the_pair_and_no_loss() -> None:
    at_limit = Row("rig", overruns=15, cycles=60000, rtt_p50=200.0, rtt_p99=450.0, lost=0)
    assert _verdicts(at_limit) == [True, True, True]
    over = Row("rig", overruns=16, cycles=60000, rtt_p50=200.0, rtt_p99=451.0, lost=1)
    assert _verdicts(over) == [False, False, False]


def test_a_loss_seen_only_by_the_order_check_fails_and_unknown_is_not_a_pass() -> None:
    assert _verdicts(Row("rig", 0, 60000, 1.0, 1.0, lost=0, order_lost=2))[2] is False
    assert _verdicts(Row("rig", 0, 60000, 1.0, 1.0))[2] is None  # no bus log figures at all
    assert _verdicts(Row("rig", math.nan, 0))[:2] == [None, None]  # a run that produced nothing


def test_a_pair_without_overruns_still_allows_one() -> None:
    floor = Row("pair", overruns=0, cycles=60000, rtt_p50=100.0, rtt_p99=300.0)
    (first, _), *_ = must_hold(floor, Row("rig", overruns=1, cycles=60000, rtt_p99=1.0, lost=0), None, None)
    assert "<= 1.5 x pair's 0" in first
    assert must_hold(floor, Row("rig", overruns=1, rtt_p99=1.0, lost=0), None, None)[0][1] is True
    assert must_hold(floor, Row("rig", overruns=2, rtt_p99=1.0, lost=0), None, None)[0][1] is False


def test_lockstep_targets() -> None:
    rig = Row("rig", 0, 1, 1.0, 1.0, lost=0)
    off = Row("off", wall_s=10.0)
    assert _verdicts(rig, off, Row("rec", rtt_p50=130.0, wall_s=12.0))[3:] == [True, True]
    assert _verdicts(rig, off, Row("rec", rtt_p50=131.0, wall_s=12.1))[3:] == [False, False]


def test_ratio_and_the_pairs_roles() -> None:
    assert ratio(3.0, 2.0).strip() == "1.50" and ratio(1.0, 0.0).strip() == "-"
    k = pair_knobs(Knobs(rt_priority=5, cpu="controller=0,plant=0"))
    assert (k.rt_priority, k.cpu) == (5, "master=0,echo=0") and set(k.cpus) == {"master", "echo"}
