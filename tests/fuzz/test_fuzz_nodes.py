"""Fuzz tier: random frames of every kind into a running emulated drive and controller side.

hypothesis draws ids (11- and 29-bit, the rig's own ids often), DLC 0-64 (FD lengths), RTR, extended,
FD and error frames, payloads seeded with hostile float patterns (NaN, inf, denormals, extremes) and
well-formed frames with hostile values; each frame takes the path the node loops give it and the
invariants of ``tests.fuzzkit`` are checked after every one (nothing invalid applied, every frame
counted once, feedback finite, bookkeeping bounded). Bounded time: a fixed number of examples,
no deadline per example (a shared CI host stalls). The 10^6-frame figure is ``python -m bench fuzz``.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.wire.e2e import e2e_p01_crc
from hil.wire.profile import Frame
from tests.fuzzkit import (
    FD_LENGTHS,
    HOSTILE_F32,
    HOSTILE_F64,
    HOSTILE_INT,
    DriveUnderFuzz,
    MasterUnderFuzz,
    ProfileDriveUnderFuzz,
    RunOver,
)

pytestmark = pytest.mark.fuzz

RIG_IDS = (0x080, 0x101, 0x181, 0x281, 0x701, 0x710)  # canhil's frames (node 1): hit the decoders often
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


@st.composite
def payloads(draw, n: int) -> bytes:
    data = bytearray(draw(st.binary(min_size=n, max_size=n)))
    if n >= 4 and draw(st.booleans()):
        at = draw(st.integers(0, n - 4))
        data[at : at + 4] = draw(st.sampled_from(HOSTILE_F32 + HOSTILE_INT))
    if n >= 8 and draw(st.booleans()):
        data[0:8] = draw(st.sampled_from(HOSTILE_F64))
    return bytes(data)


@st.composite
def frames(draw) -> Frame | str:
    kind = draw(st.sampled_from(["classic", "classic", "classic", "rtr", "extended", "fd", "error"]))
    if kind == "error":
        return "error"
    extended = kind == "extended"
    if draw(st.booleans()):
        fid = draw(st.sampled_from(RIG_IDS))
    else:
        fid = draw(st.integers(0, (1 << 29) - 1 if extended else 0x7FF))
    if kind == "rtr":
        return Frame(fid, b"", False, True, draw(st.integers(0, 8)))
    n = draw(st.sampled_from(FD_LENGTHS)) if kind == "fd" else draw(st.integers(0, 8))
    return Frame(fid, draw(payloads(n)), extended, False, None, kind == "fd")


def deliver_drive(fz: DriveUnderFuzz, frame: Frame | str) -> None:
    if frame == "error":  # error frames never leave python-can's recv: the bus link counts them
        fz.census.count(Frame(0x001), "error")
        return
    fz.deliver(frame)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@FUZZ
@given(batch=st.lists(frames(), min_size=1, max_size=40))
def test_fuzzed_frames_never_reach_the_drive_unchecked(mode: str, batch: list) -> None:
    fz = DriveUnderFuzz(mode)
    for frame in batch:
        deliver_drive(fz, frame)
        fz.next_period()  # the run goes on between hostile frames: SYNCs, valid commands
    t = fz.tally
    assert t.used + t.rejected + t.ignored == t.frames  # every frame counted exactly once


@FUZZ
@given(batch=st.lists(frames(), min_size=1, max_size=40))
def test_fuzzed_frames_never_reach_the_law_unchecked(batch: list) -> None:
    fz = MasterUnderFuzz()
    for frame in batch:
        if frame == "error":
            continue
        fz.deliver(frame)
    assert fz.used + fz.bad + fz.stopped + fz.census.total == fz.frames


@FUZZ
@given(
    torque=st.floats(allow_nan=True, allow_infinity=True, width=32),
    counter=st.integers(0, 255),
    enable=st.booleans(),
    reset=st.booleans(),
)
def test_hostile_command_values_encoded_raw(torque: float, counter: int, enable: bool, reset: bool) -> None:
    """The torque field's raw bits from any float32 pattern: out-of-range values are rejected."""
    import struct

    fz = DriveUnderFuzz("lockstep")
    c = fz.codec
    raw = int.from_bytes(struct.pack("<f", torque), "little", signed=False)
    data = bytearray(raw.to_bytes(4, "little") + bytes([counter, int(enable) | (int(reset) << 1), 0, 0]))
    data[c.cmd_crc_byte] = e2e_p01_crc(c.cmd.frame_id, data, c.cmd_crc_byte)  # a valid E2E CRC: the range check's turn
    fz.deliver(Frame(c.cmd.frame_id, bytes(data)))


PROFILES = ("canhil", "cia402", "odrive-0.5", "odrive-0.6", "mit")
FUZZ_PROFILES = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


@st.composite
def profile_frames(draw, fz) -> Frame | str:
    """Any frame (over the run's own ids often), or one of the master's shapes with hostile contents."""
    if draw(st.booleans()):
        template = draw(st.sampled_from(fz.templates))
        n = len(template.data) if draw(st.booleans()) else draw(st.integers(0, 8))
        return Frame(template.arbitration_id, draw(payloads(n)), template.is_extended_id, template.is_remote_frame)
    frame = draw(frames())
    if frame != "error" and not frame.is_extended_id and draw(st.booleans()):
        frame.arbitration_id = draw(st.sampled_from(sorted(fz.ids)))
    return frame


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("profile", PROFILES)
@FUZZ_PROFILES
@given(data=st.data())
def test_fuzzed_frames_never_reach_any_profiles_drive_unchecked(profile: str, mode: str, data) -> None:
    """Every profile's drive, started and kept running by its own master, takes hostile frames between
    the master's: nothing invalid applied, every frame counted once (tests.fuzzkit's invariants)."""
    fz = ProfileDriveUnderFuzz(profile, mode)
    for _ in range(data.draw(st.integers(1, 30))):
        frame = data.draw(profile_frames(fz))
        try:
            if frame == "error":
                fz.census.count(Frame(0x001), "error")
            else:
                fz.deliver(frame)
            fz.next_period()
        except RunOver:  # the frame rightly ended the run (another drive with our node id, the master's Done)
            break
    t = fz.tally
    assert t.used + t.rejected + t.ignored == t.frames  # every frame counted exactly once
