"""ODrive CAN Simple 0.5 / 0.6: the emulated axis against the controller's master, frame by frame."""

from __future__ import annotations

import itertools
import math
import struct

import pytest

from hil.wire.frames import DriveState
from hil.wire.profile import BusBusy, DriveFault, DriveSilent, Frame, ProfileSettings, get_profile
from hil.wire.profiles.odrive_wire import GENERATIONS, AxisState, Cmd, OdriveCodec, frame_id
from tests.profile_harness import Exchange, StubPlant, StubStage

GENS = ("0.5", "0.6")


def make(
    gen: str, *, node: int = 0, limit: float = 1.0, timeout: float = 0.05, mode: str = "offline", **options
) -> Exchange:
    prof = get_profile(f"odrive-{gen}")
    s = ProfileSettings(mode=mode, node=node, options=options)
    plant = StubPlant(StubStage(limit, timeout))
    return Exchange(prof.make_drive(s), prof.make_master(s), plant)


def sent(ex: Exchange, direction: str, cmd: int) -> list[Frame]:
    return [f for d, f in ex.wire if d == direction and f.arbitration_id & 0x1F == cmd]


def heartbeat(ex: Exchange) -> tuple[int, int]:
    codec = OdriveCodec(ex.drive.gen)
    values = codec.decode(Cmd.HEARTBEAT, ex.drive.heartbeat().data)
    return int(values[0]), int(values[1])


@pytest.mark.parametrize("gen", GENS)
def test_startup_waits_for_the_heartbeat_then_sets_torque_mode_zero_torque_and_closed_loop(gen: str) -> None:
    ex = make(gen, node=3)
    assert ex.master.startup(0.0) == ()  # nothing before the axis has told its state
    ex.start()
    to_drive = [f for d, f in ex.wire if d == "m>d"]
    codec = OdriveCodec(GENERATIONS[gen])
    cmds = [f.arbitration_id & 0x1F for f in to_drive]
    assert cmds == [Cmd.SET_CONTROLLER_MODE, Cmd.SET_INPUT_TORQUE, Cmd.SET_AXIS_STATE]
    assert all(f.arbitration_id >> 5 == 3 for f in to_drive)  # node << 5 | cmd
    assert codec.decode(Cmd.SET_CONTROLLER_MODE, to_drive[0].data) == (1, 1)  # TORQUE_CONTROL, PASSTHROUGH
    assert codec.decode(Cmd.SET_INPUT_TORQUE, to_drive[1].data) == (0.0,)
    assert codec.decode(Cmd.SET_AXIS_STATE, to_drive[2].data) == (AxisState.CLOSED_LOOP_CONTROL,)
    # the first heartbeat came before any command (the master waited for it)
    first_hb = next(i for i, (d, f) in enumerate(ex.wire) if d == "d>m" and f.arbitration_id == frame_id(3, 1))
    assert first_hb < ex.wire.index(("m>d", to_drive[0]))
    assert ex.drive.state == AxisState.CLOSED_LOOP_CONTROL
    assert ex.plant.stage.state == DriveState.ENABLED


@pytest.mark.parametrize(("gen", "name"), [("0.5", "MOTOR_FAILED"), ("0.6", "DRV_FAULT")])
def test_master_refuses_to_start_on_a_drive_fault_and_sends_nothing(gen: str, name: str) -> None:
    ex = make(gen)
    ex.plant.stage.trip("drv_fault")
    with pytest.raises(DriveFault, match=f"{name}.*refusing to start"):
        ex.start()
    assert not sent(ex, "m>d", Cmd.SET_AXIS_STATE)
    assert ex.drive.state == AxisState.IDLE


