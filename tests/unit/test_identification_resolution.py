"""What a coarse feedback field lets the programme identify: quanta from the profile, slope velocity."""

from __future__ import annotations

import math

import cantools
import numpy as np
import pytest

from controller.identification.fit_data import Series
from controller.identification.fit_static import plateau_means
from controller.identification.programme import Plateau, staircase
from controller.identification.resolution import (
    Quanta,
    presliding_unresolved,
    slope,
    slope_is_finer,
    slowest_resolvable_speed,
    stribeck_unpinned,
)
from controller.identification.settings import read_settings
from hil.wire.profile import ProfileSettings, get_profile
from hil.wire.profiles.mit import DBC as MIT_DBC


def test_mit_quanta_are_the_dbc_scaling_of_the_reply() -> None:
    """The MIT master's quanta (from its ranges) are the factors of the reply's signals in the DBC."""
    db = cantools.database.load_file(MIT_DBC)
    assert isinstance(db, cantools.database.can.Database)
    reply = db.get_message_by_name("Reply")
    q = get_profile("mit").make_master(ProfileSettings()).feedback_quanta(1e7)
    assert q.position == pytest.approx(reply.get_signal_by_name("Position").scale)
    assert q.velocity == pytest.approx(reply.get_signal_by_name("Velocity").scale)
    assert q.torque == pytest.approx(reply.get_signal_by_name("Torque").scale)
    assert q.position_range == (-12.5, 12.5)


def test_narrower_mit_ranges_give_finer_quanta_and_a_fine_encoder_keeps_its_count() -> None:
    narrow = get_profile("mit").make_master(ProfileSettings(options={"p_max": 1.25, "v_max": 5.0}))
    q = narrow.feedback_quanta(1e7)
    assert q.position == pytest.approx(2.5 / 65535) and q.velocity == pytest.approx(10 / 4095)
    assert get_profile("canhil").make_master(ProfileSettings()).feedback_quanta(1e7).position == 1e-7
    coarse_encoder = narrow.feedback_quanta(100.0)  # an encoder coarser than the field decides
    assert coarse_encoder.position == 0.01


def test_slope_of_quantised_positions_resolves_a_quantum_over_the_window() -> None:
    q, dt, n = 3.8e-4, 1e-3, 400
    for v in (0.01, 0.05, 0.3):
        x = np.floor((0.123 + v * np.arange(n + 1) * dt) / q) * q  # truncating fixed point
        assert abs(slope(x, dt) - v) < q / (n * dt)
    quanta = Quanta(q, 0.0244)
    assert slope_is_finer(quanta, 0.4) and not slope_is_finer(Quanta(1e-7, 1e-7), 0.1)
    assert slowest_resolvable_speed(quanta, 0.4) == pytest.approx(100 * q / 0.4)


def test_plateau_velocity_from_positions_where_the_velocity_field_is_coarse() -> None:
    dt, v = 1e-3, 0.2
    t = np.arange(1001) * dt
    x = np.floor(v * t / 3.8e-4) * 3.8e-4
    vq = np.full_like(t, math.floor(v / 0.0244) * 0.0244)  # the coarse field reads 0.195
    data = Series(dt, x, vq, np.ones(1000))
    (measured,), _, _ = plateau_means(data, [Plateau(0.0, 1.0, v)], quanta=Quanta(3.8e-4, 0.0244))
    assert measured == pytest.approx(v, abs=3.8e-4 / 0.4)
    (mean,), _, _ = plateau_means(data, [Plateau(0.0, 1.0, v)])
    assert abs(mean - v) > 0.004  # the field's mean is a quantum off


def test_presliding_below_three_quanta_is_not_identifiable() -> None:
    q = Quanta(3.8e-4, 0.0244)
    gap = presliding_unresolved(q, 9e-6, "m")
    assert gap is not None and gap.quantum == 3.8e-4 and gap.as_dict()["identifiable"] is False
    assert presliding_unresolved(Quanta(1e-7, 1e-7), 9e-6, "m") is None


def test_the_velocity_loop_gain_respects_a_coarse_velocity_quantum() -> None:
    st = read_settings(
        {"travel": [-1, 1], "torque_ceiling": 6.0, "step_torques": [3.0], "step_speed": 0.2, "speeds": [1e-3, 0.1],
         "ramp_limit": 2.0}
    )  # fmt: skip
    fine = staircase(st, 1e-3, 1.0, quanta=Quanta(1e-7, 1e-7)).law
    coarse = staircase(st, 1e-3, 1.0, quanta=Quanta(3.8e-4, 0.0244)).law
    assert fine["K"] == pytest.approx(1000.0)  # dead-beat m / dt
    assert coarse["K"] * 0.0244 == pytest.approx(0.1 * 6.0)  # a quantum moves the command by a tenth
    assert coarse["Ti"] == pytest.approx(4 * 1.0 / coarse["K"])  # critically damped


def test_a_stribeck_velocity_the_plateaus_do_not_pin_down_is_not_identifiable() -> None:
    """A Stribeck fit whose vs interval is wider than half of vs (realtime: plateaus only far above vs,
    where friction rises by less than their scatter) is reported not identifiable instead of as a number."""
    q = Quanta(1e-7, 1e-7)
    assert stribeck_unpinned(1e-3, 1e-5, 2e-4, "m/s", q) is None
    gap = stribeck_unpinned(0.044, 0.48, 2.8e-3, "m/s", q)
    assert gap is not None and "do not pin the Stribeck part down" in gap.reason and gap.quantum_name == "velocity"
    assert stribeck_unpinned(1e-3, math.nan, 2e-4, "m/s", q) is not None  # no interval: nothing pinned
