"""DBC codec: frame layout and scaling come from the DBC, encode/decode are precompiled for the loop.

cantools' own strict encode costs ~15 µs per frame on our machines; the control loop encodes and
decodes a few frames per cycle at 1 kHz. So for every message whose signals are little-endian
integers or IEEE floats (the rig's own protocol and ODrive's) we generate a specialised Python
function with scaling, offsets, bit positions and range checks inlined as constants (~1 µs).
Anything else (big-endian, multiplexed) falls back to cantools itself, strict. Both paths raise
:class:`FrameError` subclasses that name the message, the signal and the bad value.
"""

from __future__ import annotations

import hashlib
import math
import numbers
import struct
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import cantools
import cantools.database

Number = int | float


class FrameError(ValueError):
    """A frame or a value does not fit the DBC."""


class FrameIdError(FrameError):
    """A frame id the codec does not know."""


class FrameLengthError(FrameError):
    """A frame whose length differs from the DBC."""


class SignalRangeError(FrameError):
    """A value that is NaN, infinite, or outside the DBC range of its signal."""


class DbcError(ValueError):
    """The DBC file cannot be loaded or lacks a message/signal the rig needs."""


def load_dbc(path: str | Path) -> cantools.database.Database:
    path = Path(path)
    if not path.is_file():
        raise DbcError(f"DBC file {path} does not exist")
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as exc:  # cantools raises several parser error types
        raise DbcError(f"DBC file {path} cannot be parsed: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise DbcError(f"{path} is not a CAN DBC database")
    return db


def _physical_limits(sig: Any) -> tuple[float, float]:
    """The physical range of a signal: the DBC [min|max] if given, else what its raw bits can hold."""
    if sig.is_float:
        raw_lo, raw_hi = (
            (-3.4028234663852886e38, 3.4028234663852886e38)
            if sig.length == 32
            else (-1.7976931348623157e308, 1.7976931348623157e308)
        )
    elif sig.is_signed:
        raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << sig.length) - 1
    scale, offset = sig.scale, sig.offset
    a, b = raw_lo * scale + offset, raw_hi * scale + offset
    lo, hi = min(a, b), max(a, b)
    if sig.minimum is not None:
        lo = max(lo, sig.minimum) if not sig.is_float else sig.minimum
    if sig.maximum is not None:
        hi = min(hi, sig.maximum) if not sig.is_float else sig.maximum
    return float(lo), float(hi)


def _compilable(msg: Any) -> str | None:
    """None if the fast path can encode this message exactly like cantools, else the reason why not."""
    if msg.is_multiplexed():
        return "multiplexed"
    for sig in msg.signals:
        if sig.byte_order != "little_endian":
            return f"signal {sig.name} is big-endian"
        if sig.is_float and (sig.length not in (32, 64) or sig.start % 8):
            return f"float signal {sig.name} is not byte-aligned 32/64 bits"
        if sig.start + sig.length > 8 * msg.length:
            return f"signal {sig.name} extends past the frame"
    return None


