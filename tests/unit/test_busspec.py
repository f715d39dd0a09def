"""Bus specs: parsing, the default choice, and open_bus errors that name the spec and the cause."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from collections.abc import Iterator

import can
import pytest

from hil.bus import spec as busspec
from hil.bus import unixcan
from hil.bus.spec import BusError, BusSpec, BusSpecError, default_bus_spec, open_bus, parse_bus_spec

NO_AF_CAN = "kernel has no SocketCAN (AF_CAN errno 97)"
MISSING = r"driver or Python module .* missing"


@pytest.fixture(autouse=True)
def isolated(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv(busspec.ENV_BUS, raising=False)
    path = tempfile.mkdtemp(prefix="cu")
    monkeypatch.setenv(unixcan.ENV_DIR, path)
    yield
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.parametrize(
    ("text", "interface", "channel", "options"),
    [
        ("socketcan:vcan0", "socketcan", "vcan0", {}),
        ("virtual:rig", "virtual", "rig", {}),
        ("unixcan:rig", "unixcan", "rig", {}),
        ("pcan:PCAN_USBBUS1,bitrate=500000", "pcan", "PCAN_USBBUS1", {"bitrate": 500000}),
        ("slcan:/dev/ttyACM0,bitrate=1000000", "slcan", "/dev/ttyACM0", {"bitrate": 1000000}),
        (" unixcan : rig , fd = true ", "unixcan", "rig", {"fd": True}),
        (
            "virtual:x,a=0x10,b=1.5,c=off,d=hello,e=-3,f=007,g=1e3,h=nan",
            "virtual",
            "x",
            {"a": 16, "b": 1.5, "c": False, "d": "hello", "e": -3, "f": 7, "g": 1000.0, "h": "nan"},
        ),
    ],
)
def test_parse(text: str, interface: str, channel: str, options: dict) -> None:
    spec = parse_bus_spec(text)
    assert (spec.interface, spec.channel, dict(spec.options)) == (interface, channel, options)
    for key, value in options.items():
        assert type(spec.options[key]) is type(value)
    assert parse_bus_spec(str(spec)) == spec


def test_str_gives_the_spec_back() -> None:
    spec = parse_bus_spec("pcan:PCAN_USBBUS1,bitrate=500000,fd=TRUE")
    assert str(spec) == "pcan:PCAN_USBBUS1,bitrate=500000,fd=true"
    assert str(BusSpec("virtual", "rig")) == "virtual:rig"


def test_spec_is_frozen_and_hashable() -> None:
    spec = parse_bus_spec("virtual:rig,bitrate=500000")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.channel = "other"  # type: ignore[misc]
    with pytest.raises(TypeError):
        spec.options["bitrate"] = 1  # type: ignore[index]
    assert {spec: 1}[parse_bus_spec("virtual:rig,bitrate=500000")] == 1


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("vcan0", r"'vcan0': expected INTERFACE:CHANNEL"),
        (":vcan0", r"interface is empty"),
        ("sockecan:vcan0", r"unknown interface 'sockecan'; did you mean 'socketcan'"),
        ("nosuchthing:x", r"unknown interface 'nosuchthing'; known: .*unixcan"),
        ("socketcan:", r"channel is empty"),
        ("virtual:rig,bitrate", r"option 'bitrate' is not key=value"),
        ("virtual:rig,bit rate=1", r"option name 'bit rate'"),
        ("virtual:rig,bitrate=", r"option 'bitrate' has an empty value"),
        ("virtual:rig,a=1,a=2", r"option 'a' given twice"),
        ("virtual:rig,channel=x", r"option 'channel' cannot be set"),
        ("virtual:rig,can_filters=x", r"option 'can_filters' cannot be set"),
    ],
)
def test_bad_specs_name_the_problem(text: str, match: str) -> None:
    with pytest.raises(BusSpecError, match=match) as info:
        parse_bus_spec(text)
    assert isinstance(info.value, ValueError) and isinstance(info.value, RuntimeError)


def test_non_string_spec() -> None:
    with pytest.raises(BusSpecError, match="must be a string"):
        parse_bus_spec(42)  # type: ignore[arg-type]


def test_default_falls_back_to_unixcan_with_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(busspec, "socketcan_problem", lambda channel="vcan0": NO_AF_CAN)
    assert default_bus_spec() == ("unixcan:canhil", NO_AF_CAN)
    monkeypatch.setattr(busspec, "socketcan_problem", lambda channel="vcan0": "no vcan0 interface")
    assert default_bus_spec() == ("unixcan:canhil", "no vcan0 interface")
    for text in ("", "default", "  DEFAULT "):
        assert parse_bus_spec(text) == BusSpec("unixcan", "canhil")


def test_default_prefers_vcan0_when_usable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(busspec, "socketcan_problem", lambda channel="vcan0": None)
    spec, reason = default_bus_spec()
    assert spec == "socketcan:vcan0" and "vcan0" in reason


def test_env_var_overrides_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(busspec.ENV_BUS, "virtual:ci")
    assert default_bus_spec() == ("virtual:ci", "CANHIL_BUS is set")
    assert parse_bus_spec("default") == BusSpec("virtual", "ci")
    monkeypatch.setenv(busspec.ENV_BUS, "default")
    with pytest.raises(BusSpecError, match="CANHIL_BUS"):
        parse_bus_spec("")


def test_socketcan_problem_on_this_machine_is_a_reason_or_none() -> None:
    problem = busspec.socketcan_problem("vcan0")
    assert problem is None or (isinstance(problem, str) and problem)


def test_open_virtual_with_own_messages_and_filters() -> None:
    filters = [{"can_id": 0x10, "can_mask": 0x7FF, "extended": False}]
    with open_bus("virtual:t1", receive_own_messages=True, can_filters=filters) as bus:
        bus.send(can.Message(arbitration_id=0x11, is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x10, is_extended_id=False))
        rx = bus.recv(1.0)
        assert rx is not None and rx.arbitration_id == 0x10


def test_open_unixcan_from_spec_string_and_object() -> None:
    with open_bus("unixcan:rig,peer_timeout=0.5", fd=True) as a, open_bus(BusSpec("unixcan", "rig")) as b:
        assert isinstance(a, unixcan.UnixCanBus) and a.protocol == can.CanProtocol.CAN_FD
        a.send(can.Message(arbitration_id=5, data=b"hi"))
        rx = b.recv(1.0)
        assert rx is not None and bytes(rx.data) == b"hi"


def test_fd_from_spec_option() -> None:
    with open_bus("unixcan:rig,fd=true") as bus:
        assert bus.protocol == can.CanProtocol.CAN_FD


def test_socketcan_missing_is_explained_with_a_way_out(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(busspec, "socketcan_problem", lambda channel="vcan0": NO_AF_CAN)
    way_out = r"'socketcan:vcan0': kernel has no SocketCAN .*hil vcan up.*unixcan:canhil"
    with pytest.raises(BusError, match=way_out):
        open_bus("socketcan:vcan0")


def test_missing_hardware_channel_gets_a_hardware_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(busspec, "socketcan_problem", lambda channel="vcan0": f"no {channel} interface")
    with pytest.raises(BusError, match=r"'socketcan:can0': no can0 interface; check the adapter"):
        open_bus("socketcan:can0")
    with pytest.raises(BusError, match=r"'socketcan:vcan1': no vcan1 interface; .*hil vcan up"):
        open_bus("socketcan:vcan1")


def test_socketcan_absent_interface_on_this_machine() -> None:
    # Whatever this kernel offers, a made-up interface is never present.
    with pytest.raises(BusError, match=r"socketcan:nosuchcan9"):
        open_bus("socketcan:nosuchcan9")


@pytest.mark.parametrize(
    ("exc", "match"),
    [
        (can.CanInterfaceNotImplementedError("No module named 'serial'"), MISSING),
        (NameError("name 'canGetNumberOfChannels' is not defined"), MISSING),
        (NotImplementedError("CAN interface 'x' not supported"), r"unknown interface"),
        (PermissionError(13, "Permission denied"), r"permission denied"),
        (FileNotFoundError(2, "No such file or directory"), r"channel '/dev/ttyACM0' is not present"),
        (TypeError("unexpected keyword argument 'bogus'"), r"bad option for interface 'slcan'"),
        (can.CanInitializationError("device busy"), r"CanInitializationError: device busy"),
    ],
)
def test_open_errors_name_spec_and_cause(monkeypatch: pytest.MonkeyPatch, exc: Exception, match: str) -> None:
    def fail(**kwargs: object) -> can.BusABC:
        raise exc

    monkeypatch.setattr(busspec.can, "Bus", fail)
    prefix = r"cannot open bus 'slcan:/dev/ttyACM0,bitrate=1000000': "
    with pytest.raises(BusError, match=prefix + match) as info:
        open_bus("slcan:/dev/ttyACM0,bitrate=1000000")
    assert info.value.__cause__ is exc


def test_real_python_can_errors_are_wrapped() -> None:
    with pytest.raises(BusError, match=r"'unixcan:a\.b,bogus=1': .*bogus"):
        open_bus("unixcan:a.b,bogus=1")
    with pytest.raises(BusError, match=r"unixcan channel '\.\.'"):
        open_bus("unixcan:..")
    with pytest.raises(BusError, match="unknown interface 'nope'"):
        open_bus(BusSpec("nope", "x"))
