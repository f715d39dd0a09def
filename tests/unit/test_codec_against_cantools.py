"""The precompiled codec is cantools, byte for byte, on every kind of signal a DBC can declare.

A synthetic DBC holds little-endian integers of every length from 1 to 17 bits, signed and unsigned,
at odd bit positions, with identity, integer, fractional and negative scales and non-zero offsets,
with and without a [min|max] narrower than the raw bits; IEEE floats of 32 and 64 bits, plain and
scaled; and messages the fast path must leave to cantools (big-endian, a float off the byte grid).
Random raw frames decode like cantools' own decode (or, outside the DBC range, are refused naming
the signal); random values encode to cantools' strict bytes; the range of each signal is the one the
DBC semantics give (raw bits times scale plus offset, cut by [min|max]) and both its edges are
accepted while a value just outside either is refused.
"""

from __future__ import annotations

import math
import random
import struct
from pathlib import Path

import cantools
import pytest

from hil.wire.codec import (
    DbcCodec,
    DbcError,
    FrameError,
    FrameIdError,
    FrameLengthError,
    SignalRangeError,
)

DBC = """VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 256 Ints: 8 A
 SG_ U1 : 0|1@1+ (1,0) [0|0] "" B
 SG_ S7 : 1|7@1- (1,0) [0|0] "" B
 SG_ U10 : 8|10@1+ (2,0) [0|0] "" B
 SG_ S13 : 18|13@1- (0.125,-3) [0|0] "" B
 SG_ U16 : 31|16@1+ (-0.5,7) [0|0] "" B
 SG_ S17 : 47|17@1- (0.01,2.5) [-100|300] "" B

BO_ 257 Floats: 8 A
 SG_ F32 : 0|32@1- (1,0) [0|0] "" B
 SG_ F32s : 32|32@1- (0.5,1) [-1000|1000] "" B

BO_ 258 Double: 8 A
 SG_ F64 : 0|64@1- (1,0) [0|0] "" B

BO_ 259 Motorola: 3 A
 SG_ BE16 : 7|16@0- (0.25,-3) [0|0] "" B
 SG_ LE8 : 16|8@1+ (1,0) [0|0] "" B

BO_ 260 OffGrid: 8 A
 SG_ F32odd : 4|32@1- (1,0) [-5|5] "" B

BO_ 261 Narrow: 2 A
 SG_ U12 : 0|12@1+ (3,0) [0|0] "" B
 SG_ U4 : 12|4@1+ (1,0) [2|9] "" B

SIG_VALTYPE_ 257 F32 : 1;
SIG_VALTYPE_ 257 F32s : 1;
SIG_VALTYPE_ 258 F64 : 2;
SIG_VALTYPE_ 260 F32odd : 1;
"""

F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]  # the largest finite IEEE single


@pytest.fixture(scope="module")
def dbc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("dbc") / "kinds.dbc"
    path.write_text(DBC)
    return path


@pytest.fixture(scope="module")
def ours(dbc: Path) -> DbcCodec:
    return DbcCodec(dbc)


@pytest.fixture(scope="module")
def theirs(dbc: Path):
    return cantools.database.load_file(str(dbc), strict=True)


def expected_limits(sig) -> tuple[float, float]:
    """The physical range by the DBC's semantics: what the raw bits hold, scaled, cut by [min|max]."""
    if sig.is_float:
        big = F32_MAX if sig.length == 32 else 1.7976931348623157e308
        lo, hi = -big * abs(sig.scale) + sig.offset, big * abs(sig.scale) + sig.offset
    else:
        raw = (-(2 ** (sig.length - 1)), 2 ** (sig.length - 1) - 1) if sig.is_signed else (0, 2**sig.length - 1)
        ends = [r * sig.scale + sig.offset for r in raw]
        lo, hi = min(ends), max(ends)
    if sig.minimum is not None:
        lo = sig.minimum if sig.is_float else max(lo, sig.minimum)
    if sig.maximum is not None:
        hi = sig.maximum if sig.is_float else min(hi, sig.maximum)
    return lo, hi