class MessageCodec:
    """Encode/decode one DBC message. ``signals`` fixes the positional order of values."""

    def __init__(self, msg: Any) -> None:
        self.message = msg
        self.name: str = msg.name
        self.frame_id: int = msg.frame_id
        self.is_extended_id: bool = msg.is_extended_frame
        self.length: int = msg.length
        self.signals: tuple[str, ...] = tuple(s.name for s in msg.signals)
        self.limits: dict[str, tuple[float, float]] = {s.name: _physical_limits(s) for s in msg.signals}
        self.units: dict[str, str] = {s.name: s.unit or "" for s in msg.signals}
        reason = _compilable(msg)
        self._with_crc: dict[tuple[str, str], tuple[Callable, Callable]] = {}
        self.compiled = reason is None
        self.fallback_reason = reason
        if self.compiled:
            self.encode, self.decode = _compile(msg, self.limits)
        else:
            self.encode, self.decode = self._cantools_encode, self._cantools_decode

    def with_crc(self, signal: str, crc: tuple[str, Mapping[str, Any]]) -> tuple[Callable, Callable] | None:
        """Compiled encode and decode of this message where ``signal`` is an end-to-end CRC byte:
        ``crc`` is its expression over the frame's bytes ``data`` and the names it uses
        (:func:`hil.wire.e2e.e2e_p01_source`). encode takes the other signals' values and fills the CRC
        in; decode returns None for a frame whose CRC does not match. None: not a compiled message."""
        if not self.compiled:
            return None
        i = self.signals.index(signal)
        sig = self.message.signals[i]
        if sig.length != 8 or sig.start % 8 or sig.is_signed or sig.is_float or sig.scale != 1 or sig.offset != 0:
            raise DbcError(
                f"{self.name}.{signal}: a CRC must be one whole unsigned byte, "
                f"got start {sig.start}, length {sig.length}"
            )
        expression, names = crc
        key = (signal, expression)  # compiled once per codec (codecs are shared: shared_codec)
        if key not in self._with_crc:
            self._with_crc[key] = _compile(self.message, self.limits, (i, expression), names)
        return self._with_crc[key]

    # -- dict conveniences (not for the hot loop) -------------------------------------------------
    def encode_dict(self, values: Mapping[str, Number]) -> bytes:
        missing = [s for s in self.signals if s not in values]
        if missing:
            raise FrameError(f"{self.name}: missing signal value(s) {', '.join(missing)}")
        unknown = sorted(set(values) - set(self.signals))
        if unknown:
            raise FrameError(f"{self.name}: unknown signal(s) {', '.join(unknown)}")
        return self.encode(*(values[s] for s in self.signals))

    # -- fallback through cantools ------------------------------------------------------------------
    def _cantools_encode(self, *values: Number) -> bytes:
        if len(values) != len(self.signals):
            raise FrameError(f"{self.name}: expected {len(self.signals)} values, got {len(values)}")
        for name, value in zip(self.signals, values, strict=True):
            _check_range(self.name, name, value, *self.limits[name])
        return bytes(self.message.encode(dict(zip(self.signals, values, strict=True)), strict=True))

    def _cantools_decode(self, data: bytes | bytearray) -> tuple[Number, ...]:
        if len(data) != self.length:
            raise FrameLengthError(f"{self.name}: frame of {len(data)} bytes, the DBC says {self.length}")
        d = self.message.decode(bytes(data), decode_choices=False, scaling=True)
        out = tuple(d[s] for s in self.signals)
        for name, value in zip(self.signals, out, strict=True):  # no mutate(True -> False): built from signals
            _check_range(self.name, name, value, *self.limits[name])
        return out


def _check_range(msg: str, sig: str, value: Number, lo: float, hi: float) -> None:
    if isinstance(value, bool):
        value = int(value)
    if not isinstance(value, int | float):
        raise SignalRangeError(f"{msg}.{sig}: expected a number, got {value!r}")
    if not (lo <= value <= hi):  # also false for NaN
        if isinstance(value, float) and math.isnan(value):
            raise SignalRangeError(f"{msg}.{sig} = nan is not a number")
        raise SignalRangeError(f"{msg}.{sig} = {value!r} is outside the DBC range [{lo:g}, {hi:g}]")


def _int_literal(value: Any, what: str) -> str:
    """A DBC integer (bit position, length) as source text; anything but a plain int is refused."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise DbcError(f"{what} is {value!r}, not an integer")
    return repr(int(value))


def _float_literal(value: Any, what: str) -> str:
    """A DBC scale or offset as source text: a finite int or float, rendered by repr of the number."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DbcError(f"{what} is {value!r}, not a finite number")
    return repr(int(value)) if isinstance(value, int) else repr(float(value))