@pytest.mark.parametrize("gen", GENS)
def test_closed_loop_is_refused_while_the_axis_has_an_error_as_the_firmware_does(gen: str) -> None:
    ex = make(gen)
    d, plant, codec = ex.drive, ex.plant, OdriveCodec(GENERATIONS[gen])
    d.on_frame(Frame(frame_id(0, Cmd.ESTOP)), plant, 0.0)
    d.on_frame(Frame(frame_id(0, Cmd.SET_AXIS_STATE), codec.encode(Cmd.SET_AXIS_STATE, 8)), plant, 0.0)
    err, state = heartbeat(ex)
    assert state == AxisState.IDLE and err == GENERATIONS[gen].estop_error
    clear = b"" if gen == "0.5" else b"\x00"
    d.on_frame(Frame(frame_id(0, Cmd.CLEAR_ERRORS), clear), plant, 0.0)
    d.on_frame(Frame(frame_id(0, Cmd.SET_AXIS_STATE), codec.encode(Cmd.SET_AXIS_STATE, 8)), plant, 0.0)
    assert heartbeat(ex) == (0, AxisState.CLOSED_LOOP_CONTROL)


@pytest.mark.parametrize("gen", GENS)
def test_torque_reaches_the_motor_only_in_torque_control_passthrough_and_is_kept_from_idle(gen: str) -> None:
    ex = make(gen, limit=5.0)
    d, plant, codec = ex.drive, ex.plant, OdriveCodec(GENERATIONS[gen])

    def send(cmd: int, *values: float) -> None:
        d.on_frame(Frame(frame_id(0, cmd), codec.encode(cmd, *values)), plant, 0.0)

    send(Cmd.SET_INPUT_TORQUE, 0.75)  # stored in IDLE ...
    send(Cmd.SET_AXIS_STATE, 8)  # ... but the firmware default is POSITION_CONTROL: no torque path
    assert plant.stage.command == 0.0
    send(Cmd.SET_CONTROLLER_MODE, 1, 1)
    assert plant.stage.command == 0.75  # the stored input torque takes effect
    send(Cmd.SET_CONTROLLER_MODE, 1, 6)  # TORQUE_RAMP is not emulated: torque ignored
    assert plant.stage.command == 0.0
    send(Cmd.SET_CONTROLLER_MODE, 1, 1)
    send(Cmd.SET_INPUT_TORQUE, -0.25)
    assert plant.stage.command == -0.25


@pytest.mark.parametrize("gen", GENS)
def test_constant_torque_gives_the_mass_its_trajectory_in_turns_and_reports_applied_torque(gen: str) -> None:
    ex = make(gen, limit=1.0)
    fbs = ex.run(20, lambda fb: 0.5)
    dt = ex.plant.dt
    for k, fb in enumerate(fbs):
        # explicit Euler of a unit mass under 0.5 Nm from period 0 on: v_k = 0.5 k dt, x_k = 0.5 dt^2 k(k+1)/2
        v = 0.5 * k * dt
        x = 0.5 * dt * dt * k * (k + 1) / 2
        assert fb.velocity == pytest.approx(v, abs=2e-5)  # counts (1e-5) and f32 turns
        assert fb.position == pytest.approx(x, abs=2e-5)
        assert fb.extra["pos_turns"] == pytest.approx(fb.position / (2 * math.pi), rel=1e-12)
        if k:
            assert fb.applied_torque == pytest.approx(0.5, abs=1e-6)
            assert fb.saturated is False and fb.state == DriveState.ENABLED


@pytest.mark.parametrize("gen", GENS)
def test_drive_limit_shows_as_applied_torque_and_saturation(gen: str) -> None:
    ex = make(gen, limit=0.1)
    fbs = ex.run(3, lambda fb: 0.4)
    assert fbs[-1].applied_torque == pytest.approx(0.1, abs=1e-6)
    assert fbs[-1].saturated is True


@pytest.mark.parametrize("gen", GENS)
def test_controller_clamps_to_its_own_ceiling_whatever_the_drive_allows(gen: str) -> None:
    ex = make(gen, limit=100.0, torque_ceiling=2.0)
    assert ex.master.torque_range == (-2.0, 2.0)
    ex.start()
    (frame,) = ex.master.command(0, 50.0)
    assert OdriveCodec(GENERATIONS[gen]).decode(Cmd.SET_INPUT_TORQUE, frame.data) == (2.0,)
    assert ex.master.clamped == 1


