"""hil.log.bus_order: the figures of a candump -l log, on logs written here line by line."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from hil.log.bus_order import CANHIL, check_bus_log, main, parse_candump_line

ROOT = Path(__file__).resolve().parents[2]


def sync(k: int) -> str:
    return f"080#{k.to_bytes(4, 'little').hex().upper()}"


def encoder(k: int) -> str:
    return f"181#00000000000000{k & 0xFF:02X}"


def status(k: int) -> str:
    return f"281#000000000000{k & 0xFF:02X}00"


def write(tmp_path: Path, frames: list[tuple[float, str]]) -> Path:
    path = tmp_path / "bus.log"
    path.write_text("".join(f"({t:.6f}) rig {f} R\n" for t, f in frames))
    return path


def at(frames: list[tuple[float, str]], frame: str) -> int:
    return next(n for n, (_, f) in enumerate(frames) if f == frame)


def periods(n: int, start: int = 0, t0: float = 100.0) -> list[tuple[float, str]]:
    out = []
    for k in range(start, start + n):
        t = t0 + k * 1e-3
        out += [(t, sync(k)), (t + 1e-4, encoder(k)), (t + 2e-4, status(k)), (t + 3e-4, "101#0000000000000000")]
    return out


def test_a_log_in_bus_order(tmp_path: Path) -> None:
    order = check_bus_log(write(tmp_path, periods(300)))
    assert order.in_order
    assert (order.frames, order.syncs, order.backwards, order.sync_overtakes, order.unanswered) == (1200, 300, 0, 0, 0)
    assert (order.orphan_answers, order.sync_gaps, order.lost) == (0, 0, None)


def test_timestamps_that_fall_are_counted_with_the_largest_fall(tmp_path: Path) -> None:
    frames = periods(10)
    frames[5] = (frames[5][0] - 0.004, frames[5][1])  # 4 ms before the line above it
    frames[20] = (frames[20][0] - 0.001, frames[20][1])  # 0.3 ms before the line above it
    order = check_bus_log(write(tmp_path, frames))
    assert order.backwards == 2 and order.max_backwards_s == pytest.approx(0.004 - 1e-4, abs=1e-6)
    assert not order.in_order


def test_an_answer_logged_after_the_next_sync_is_an_overtake(tmp_path: Path) -> None:
    frames = periods(10)
    # period 3: its status answer logged after SYNC 4 (the logger interleaved two senders)
    i = at(frames, status(3))
    late = frames.pop(i)
    frames.insert(i + 2, late)  # after SYNC 4
    frames = [(100.0 + n * 1e-5, f) for n, (_, f) in enumerate(frames)]  # timestamps in line order
    order = check_bus_log(write(tmp_path, frames))
    assert (order.sync_overtakes, order.unanswered, order.orphan_answers, order.backwards) == (1, 0, 0, 0)
    assert not order.in_order


def test_answers_carry_only_the_low_byte_of_the_sync_counter(tmp_path: Path) -> None:
    # SYNC 255 -> 256 -> 257: an answer to 256 echoes 0, and answers the newest SYNC with that byte
    order = check_bus_log(write(tmp_path, periods(600)))
    assert order.in_order and order.syncs == 600


def test_a_missing_answer_a_premature_answer_and_a_skipped_sync(tmp_path: Path) -> None:
    frames = periods(10)
    del frames[at(frames, encoder(2))]  # period 2: no encoder answer at all
    j = at(frames, sync(6))
    frames.insert(j, (frames[j][0], encoder(6)))  # an answer logged before its SYNC
    frames = [f for f in frames if f[1] not in (sync(8), encoder(8), status(8))]  # SYNC 8 never logged
    order = check_bus_log(write(tmp_path, frames))
    assert order.unanswered == 1 and order.orphan_answers == 1 and order.sync_gaps == 1
    assert not order.in_order


def test_a_period_opened_again_is_one_sync_answered_by_either_opening(tmp_path: Path) -> None:
    frames = periods(10)
    j = at(frames, sync(5))
    frames.insert(j + 1, (frames[j][0], sync(5)))  # lockstep retry: SYNC 5 again, answered once
    order = check_bus_log(write(tmp_path, frames))
    assert order.in_order and order.syncs == 10 and order.sync_repeats == 1
    # the drive answered both openings, the second pair after the next SYNC: duplicates, not overtakes
    k = at(frames, sync(6))
    frames[k + 1 : k + 1] = [(frames[k][0], encoder(5)), (frames[k][0], status(5))]
    order = check_bus_log(write(tmp_path, frames))
    assert order.in_order and order.sync_overtakes == 0


def test_a_new_variant_restarts_the_counter_without_a_gap(tmp_path: Path) -> None:
    order = check_bus_log(write(tmp_path, periods(20) + periods(20, t0=101.0)))
    assert order.in_order and order.syncs == 40 and order.sync_gaps == 0


def test_lines_of_every_candump_kind_parse() -> None:
    assert parse_candump_line("(1.500000) can0 123#DEADBEEF") == (1.5, 0x123, bytes.fromhex("DEADBEEF"))
    assert parse_candump_line("(2.000000) vcan0 1ABCDEF0#R R") == (2.0, 0x1ABCDEF0, b"")
    assert parse_candump_line("(3.000000) can0 123##1AABB T") == (3.0, 0x123, b"\xaa\xbb")
    assert parse_candump_line("(3.000000) can0 123#") == (3.0, 0x123, b"")
    assert parse_candump_line("garbage") is None
    assert parse_candump_line("(x) can0 123#00") is None


def test_unreadable_lines_are_reported_and_the_cli_says_not_in_order(tmp_path: Path, capsys) -> None:
    path = write(tmp_path, periods(3))
    with open(path, "a") as f:
        f.write("this is not candump\n")
    order = check_bus_log(path)
    assert len(order.bad_lines) == 1 and "line 13" in order.bad_lines[0] and not order.in_order
    assert main([str(path)]) == 1
    assert "NOT in bus order" in capsys.readouterr().out
    assert main([str(write(tmp_path, periods(3)))]) == 0


def test_canhil_layout_matches_the_dbc() -> None:
    db = cantools.database.load_file(ROOT / "dbc" / "canhil.dbc")
    sync_msg = db.get_message_by_name("Sync")
    assert sync_msg.frame_id == CANHIL.sync_id
    (cycle,) = sync_msg.signals
    assert (cycle.start, cycle.length, cycle.byte_order) == (
        8 * CANHIL.sync_counter[0],
        8 * CANHIL.sync_counter[1],
        "little_endian",
    )
    for name, signal in (("EncoderFb", "Fb_Sync"), ("DriveStatus", "Status_Sync")):
        msg = db.get_message_by_name(name)
        sig = msg.get_signal_by_name(signal)
        assert CANHIL.answers[msg.frame_id] * 8 == sig.start and sig.length == 8
        encoded = msg.encode({s.name: 0 for s in msg.signals} | {signal: 0xA5})
        assert encoded[CANHIL.answers[msg.frame_id]] == 0xA5


def test_lost_comes_from_the_runs_summary_beside_the_log(tmp_path: Path) -> None:
    path = write(tmp_path, periods(3))
    assert check_bus_log(path).lost is None  # no summary: not knowable
    (tmp_path / "summary.json").write_text('{"bus_log": {"lost": 7, "frames": 12}}')
    assert check_bus_log(path).lost == 7
    assert check_bus_log(path, lost=0).lost == 0  # the caller's own count wins
