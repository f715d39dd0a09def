"""Start-up without the wait: a canhil controller must have heard the bus for three heartbeat periods
(no other controller, the drive not running for someone else) before SYNC 0. On unixcan the wire record
tells what was on the bus before the controller joined, so that counts as heard; the checks are the
same ones, on the same frames.

Behaviour, not a stopwatch: a start-up that looked back instead of listening makes no receive that
waits (it never had to), and it refuses exactly what a listening one refuses."""

from __future__ import annotations

import os

import can
import pytest

from hil.bus import arbiter
from hil.bus.unixcan import UnixCanBus
from hil.process.loop import STARTUP_POLL, BusLink, LockstepClock, MasterLoop
from hil.wire.frames import Mode
from hil.wire.profile import BusBusy, Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilCodec, CanhilMaster, NodeState

CODEC = CanhilCodec()


def make(buses: list[UnixCanBus], **kw: object) -> UnixCanBus:
    bus = UnixCanBus("rig", **kw)
    buses.append(bus)
    return bus


def heartbeat(sender: str, state: NodeState, counter: int = 1, mode: Mode = Mode.LOCKSTEP) -> can.Message:
    port = CODEC.drive_hb if sender == "drive" else CODEC.ctrl_hb
    data = CODEC.encode_heartbeat(sender, state, counter, mode)
    return can.Message(arbitration_id=port.frame_id, data=data, is_extended_id=False)