@pytest.mark.parametrize("gen", GENS)
def test_requests_are_answered_on_rtr_and_in_05_also_as_dlc0_data(gen: str) -> None:
    ex = make(gen)
    d, plant = ex.drive, ex.plant
    rtr = d.on_frame(Frame(frame_id(0, Cmd.GET_ENCODER_ESTIMATES), b"", is_remote_frame=True, dlc=8), plant, 0.0)
    assert [f.arbitration_id for f in rtr] == [frame_id(0, Cmd.GET_ENCODER_ESTIMATES)] and len(rtr[0].data) == 8
    empty = d.on_frame(Frame(frame_id(0, Cmd.GET_IQ), b""), plant, 0.0)
    assert len(empty) == (1 if gen == "0.5" else 0)
    assert d.on_frame(Frame(frame_id(0, Cmd.HEARTBEAT), b"", is_remote_frame=True, dlc=8), plant, 0.0) == ()


@pytest.mark.parametrize("gen", GENS)
def test_watchdog_expiry_latches_its_error_and_idle_and_the_master_stops(gen: str) -> None:
    ex = make(gen, timeout=0.05)
    ex.run(3, lambda fb: 0.2)
    # the controller goes quiet: 10 periods of 10 ms pass without a frame to the axis
    ex.plant.open_period(ex.plant.period + 10)
    assert ex.plant.stage.fault == "watchdog" and ex.plant.applied_last == 0.0
    with pytest.raises(DriveFault, match=r"WATCHDOG_TIMER_EXPIRED.*left closed loop"):
        ex.tick(0.2)
        ex.pump()
    assert heartbeat(ex) == (GENERATIONS[gen].watchdog_error, AxisState.IDLE)


@pytest.mark.parametrize("gen", GENS)
def test_every_frame_addressed_to_the_axis_feeds_the_watchdog_and_others_do_not(gen: str) -> None:
    ex = make(gen, timeout=0.05)
    ex.start()
    d, plant = ex.drive, ex.plant
    for k in range(20):  # only polls, no torque command: still fed (do_command feeds first)
        # lockstep: a poll with no torque command since the last is a repeat, no period of its own
        plant.open_period(k)
        d.on_frame(Frame(frame_id(0, Cmd.GET_ENCODER_ESTIMATES), b"", is_remote_frame=True, dlc=8), plant, 0.0)
    assert plant.stage.fault is None and plant.period == 19
    other = Frame(frame_id(1, Cmd.SET_INPUT_TORQUE), struct.pack("<ff", 0.1, 0.0))
    assert not d.accepts(other)
    plant.open_period(plant.period + 10)
    assert plant.stage.fault == "watchdog"


@pytest.mark.parametrize("gen", GENS)
def test_estop_zeroes_torque_and_idles_until_errors_are_cleared(gen: str) -> None:
    ex = make(gen)
    ex.run(2, lambda fb: 0.3)
    ex.to_drive([Frame(frame_id(0, Cmd.ESTOP))])
    assert ex.plant.stage.state == DriveState.DISABLED and ex.plant.stage.command == 0.0
    assert heartbeat(ex) == (GENERATIONS[gen].estop_error, AxisState.IDLE)


@pytest.mark.parametrize("gen", GENS)
def test_silent_drive_raises_drive_silent_after_the_heartbeat_timeout(gen: str) -> None:
    ex = make(gen, heartbeat_timeout=0.3)
    ex.run(2, lambda fb: 0.0)
    ex.master.check(ex.now + 0.2)
    with pytest.raises(DriveSilent, match="no Heartbeat"):
        ex.master.check(ex.now + 0.31)


@pytest.mark.parametrize("gen", GENS)
def test_stop_sends_zero_torque_then_idle_and_ends_the_emulator_run(gen: str) -> None:
    ex = make(gen)
    ex.run(3, lambda fb: 0.3)
    n = len(ex.wire)
    ex.stop()
    codec = OdriveCodec(GENERATIONS[gen])
    tail = [f for d, f in ex.wire[n:] if d == "m>d"]
    assert [f.arbitration_id & 0x1F for f in tail] == [Cmd.SET_INPUT_TORQUE, Cmd.SET_AXIS_STATE]
    assert codec.decode(Cmd.SET_INPUT_TORQUE, tail[0].data) == (0.0,)
    assert codec.decode(Cmd.SET_AXIS_STATE, tail[1].data) == (AxisState.IDLE,)
    assert ex.plant.stage.state == DriveState.DISABLED and ex.drive.done


