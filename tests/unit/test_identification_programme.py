"""The identification programme: its laws keep the axis inside the safety envelope, its timing holds."""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from pathlib import Path

import pytest

from controller.identification.laws import ABORT_TORQUE, ABORT_TRAVEL, Ramps, Relay, Sequence, Staircase, Steps
from controller.identification.programme import feed_forward, plan, stages
from controller.identification.settings import read_settings
from controller.laws.base import Measurement
from controller.laws.registry import build_law
from hil.config import ConfigError, Section
from hil.run.toml_out import dumps

ROOT = Path(__file__).resolve().parents[2]
SAFE = dict(travel=(-0.1, 0.1), torque_ceiling=5.0, lookahead=0.05)


def test_leaving_the_travel_aborts_to_zero_torque_for_good() -> None:
    law = Steps(1e-3, [0.0], [2.0], **SAFE)
    assert law.update(0, Measurement(0.0, 0.0, 0.0)) == 2.0
    # at 0.09 m moving at 0.3 m/s: 0.05 s on it would be at 0.105, beyond the travel
    assert law.update(0, Measurement(0.001, 0.09, 0.3)) == 0.0
    assert law.aborted == ABORT_TRAVEL
    assert law.update(0, Measurement(0.002, 0.0, 0.0)) == 0.0  # latched, even back inside


def test_a_command_above_the_ceiling_aborts_instead_of_being_sent() -> None:
    law = Steps(1e-3, [0.0, 0.5], [1.0, 6.0], **SAFE)
    assert law.update(0, Measurement(0.0, 0.0, 0.0)) == 1.0
    assert law.update(0, Measurement(0.5, 0.0, 0.0)) == 0.0
    assert law.aborted == ABORT_TORQUE


def test_relay_reverses_past_the_speed_and_brakes_to_rest() -> None:
    law = Relay(1e-3, [3.0], speed=0.2, level_duration=1.0, **SAFE)
    assert law.update(0, Measurement(0.0, 0.0, 0.1)) == 3.0
    assert law.update(0, Measurement(0.1, 0.0, 0.21)) == -3.0
    assert law.update(0, Measurement(0.2, 0.0, 0.0)) == -3.0
    assert law.update(0, Measurement(0.3, 0.0, -0.21)) == 3.0
    assert law.update(0, Measurement(1.0, 0.0, -0.1)) == 3.0  # braking against the motion
    assert law.update(0, Measurement(1.1, 0.0, 0.0)) == 0.0  # stopped
    assert law.update(0, Measurement(1.2, 0.0, -0.05)) == 0.0


def test_ramp_stops_at_breakaway() -> None:
    law = Ramps(1e-3, [0.0], [10.0], ramp_limit=3.0, breakaway_velocity=1e-3, **SAFE)
    assert law.update(0, Measurement(0.1, 0.0, 0.0)) == pytest.approx(1.0)
    assert law.update(0, Measurement(0.101, 0.0, 2e-3)) == 0.0
    assert law.signals()["breakaway"] == pytest.approx(1.0)
    assert law.update(0, Measurement(0.2, 0.0, 0.0)) == 0.0


def test_sequence_gives_each_part_its_own_time_and_propagates_an_abort() -> None:
    seq = Sequence(1e-3, [Steps(1e-3, [0.0], [1.0], **SAFE), Steps(1e-3, [0.0, 0.1], [0.5, 9.0], **SAFE)], [0.0, 1.0])
    assert seq.update(0, Measurement(0.5, 0.0, 0.0)) == 1.0
    assert seq.update(0, Measurement(1.05, 0.0, 0.0)) == 0.5
    assert seq.update(0, Measurement(1.1, 0.0, 0.0)) == 0.0  # 9 N > ceiling
    assert seq.aborted == ABORT_TORQUE
    assert seq.update(0, Measurement(1.2, 0.0, 0.0)) == 0.0


def _settings():
    raw = tomllib.loads((ROOT / "scenarios" / "identify.toml").read_text())
    return raw, read_settings(raw["identify"])


def test_the_stage_laws_build_from_their_tables_and_survive_toml() -> None:
    _, st = _settings()
    for stage in stages(plan(st, 1e-3, inertia=1.0, breakaway_force=1.4), 1e-3):
        table = tomllib.loads(dumps({"controller": stage.law}))["controller"]
        law = build_law(Section(table, "controller"), 1e-3)
        assert isinstance(law, Sequence)
        # every experiment starts on a whole period, in order, inside the stage
        assert stage.offsets[0] == 0 and all(b > a for a, b in itertools.pairwise(stage.offsets))
        assert stage.periods * 1e-3 >= sum(e.duration for e in stage.experiments) - 1e-9