def test_which_messages_are_precompiled(ours: DbcCodec) -> None:
    for name in ("Ints", "Floats", "Double", "Narrow"):
        assert ours.message(name).compiled, name
    assert not ours.message("Motorola").compiled and "big-endian" in str(ours.message("Motorola").fallback_reason)
    off = ours.message("OffGrid")
    assert not off.compiled and "byte-aligned" in str(off.fallback_reason)


def test_limits_are_the_dbc_semantics(ours: DbcCodec, theirs) -> None:
    for msg in theirs.messages:
        mc = ours.message(msg.name)
        for sig in msg.signals:
            assert mc.limits[sig.name] == pytest.approx(expected_limits(sig), rel=1e-12), (msg.name, sig.name)
    assert ours.message("Ints").limits["U16"] == (7 - 0.5 * 65535, 7.0)  # a negative scale flips the ends
    assert ours.message("Narrow").limits["U4"] == (2.0, 9.0)
    assert ours.message("Floats").limits["F32"] == (-F32_MAX, F32_MAX)


def random_raw(sig, rng: random.Random) -> int:
    return rng.randrange(0, 1 << sig.length)


def frame_of(msg, raws: dict[str, int]) -> bytes:
    """Little-endian signals packed by hand from raw bit patterns (the DBC's bit numbering)."""
    word = 0
    for sig in msg.signals:
        word |= raws[sig.name] << sig.start
    return word.to_bytes(msg.length, "little")


@pytest.mark.parametrize("name", ["Ints", "Floats", "Double", "Narrow"])
def test_random_frames_decode_like_cantools_or_are_refused(ours: DbcCodec, theirs, name: str) -> None:
    msg = theirs.get_message_by_name(name)
    mc = ours.message(name)
    rng = random.Random(hash(name) & 0xFFFF)
    accepted = refused = 0
    for _ in range(600):
        data = frame_of(msg, {s.name: random_raw(s, rng) for s in msg.signals})
        expected = msg.decode(data, decode_choices=False, scaling=True)
        inside = all(
            isinstance(expected[s.name], int | float)
            and mc.limits[s.name][0] <= expected[s.name] <= mc.limits[s.name][1]
            for s in msg.signals
        )
        if inside:
            got = dict(zip(mc.signals, mc.decode(data), strict=True))
            for s in msg.signals:
                assert got[s.name] == pytest.approx(expected[s.name], rel=1e-12, abs=1e-12), (s.name, data.hex())
            accepted += 1
        else:
            with pytest.raises(SignalRangeError):
                mc.decode(data)
            refused += 1
    assert accepted > 50


