"""Bus specs (``INTERFACE:CHANNEL[,key=value,...]``): parse them, pick the default, open the bus.

Examples: ``socketcan:vcan0``, ``virtual:rig``, ``unixcan:rig``, ``pcan:PCAN_USBBUS1,bitrate=500000``,
``slcan:/dev/ttyACM0,bitrate=1000000``. ``default`` (or an empty spec) means the automatic choice of
:func:`default_bus_spec`. Errors name the spec and the cause and are :class:`BusError`, never a bare
traceback from inside python-can.
"""

from __future__ import annotations

import difflib
import errno
import os
import re
import socket
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import can
from can.interfaces import BACKENDS

ENV_BUS = "CANHIL_BUS"
FALLBACK_SPEC = "unixcan:canhil"
VCAN_SPEC = "socketcan:vcan0"
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_INT_RE = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[bB][01]+|0[oO][0-7]+|\d+)")
_BOOLS = {"true": True, "false": False, "yes": True, "no": False, "on": True, "off": False}
# Keys that open_bus() passes itself, or that python-can's Bus() would misread.
_RESERVED_KEYS = {"interface", "channel", "can_filters", "bustype", "context", "config_context"}
_VCAN_HINT = "start one with `hil vcan up`, run under `hil vcan exec ...`, or use the default bus"


class BusError(RuntimeError):
    """A bus could not be opened; the message names the spec and the cause."""


