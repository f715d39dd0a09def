"""The canhil profile's fused offline step (hil/wire/profiles/canhil_offline.py) is the two sides' own
path, bit for bit: every scenario variant runs offline both ways, and the traces (as bytes), the
events, and every plain attribute of both sides and of the emulated power stage are the same.

The general path is the sides called one by one by the loop: a subclass of CanhilMaster that changes
nothing (the fused step is only for the exact classes). The second test makes the fused step hand
periods to the loop and take them back (answers that do not decode, commands failing their CRC or
their counter, a heartbeat falling due, a fault latched) and checks the same equality.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import pytest

from hil.run.offline import OfflineResult, run_offline
from hil.scenario import Scenario, load_scenarios
from hil.wire.codec import FrameError
from hil.wire.profile import ProfileSettings
from hil.wire.profiles.canhil import PROFILE, CanhilDrive, CanhilMaster
from tests.rigutil import SCENARIOS

FILES = sorted(SCENARIOS.glob("*.toml"))
MAX_CYCLES = 1500  # per variant: every variant's start, transients and first limit cycles


class GeneralMaster(CanhilMaster):
    """CanhilMaster as it is, but not the exact class: the loop calls the sides one by one."""


@dataclass
class Run:
    result: OfflineResult
    master: CanhilMaster
    drive: CanhilDrive


def _run(scn: Scenario, general: bool, patch: Callable[[CanhilMaster, CanhilDrive], None] | None = None) -> Run:
    sides: dict[str, Any] = {}

    def make_master(settings: ProfileSettings) -> CanhilMaster:
        sides["master"] = (GeneralMaster if general else CanhilMaster)(settings)
        return sides["master"]

    def make_drive(settings: ProfileSettings) -> CanhilDrive:
        sides["drive"] = CanhilDrive(settings)
        if patch is not None:
            patch(sides["master"], sides["drive"])
        return sides["drive"]

    profile = replace(PROFILE, make_master=make_master, make_drive=make_drive)
    return Run(run_offline(scn, profile), sides["master"], sides["drive"])


def _plain(value: Any) -> Any:
    """A value as data to compare exactly (floats by their bits, NaN included); None for what is not
    data of the run (codecs, bound methods, the plant port)."""
    if isinstance(value, float):
        return ("float", value.hex())
    if value is None or isinstance(value, bool | int | str | bytes | enum.Enum):
        return value
    if isinstance(value, tuple | list | deque):
        return tuple(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return None


def _state(obj: Any) -> dict[str, Any]:
    names = [*getattr(obj, "__dict__", {}), *getattr(type(obj), "__slots__", ())]
    return {n: _plain(getattr(obj, n)) for n in names if hasattr(obj, n)}


def assert_same_runs(a: Run, b: Run, label: str) -> None:
    for role in ("plant", "controller"):
        ta, tb = getattr(a.result, role).trace, getattr(b.result, role).trace
        assert ta.columns == tb.columns and ta.length == tb.length, f"{label}: {role} trace shape"
        for col in ta.columns:
            assert ta.column(col).tobytes() == tb.column(col).tobytes(), f"{label}: {role}.{col} differs"
    assert a.result.events == b.result.events, label
    for what in ("master", "drive"):
        side_a, side_b = getattr(a, what), getattr(b, what)
        assert _state(side_a) == _state(side_b), f"{label}: {what} side state"
        assert _state(side_a.hb) == _state(side_b.hb), f"{label}: {what} heartbeat"
    pa, pb = a.result.plant, b.result.plant
    assert _state(pa.drive) == _state(pb.drive), f"{label}: power stage"
    assert _state(pa.axis) == _state(pb.axis) and _state(pa.friction) == _state(pb.friction), label
    assert pa.errors.by_reason == pb.errors.by_reason and pa.samples == pb.samples, label
    assert a.result.controller.clamped == b.result.controller.clamped, label


def _variants() -> list[Scenario]:
    out = []
    for path in FILES:
        for scn in load_scenarios(path):
            out.append(replace(scn, duration=min(scn.duration, MAX_CYCLES / scn.rate_hz)))
    return out


VARIANTS = _variants()


@pytest.mark.slow
@pytest.mark.parametrize("scn", VARIANTS, ids=[f"{s.name}[{s.variant}]" for s in VARIANTS])
def test_every_scenario_variant_is_the_same_run_fused_and_side_by_side(scn: Scenario) -> None:
    fused, general = _run(scn, general=False), _run(scn, general=True)
    # the fused step ran every period (but period 0 where the master's heartbeat falls due as start-up
    # ends: the sides send it) ...
    assert fused.result.fused_cycles >= scn.cycles - 1
    assert general.result.fused_cycles == 0  # ... and the general path none
    assert_same_runs(fused, general, scn.label)


MARKED = 0x40  # DriveStatus byte 5 bit 6 (bit 46): no signal there; the master below refuses it


def _marked(k: int) -> bool:
    return (k & 0xFF) % 53 == 7


def _awkward(master: CanhilMaster, drive: CanhilDrive) -> None:
    """Both runs alike: some answers do not decode (the master opens the period again, the drive answers
    it again), some commands arrive with a broken CRC or a repeated counter, one sets Fault_Reset.

    Decoding stays a function of the data (the fused step may decode a frame before handing it to the
    sides, which decode it again): a marked DriveStatus never decodes; the drive's answer to the
    repeated SYNC is the unmarked one."""
    encode_status, decode_status, encode_cmd = drive._encode_status, master._decode_status, master._encode_cmd

    def marking_status(*values: float) -> bytes:
        data = encode_status(*values)
        return data[:5] + bytes((data[5] | MARKED,)) + data[6:] if _marked(int(values[6])) else data

    def strict_status(data: bytes | bytearray) -> tuple:
        if data[5] & MARKED:
            last = drive._last_answer
            if last is not None and last[1] == data:  # (idempotent: the same whoever decodes it first)
                drive._last_answer = (last[0], data[:5] + bytes((data[5] & ~MARKED,)) + data[6:])
            raise FrameError("DriveStatus: bit 46 is set")
        return decode_status(data)

    def noisy_cmd(torque: float, cycle: int, enable: bool, fault_reset: bool = False) -> bytes:
        if cycle % 41 == 3:  # one bit flipped: the CRC catches it
            data = bytearray(encode_cmd(torque, cycle, enable, fault_reset))
            data[0] ^= 0x10
            return bytes(data)
        if 300 <= cycle < 304:  # the counter of the previous command, four times: a latched fault
            return encode_cmd(torque, 299, enable, fault_reset)
        if 400 <= cycle < 403:  # Fault_Reset clears it, then the commands go on
            return encode_cmd(torque, cycle, enable, True)
        return encode_cmd(torque, cycle, enable, fault_reset)

    drive._encode_status = marking_status
    master._decode_status = strict_status
    master._encode_cmd = noisy_cmd


@pytest.mark.parametrize(
    ("file", "variant"), [("control_hunting.toml", "PID"), ("windup.toml", "Tt=1"), ("friction_lag.toml", None)]
)
def test_periods_handed_to_the_sides_and_back_are_the_same_run(file: str, variant: str | None) -> None:
    scn = load_scenarios(SCENARIOS / file, [variant] if variant else None)[0]
    scn = replace(scn, duration=min(scn.duration, 1000 / scn.rate_hz))
    fused, general = _run(scn, False, _awkward), _run(scn, True, _awkward)
    assert_same_runs(fused, general, scn.label)
    # what the awkward frames did, in both: re-opened periods, CRC and counter rejections, a fault
    d = fused.drive
    assert d.repeated_syncs == sum(map(_marked, range(scn.cycles))) and d.crc_errors > 10 and d.counter_errors >= 3
    assert any("fault at cycle" in text for text, _, _ in fused.result.events)
    assert any("bad frame from drive ignored" in text for text, _, _ in fused.result.events)
    # ... and the fused step still ran nearly every period, handing the awkward ones over
    assert 0.9 * scn.cycles < fused.result.fused_cycles < scn.cycles
