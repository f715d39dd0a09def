"""TorqueCmd's end-to-end CRC (AUTOSAR E2E Profile 1 style): computed by the master, checked by the drive.

Issue 15, "frame integrity the way safety frames do it": a command altered on the way (a bit error
CAN's own CRC missed, ``--faults flip=``) is rejected by the CRC and counted as its own kind, never
applied, where before the drive applied whatever in-range torque the altered bits said.
"""

from __future__ import annotations

import random
from pathlib import Path

import can
import cantools
import pytest

from hil.bus.faults import FaultInjector, FaultSpec
from hil.scenario import load_scenarios
from hil.wire.codec import DbcError, SignalRangeError
from hil.wire.e2e import crc8_sae_j1850, e2e_p01_crc, e2e_p01_crc_of
from hil.wire.profile import Frame, ProfileSettings
from hil.wire.profiles.canhil import DBC, CanhilCodec, CanhilDrive
from plant_emulator.node import LockstepPlant, PlantNode

ROOT = Path(__file__).resolve().parents[2]
WINDUP = ROOT / "scenarios" / "windup.toml"

# Published check values, not computed here.
# AUTOSAR "Specification of CRC Routines", 8-bit SAE J1850 CRC (poly 0x1D, start 0xFF, XOR 0xFF):
AUTOSAR_SAE_J1850 = [
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
]
# The standard check input "123456789": CRC-8/SAE-J1850 -> 0x4B; the same polynomial with start and
# XOR 0x00 (what E2E Profile 1 computes in effect; CRC-8/GSM-A in Greg Cook's catalogue of
# parametrised CRC algorithms) -> 0x37.
CHECK = b"123456789"


def test_crc8_sae_j1850_check_value() -> None:
    assert crc8_sae_j1850(CHECK) == 0x4B


@pytest.mark.parametrize(("data", "crc"), AUTOSAR_SAE_J1850)
def test_crc8_sae_j1850_autosar_test_vectors(data: str, crc: int) -> None:
    assert crc8_sae_j1850(bytes.fromhex(data)) == crc


def test_profile_1_start_and_xor_zero_check_value() -> None:
    assert crc8_sae_j1850(CHECK, start=0x00, xor_out=0x00) == 0x37


def test_profile_1_covers_data_id_then_data_and_skips_its_own_byte() -> None:
    data = bytes.fromhex("50C3000007010000")
    crc = e2e_p01_crc(0x101, data, 7)
    # the CRC byte's own value is not covered
    assert e2e_p01_crc(0x101, data[:7] + b"\xaa", 7) == crc
    # data id low byte first, then high byte, then the data: 0x101 -> 01 01 ...
    assert crc == crc8_sae_j1850(b"\x01\x01" + data[:7], start=0, xor_out=0)
    # a CRC-8 detects every single-bit error, in the data and in the data id
    for bit in range(56):
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert e2e_p01_crc(0x101, bad, 7) != crc, bit
    for bit in range(16):
        assert e2e_p01_crc(0x101 ^ (1 << bit), data, 7) != crc, bit


def _drive():
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    node = PlantNode(scn)
    plant = LockstepPlant(node)
    side = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    side.on_frame(Frame(side.codec.sync.frame_id, side.codec.encode_sync(0)), plant, 0.0)
    return node, plant, side


def test_a_command_altered_on_the_way_is_rejected_by_the_crc_never_applied() -> None:
    node, plant, side = _drive()
    c = side.codec
    lo, hi = c.torque_range
    limit = node.scn.drive.torque_limit
    flip = FaultInjector(FaultSpec.parse("flip=1,seed=11"))  # one undetected bit error per frame
    good_torque = 0.0
    altered_in_range = 0
    for k in range(1, 400):
        torque = round(0.4 * limit * ((k % 7) - 3) / 3, 6)
        data = c.encode_cmd(torque, k, True)
        if k % 2:  # every other command arrives intact
            side.on_frame(Frame(c.cmd.frame_id, data), plant, 0.0)
            good_torque = torque
            assert abs(node.drive.command - good_torque) < 1e-9
            continue
        ((_, bad),) = flip.plan(can.Message(arbitration_id=c.cmd.frame_id, is_extended_id=False, data=data), 0.0)
        bad_data = bytes(bad.data)
        try:
            said = c.cmd.codec.decode(bad_data)[0]  # what the bits say, CRC aside
        except SignalRangeError:
            said = None  # the range check alone would catch this one
        if said is not None and lo <= said <= hi and said != torque:
            altered_in_range += 1  # a different, plausible torque: without a CRC it would be applied
        side.on_frame(Frame(c.cmd.frame_id, bad_data), plant, 0.0)
        assert abs(node.drive.command - good_torque) < 1e-9, f"cycle {k}: altered command applied"
    flips = flip.counts["flipped"]
    assert altered_in_range > 20  # the test exercises what it claims
    assert side.crc_errors == flips and node.drive.rejected_frames == flips
    assert side.counter_errors == 0  # rejected before the counter is looked at
    assert any("E2E CRC" in reason for reason in node.errors.by_reason)