def _compile(
    msg: Any,
    limits: Mapping[str, tuple[float, float]],
    crc: tuple[int, str] | None = None,
    crc_names: Mapping[str, Any] | None = None,
) -> tuple[Callable, Callable]:
    """Generate encode(*values) -> bytes and decode(data) -> tuple for one message.

    ``crc``: (index of a signal, expression): that signal is an end-to-end CRC byte (a whole unscaled
    byte) computed by the expression from the frame's other bytes (``data``; :mod:`hil.wire.e2e` writes
    it). encode then takes every other signal's value and fills the CRC in; decode returns None for a
    frame whose CRC does not match (integrity first: its signals are not looked at).

    The generated source holds only identifiers of our own and numbers rendered by ``repr`` of an
    int or float. Names from the DBC (message, signal) reach the code as values in its namespace,
    never as source text: a hostile DBC or KCD file cannot inject code.
    """
    n = _int_literal(msg.length, f"message {msg.name!r} length")
    ci = -1 if crc is None else crc[0]
    args = [i for i in range(len(msg.signals)) if i != ci]
    enc_args = ", ".join(f"v{i}" for i in args)
    enc: list[str] = [f"def encode({enc_args}):"]
    dec: list[str] = [
        "def decode(data):",
        f"    if len(data) != {n}:",
        f"        raise FrameLengthError(MSG + ': frame of %d bytes, the DBC says {n}' % len(data))",
    ]
    if crc is not None:
        dec.append(f"    if data[{msg.signals[ci].start // 8}] != {crc[1]}:")
        dec.append("        return None")
    dec.append("    raw = _from_bytes(data, 'little')")
    parts: list[str] = []
    outs: list[str] = []
    consts: dict[str, Any] = {"MSG": str(msg.name)}
    for i, sig in enumerate(msg.signals):
        what = f"signal {sig.name!r} of {msg.name!r}"
        start = _int_literal(sig.start, f"{what} start bit")
        length = int(_int_literal(sig.length, f"{what} length"))
        scale = _float_literal(sig.scale, f"{what} scale")
        offset = _float_literal(sig.offset, f"{what} offset")
        lo, hi = limits[sig.name]
        consts[f"LO{i}"], consts[f"HI{i}"], consts[f"SIG{i}"] = lo, hi, str(sig.name)
        mask = (1 << length) - 1
        # the limits inline as literals where they are finite (a constant, not a name looked up per frame)
        lo_src = _float_literal(lo, "") if math.isfinite(lo) else f"LO{i}"
        hi_src = _float_literal(hi, "") if math.isfinite(hi) else f"HI{i}"
        identity = sig.scale == 1 and sig.offset == 0
        # an integer field's integral limits as int literals: the same comparison for every number, but
        # an int compared with an int (what the loop passes) is cheaper than with a float
        int_limits = identity and not sig.is_float and float(lo).is_integer() and float(hi).is_integer()
        lo_enc = repr(int(lo)) if int_limits else lo_src
        hi_enc = repr(int(hi)) if int_limits else hi_src
        if i == ci:  # the CRC byte: decoded as it is, encoded last (below)
            dec.append(f"    p{i} = (raw >> {start}) & {mask}")
            if not _raw_within(sig, lo, hi):
                dec.append(f"    if not ({lo_src} <= p{i} <= {hi_src}): _range(MSG, SIG{i}, p{i}, LO{i}, HI{i})")
            outs.append(f"p{i}")
            continue
        enc.append(f"    if not ({lo_enc} <= v{i} <= {hi_enc}): _range(MSG, SIG{i}, v{i}, LO{i}, HI{i})")
        if sig.is_float:
            fmt = "<f" if length == 32 else "<d"
            consts[f"PK{i}"] = struct.Struct(fmt).pack
            consts[f"UP{i}"] = struct.Struct("<I" if length == 32 else "<Q").unpack
            consts[f"FPK{i}"] = struct.Struct("<I" if length == 32 else "<Q").pack
            consts[f"FUP{i}"] = struct.Struct(fmt).unpack
            phys = f"v{i}" if identity else f"((v{i} - {offset}) / {scale})"
            enc.append(f"    r{i} = UP{i}(PK{i}({phys}))[0]")
            dec.append(f"    r{i} = FUP{i}(FPK{i}((raw >> {start}) & {mask}))[0]")
        else:
            if identity:
                # round() of an int is the int itself, at ten times the cost of asking whether it is one
                enc.append(f"    r{i} = v{i} if v{i}.__class__ is int else round(v{i})")
            elif sig.offset == 0 and float(sig.scale).is_integer():
                # cantools' LinearIntegerConversion keeps exact integer division when possible
                enc.append(f"    r{i} = _lin_int(v{i}, {int(sig.scale)!r}, 0)")
            elif sig.offset == 0:  # x - 0 is x for every float, -0.0 and NaN included: no subtraction
                enc.append(f"    r{i} = round(v{i} / {scale})")
            else:
                enc.append(f"    r{i} = round((v{i} - {offset}) / {scale})")
            shifted = "raw" if start == "0" else f"(raw >> {start})"
            # an unsigned field without scaling: the raw bits are the value, no second name for them
            dec.append(f"    {'p' if identity and not sig.is_signed else 'r'}{i} = {shifted} & {mask}")
            if sig.is_signed:
                dec.append(f"    if r{i} & {1 << (length - 1)}: r{i} -= {1 << length}")
        # an unsigned integer field checked within [0, mask] is its own raw value: no mask needed
        bare = int_limits and not sig.is_signed and lo >= 0 and hi <= mask
        field = f"r{i}" if bare else f"(r{i} & {mask})"
        parts.append(field if start == "0" else f"({field} << {start})")
        if identity and (sig.is_float or sig.is_signed):
            dec.append(f"    p{i} = r{i}")
        elif not identity:
            dec.append(f"    p{i} = r{i} * {scale} + {offset}")
        if sig.is_float or not _raw_within(sig, lo, hi):
            # (an integer field whose every raw value is within the DBC range cannot fail the check)
            dec.append(f"    if not ({lo_src} <= p{i} <= {hi_src}): _range(MSG, SIG{i}, p{i}, LO{i}, HI{i})")
        outs.append(f"p{i}")
    if crc is None:
        enc.append(f"    return ({' | '.join(parts) or '0'}).to_bytes({n}, 'little')")
    else:  # the frame with a 0 in the CRC byte (which the CRC does not cover), then the CRC in it
        enc.append(f"    raw = {' | '.join(parts) or '0'}")
        enc.append(f"    data = raw.to_bytes({n}, 'little')")
        crc_at = _int_literal(msg.signals[ci].start, "CRC start bit")
        enc.append(f"    return (raw | ({crc[1]}) << {crc_at}).to_bytes({n}, 'little')")
    dec.append(f"    return ({', '.join(outs)}{',' if len(outs) == 1 else ''})")
    # a value of no number type (a str, None, an array) or data that is not bytes fails in the
    # arithmetic: the codec's own error, naming the signal and the value (a try costs nothing in 3.11)
    enc = [enc[0], "    try:", *("    " + line for line in enc[1:])]
    values = f"({enc_args}{',' if len(args) == 1 else ''})"
    enc += ["    except (_TypeError, _StructError):", f"        _refuse_type(MSG, SIGS, {values})", "        raise"]
    dec = [dec[0], "    try:", *("    " + line for line in dec[1:])]
    dec += ["    except _TypeError:", "        _refuse_data(MSG, data)", "        raise"]
    consts["SIGS"] = tuple(str(msg.signals[i].name) for i in args)
    src = "\n".join(enc) + "\n\n" + "\n".join(dec) + "\n"
    namespace: dict[str, Any] = {
        "__builtins__": {"round": round, "len": len, "int": int},
        "_from_bytes": int.from_bytes,
        "_range": _raise_range,
        "_lin_int": _linear_int_raw,
        "FrameLengthError": FrameLengthError,
        "_TypeError": TypeError,
        "_StructError": struct.error,
        "_refuse_type": _refuse_type,
        "_refuse_data": _refuse_data,
        **(crc_names or {}),
        **consts,
    }
    exec(compile(src, "<canhil codec>", "exec"), namespace)
    return namespace["encode"], namespace["decode"]


