"""The rig's drive protocol: typed frames on top of the DBC codec.

Which messages and signals the rig needs is fixed here; where they sit in the frame, their scaling
and ranges are read from the DBC (``dbc/canhil.dbc`` by default), so a DBC that moves a signal or
changes a scale changes the wire format without touching code.
"""

from __future__ import annotations

from pathlib import Path

from hil.wire.codec import DbcCodec, FrameError, FrameIdError, MessageCodec

# The frame types live in the pure hil.wire.frames; re-exported so `from hil.wire.protocol import ...` keeps working.
from hil.wire.frames import DriveState, DriveStatus, EncoderFb, Frame, Heartbeat, Mode, NodeState, Sync, TorqueCmd

__all__ = [
    "DEFAULT_DBC", "DriveState", "DriveStatus", "EncoderFb", "Frame", "Heartbeat", "Mode", "NodeState", "RigProtocol",
    "Sync", "TorqueCmd",
]

DEFAULT_DBC = Path(__file__).resolve().parents[2] / "dbc" / "canhil.dbc"

# message -> the signals the rig reads/writes, in the order of the dataclass fields
_LAYOUT: dict[str, tuple[str, ...]] = {
    "Sync": ("Sync_Cycle",),
    "TorqueCmd": ("Torque_Cmd", "Cmd_Counter", "Enable", "Fault_Reset"),
    "EncoderFb": ("Position_Cnt", "Velocity_Cnt", "Fb_Sync"),
    "DriveStatus": ("Applied_Torque", "Cmd_Counter_Echo", "Drive_State", "Saturated", "Fault_Watchdog",
                    "Fault_Bad_Frame", "Status_Sync", "Rejected_Frames"),
    "Drive_Heartbeat": ("Drive_Hb_State", "Drive_Hb_Counter", "Drive_Hb_Mode"),
    "Controller_Heartbeat": ("Ctrl_Hb_State", "Ctrl_Hb_Counter", "Ctrl_Hb_Mode"),
}


class _Port:
    """Encode/decode one message by the rig's field order, whatever order the DBC lists signals in."""

    def __init__(self, codec: MessageCodec, fields: tuple[str, ...]) -> None:
        self.codec = codec
        self.frame_id = codec.frame_id
        self.is_extended_id = codec.is_extended_id
        order = [codec.signals.index(f) for f in fields]
        self._identity = order == list(range(len(codec.signals)))
        self._order = order
        self._n = len(codec.signals)
        self.limits = {f: codec.limits[f] for f in fields}

    def encode(self, *values: float | int) -> bytes:
        if self._identity:
            return self.codec.encode(*values)
        full = [0] * self._n
        for pos, value in zip(self._order, values, strict=True):
            full[pos] = value
        return self.codec.encode(*full)

    def decode(self, data: bytes | bytearray) -> tuple:
        raw = self.codec.decode(data)
        return raw if self._identity else tuple(raw[i] for i in self._order)


class RigProtocol:
    """Typed access to the rig's frames. Raises FrameError (naming message, signal and value)."""

    def __init__(self, dbc_path: str | Path = DEFAULT_DBC) -> None:
        self.dbc = DbcCodec(dbc_path)
        ports = {name: _Port(self.dbc.require(name, fields), fields) for name, fields in _LAYOUT.items()}
        self.sync, self.cmd, self.fb = ports["Sync"], ports["TorqueCmd"], ports["EncoderFb"]
        self.status = ports["DriveStatus"]
        self.drive_hb, self.ctrl_hb = ports["Drive_Heartbeat"], ports["Controller_Heartbeat"]
        self.sync_modulus = 1 << 32
        self.counter_modulus = 256
        ids = [p.frame_id for p in ports.values()]
        if len(set(ids)) != len(ids):
            raise FrameError(f"{self.dbc.path.name}: the rig's messages must have distinct frame ids")
        self._decoders = {
            self.sync.frame_id: self._dec_sync,
            self.cmd.frame_id: self._dec_cmd,
            self.fb.frame_id: self._dec_fb,
            self.status.frame_id: self._dec_status,
            self.drive_hb.frame_id: self._dec_drive_hb,
            self.ctrl_hb.frame_id: self._dec_ctrl_hb,
        }

    @property
    def torque_range(self) -> tuple[float, float]:
        return self.cmd.limits["Torque_Cmd"]

    # -- encode ----------------------------------------------------------------------------------
    def encode_sync(self, cycle: int) -> bytes:
        return self.sync.encode(cycle % self.sync_modulus)

    def encode_cmd(self, torque: float, counter: int, enable: bool, fault_reset: bool = False) -> bytes:
        return self.cmd.encode(torque, counter % self.counter_modulus, int(enable), int(fault_reset))

    def encode_fb(self, position_cnt: int, velocity_cnt: int, sync: int) -> bytes:
        return self.fb.encode(position_cnt, velocity_cnt, sync & 0xFF)

    def encode_status(self, s: DriveStatus) -> bytes:
        return self.status.encode(s.applied_torque, s.cmd_counter, int(s.state), int(s.saturated),
                                  int(s.fault_watchdog), int(s.fault_bad_frame), s.sync & 0xFF,
                                  min(s.rejected_frames, 255))

    def encode_heartbeat(self, sender: str, state: int, counter: int, mode: int = 0) -> bytes:
        port = self.drive_hb if sender == "drive" else self.ctrl_hb
        return port.encode(int(state), counter & 0xFF, int(mode))

    # -- decode ----------------------------------------------------------------------------------
    def decode(self, frame_id: int, data: bytes | bytearray) -> Frame:
        decoder = self._decoders.get(frame_id)
        if decoder is None:
            raise FrameIdError(f"frame id 0x{frame_id:X} is not a canhil rig frame")
        return decoder(data)

    def _dec_sync(self, data: bytes | bytearray) -> Sync:
        return Sync(*self.sync.decode(data))

    def _dec_cmd(self, data: bytes | bytearray) -> TorqueCmd:
        t, c, e, r = self.cmd.decode(data)
        return TorqueCmd(t, c, bool(e), bool(r))

    def _dec_fb(self, data: bytes | bytearray) -> EncoderFb:
        return EncoderFb(*self.fb.decode(data))

    def _dec_status(self, data: bytes | bytearray) -> DriveStatus:
        t, c, st, sat, wd, bad, sy, rej = self.status.decode(data)
        return DriveStatus(t, c, st, bool(sat), bool(wd), bool(bad), sy, rej)

    def _dec_drive_hb(self, data: bytes | bytearray) -> Heartbeat:
        return Heartbeat("drive", *self.drive_hb.decode(data))

    def _dec_ctrl_hb(self, data: bytes | bytearray) -> Heartbeat:
        return Heartbeat("controller", *self.ctrl_hb.decode(data))
