"""End-to-end protection of a frame's payload the way AUTOSAR E2E Profile 1 does it: a CRC-8 over the
data id and the data.

References: AUTOSAR, "E2E Protocol Specification" (AUTOSAR_PRS_E2EProtocol, Foundation), Profile 1;
AUTOSAR, "Specification of CRC Routines" (AUTOSAR_SWS_CRCLibrary), 8-bit SAE J1850 CRC calculation.

- The CRC routine is CRC-8 SAE J1850: polynomial 0x1D, no reflection; the CRC library's
  ``Crc_CalculateCRC8`` starts from 0xFF and XORs the result with 0xFF (check value of "123456789":
  0x4B).
- Profile 1 uses that routine with start value 0x00 and final XOR 0x00 in effect (it passes the
  library 0xFF-complemented values to cancel the library's own 0xFF), computed over the data id's low
  byte, then its high byte (data id mode "both", Profile 1 variant 1A), then every byte of the data
  except the one that carries the CRC.

Pure: no bus, no DBC; :mod:`hil.wire.profiles.canhil` places the CRC where the DBC says.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

SAE_J1850_POLY = 0x1D


def _table(poly: int) -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return tuple(out)


_TABLE = _table(SAE_J1850_POLY)


def crc8_sae_j1850(data: bytes | bytearray, start: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8 SAE J1850 of ``data``; the defaults are the CRC library's (``Crc_CalculateCRC8``)."""
    crc = start & 0xFF
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ (xor_out & 0xFF)


def _data_id_state(data_id: int) -> int:
    """The CRC after the data id's two bytes (low, then high) from start value 0: the same for every
    frame of one id, so the per-frame work is the data alone."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E Profile 1: data id must be 0..0xFFFF, got {data_id!r}")
    return _TABLE[_TABLE[data_id & 0xFF] ^ (data_id >> 8)]


def e2e_p01_crc(data_id: int, data: bytes | bytearray, crc_byte: int) -> int:
    """The Profile 1 CRC of ``data`` under ``data_id`` (16 bit, mode "both"), skipping byte ``crc_byte``.

    Works on ``data`` in place (no copy of the covered bytes): the data id is folded in first, then
    every byte but the CRC's own goes through the table."""
    crc = _data_id_state(data_id)
    if not 0 <= crc_byte < len(data):
        raise ValueError(f"E2E Profile 1: CRC byte {crc_byte} is outside a {len(data)}-byte frame")
    table = _TABLE
    for i, byte in enumerate(data):
        if i != crc_byte:
            crc = table[crc ^ byte]
    return crc


def e2e_p01_source(data_id: int, length: int, crc_byte: int) -> tuple[str, dict[str, Any]]:
    """:func:`e2e_p01_crc` for one frame layout as one expression over a ``length``-byte frame named
    ``data`` (the data id folded in ahead, the bytes read by position: one table look-up each), and the
    names it uses. For compiled code: the source holds only numbers of our own and the table's name."""
    start = _data_id_state(data_id)
    if isinstance(length, bool) or not isinstance(length, int) or not 0 <= crc_byte < length:
        raise ValueError(f"E2E Profile 1: CRC byte {crc_byte!r} is outside a {length!r}-byte frame")
    expr = str(int(start))
    for i in range(length):
        if i != crc_byte:
            expr = f"_E2E_T[{expr} ^ data[{i}]]"
    return expr, {"_E2E_T": _TABLE}


@functools.cache  # one function per layout and process (every node and run of it asks again)
def e2e_p01_crc_of(data_id: int, length: int, crc_byte: int) -> Callable[[bytes | bytearray], int]:
    """:func:`e2e_p01_crc` for one frame layout, as a function of the data alone (no loop, nothing
    allocated). ``data`` must be ``length`` bytes long (the caller checks: a frame of another length is
    the codec's error)."""
    expr, names = e2e_p01_source(data_id, length, crc_byte)
    namespace: dict[str, Any] = {**names, "__builtins__": {}}
    exec(compile(f"def crc(data):\n    return {expr}\n", "<e2e p01 crc>", "exec"), namespace)
    return namespace["crc"]