class CountingLink(BusLink):
    """A bus link that counts the receives that may wait (timeout > 0)."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.waits = 0

    def recv(self, timeout: float) -> Frame | None:
        if timeout > 0:
            self.waits += 1
        return super().recv(timeout)


def controller(bus: can.BusABC, startup_timeout: float = 5.0) -> tuple[MasterLoop, CountingLink]:
    master = CanhilMaster(ProfileSettings(mode="lockstep", bus="unixcan:rig"))
    link = CountingLink(bus)
    loop = MasterLoop(master, lambda k, fb: 0.0, link, LockstepClock(), cycles=1, startup_timeout=startup_timeout)
    return loop, link


# -- the record --------------------------------------------------------------------------------------
def test_what_was_on_the_bus_before_a_join_is_told_from_members_still_on_it(buses: list[UnixCanBus]) -> None:
    stays, leaves = make(buses), make(buses)
    stays.send(can.Message(arbitration_id=0x11, data=b"\x01", is_extended_id=False))
    leaves.send(can.Message(arbitration_id=0x22, data=b"\x02", is_extended_id=False))
    stays.send(can.Message(arbitration_id=0x11, data=b"\x03", is_extended_id=False))
    leaves.shutdown()
    late = make(buses)
    stays.send(can.Message(arbitration_id=0x11, data=b"\x04", is_extended_id=False))  # after the join
    told = late.heard_before_join(5.0)
    assert told is not None
    # the one that left is not on the bus any more: a node listening now would not hear it either
    assert [bytes(m.data) for m in told] == [b"\x01", b"\x03"]
    assert all(m.arbitration_id == 0x11 and m.is_rx for m in told)
    # from the join on the socket has every frame, so the record does not tell it twice
    assert [bytes(m.data) for m in iter(lambda: late.recv(0), None)] == [b"\x04"]


def test_the_record_tells_only_the_span_asked_for(buses: list[UnixCanBus], monkeypatch: pytest.MonkeyPatch) -> None:
    a = make(buses)
    now = arbiter.time.time()
    with monkeypatch.context() as patch:
        patch.setattr(arbiter.time, "time", lambda: now - 10.0)  # a frame stamped 10 s ago
        a.send(can.Message(arbitration_id=0x11, data=b"\x01", is_extended_id=False))
    a.send(can.Message(arbitration_id=0x11, data=b"\x02", is_extended_id=False))
    late = make(buses)
    told = late.heard_before_join(1.0)
    assert told is not None and [bytes(m.data) for m in told] == [b"\x02"]


def test_a_record_that_no_longer_reaches_back_tells_nothing(buses: list[UnixCanBus]) -> None:
    a, late = make(buses), make(buses)
    sink = make(buses, drop_when_full=True)  # lets a's sends go somewhere
    del sink
    for i in range(arbiter.SLOTS + 1):  # every frame before late's join is overwritten
        a.send(can.Message(arbitration_id=0x11, data=i.to_bytes(4, "little"), is_extended_id=False))
    assert late.heard_before_join(60.0) is None  # only listening can tell now
    assert a.heard_before_join(60.0) is None


def test_a_new_channel_has_heard_everything(buses: list[UnixCanBus]) -> None:
    assert make(buses).heard_before_join(3600.0) == []


# -- start-up ---------------------------------------------------------------------------------------
def test_a_drive_heard_before_the_join_starts_the_run_without_a_wait(buses: list[UnixCanBus]) -> None:
    drive = make(buses)
    drive.send(heartbeat("drive", NodeState.READY))
    loop, link = controller(make(buses))
    loop.start()
    assert loop.owns_drive and link.waits == 0
    # our heartbeat went out before SYNC 0 could: the drive (and any other controller) has heard us
    hb = drive.recv(1.0)
    assert hb is not None and hb.arbitration_id == CODEC.ctrl_hb.frame_id


def test_another_controller_heard_before_the_join_refuses_the_start(buses: list[UnixCanBus]) -> None:
    drive, other = make(buses), make(buses)
    other.send(heartbeat("controller", NodeState.RUNNING))
    drive.send(heartbeat("drive", NodeState.READY))
    loop, link = controller(make(buses))
    with pytest.raises(BusBusy, match="another controller"):
        loop.start()
    assert not loop.owns_drive and link.waits == 0


def test_a_drive_running_for_someone_else_refuses_the_start(buses: list[UnixCanBus]) -> None:
    drive = make(buses)
    drive.send(heartbeat("drive", NodeState.RUNNING))
    loop, _ = controller(make(buses))
    with pytest.raises(BusBusy, match="already running for another controller"):
        loop.start()


def test_a_drive_in_the_other_mode_refuses_the_start(buses: list[UnixCanBus]) -> None:
    drive = make(buses)
    drive.send(heartbeat("drive", NodeState.READY, mode=Mode.REALTIME))
    loop, _ = controller(make(buses))
    with pytest.raises(BusBusy, match="realtime mode"):
        loop.start()


def test_a_controller_that_left_before_the_join_is_no_reason_to_refuse(buses: list[UnixCanBus]) -> None:
    drive, previous = make(buses), make(buses)
    previous.send(heartbeat("controller", NodeState.RUNNING, counter=7))
    for _ in range(3):
        previous.send(heartbeat("controller", NodeState.DONE, counter=7))  # the last variant's end
    previous.shutdown()
    drive.send(heartbeat("drive", NodeState.READY))
    loop, link = controller(make(buses))
    loop.start()
    assert loop.owns_drive and link.waits == 0


def test_of_two_controllers_starting_together_the_later_one_to_look_refuses(buses: list[UnixCanBus]) -> None:
    drive = make(buses)
    drive.send(heartbeat("drive", NodeState.READY))
    first_bus, second_bus = make(buses), make(buses)  # both joined before either looked back
    first, _ = controller(first_bus)
    second, _ = controller(second_bus)
    first.start()  # its heartbeat went out before it looked
    with pytest.raises(BusBusy, match="another controller"):
        second.start()  # the first one's heartbeat came after its join: in its socket, not the record
    assert first.owns_drive and not second.owns_drive


def test_without_a_drive_start_up_still_waits_for_one(buses: list[UnixCanBus]) -> None:
    loop, link = controller(make(buses), startup_timeout=3 * STARTUP_POLL)
    with pytest.raises(Exception, match="no drive heartbeat"):
        loop.start()
    assert link.waits > 0 and not loop.owns_drive


def test_a_bus_without_a_record_listens_the_whole_span() -> None:
    channel = f"lb-{os.getpid()}"
    drive = can.Bus(interface="virtual", channel=channel)
    try:
        loop, link = controller(can.Bus(interface="virtual", channel=channel))
        assert link.heard_before_join(1.0) is None
        drive.send(heartbeat("drive", NodeState.READY))
        started_after = {"recv": 0}
        real = link.recv

        def recv(timeout: float) -> Frame | None:  # the drive keeps beating, as a real one does
            started_after["recv"] += 1
            drive.send(heartbeat("drive", NodeState.READY, counter=started_after["recv"] & 0xFF))
            return real(timeout)

        link.recv = recv  # type: ignore[method-assign]
        loop.start()
        assert loop.owns_drive
        # it heard the drive at once, but had to listen for three heartbeat periods
        assert link.waits >= 3 * 0.1 / STARTUP_POLL - 1
    finally:
        loop.link.bus.shutdown()  # type: ignore[attr-defined]
        drive.shutdown()
