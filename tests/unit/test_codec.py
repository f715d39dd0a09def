"""The precompiled codec is byte-for-byte cantools, and rejects what the DBC does not allow."""

from __future__ import annotations

import math
import random
from pathlib import Path

import cantools
import pytest

from hil.wire.codec import DbcCodec, DbcError, FrameIdError, FrameLengthError, SignalRangeError

ROOT = Path(__file__).resolve().parents[2]
RIG_DBC = ROOT / "dbc" / "canhil.dbc"
ODRIVE_DBC = ROOT / "tests" / "data" / "odrive-cansimple-0.6.10.dbc"


def _random_physical(sig, rng: random.Random) -> float:
    if sig.is_float:
        return float(f"{rng.uniform(-1e4, 1e4):.6g}") if sig.length == 32 else rng.uniform(-1e6, 1e6)
    if sig.is_signed:
        raw = rng.randint(-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1)
    else:
        raw = rng.randint(0, (1 << sig.length) - 1)
    value = raw * sig.scale + sig.offset
    if sig.minimum is not None:
        value = max(value, sig.minimum)
    if sig.maximum is not None:
        value = min(value, sig.maximum)
    if sig.scale != 1:  # off-grid values exercise the rounding
        value += rng.uniform(-0.49, 0.49) * sig.scale
        if sig.minimum is not None:
            value = max(value, sig.minimum)
        if sig.maximum is not None:
            value = min(value, sig.maximum)
    return value


@pytest.mark.parametrize("dbc", [RIG_DBC, ODRIVE_DBC], ids=["canhil", "odrive-0.6.10"])
def test_encode_decode_byte_identical_to_cantools(dbc: Path) -> None:
    db = cantools.database.load_file(str(dbc))
    codec = DbcCodec(dbc)
    rng = random.Random(1)
    checked = 0
    for msg in db.messages:
        mc = codec.message(msg.name)
        if not mc.compiled:
            continue
        for _ in range(300):
            values = {s.name: _random_physical(s, rng) for s in msg.signals}
            ours = mc.encode_dict(values)
            theirs = bytes(msg.encode(values, strict=True))
            assert ours == theirs, (msg.name, values)
            decoded = mc.decode(ours)
            expected = msg.decode(theirs, decode_choices=False)
            for name, value in zip(mc.signals, decoded, strict=True):
                ref = expected[name]
                assert value == ref or (math.isnan(value) and math.isnan(ref)), (msg.name, name)
            checked += 1
    assert checked > 100


def test_rig_protocol_is_fully_precompiled() -> None:
    codec = DbcCodec(RIG_DBC)
    assert all(m.compiled for m in codec.messages.values())


def test_out_of_range_and_nan_are_rejected_with_names() -> None:
    cmd = DbcCodec(RIG_DBC).message("TorqueCmd")
    _lo, hi = cmd.limits["Torque_Cmd"]
    with pytest.raises(SignalRangeError, match=r"TorqueCmd\.Torque_Cmd = nan"):
        cmd.encode(float("nan"), 0, 1, 0, 0)
    with pytest.raises(SignalRangeError, match=r"TorqueCmd\.Torque_Cmd = .*outside"):
        cmd.encode(hi * 1.5, 0, 1, 0, 0)
    with pytest.raises(SignalRangeError, match=r"TorqueCmd\.Cmd_Counter"):
        cmd.encode(0.0, 256, 1, 0, 0)
    # a frame whose raw bits decode beyond the DBC's physical range is refused on decode too
    raw_too_big = round(hi * 1.01 / 1e-6).to_bytes(4, "little", signed=True) + bytes(4)
    with pytest.raises(SignalRangeError, match=r"TorqueCmd\.Torque_Cmd"):
        cmd.decode(raw_too_big)


def test_wrong_length_and_unknown_id() -> None:
    codec = DbcCodec(RIG_DBC)
    with pytest.raises(FrameLengthError, match=r"TorqueCmd: frame of 7 bytes, the DBC says 8"):
        codec.message("TorqueCmd").decode(bytes(7))
    with pytest.raises(FrameIdError, match=r"0x123"):
        codec.decode(0x123, bytes(8))


def test_float_nan_from_bus_is_rejected() -> None:
    codec = DbcCodec(ODRIVE_DBC)
    msg = codec.message("Axis0_Set_Input_Torque")
    nan = bytes.fromhex("0000c07f") + bytes(msg.length - 4)
    with pytest.raises(SignalRangeError, match="Input_Torque"):
        msg.decode(nan)


def test_missing_signal_names_message_and_signal(tmp_path: Path) -> None:
    text = RIG_DBC.read_text().replace(' SG_ Enable : 40|1@1+ (1,0) [0|1] "" Drive\n', "")
    broken = tmp_path / "broken.dbc"
    broken.write_text(
        text.replace(
            'CM_ SG_ 257 Enable "0 disables the power stage (zero torque); a 0 also clears a latched fault.";\n', ""
        )
    )
    with pytest.raises(DbcError, match=r"TorqueCmd lacks signal.*Enable"):
        DbcCodec(broken).require("TorqueCmd", ["Torque_Cmd", "Cmd_Counter", "Enable"])


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="does not exist"):
        DbcCodec(tmp_path / "nope.dbc")