def test_a_command_for_another_node_fails_the_crc() -> None:
    node, plant, side = _drive()
    other = CanhilCodec(node=2)
    data = other.encode_cmd(0.1, 1, True)  # node 2's command, arriving under node 1's id
    side.on_frame(Frame(side.codec.cmd.frame_id, data), plant, 0.0)
    assert side.crc_errors == 1 and node.drive.command == 0.0


def test_a_third_party_encoder_with_the_profile_1_crc_is_accepted() -> None:
    """cantools from the DBC (as a bench tool would build it), CRC by the published formula."""
    node, plant, side = _drive()
    msg = cantools.database.load_file(str(DBC)).get_message_by_name("TorqueCmd")
    data = bytearray(msg.encode({"Torque_Cmd": 0.25, "Cmd_Counter": 1, "Enable": 1, "Fault_Reset": 0, "Cmd_Crc": 0}))
    fid = msg.frame_id
    data[7] = crc8_sae_j1850(bytes([fid & 0xFF, fid >> 8]) + bytes(data[:7]), start=0x00, xor_out=0x00)
    side.on_frame(Frame(fid, bytes(data)), plant, 0.0)
    assert side.crc_errors == 0 and abs(node.drive.command - 0.25) < 1e-9


def test_a_crc_signal_that_is_not_a_whole_byte_is_a_clear_dbc_error(tmp_path: Path) -> None:
    text = DBC.read_text().replace("SG_ Cmd_Crc : 56|8@1+", "SG_ Cmd_Crc : 52|8@1+")
    bad = tmp_path / "crc-unaligned.dbc"
    bad.write_text(text)
    with pytest.raises(DbcError, match=r"TorqueCmd\.Cmd_Crc must be one whole unsigned byte.*start 52"):
        CanhilCodec(bad)


def test_the_crc_in_place_and_compiled_is_the_published_formula_over_the_covered_bytes() -> None:
    """e2e_p01_crc works on the data where it is (no copy), e2e_p01_crc_of and the command codec's own
    compiled CRC read the bytes by position: all are CRC-8 SAE J1850 (start 0, XOR 0) over the data id's
    low and high byte and every byte but the CRC's, for any data id, CRC position and payload."""
    rng = random.Random(5)
    for _ in range(300):
        length = rng.randint(1, 8)
        crc_byte = rng.randrange(length)
        data_id = rng.randrange(0x10000)
        data = bytes(rng.randrange(256) for _ in range(length))
        covered = bytes((data_id & 0xFF, data_id >> 8)) + data[:crc_byte] + data[crc_byte + 1 :]
        want = crc8_sae_j1850(covered, start=0x00, xor_out=0x00)
        assert e2e_p01_crc(data_id, data, crc_byte) == want
        assert e2e_p01_crc(data_id, bytearray(data), crc_byte) == want
        assert e2e_p01_crc_of(data_id, length, crc_byte)(data) == want
    with pytest.raises(ValueError, match=r"data id must be 0\.\.0xFFFF"):
        e2e_p01_crc_of(0x10000, 8, 7)
    with pytest.raises(ValueError, match="CRC byte 8 is outside a 8-byte frame"):
        e2e_p01_crc_of(0x101, 8, 8)


def test_the_command_codec_fills_in_and_checks_the_crc_itself() -> None:
    """TorqueCmd's compiled encode with the CRC (what encode_cmd sends) gives the frame the codec and the
    published formula give; its decode returns the values, or None once any bit is off."""
    c = CanhilCodec(node=3)
    assert c.cmd_e2e is not None
    encode, decode = c.cmd_e2e
    rng = random.Random(9)
    for _ in range(200):
        torque, counter = round(rng.uniform(-2000, 2000), 6), rng.randrange(256)
        enable, reset = rng.randrange(2), rng.randrange(2)
        data = encode(torque, counter, enable, reset)
        plain = bytearray(c.cmd.codec.encode(torque, counter, enable, reset, 0))
        plain[c.cmd_crc_byte] = e2e_p01_crc(c.cmd.frame_id, plain, c.cmd_crc_byte)
        assert data == bytes(plain) == c.encode_cmd(torque, counter, bool(enable), bool(reset))
        assert decode(data) == c.cmd.codec.decode(data) and c.cmd_crc_problem(data) is None
        bit = rng.randrange(64)
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert decode(bytes(bad)) is None and c.cmd_crc_problem(bad) is not None
    with pytest.raises(SignalRangeError, match=r"TorqueCmd\.Cmd_Counter: expected a number, got None"):
        encode(0.0, None, 1, 0)