@pytest.mark.parametrize("name", ["Ints", "Floats", "Double", "Narrow", "Motorola", "OffGrid"])
def test_random_values_encode_to_cantools_bytes(ours: DbcCodec, theirs, name: str) -> None:
    msg = theirs.get_message_by_name(name)
    mc = ours.message(name)
    rng = random.Random(len(name))
    for _ in range(400):
        values = {}
        for s in msg.signals:
            lo, hi = mc.limits[s.name]
            if s.is_float:
                lo, hi = max(lo, -1e6), min(hi, 1e6)
                values[s.name] = rng.uniform(lo, hi)
            else:  # a raw step inside the range, scaled: exactly representable as cantools rounds it
                r_lo, r_hi = sorted(((lo - s.offset) / s.scale, (hi - s.offset) / s.scale))
                values[s.name] = rng.randint(math.ceil(r_lo - 1e-9), math.floor(r_hi + 1e-9)) * s.scale + s.offset
                values[s.name] = min(max(values[s.name], lo), hi)
        expected = bytes(msg.encode(values, strict=True))
        assert mc.encode_dict(values) == expected, values
        back = dict(zip(mc.signals, mc.decode(expected), strict=True))
        theirs_back = msg.decode(expected, decode_choices=False, scaling=True)
        for s in msg.signals:
            assert back[s.name] == pytest.approx(theirs_back[s.name], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", ["Ints", "Floats", "Double", "Narrow", "Motorola", "OffGrid"])
def test_both_range_edges_encode_and_just_outside_is_refused(ours: DbcCodec, name: str) -> None:
    mc = ours.message(name)
    middle = {s: (lo + hi) / 2 for s, (lo, hi) in mc.limits.items()}
    for s, (lo, hi) in mc.limits.items():
        for edge, outward in ((lo, -1.0), (hi, 1.0)):
            values = dict(middle, **{s: edge})
            try:
                mc.encode_dict(values)
            except SignalRangeError as exc:  # pragma: no cover - the failure message
                raise AssertionError(f"{name}.{s} = {edge!r} is inside its range") from exc
            step = abs(edge) * 1e-6 + 1e-6
            beyond = edge + outward * step if math.isfinite(edge + outward * step) else outward * math.inf
            with pytest.raises(SignalRangeError, match=f"{name}.{s}"):
                mc.encode_dict(dict(middle, **{s: beyond}))
        with pytest.raises(SignalRangeError, match="nan"):
            mc.encode_dict(dict(middle, **{s: math.nan}))
        with pytest.raises(SignalRangeError, match=f"{name}.{s}: expected a number, got '1'"):
            mc.encode_dict(dict(middle, **{s: "1"}))  # compiled or through cantools: the same error


def test_the_largest_floats_encode_and_beyond_them_is_a_range_error(ours: DbcCodec) -> None:
    mc = ours.message("Floats")
    assert mc.decode(mc.encode(F32_MAX, 0.0))[0] == F32_MAX
    assert mc.decode(mc.encode(-F32_MAX, 0.0))[0] == -F32_MAX
    with pytest.raises(SignalRangeError, match="F32"):
        mc.encode(3.5e38, 0.0)  # would overflow the single: a range error, not struct's OverflowError
    d = ours.message("Double")
    assert d.decode(d.encode(1.7976931348623157e308)) == (1.7976931348623157e308,)
    with pytest.raises(SignalRangeError, match="F64"):
        d.encode(math.inf)
    with pytest.raises(SignalRangeError, match="F64"):
        d.decode(struct.pack("<d", math.nan))


def test_integer_scale_rounds_like_cantools(ours: DbcCodec, theirs) -> None:
    msg = theirs.get_message_by_name("Narrow")
    mc = ours.message("Narrow")
    for value in (0, 3, 4, 5, 6, 7, 8, 4.5, 1.5, 3 * 4095):
        expected = bytes(msg.encode({"U12": value, "U4": 5}, strict=True))
        assert mc.encode(value, 5) == expected, value
    assert mc.encode(True, 5) == mc.encode(1, 5)  # a bool is the integer it stands for


def test_frame_and_dbc_errors_name_what_is_wrong(ours: DbcCodec) -> None:
    for name in ("Ints", "Motorola"):
        mc = ours.message(name)
        with pytest.raises(FrameLengthError, match=f"{name}: frame of 2 bytes, the DBC says {mc.length}"):
            mc.decode(b"\x00\x00")
        with pytest.raises(FrameError, match="missing signal"):
            mc.encode_dict({})
        with pytest.raises(FrameError, match="unknown signal"):
            mc.encode_dict({**dict.fromkeys(mc.signals, 0), "Nope": 1})
    with pytest.raises(FrameError, match="expected 2 values, got 1"):
        ours.message("Motorola").encode(1.0)
    with pytest.raises(FrameIdError, match="0x7FF"):
        ours.decode(0x7FF, bytes(8))
    codec, values = ours.decode(261, ours.message("Narrow").encode(6, 2))
    assert codec.name == "Narrow" and values == (6, 2)
    with pytest.raises(DbcError, match="no message 'Nope'"):
        ours.message("Nope")
    with pytest.raises(DbcError, match="lacks signal"):
        ours.require("Narrow", ["U12", "X"])
    with pytest.raises(DbcError, match="is 2 bytes, the rig needs 8"):
        ours.require("Narrow", ["U12"], length=8)
    assert ours.require("Narrow", ["U4"], length=2).name == "Narrow"
    assert ours.require("Narrow", ["U4"]).frame_id == 261
    m = ours.message("Ints")
    assert (m.frame_id, m.is_extended_id, m.length, m.units["U1"]) == (256, False, 8, "")