@pytest.mark.parametrize("gen", GENS)
def test_a_short_set_axis_state_is_accepted_and_a_short_torque_frame_rejected(gen: str) -> None:
    ex = make(gen)
    d, plant = ex.drive, ex.plant
    d.on_frame(Frame(frame_id(0, Cmd.SET_CONTROLLER_MODE), struct.pack("<II", 1, 1)), plant, 0.0)
    d.on_frame(Frame(frame_id(0, Cmd.SET_AXIS_STATE), struct.pack("<I", 8)), plant, 0.0)  # as ODrive's examples
    assert d.state == AxisState.CLOSED_LOOP_CONTROL
    d.on_frame(Frame(frame_id(0, Cmd.SET_INPUT_TORQUE), b"\x00\x00"), plant, 0.0)
    assert len(plant.rejected) == 1 and "at least 4" in plant.rejected[0]
    nan = struct.pack("<f", math.nan) + bytes(4)
    d.on_frame(Frame(frame_id(0, Cmd.SET_INPUT_TORQUE), nan), plant, 0.0)
    assert len(plant.rejected) == 2 and plant.stage.command == 0.0


def test_another_odrive_with_our_node_id_is_bus_busy() -> None:
    ex = make("0.6", node=5)
    other = ex.drive.heartbeat()
    assert ex.drive.accepts(other)
    with pytest.raises(BusBusy, match="node id 5"):
        ex.drive.on_frame(other, ex.plant, 0.0)


@pytest.mark.parametrize("gen", GENS)
def test_realtime_cyclic_messages_follow_their_configured_rates(gen: str) -> None:
    ex = make(gen, mode="realtime", heartbeat_rate_ms=100, encoder_rate_ms=10)
    d, plant = ex.drive, ex.plant
    hb, enc = frame_id(0, Cmd.HEARTBEAT), frame_id(0, Cmd.GET_ENCODER_ESTIMATES)
    plant.open_period(0)
    times = [i * 0.001 for i in range(1000)]  # 1 s at 1 ms
    out = [(t, f.arbitration_id) for t in times for f in d.cyclic(plant, t)]
    hb_t = [t for t, i in out if i == hb]
    enc_t = [t for t, i in out if i == enc]
    assert len(hb_t) == 10 and len(enc_t) == 100
    assert all(b - a == pytest.approx(0.1) for a, b in itertools.pairwise(hb_t))
    assert d.next_due(times[-1]) == pytest.approx(enc_t[-1] + 0.01)
    lockstep = make(gen, mode="lockstep")
    lockstep.plant.open_period(0)
    ids = {f.arbitration_id for t in times for f in lockstep.drive.cyclic(lockstep.plant, t)}
    assert ids == {hb}  # lockstep: an axis configured for polling (encoder rate 0)


@pytest.mark.parametrize("gen", GENS)
def test_a_drive_that_comes_up_late_is_still_enabled(gen: str) -> None:
    """The closed-loop timeout counts from the enable request, not from the controller's start."""
    ex = make(gen, startup_timeout=2.0)
    ex.master.startup(0.0)
    ex.master.startup = lambda now: ()  # started once, at t = 0
    ex.now = 10.0  # the drive's first heartbeat comes 10 s later (a slow machine, a drive powered late)
    ex.start()
    assert ex.master.ready(ex.now) and ex.drive.state == AxisState.CLOSED_LOOP_CONTROL


@pytest.mark.parametrize("gen", GENS)
def test_an_axis_that_never_reaches_closed_loop_is_a_drive_fault(gen: str) -> None:
    ex = make(gen, startup_timeout=0.5)
    ex.drive.control_mode = 0
    ex.drive._request_state = lambda requested, plant: None  # an axis that ignores the request
    with pytest.raises(DriveFault, match=r"not in CLOSED_LOOP_CONTROL after 0.5 s"):
        ex.start()
