"""Hostile frames into the emulated CiA 402 drive (found by ``python -m bench fuzz``): each used to raise
out of the drive (a crash of the plant process) or leave PDO maps that broke it at the next SYNC."""

from __future__ import annotations

import logging
import struct

import pytest

from hil.wire.profile import Frame
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.master import Cia402Master
from tests.cia402util import exchange, plant_for, scenario, start

NODE = 3
SYNC = Frame(0x80, b"")


def sdo(cmd: int, index: int, sub: int, payload: bytes = bytes(4)) -> Frame:
    return Frame(0x600 + NODE, struct.pack("<BHB", cmd, index, sub) + payload)


def write(index: int, sub: int, value: int, size: int) -> Frame:
    return sdo(0x23 | ((4 - size) << 2), index, sub, value.to_bytes(size, "little") + bytes(4 - size))


def abort_code(frames) -> int | None:
    answers = [f for f in frames if f.arbitration_id == 0x580 + NODE]
    assert len(answers) == 1, answers
    return struct.unpack_from("<I", answers[0].data, 4)[0] if answers[0].data[0] == 0x80 else None


@pytest.fixture
def running():
    """A drive the rig's master started (PDOs mapped, OPERATION ENABLED), and that master."""
    plant = plant_for(scenario())
    drive, master = Cia402Drive(NODE, rated_torque=1.0), Cia402Master(NODE, counts_per_unit=1e5)
    start(master, drive, plant)
    return drive, plant, master


def tpdos_after_sync(drive, plant):
    answers, _ = exchange(drive, plant, [SYNC])
    return {f.arbitration_id: f.data for f in answers if 0x180 < f.arbitration_id < 0x580}


@pytest.mark.parametrize("data", [b"", b"\x40\x41\x60", bytes(7), bytes(12)])
def test_an_sdo_request_that_is_not_8_bytes_is_refused_and_counted(running, data: bytes) -> None:
    drive, plant, _ = running
    answers, _ = exchange(drive, plant, [Frame(0x600 + NODE, data, is_fd=len(data) > 8)])
    assert answers == [] and plant.stage.rejected_frames == 1


@pytest.mark.parametrize("cmd", [0x00, 0x60, 0xA0, 0xC0])  # segment down/up without a transfer, block up/down
def test_an_sdo_transfer_the_server_is_not_in_gets_an_abort_not_a_logged_exception(
    running, cmd: int, caplog: pytest.LogCaptureFixture
) -> None:
    drive, plant, _ = running
    with caplog.at_level(logging.INFO, logger="canopen"):
        answers, _ = exchange(drive, plant, [sdo(cmd, 0x6040, 0)])
    assert abort_code(answers) == 0x05040001  # command specifier not valid
    assert plant.stage.rejected_frames == 1
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


@pytest.mark.parametrize(
    ("frame", "code"),
    [
        (write(0x1A01, 0, 0xB7, 1), 0x06090030),  # more mapping entries than CiA 301 has
        ([write(0x1A01, 3, 0x60640020, 4), write(0x1A01, 0, 3, 1)], 0x06040042),  # 3 x 32 bits: past the PDO
        (write(0x1A01, 1, 0x12340010, 4), 0x06040041),  # an object that does not exist
        (write(0x1A01, 1, 0x60640010, 4), 0x06040041),  # a length that is not the object's
        (write(0x1600, 1, 0x60410010, 4), 0x06040041),  # the (read-only) statusword into an RPDO
        (write(0x1801, 1, 0x000, 4), 0x06090030),  # a TPDO on NMT's id
        (write(0x1400, 1, 0x601, 4), 0x06090030),  # an RPDO on our SDO id
        (write(0x1801, 1, 0x20000281, 4), 0x06090030),  # 29-bit: this drive has none
        (write(0x1801, 2, 245, 1), 0x06090030),  # a reserved transmission type
    ],
)
def test_pdo_parameters_the_drive_cannot_honour_are_refused_and_the_maps_keep_working(running, frame, code) -> None:
    drive, plant, _ = running
    before = tpdos_after_sync(drive, plant)
    *first, last = frame if isinstance(frame, list) else [frame]
    for f in first:  # stored: a third entry not yet counted is nobody's business
        assert abort_code(exchange(drive, plant, [f])[0]) is None
    assert abort_code(exchange(drive, plant, [last])[0]) == code
    after = tpdos_after_sync(drive, plant)
    assert set(after) == set(before) and all(len(after[c]) == len(before[c]) for c in before)


def test_the_master_refuses_a_tpdo_remapped_under_it_as_a_frame_that_does_not_decode(running) -> None:
    """A valid remap by someone else (TPDO1 = statusword only): the master's feedback no longer
    decodes; that is a ValueError (logged and ignored by its loop), not a crash."""
    drive, plant, master = running
    for f in (write(0x1800, 1, 0x80000183, 4), write(0x1A00, 0, 1, 1), write(0x1800, 1, 0x183, 4)):
        assert abort_code(exchange(drive, plant, [f])[0]) is None
    master.open_period(0)
    with pytest.raises(ValueError, match="do not decode as mapped"):
        exchange(drive, plant, [SYNC], master)
