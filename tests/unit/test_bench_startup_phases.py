"""The start-up benchmark's per-variant phases: each is the time from the mark before it to its own
mark, summed over the variants (the figures belong to the benchmark; this checks only the arithmetic)."""

from __future__ import annotations

import random

from bench.bench_startup import VARIANT_PHASES, VARIANT_START, phases

ORDER = [VARIANT_START, *VARIANT_PHASES]  # the controller's marks of one variant, in order


def _variant(t0: float, rng: random.Random) -> list[dict]:
    t, marks = t0, []
    for what in ORDER:
        t += rng.uniform(0.01, 1.0)
        marks.append({"role": "controller", "what": what, "t": t, "pid": 1})
    return marks


def test_each_variant_phase_is_the_sum_over_variants_of_the_span_from_the_mark_before() -> None:
    rng = random.Random(3)
    first, second = _variant(0.0, rng), _variant(10.0, rng)
    got = dict(phases(first + second, 30.0))
    for what, (since, name) in VARIANT_PHASES.items():
        expected = sum(
            next(m["t"] for m in v if m["what"] == what) - next(m["t"] for m in v if m["what"] == since)
            for v in (first, second)
        )
        assert got[name] == expected, name


def test_a_mark_whose_phase_never_started_counts_nothing() -> None:
    rng = random.Random(4)
    marks = [m for m in _variant(0.0, rng) if m["what"] != "running"]  # the set-up mark went missing
    got = dict(phases(marks, 10.0))
    after = [name for what, (since, name) in VARIANT_PHASES.items() if ORDER.index(what) > ORDER.index("running")]
    assert VARIANT_PHASES["building"][1] in got
    assert not any(name in got for name in after)  # no phase runs from a mark that was never seen
