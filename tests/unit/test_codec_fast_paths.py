"""The codec's shortcuts change nothing a frame can show: the DBC is parsed once per unchanged file, and
a decode range check is left out only where an integer field cannot hold a value outside its range."""

from __future__ import annotations

import os
import re
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

from hil.wire.codec import FrameError, SignalRangeError, shared_codec

RIG_DBC = Path(__file__).resolve().parents[2] / "dbc" / "canhil.dbc"


def test_one_codec_per_unchanged_file_and_a_new_one_when_it_changes(tmp_path: Path) -> None:
    dbc = tmp_path / "rig.dbc"
    dbc.write_text(RIG_DBC.read_text())
    first = shared_codec(dbc)
    assert shared_codec(dbc) is first
    # the drive state field narrowed to [0|5]: a changed file is parsed again, and its range holds
    dbc.write_text(dbc.read_text().replace("Drive_State : 40|3@1+ (1,0) [0|7]", "Drive_State : 40|3@1+ (1,0) [0|5]"))
    st = dbc.stat()
    os.utime(dbc, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    second = shared_codec(dbc)
    assert second is not first
    status = second.message("DriveStatus")
    ok = status.encode(0.5, 1, 5, 0, 0, 0, 3, 0)
    assert status.decode(ok)[2] == 5
    six = bytearray(ok)
    six[5] = (six[5] & ~0x07) | 6  # Drive_State = 6: fits the 3 bits, not the DBC's [0|5]
    with pytest.raises(SignalRangeError, match="Drive_State"):
        status.decode(bytes(six))
    assert first.message("DriveStatus").decode(bytes(six))[2] == 6  # the old file's [0|7] took it


def test_a_scaled_field_wider_than_its_range_is_still_checked() -> None:
    status = shared_codec(RIG_DBC).message("DriveStatus")
    frame = bytearray(status.encode(0.0, 0, 0, 0, 0, 0, 0, 0))
    frame[0:4] = (2_100_000_000).to_bytes(4, "little", signed=True)  # 2100 N: the 32 bits hold it, [-2000|2000] not
    with pytest.raises(SignalRangeError, match="Applied_Torque"):
        status.decode(bytes(frame))


def test_integers_and_floats_encode_as_before() -> None:
    fb = shared_codec(RIG_DBC).message("EncoderFb")
    assert fb.encode(5, -3, 7) == fb.encode(5.0, -3.0, 7.0) == fb.encode(4.6, -3.4, 7.2)
    assert fb.encode(True, 0, 0) == fb.encode(1, 0, 0)  # a bool is no int here: round() as before
    assert fb.decode(fb.encode(2.5, 0, 0))[0] == 2  # round half to even, as round() does


@pytest.mark.parametrize("bad", ["1", None, 1j, [1.0], np.array([0.5]), Decimal("0.5")])
def test_a_value_of_no_number_type_is_the_codecs_error_naming_signal_and_value(bad: object) -> None:
    """Not Python's TypeError from inside the compiled function: a FrameError the loop and the nodes
    handle, naming the message, the signal and the value, whichever position the bad value is in."""
    for mc in shared_codec(RIG_DBC).messages.values():
        assert mc.compiled
        good = [0] * len(mc.signals)
        mc.encode(*good)
        for i, sig in enumerate(mc.signals):
            if isinstance(bad, Decimal) and mc.message.signals[i].scale == 1:
                continue  # an unscaled integer field rounds a Decimal like an int: nothing fails
            values = list(good)
            values[i] = bad
            with pytest.raises(SignalRangeError, match=re.escape(f"{mc.name}.{sig}: expected a number, got {bad!r}")):
                mc.encode(*values)


@pytest.mark.parametrize("data", ["\x00" * 8, None, 12345678])
def test_data_that_is_not_bytes_is_the_codecs_error(data: object) -> None:
    fb = shared_codec(RIG_DBC).message("EncoderFb")
    with pytest.raises(FrameError, match=f"EncoderFb: expected the frame's data bytes, got {type(data).__name__}"):
        fb.decode(data)  # type: ignore[arg-type]