def _raw_within(sig: Any, lo: float, hi: float) -> bool:
    """Every raw value of this integer signal decodes to a physical value within [lo, hi]."""
    if sig.is_signed:
        raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << sig.length) - 1
    a, b = raw_lo * sig.scale + sig.offset, raw_hi * sig.scale + sig.offset
    return lo <= min(a, b) and max(a, b) <= hi


def _raise_range(msg: str, sig: str, value: Any, lo: float, hi: float) -> None:
    _check_range(msg, sig, value, lo, hi)
    raise SignalRangeError(f"{msg}.{sig}: bad value {value!r}")  # e.g. a non-number that compared


def _refuse_type(msg: str, signals: tuple[str, ...], values: tuple[Any, ...]) -> None:
    """A compiled encode failed on a type: the first value that is no real number is what it was."""
    for sig, value in zip(signals, values, strict=True):
        if not isinstance(value, numbers.Real):  # bool, int, float, Fraction, numpy scalars are
            raise SignalRangeError(f"{msg}.{sig}: expected a number, got {value!r:.80}") from None


def _refuse_data(msg: str, data: Any) -> None:
    """A compiled decode failed on a type: the frame's data was not bytes."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise FrameError(f"{msg}: expected the frame's data bytes, got {type(data).__name__} {data!r:.80}") from None


def _linear_int_raw(value: Number, scale: int, offset: int) -> int:
    raw = value - offset
    quotient, remainder = divmod(raw, scale)
    return round(quotient if remainder == 0 else raw / scale)


class DbcCodec:
    """All messages of one DBC, by name and by frame id."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.db = load_dbc(self.path)
        self.messages: dict[str, MessageCodec] = {m.name: MessageCodec(m) for m in self.db.messages}
        self.by_id: dict[int, MessageCodec] = {c.frame_id: c for c in self.messages.values()}

    def message(self, name: str) -> MessageCodec:
        try:
            return self.messages[name]
        except KeyError:
            raise DbcError(f"{self.path.name}: no message {name!r} (has: {', '.join(self.messages)})") from None

    def require(self, name: str, signals: Iterable[str], length: int | None = None) -> MessageCodec:
        """The message ``name`` with exactly these signals in this order of use; clear error otherwise."""
        codec = self.message(name)
        missing = [s for s in signals if s not in codec.signals]
        if missing:
            raise DbcError(f"{self.path.name}: message {name} lacks signal(s) {', '.join(missing)}")
        if length is not None and codec.length != length:
            raise DbcError(f"{self.path.name}: message {name} is {codec.length} bytes, the rig needs {length}")
        return codec

    def decode(self, frame_id: int, data: bytes | bytearray) -> tuple[MessageCodec, tuple[Number, ...]]:
        codec = self.by_id.get(frame_id)
        if codec is None:
            raise FrameIdError(f"frame id 0x{frame_id:X} is not in {self.path.name}")
        return codec, codec.decode(data)


_SHARED: dict[tuple[str, str], DbcCodec] = {}


def shared_codec(path: str | Path) -> DbcCodec:
    """The compiled codec of a DBC, compiled once per process and content (keyed by the file's
    SHA-256): the runner checks every variant's profile, and a served node runs variant after
    variant, all with the same DBC. Codecs hold no state, so sharing one is safe; an edited DBC
    has another hash and is compiled again."""
    path = Path(path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return DbcCodec(path)  # a missing or unreadable file: DbcCodec's own clear error
    key = (str(path.resolve()), digest)
    codec = _SHARED.get(key)
    if codec is None:
        codec = _SHARED[key] = DbcCodec(path)
    return codec