class BusSpecError(BusError, ValueError):
    """A bus spec string is malformed (also a ValueError: it is bad input)."""


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec. ``str(spec)`` gives the spec back in canonical form."""

    interface: str
    channel: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # frozen all the way down: a spec can be shared between threads and used as a dict key
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    def __hash__(self) -> int:
        return hash((self.interface, self.channel, tuple(sorted(self.options.items()))))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BusSpec):
            return NotImplemented
        return (self.interface, self.channel, dict(self.options)) == (
            other.interface,
            other.channel,
            dict(other.options),
        )

    def __str__(self) -> str:
        parts = [f"{self.interface}:{self.channel}"]
        parts += [f"{k}={_format_value(v)}" for k, v in self.options.items()]
        return ",".join(parts)


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _parse_value(text: str) -> Any:
    """int (also 0x/0b/0o), float, bool (true/false/yes/no/on/off), else the string itself."""
    if _INT_RE.fullmatch(text):
        return int(text, 0) if not re.fullmatch(r"[+-]?0\d+", text) else int(text, 10)
    low = text.lower()
    if low in _BOOLS:
        return _BOOLS[low]
    if low not in {"nan", "inf", "-inf", "+inf", "infinity", "-infinity"}:
        try:
            return float(text)
        except ValueError:
            pass
    return text


def known_interfaces() -> list[str]:
    """python-can's interface names, including plugins registered by entry point (e.g. unixcan)."""
    return sorted(BACKENDS)


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse ``INTERFACE:CHANNEL[,key=value,...]``; ``default`` or empty resolves via default_bus_spec()."""
    if not isinstance(spec, str):
        raise BusSpecError(f"bus spec must be a string like 'unixcan:rig', got {spec!r}")
    text = spec.strip()
    if text.lower() in {"", "default", "auto"}:
        resolved, _reason = default_bus_spec()
        if resolved.strip().lower() in {"", "default", "auto"}:
            raise BusSpecError(f"{ENV_BUS}={resolved!r} must name a bus, not 'default'")
        return parse_bus_spec(resolved)
    head, sep, rest = text.partition(":")
    if not sep:
        raise BusSpecError(
            f"bus spec {spec!r}: expected INTERFACE:CHANNEL[,key=value,...], e.g. 'unixcan:rig' or 'socketcan:vcan0'"
        )
    interface = head.strip()
    if not interface:
        raise BusSpecError(f"bus spec {spec!r}: interface is empty (before ':')")
    known = known_interfaces()
    if interface not in known:
        close = difflib.get_close_matches(interface, known, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise BusSpecError(f"bus spec {spec!r}: unknown interface {interface!r}; {hint}known: {', '.join(known)}")
    fields = rest.split(",")
    channel = fields[0].strip()
    if not channel:
        raise BusSpecError(f"bus spec {spec!r}: channel is empty (after '{interface}:')")
    options: dict[str, Any] = {}
    for item in fields[1:]:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise BusSpecError(f"bus spec {spec!r}: option {item.strip()!r} is not key=value")
        if not _KEY_RE.fullmatch(key):
            raise BusSpecError(f"bus spec {spec!r}: option name {key!r} is not a valid identifier")
        if key in _RESERVED_KEYS:
            raise BusSpecError(f"bus spec {spec!r}: option {key!r} cannot be set in a spec")
        if key in options:
            raise BusSpecError(f"bus spec {spec!r}: option {key!r} given twice")
        value = value.strip()
        if not value:
            raise BusSpecError(f"bus spec {spec!r}: option {key!r} has an empty value")
        options[key] = _parse_value(value)
    return BusSpec(interface, channel, options)


def socketcan_problem(channel: str = "vcan0") -> str | None:
    """Why ``socketcan:<channel>`` cannot work here, or None if it looks usable."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return "this platform has no SocketCAN (no AF_CAN in Python's socket module)"
    try:
        socket.socket(af_can, socket.SOCK_RAW, getattr(socket, "CAN_RAW", 1)).close()
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return f"kernel has no SocketCAN (AF_CAN errno {exc.errno})"
        return f"cannot open an AF_CAN socket (errno {exc.errno}: {exc.strerror})"
    net = f"/sys/class/net/{channel}"
    if not os.path.exists(net):
        return f"no {channel} interface"
    try:
        with open(f"{net}/flags") as f:
            up = int(f.read().strip(), 16) & 0x1  # IFF_UP
    except (OSError, ValueError):
        return None
    return None if up else f"{channel} is down (`ip link set up {channel}`)"


def default_bus_spec() -> tuple[str, str]:
    """(spec, reason): $CANHIL_BUS if set, else socketcan:vcan0 if usable, else unixcan:canhil."""
    env = os.environ.get(ENV_BUS, "").strip()
    if env:
        return env, f"{ENV_BUS} is set"
    problem = socketcan_problem("vcan0")
    if problem is None:
        return VCAN_SPEC, "vcan0 is up and the kernel has SocketCAN"
    return FALLBACK_SPEC, problem


def open_bus(
    spec: str | BusSpec,
    *,
    receive_own_messages: bool = False,
    can_filters: can.typechecking.CanFilters | None = None,
    fd: bool = False,
) -> can.BusABC:
    """Open the bus ``spec`` names. Raises BusError naming the spec and the cause."""
    parsed = spec if isinstance(spec, BusSpec) else parse_bus_spec(spec)
    kwargs: dict[str, Any] = dict(parsed.options)
    # spec options and arguments combine: either one can ask for FD or own messages
    if fd or kwargs.get("fd") is True:
        kwargs["fd"] = True
    if receive_own_messages or kwargs.get("receive_own_messages") is True:
        kwargs["receive_own_messages"] = True
    if parsed.interface == "unixcan":
        # python-can interfaces swallow unknown keywords; for our own bus, catch typos in the spec
        from hil.bus.unixcan import IGNORED_OPTIONS, OPTIONS

        unknown = sorted(set(parsed.options) - OPTIONS - IGNORED_OPTIONS)
        if unknown:
            raise BusSpecError(
                f"bus spec {str(parsed)!r}: unixcan has no option {', '.join(map(repr, unknown))}; "
                f"it takes {', '.join(sorted(OPTIONS))}"
            )
    if parsed.interface == "socketcan":
        problem = socketcan_problem(parsed.channel)
        if problem is not None:
            hint = f"{_VCAN_HINT} ({FALLBACK_SPEC})"
            if not parsed.channel.startswith(("vcan", "vxcan")) and "no SocketCAN" not in problem:
                hint = f"check the adapter and `ip link set {parsed.channel} up type can bitrate ...`"
            raise BusError(f"cannot open bus {str(parsed)!r}: {problem}; {hint}")
    try:
        return can.Bus(
            interface=parsed.interface,
            channel=parsed.channel,
            can_filters=can_filters,
            ignore_config=True,  # the spec is the whole truth; no ~/.canrc or CAN_* env surprises
            **kwargs,
        )
    except BusError:
        raise
    except Exception as exc:
        raise BusError(f"cannot open bus {str(parsed)!r}: {_explain(parsed, exc)}") from exc


def _explain(spec: BusSpec, exc: Exception) -> str:
    """One line saying why python-can could not open ``spec`` (the cause stays in __cause__)."""
    what = f"{type(exc).__name__}: {exc}"
    # CanInterfaceNotImplementedError subclasses NotImplementedError: test it first
    if isinstance(exc, can.CanInterfaceNotImplementedError | ImportError | NameError):
        # NameError: some python-can drivers (kvaser) fail that way when the vendor library is absent
        return f"driver or Python module for interface {spec.interface!r} is missing ({what})"
    if isinstance(exc, NotImplementedError):
        return f"unknown interface {spec.interface!r} ({what})"
    if isinstance(exc, PermissionError):
        return f"permission denied ({what})"
    if isinstance(exc, OSError) and exc.errno in (errno.ENODEV, errno.ENXIO, errno.ENOENT):
        return f"channel {spec.channel!r} is not present ({what})"
    if isinstance(exc, TypeError):  # an option the interface's constructor does not take
        return f"bad option for interface {spec.interface!r} ({what})"
    return what
