"""MIT mode: packing against the published formula, and the emulated motor against the controller's master.

The test vectors are computed here from the formula of Katz's motor-control firmware (math_ops.c), in
single precision with numpy, and the fields are placed into the frame by integer arithmetic on a 64-bit
word — independent of the byte shuffling in ``hil.wire.profiles.mit_wire``.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.wire.frames import DriveState
from hil.wire.profile import DriveFault, Frame, ProfileSettings, get_profile
from hil.wire.profiles.mit_wire import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MitCommand,
    MitRanges,
    MitReply,
    pack_command,
    pack_reply,
    unpack_command,
    unpack_reply,
)
from tests.profile_harness import Exchange, StubPlant, StubStage

AK80_9 = MitRanges()  # P ±12.5 rad, V ±50 rad/s, Kp 0..500, Kd 0..5, T ±18 Nm
f32 = np.float32


def formula_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """float_to_uint: (int)((x - x_min) * ((float)((1 << bits) - 1)) / span), all in float."""
    span = f32(hi) - f32(lo)
    return int((f32(x) - f32(lo)) * f32((1 << bits) - 1) / span)


def formula_float(u: int, lo: float, hi: float, bits: int) -> float:
    """uint_to_float: ((float)x_int) * span / ((float)((1 << bits) - 1)) + offset."""
    span = f32(hi) - f32(lo)
    return float(f32(u) * span / f32((1 << bits) - 1) + f32(lo))


def formula_command(p: float, v: float, kp: float, kd: float, t: float, r: MitRanges) -> bytes:
    word = (
        formula_uint(p, -r.p_max, r.p_max, 16) << 48
        | formula_uint(v, -r.v_max, r.v_max, 12) << 36
        | formula_uint(kp, 0, r.kp_max, 12) << 24
        | formula_uint(kd, 0, r.kd_max, 12) << 12
        | formula_uint(t, -r.t_max, r.t_max, 12)
    )
    return word.to_bytes(8, "big")


def test_zero_command_is_the_hand_computed_frame() -> None:
    # p = 0: (0 + 12.5) * 65535 / 25 = 32767.5 -> 32767 = 0x7FFF; v = 0 -> 2047.5 -> 0x7FF; kp = kd = 0 -> 0;
    # t = 0 -> 0x7FF. Packed: 7F FF | 7F F0 | 00 | 00 0 | 7 FF
    assert pack_command(MitCommand(0, 0, 0, 0, 0), AK80_9) == bytes.fromhex("7FFF7FF0000007FF")
    # the range ends: all ones (kp, kd at their maxima) and all zeros
    assert pack_command(MitCommand(12.5, 50, 500, 5, 18), AK80_9) == bytes.fromhex("FFFFFFFFFFFFFFFF")
    assert pack_command(MitCommand(-12.5, -50, 0, 0, -18), AK80_9) == bytes(8)


@pytest.mark.parametrize("seed", range(5))
def test_command_packing_agrees_with_the_published_formula(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        p, v = rng.uniform(-12.5, 12.5), rng.uniform(-50, 50)
        kp, kd, t = rng.uniform(0, 500), rng.uniform(0, 5), rng.uniform(-18, 18)
        data = pack_command(MitCommand(p, v, kp, kd, t), AK80_9)
        assert data == formula_command(p, v, kp, kd, t, AK80_9)
        back = unpack_command(data, AK80_9)
        word = int.from_bytes(data, "big")
        assert back.p_des == formula_float(word >> 48, -12.5, 12.5, 16)
        assert back.v_des == formula_float((word >> 36) & 0xFFF, -50, 50, 12)
        assert back.kp == formula_float((word >> 24) & 0xFFF, 0, 500, 12)
        assert back.kd == formula_float((word >> 12) & 0xFFF, 0, 5, 12)
        assert back.t_ff == formula_float(word & 0xFFF, -18, 18, 12)
        assert abs(back.t_ff - t) <= 36 / 4095  # within one step of 12 bits over ±18 Nm


def test_reply_layout_agrees_with_the_published_formula() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        p, v, t = rng.uniform(-12.5, 12.5), rng.uniform(-50, 50), rng.uniform(-18, 18)
        data = pack_reply(MitReply(9, p, v, t), AK80_9)
        pu, vu, tu = formula_uint(p, -12.5, 12.5, 16), formula_uint(v, -50, 50, 12), formula_uint(t, -18, 18, 12)
        # [id][p15-8][p7-0][v11-4][v3-0|t11-8][t7-0]
        assert data == bytes([9]) + ((pu << 24) | (vu << 12) | tu).to_bytes(5, "big")
        r = unpack_reply(data, AK80_9)
        assert (r.motor_id, r.position, r.velocity, r.torque) == (
            9,
            formula_float(pu, -12.5, 12.5, 16),
            formula_float(vu, -50, 50, 12),
            formula_float(tu, -18, 18, 12),
        )
    eight = pack_reply(MitReply(9, 0.0, 0.0, 0.0, temperature=31, error=2), AK80_9, length=8)
    assert len(eight) == 8 and eight[6:] == bytes([31, 2])


def test_out_of_range_values_are_clamped_not_wrapped() -> None:
    assert pack_command(MitCommand(99, -99, 1e4, -1, 40), AK80_9) == pack_command(
        MitCommand(12.5, -50, 500, 0, 18), AK80_9
    )


# -- the two sides ---------------------------------------------------------------------------------
def make(*, limit: float = 5.0, timeout: float = 0.05, mode: str = "offline", **options) -> Exchange:
    prof = get_profile("mit")
    s = ProfileSettings(mode=mode, options=options)
    return Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(limit, timeout)))


def test_startup_probes_enters_motor_mode_and_each_period_is_polled_then_commanded() -> None:
    ex = make(t_max=2.0)
    ex.run(3, lambda fb: 0.5)
    to_motor = [f.data for d, f in ex.wire if d == "m>d"]
    cmd = pack_command(MitCommand(0, 0, 0, 0, 0.5), ex.master.r)
    # a probe (exit motor mode: harmless), enter motor mode, then per period: poll, command; the final poll
    assert to_motor == [EXIT_MOTOR_MODE, ENTER_MOTOR_MODE] + [ENTER_MOTOR_MODE, cmd] * 3 + [ENTER_MOTOR_MODE]
    replies = [f for d, f in ex.wire if d == "d>m"]
    assert len(replies) == len(to_motor)  # every frame answered
    assert all(f.arbitration_id == 0 and f.data[0] == 1 and len(f.data) == 6 for f in replies)
    assert ex.plant.stage.state == DriveState.ENABLED


def test_constant_torque_moves_the_mass_by_its_formula_through_the_wire_quantisation() -> None:
    ex = make(t_max=2.0, p_max=1.0, v_max=1.0)
    fbs = ex.run(30, lambda fb: 0.5)
    t_q = unpack_command(pack_command(MitCommand(0, 0, 0, 0, 0.5), ex.master.r), ex.master.r).t_ff
    assert t_q != 0.5 and abs(t_q - 0.5) < 4 / 4095  # 12 bits over ±2 Nm
    dt = ex.plant.dt
    for k, fb in enumerate(fbs):
        v, x = t_q * k * dt, t_q * dt * dt * k * (k + 1) / 2
        assert fb.velocity == pytest.approx(v, abs=2 / 4095 + 1e-5)  # 12 bits over ±1 rad/s
        assert fb.position == pytest.approx(x, abs=2 / 65535 + 1e-5)
        if k:
            assert fb.applied_torque == pytest.approx(t_q, abs=2 * 4 / 4095) and not fb.saturated


def test_drive_applies_kp_kd_law_so_a_position_mode_user_is_served() -> None:
    ex = make(limit=100.0)
    ex.start()
    ex.to_drive(ex.master.open_period(0))
    ex.pump()
    # at rest at 0: tau = kp (p_des - p) + kd (v_des - v) + t_ff = 10 * 0.5 + 1 * 0.2 + 0.3
    data = pack_command(MitCommand(0.5, 0.2, 10.0, 1.0, 0.3), AK80_9)
    c = unpack_command(data, AK80_9)
    ex.to_drive([Frame(1, data)])
    assert ex.plant.stage.command == pytest.approx(c.kp * c.p_des + c.kd * c.v_des + c.t_ff, rel=1e-6)
    assert ex.plant.stage.command == pytest.approx(5.5, abs=0.2)


def test_exit_motor_mode_disables_and_set_zero_works_only_outside_motor_mode() -> None:
    ex = make(t_max=2.0)
    ex.run(20, lambda fb: 0.5)
    ex.stop()
    assert ex.plant.stage.state == DriveState.DISABLED and ex.drive.done
    moved = ex.drive._position(ex.drive.last)
    assert moved > 0
    ex.to_drive([Frame(1, SET_ZERO)])
    assert ex.drive._position(ex.drive.last) == pytest.approx(0.0, abs=1e-12)
    ex.to_drive([Frame(1, ENTER_MOTOR_MODE), Frame(1, SET_ZERO)])  # in motor mode: ignored
    assert ex.drive.zero_offset == pytest.approx(moved)
    ex.to_drive([Frame(1, EXIT_MOTOR_MODE)])


def test_stop_sends_zero_torque_then_exit() -> None:
    ex = make()
    ex.run(2, lambda fb: 0.3)
    frames = ex.master.stop(2)
    assert [f.data for f in frames] == [pack_command(MitCommand(0, 0, 0, 0, 0), AK80_9), EXIT_MOTOR_MODE]


def test_controller_clamps_to_its_own_ceiling_and_the_motor_range() -> None:
    ex = make(torque_ceiling=1.5)
    assert ex.master.torque_range == (-1.5, 1.5)
    ex.start()
    (frame,) = ex.master.command(0, 40.0)
    assert unpack_command(frame.data, AK80_9).t_ff == pytest.approx(1.5, abs=36 / 4095)
    assert make(torque_ceiling=50.0).master.torque_range == (-18.0, 18.0)


def test_cubemars_error_byte_stops_the_start_up() -> None:
    ex = make(reply_length=8)
    ex.plant.stage.trip("over_current")
    with pytest.raises(DriveFault, match=r"error 2 \(over-current\)"):
        ex.start()


def test_can_timeout_zeroes_torque_and_the_next_command_resumes_as_the_firmware() -> None:
    ex = make(timeout=0.05)
    ex.run(3, lambda fb: 0.4)
    ex.plant.open_period(ex.plant.period + 10)  # commands stopped for 100 ms
    assert ex.plant.stage.fault == "watchdog" and ex.plant.applied_last == 0.0
    ex.to_drive([Frame(1, pack_command(MitCommand(0, 0, 0, 0, 0.4), AK80_9))])
    assert ex.plant.stage.state == DriveState.ENABLED and ex.plant.stage.command == pytest.approx(0.4, abs=0.01)


def test_settings_are_checked_with_a_clear_message() -> None:
    prof = get_profile("mit")
    with pytest.raises(ValueError, match="profile setting t_max: expected a finite number > 0, got -1"):
        prof.make_master(ProfileSettings(options={"t_max": -1}))
    with pytest.raises(ValueError, match=r"unknown MIT profile setting.*tmax"):
        prof.make_master(ProfileSettings(options={"tmax": 3}))
    with pytest.raises(ValueError, match="motor_id and master_id must differ"):
        prof.make_drive(ProfileSettings(node=0))


def test_our_mit_dbc_decodes_the_frames_of_a_run_as_the_profile_does() -> None:
    """dbc/mit-ak80-9.dbc (big-endian signals, the AK80-9 scaling) is what can-utils users decode with."""
    import cantools

    from hil.wire.profiles.mit import DBC

    db = cantools.database.load_file(str(DBC))
    ex = make(limit=1.0)
    ex.run(25, lambda fb: 0.6 - fb.position)
    n_cmd = n_reply = 0
    for direction, f in ex.wire:
        if f.data in (ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO):
            continue
        msg = db.get_message_by_frame_id(f.arbitration_id)
        d = msg.decode(f.data)
        if direction == "m>d":
            c = unpack_command(f.data, AK80_9)
            ours, theirs = (c.p_des, c.v_des, c.kp, c.kd, c.t_ff), (d["P_des"], d["V_des"], d["Kp"], d["Kd"], d["T_ff"])
            n_cmd += 1
        else:
            r = unpack_reply(f.data, AK80_9)
            ours, theirs = (
                (r.motor_id, r.position, r.velocity, r.torque),
                (d["Motor_ID"], d["Position"], d["Velocity"], d["Torque"]),
            )
            n_reply += 1
        # the firmware computes in single precision, cantools in double: equal to f32 rounding
        assert theirs == pytest.approx(ours, rel=2e-6, abs=2e-5)
    assert n_cmd == 25 and n_reply > 25