def test_the_staircase_adds_stage_ones_coulomb_force_in_the_reference_direction() -> None:
    """u = PI(target - v) + friction sgn(target): at a reversal the feed-forward jumps by 2 friction at
    once, the integrator need not wind through it (a slow realtime loop left a direction stuck)."""
    with_ff = Staircase(1e-3, [0.0, 1.0, 2.0], [0.1, 0.1, -0.1], K=10.0, Ti=1.0, friction=0.8, **SAFE)
    without = Staircase(1e-3, [0.0, 1.0, 2.0], [0.1, 0.1, -0.1], K=10.0, Ti=1.0, **SAFE)
    for t, sign in ((0.0, 1.0), (1.9, -1.0)):  # 1.9 s: past the reversal at 1.5 s
        m = Measurement(t, 0.0, 0.05)
        assert with_ff.update(0, m) - without.update(0, m) == pytest.approx(0.8 * sign)
    _, st = _settings()
    (stair,) = [e for e in plan(st, 1e-3, inertia=1.0, friction=0.9) if e.name == "staircase"]
    assert stair.law["friction"] == 0.9 and "feed-forward 0.9 sgn v" in stair.notes[0]
    # the relay's Coulomb force, kept between zero and the smallest break-away force
    assert (feed_forward(1.0, 1.4), feed_forward(2.0, 1.4), feed_forward(-0.3, 1.4)) == (1.0, 1.4, 0.0)
    assert feed_forward(math.nan, 1.4) == 0.0


def test_timing_does_not_depend_on_what_stage_one_measured() -> None:
    _, st = _settings()
    a = stages(plan(st, 1e-3, inertia=1.0, breakaway_force=1.4), 1e-3)
    b = stages(plan(st, 1e-3, inertia=3.0, breakaway_force=0.2), 1e-3)
    assert [s.offsets for s in a] == [s.offsets for s in b] and [s.periods for s in a] == [s.periods for s in b]


def test_staircase_speeds_are_log_spaced_in_both_directions() -> None:
    _, st = _settings()
    (stair,) = [e for e in plan(st, 1e-3, inertia=1.0) if e.name == "staircase"]
    speeds = [p.speed for p in stair.plateaus]
    pos = [s for s in speeds if s > 0]
    assert [-s for s in pos] == [s for s in speeds if s < 0]
    ratios = [b / a for a, b in itertools.pairwise(pos)]
    assert (
        max(ratios) == pytest.approx(min(ratios)) and pos[0] == st.speeds[1] and pos[-1] == pytest.approx(st.speeds[0])
    )
    assert stair.law["K"] == pytest.approx(1.0 / 1e-3)  # dead-beat for the identified inertia
    (slow,) = [e for e in plan(st, 1e-3, inertia=1.0, delay=1) if e.name == "staircase"]
    assert slow.law["K"] == pytest.approx(0.25 / 1e-3)  # a period of transport delay: a quarter of it


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("travel", [0.1, -0.1], "identify.travel: expected [lo, hi] with lo < hi"),
        ("torque_ceiling", -1.0, "identify.torque_ceiling: must be > 0"),
        ("step_torques", [3.0, 9.0], "identify.step_torques[1]: must not exceed torque_ceiling"),
        ("presliding_fractions", [0.5, 1.2], "identify.presliding_fractions[1]: must be < 1"),
        ("speedz", 1.0, "unknown key(s): identify.speedz"),
    ],
)
def test_bad_settings_name_the_key(key: str, value, message: str) -> None:
    raw, _ = _settings()
    with pytest.raises(ConfigError, match=re.escape(message)):
        read_settings({**raw["identify"], key: value})


def test_missing_identify_table_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"no \[identify\] table"):
        read_settings(None)


def test_toml_writer_round_trips_every_scenario_file() -> None:
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        raw = tomllib.loads(path.read_text())
        assert tomllib.loads(dumps(raw)) == raw, path.name
    odd = {"a": {"b c": [1, 2.5, math.inf], "s": 'q"\\\nü', "t": [{"x": 1}, {"y": {"z": True}}]}}
    assert tomllib.loads(dumps(odd)) == odd


@pytest.mark.parametrize("delay", [0, 1, 2, 3, 4])
def test_the_staircase_gain_is_critically_damped_for_its_delay(delay: int) -> None:
    """z^d (z - 1) + g: a double root at d / (d + 1) (no overshoot, the fastest such loop), every root
    inside the unit circle; dead-beat without delay, a quarter with one period (CiA 402 in lockstep)."""
    import numpy as np

    from controller.identification.programme import loop_gain

    g = loop_gain(delay)
    coeffs = [1.0, -1.0] + [0.0] * (delay - 1) + [g] if delay else [1.0, g - 1.0]
    z0 = delay / (delay + 1)
    assert np.polyval(coeffs, z0) == pytest.approx(0.0, abs=1e-12)
    if delay:  # without delay the one root sits at 0: dead-beat
        assert np.polyval(np.polyder(coeffs), z0) == pytest.approx(0.0, abs=1e-12)
    assert max(abs(np.roots(coeffs))) < 1.0
    assert (loop_gain(0), loop_gain(1)) == (1.0, 0.25)


def test_realtime_designs_the_staircase_for_the_wall_clock_delay() -> None:
    from hil.run.identify import loop_delay
    from hil.wire.profile import Clocking

    # offline and lockstep: as before (dead-beat; one period through CiA 402)
    assert [loop_delay(c, "lockstep") for c in Clocking] == [1 if c == Clocking.SYNC_PDO else 0 for c in Clocking]
    assert loop_delay(Clocking.SYNC_ECHO, "offline") == 0
    assert loop_delay(Clocking.SYNC_ECHO, "realtime") == 1  # canhil
    assert loop_delay(Clocking.POLL, "realtime") == 2 and loop_delay(Clocking.SYNC_PDO, "realtime") == 3
