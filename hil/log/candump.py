"""``candump -l`` lines for many frames at once: what python-can's ``CanutilsLogWriter`` writes.

The bus logger of ``hil run`` reads unixcan's wire record in batches (``UnixCanBus.recv_record``);
building a ``can.Message`` per frame only to have ``CanutilsLogWriter.on_message_received`` format it
was most of the logger's time, about 4 us a frame. :func:`write_frames` formats the frames' fields
into the same text through the same writer (its file, its timestamp rule), so a log may mix both.
"""

from __future__ import annotations

from collections.abc import Iterable

import can

CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSERROR = 0x00000080
CANFD_BRS = 0x01
CANFD_ESI = 0x02
# timestamp, arbitration_id, data, is_extended_id, is_remote_frame, is_error_frame, is_fd,
# bitrate_switch, error_state_indicator (hil.bus.unixcan.LoggedFrame); all received (" R")
Fields = tuple[float, int, bytes, bool, bool, bool, bool, bool, bool]


def channel_name(channel: str | int) -> str:
    """The channel as CanutilsLogWriter names it on a line (a number: ``can<number>``)."""
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return channel


def write_frames(writer: can.CanutilsLogWriter, frames: Iterable[Fields], channel: str | int) -> int:
    """Append the frames to ``writer``'s file as its ``on_message_received`` would (received frames
    of ``channel``); the number written."""
    name = channel_name(channel)
    error_id = f" {CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}#"
    lines = []
    first = writer.last_timestamp
    for ts, arbitration_id, data, ext, rtr, err, fd, brs, esi in frames:
        if first is None:  # python-can keeps the first frame's stamp as the floor of every later one
            first = writer.last_timestamp = ts or 0.0
        stamp = first if ts < first else ts
        if err:
            head, eol = error_id, "\n"
        else:
            head, eol = (f" {arbitration_id:08X}#" if ext else f" {arbitration_id:03X}#"), " R\n"
        if rtr:
            lines.append(f"({stamp:f}) {name}{head}R{eol}")
        elif fd:
            flags = (CANFD_BRS if brs else 0) | (CANFD_ESI if esi else 0)
            lines.append(f"({stamp:f}) {name}{head}#{flags:X}{data.hex().upper()}{eol}")
        else:
            lines.append(f"({stamp:f}) {name}{head}{data.hex().upper()}{eol}")
    writer.file.write("".join(lines))
    return len(lines)
