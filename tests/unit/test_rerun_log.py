"""Rerun logging layer: values logged are the values read back, across blocks, processes, kills."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from hil.log.recording import (
    chunk_count,
    complete_length,
    list_entities,
    read_all_scalars,
    read_scalars,
    read_text_logs,
    recording_ids,
)
from hil.log.rerun_log import (
    DEFAULT_CONNECT_URL,
    LiveSpec,
    RerunModeError,
    RigRecorder,
    add_rerun_argument,
    entity_path,
    merge_recordings,
    new_recording_id,
    normalize_entity,
    parse_rerun_mode,
    rig_blueprint,
    rrd_stats_warns,
)

ROOT = Path(__file__).resolve().parents[2]
PERIOD = 1e-3

# Odd characters on purpose: '=', '.', spaces in a variant name.
GROUPS = {
    "windup/Tt=1.5 fast/plant/state": ["pos", "vel", "acc"],
    "windup/Tt=1.5 fast/plant/friction": ["f"],
    "timing": ["jitter_us", "latency_us"],
}


def _values(k: int) -> dict[str, tuple[float, ...]]:
    # Not representable as short decimals, so an exact comparison means an exact round trip.
    return {
        "windup/Tt=1.5 fast/plant/state": (np.sin(k / 7.0), np.cos(k / 3.0), k / 3.0),
        "windup/Tt=1.5 fast/plant/friction": (-(k**0.5),),
        "timing": (k * 0.1, 1e-9 * k),
    }


def _expected(cycles: np.ndarray, group: str) -> np.ndarray:
    return np.array([_values(int(k))[group] for k in cycles], dtype=np.float64)


def _record(path: Path, n: int, *, block: int = 64, first: int = 0, **kw) -> RigRecorder:
    rec = RigRecorder(
        "plant", kw.pop("recording_id", "rid-unit"), path, kw.pop("live", None), GROUPS, PERIOD, block=block, **kw
    )
    for k in range(first, first + n):
        rec.append(k, _values(k))
    return rec


# -------------------------------------------------------------------------------------------------
# round trip in one process


def test_values_read_back_exactly_on_both_timelines(tmp_path: Path) -> None:
    path = tmp_path / "plant.rrd"
    n = 5 * 64 + 37  # several full blocks and a partial last one
    rec = _record(path, n, first=10)
    rec.close()
    assert recording_ids(path) == ["rid-unit"]
    cycles = np.arange(10, 10 + n)
    for group, names in GROUPS.items():
        t, v = read_scalars(path, group)
        assert t.dtype == np.int64 and v.dtype == np.float64
        np.testing.assert_array_equal(t, cycles)
        assert v.shape == (n, len(names))
        np.testing.assert_array_equal(v, _expected(cycles, group))
        ts, vs = read_scalars(path, group, timeline="sim_time")
        np.testing.assert_array_equal(ts, cycles * 1_000_000)  # ns
        np.testing.assert_array_equal(vs, v)
    every = read_all_scalars(path)
    assert set(every) == {normalize_entity(g) for g in GROUPS}
    for group in GROUPS:
        np.testing.assert_array_equal(every[normalize_entity(group)][1], _expected(cycles, group))
    with pytest.raises(RuntimeError, match="after close"):
        rec.append(0, _values(0))


@pytest.mark.parametrize("isolate", [False, True])
def test_a_row_appended_side_by_side_reads_back_as_appended_by_group(tmp_path: Path, isolate: bool) -> None:
    """append_row (the loop's path: one tuple of every group's values) records what append records."""
    by_group, side_by_side = tmp_path / "g.rrd", tmp_path / "r.rrd"
    n = 3 * 64 + 5
    _record(by_group, n, isolate=isolate).close()
    rec = RigRecorder("plant", "rid-unit", side_by_side, None, GROUPS, PERIOD, block=64, isolate=isolate)
    for k in range(n):
        rec.append_row(k, tuple(x for group in GROUPS for x in _values(k)[group]))
    with pytest.raises(ValueError, match="a row of 6 values"):
        rec.append_row(n, (1.0,))  # one value would fill every column of the row
    rec.close()
    for group in GROUPS:
        t, v = read_scalars(side_by_side, group)
        t0, v0 = read_scalars(by_group, group)
        np.testing.assert_array_equal(t, t0)
        np.testing.assert_array_equal(v, v0)
        np.testing.assert_array_equal(v, _expected(np.arange(n), group))
    with pytest.raises(RuntimeError, match="after close"):
        rec.append_row(0, (0.0,) * 6)


def test_entity_spellings_agree(tmp_path: Path) -> None:
    canon = entity_path("windup", "Tt=1.5 fast", "plant", "state")
    assert canon == "/windup/Tt\\=1.5\\ fast/plant/state"
    assert normalize_entity("windup/Tt=1.5 fast/plant/state") == canon
    assert normalize_entity(canon) == canon  # idempotent
    assert entity_path("a/b") == "/a\\/b"  # a part is one level
    path = tmp_path / "p.rrd"
    _record(path, 10).close()
    assert canon in list_entities(path)
    for spelling in ("windup/Tt=1.5 fast/plant/state", canon, canon[1:]):
        t, _ = read_scalars(path, spelling)
        assert len(t) == 10
    with pytest.raises(KeyError, match="no Scalars"):
        read_scalars(path, "windup/Tt=2/plant/state")


def test_loop_faster_than_real_time_ships_large_chunks_and_merges_compact(tmp_path: Path) -> None:
    """The block age is wall time: 2000 cycles of 10 ms appended in a few ms of wall time (as in
    lockstep) are a few chunks, not one per 0.1 s of simulated time (200 of them per group)."""
    path = tmp_path / "p.rrd"
    rec = RigRecorder("plant", "rid-big", path, None, GROUPS, period_s=0.01, max_latency_s=5.0)
    for k in range(2000):
        rec.append(k, _values(k))
    rec.close()
    assert chunk_count(path) < 4 * len(GROUPS)
    small = tmp_path / "small.rrd"
    _record(small, 2000, block=10).close()  # many small chunks, as a live 1 kHz run writes
    assert chunk_count(small) > 200 * len(GROUPS)
    merged = merge_recordings([small], tmp_path / "m.rrd")
    assert chunk_count(merged) < 4 * len(GROUPS) + 4
    assert merged.stat().st_size < small.stat().st_size / 2
    assert rrd_stats_warns(merged) is False
    assert rrd_stats_warns(small) is True
    for group in GROUPS:
        t, v = read_scalars(merged, group)
        np.testing.assert_array_equal(t, np.arange(2000))
        np.testing.assert_array_equal(v, _expected(t, group))


def test_append_checks_groups(tmp_path: Path) -> None:
    rec = _record(tmp_path / "p.rrd", 3)
    with pytest.raises(KeyError, match="missing groups"):
        rec.append(3, {"timing": (1.0, 2.0)})
    rec.append(3, _values(3))
    rec.close()
    t, _ = read_scalars(tmp_path / "p.rrd", "timing")
    np.testing.assert_array_equal(t, np.arange(4))  # the rejected call left no row


def test_events_and_close_is_idempotent(tmp_path: Path) -> None:
    path = tmp_path / "p.rrd"
    rec = RigRecorder("ctrl", "rid-ev", path, None, GROUPS, PERIOD, block=16, log_prefix="windup/Tt=1.5 fast")
    rec.event("before any cycle", "debug")
    for k in range(40):
        rec.append(k, _values(k))
        if k == 20:
            rec.event("saturated", level="WARN")
    rec.event("explicit", cycle=5)
    rec.event("global", prefix="")
    rec.close()
    rec.close()
    logs = read_text_logs(path, "/windup/*/log/**")
    assert logs == [("before any cycle", "DEBUG"), ("explicit", "INFO"), ("saturated", "WARN")]
    assert read_text_logs(path, "/log/**") == [("global", "INFO")]
    assert len(read_text_logs(path)) == 4
    with pytest.raises(RuntimeError):
        rec.event("late")


def test_keyboard_interrupt_mid_block_keeps_everything(tmp_path: Path) -> None:
    path = tmp_path / "p.rrd"
    rec = RigRecorder("plant", "rid-ki", path, None, GROUPS, PERIOD, block=100)
    done = -1
    try:
        for k in range(10_000):
            rec.append(k, _values(k))
            done = k
            if k == 250:  # mid-block: 50 rows not handed over yet
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    finally:
        rec.close()
    t, v = read_scalars(path, "windup/Tt=1.5 fast/plant/state")
    np.testing.assert_array_equal(t, np.arange(done + 1))
    np.testing.assert_array_equal(v, _expected(t, "windup/Tt=1.5 fast/plant/state"))
    RrdReader(path).store()  # needs the footer written by close()


def test_off_mode_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "p.rrd"
    rec = _record(path, 200, live=parse_rerun_mode("off"))
    rec.event("ignored")
    rec.close()
    assert not path.exists()


# -------------------------------------------------------------------------------------------------
# --rerun parsing


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("save", LiveSpec("save")),
        ("off", LiveSpec("off")),
        ("connect", LiveSpec("connect", url=DEFAULT_CONNECT_URL)),
        ("connect=9877", LiveSpec("connect", url="rerun+http://127.0.0.1:9877/proxy")),
        ("connect=localhost:9000", LiveSpec("connect", url="rerun+http://localhost:9000/proxy")),
        ("connect=rerun+http://127.0.0.1:9001/proxy", LiveSpec("connect", url="rerun+http://127.0.0.1:9001/proxy")),
        ("serve", LiveSpec("serve", url="rerun+http://127.0.0.1:9876/proxy", port=9876)),
        ("serve=9890", LiveSpec("serve", url="rerun+http://127.0.0.1:9890/proxy", port=9890)),
    ],
)
def test_parse_rerun_mode(text: str, expected: LiveSpec) -> None:
    spec = parse_rerun_mode(text)
    assert spec == expected
    assert parse_rerun_mode(str(spec)) == spec  # round trip for child processes


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("bogus", "bogus"),
        ("save=x.rrd", "save=x.rrd"),
        ("off=1", "off=1"),
        ("serve=abc", "abc"),
        ("serve=70000", "70000"),
        ("serve=", "serve="),
        ("connect=", "connect="),
        ("connect=http://127.0.0.1:9876/proxy", "http"),
        ("connect=rerun+http://127.0.0.1/proxy", "rerun+http://127.0.0.1/proxy"),
        ("connect=host:port", "port"),
    ],
)
def test_parse_errors_name_the_value(text: str, named: str) -> None:
    with pytest.raises(RerunModeError) as err:
        parse_rerun_mode(text)
    assert named in str(err.value)
    assert isinstance(err.value, ValueError)


def test_argparse_integration(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="hil")
    add_rerun_argument(parser)
    assert parser.parse_args([]).rerun == LiveSpec("save")
    assert parser.parse_args(["--rerun", "serve=9999"]).rerun.port == 9999
    with pytest.raises(SystemExit):
        parser.parse_args(["--rerun", "sevre"])
    assert "sevre" in capsys.readouterr().err


def test_serve_peer_connects_to_the_server() -> None:
    spec = parse_rerun_mode("serve=9890").for_peer()
    assert spec.mode == "connect" and spec.url == "rerun+http://127.0.0.1:9890/proxy" and not spec.probe


# -------------------------------------------------------------------------------------------------
# live sinks


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listeners(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on the port."""
    out = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(name) as f:
            for line in f.read().splitlines()[1:]:
                fields = line.split()
                addr, hexport = fields[1].split(":")
                if fields[3] == "0A" and int(hexport, 16) == port:
                    out.add(addr)
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_serve_binds_loopback_and_still_writes_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    path = tmp_path / "p.rrd"
    rec = _record(path, 130, live=parse_rerun_mode(f"serve={port}"))
    assert _listeners(port) == {"0100007F"}  # 127.0.0.1 only
    assert str(port) in capsys.readouterr().err and rec.live_url and str(port) in rec.live_url
    rec.close()
    t, _ = read_scalars(path, "timing")
    np.testing.assert_array_equal(t, np.arange(130))


def test_connect_to_nobody_warns_and_keeps_file(tmp_path: Path) -> None:
    path = tmp_path / "p.rrd"
    with pytest.warns(RuntimeWarning, match="nobody listens"):
        rec = _record(path, 50, live=parse_rerun_mode(f"connect={_free_port()}"))
    assert rec.live_url is None
    rec.close()
    assert len(read_scalars(path, "timing")[0]) == 50


def test_blueprint_is_written(tmp_path: Path) -> None:
    groups = {"plant/state": ["pos", "vel"], "ctrl/torque": ["cmd", "sat"], "timing": ["jit"]}
    bp = rig_blueprint(["windup/Tt=1", "windup/Tt=inf"], groups)
    path = tmp_path / "c.rrd"
    rec = RigRecorder("ctrl", "rid-bp", path, None, {"windup/Tt=1/ctrl/torque": ["cmd", "sat"]}, PERIOD, blueprint=bp)
    rec.append(0, {"windup/Tt=1/ctrl/torque": (1.0, 2.0)})
    rec.close()
    assert RrdReader(path).blueprints()
    assert recording_ids(path) == ["rid-bp"]


# -------------------------------------------------------------------------------------------------
# separate OS processes

CHILD = r"""
import sys, time, numpy as np
from pathlib import Path
from hil.log.rerun_log import RigRecorder, rig_blueprint, raise_on_sigterm
role, rid, out, n, how = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
isolate = sys.argv[6:] == ["isolate"]
groups = {f"exp/v 1/{role}/state": ["a", "b"], f"exp/v 1/{role}/timing": ["jit"]}
bp = rig_blueprint(["exp/v 1"], {"ctrl/state": ["a", "b"]}) if role == "ctrl" else None
raise_on_sigterm()
rec = RigRecorder(role, rid, Path(out), None, groups, 1e-3, blueprint=bp, isolate=isolate)
rec.event(f"{role} started")
print("ready", flush=True)
t0 = time.perf_counter()
k = -1
try:
    for k in range(n):
        rec.append(k, {f"exp/v 1/{role}/state": (k * 1.5, -k), f"exp/v 1/{role}/timing": (k % 7,)})
        if how != "fast":
            if k % 10 == 9:
                print(k, flush=True)
            while time.perf_counter() < t0 + (k + 1) * 1e-3:
                time.sleep(2e-4)
    if how == "noclose":
        sys.exit(0)  # atexit must flush and write the footer
    rec.event(f"{role} done")
finally:
    print("last", k, flush=True)
    if how != "noclose":
        rec.close()
"""


def _child(role: str, rid: str, out: Path, n: int, how: str = "fast", isolate: bool = False) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, role, rid, str(out), str(n), how, *(["isolate"] if isolate else [])],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def test_two_processes_one_recording_after_merge(tmp_path: Path) -> None:
    rid = new_recording_id()
    n = 1234
    procs = {
        r: _child(r, rid, tmp_path / f"{r}.rrd", n, "fast" if r == "ctrl" else "noclose") for r in ("ctrl", "plant")
    }
    for p in procs.values():
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    plant = tmp_path / "plant.rrd"
    RrdReader(plant).store()  # footer written by atexit although close() was never called
    merged = merge_recordings([tmp_path / "ctrl.rrd", plant], tmp_path / "run.rrd")
    assert recording_ids(merged) == [rid]
    assert RrdReader(merged).blueprints()  # the controller's layout survives the merge
    for role in ("ctrl", "plant"):
        t, v = read_scalars(merged, f"exp/v 1/{role}/state", timeline="cycle")
        np.testing.assert_array_equal(t, np.arange(n))
        np.testing.assert_array_equal(v, np.stack([t * 1.5, -t], axis=1).astype(float))
    logs = read_text_logs(merged, "/log/**")
    assert {("ctrl started", "INFO"), ("plant started", "INFO"), ("ctrl done", "INFO")} <= set(logs)


def test_merge_python_path_and_mismatched_ids(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hil.log.rerun_log as rerun_log

    monkeypatch.setattr(rerun_log, "_rerun_cli", lambda: None)  # no CLI: merged in Python, uncompacted
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    _record(a, 100, recording_id="same").close()
    rec = RigRecorder("ctrl", "same", b, None, {"ctrl/u": ["u"]}, PERIOD)
    rec.append(3, {"ctrl/u": (9.0,)})
    rec.close()
    out = merge_recordings([a, b], tmp_path / "m.rrd")  # LazyChunkStream.merge
    assert recording_ids(out) == ["same"]
    assert set(list_entities(out)) >= {normalize_entity(g) for g in GROUPS} | {"/ctrl/u"}
    other = tmp_path / "o.rrd"
    _record(other, 5, recording_id="other").close()
    with pytest.raises(ValueError, match="recordings"):
        merge_recordings([a, other], tmp_path / "x.rrd")


def test_torn_file_is_readable_and_mergeable(tmp_path: Path) -> None:
    """A process killed in the middle of a write leaves half a message; the Rerun reader rejects
    such a file, ours cuts it at the last whole message."""
    full = tmp_path / "full.rrd"
    _record(full, 1000, block=50).close()
    data = full.read_bytes()
    torn = tmp_path / "torn.rrd"
    torn.write_bytes(data[: len(data) // 2 + 7])
    assert complete_length(torn) is not None
    t, v = read_scalars(torn, "timing")
    assert 0 < len(t) < 1000
    np.testing.assert_array_equal(t, np.arange(len(t)))
    np.testing.assert_array_equal(v, _expected(t, "timing"))
    merged = merge_recordings([torn], tmp_path / "m.rrd")
    np.testing.assert_array_equal(read_scalars(merged, "timing")[0], t)


def _run_until(p: subprocess.Popen[str], cycle: int) -> int:
    """Read the child's progress lines until it has appended `cycle`; return the last seen."""
    assert p.stdout is not None
    last = -1
    for line in p.stdout:
        if line.strip().isdigit():
            last = int(line)
            if last >= cycle:
                return last
    raise AssertionError(f"child ended early: {p.stderr.read() if p.stderr else ''}")


def test_sigkill_loses_at_most_a_quarter_second(tmp_path: Path) -> None:
    out = tmp_path / "plant.rrd"
    p = _child("plant", "rid-kill", out, 100_000, "paced")
    seen = _run_until(p, 1200)  # 1.2 s of 1 kHz data
    p.send_signal(signal.SIGKILL)
    rest, _ = p.communicate(timeout=30)
    seen = max([seen] + [int(x) for x in rest.split() if x.isdigit()])
    t, v = read_scalars(out, "exp/v 1/plant/state")
    np.testing.assert_array_equal(t, np.arange(len(t)))  # no holes, readable without footer
    np.testing.assert_array_equal(v[:, 0], t * 1.5)
    lost = seen - int(t[-1])
    assert lost <= 250, f"lost {lost} cycles (> 0.25 s at 1 kHz)"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_block_keeps_everything(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "plant.rrd"
    p = _child("plant", "rid-sig", out, 100_000, "paced")
    _run_until(p, 333)
    time.sleep(0.013)  # land somewhere inside a block
    p.send_signal(sig)
    rest, err = p.communicate(timeout=30)
    assert p.returncode != 0
    last = int(rest.split("last")[-1].split()[0])
    t, _ = read_scalars(out, "exp/v 1/plant/state")
    # the row being written when the signal hit may or may not be complete
    assert int(t[-1]) in (last - 1, last), err
    np.testing.assert_array_equal(t, np.arange(len(t)))
    RrdReader(out).store()  # footer written by close() in the child's finally


def test_connect_pushes_into_a_served_peer(tmp_path: Path) -> None:
    """The run's two processes in serve mode: one serves, the peer connects (for_peer)."""
    serve = parse_rerun_mode(f"serve={_free_port()}")
    srv = RigRecorder("ctrl", "rid-live", tmp_path / "c.rrd", serve, {"ctrl/u": ["u"]}, PERIOD)
    peer = RigRecorder("plant", "rid-live", tmp_path / "p.rrd", serve.for_peer(), {"plant/x": ["x"]}, PERIOD)
    assert peer.live_url == srv.live_url
    for k in range(150):
        srv.append(k, {"ctrl/u": (k,)})
        peer.append(k, {"plant/x": (-k,)})
    peer.close()
    srv.close()
    np.testing.assert_array_equal(read_scalars(tmp_path / "p.rrd", "plant/x")[1][:, 0], -np.arange(150))


def test_serve_given_to_both_processes_does_not_double_bind(tmp_path: Path) -> None:
    spec = parse_rerun_mode(f"serve={_free_port()}")
    first = RigRecorder("ctrl", "rid-2s", tmp_path / "c.rrd", spec, {"ctrl/u": ["u"]}, PERIOD)
    second = RigRecorder("plant", "rid-2s", tmp_path / "p.rrd", spec, {"plant/x": ["x"]}, PERIOD)
    assert second.live_url == first.live_url  # pushes into the first one's server
    assert _listeners(spec.port or 0) == {"0100007F"}
    second.append(0, {"plant/x": (1.0,)})
    second.close()
    first.close()
    assert len(read_scalars(tmp_path / "p.rrd", "plant/x")[0]) == 1


# -------------------------------------------------------------------------------------------------
# isolate=True: the Rerun work in a logging process, fed through a shared ring


def test_isolated_recorder_round_trips_values_and_events(tmp_path: Path) -> None:
    path = tmp_path / "p.rrd"
    rec = RigRecorder("plant", "rid-iso", path, None, GROUPS, PERIOD, isolate=True, log_prefix="windup")
    assert rec.stream is None  # no Rerun stream in this process
    rec.event("first")
    for k in range(3000):
        rec.append(k, _values(k))
    rec.event("last", "WARN")
    with pytest.raises(KeyError, match="missing groups"):
        rec.append(3000, {"timing": (1.0, 2.0)})
    rec.close()
    rec.close()  # idempotent
    RrdReader(path).store()  # footer written
    for group in GROUPS:
        t, v = read_scalars(path, group)
        np.testing.assert_array_equal(t, np.arange(3000))
        np.testing.assert_array_equal(v, _expected(t, group))
    assert read_text_logs(path, "/windup/log/**") == [("first", "INFO"), ("last", "WARN")]
    with pytest.raises(RuntimeError, match="after close"):
        rec.append(0, _values(0))


def test_isolated_recorder_in_off_mode_starts_no_process(tmp_path: Path) -> None:
    rec = RigRecorder("plant", "r", tmp_path / "p.rrd", LiveSpec("off"), GROUPS, PERIOD, isolate=True)
    assert rec._proc is None
    rec.append(0, _values(0))
    rec.close()
    assert not (tmp_path / "p.rrd").exists()


def test_isolated_sigkill_of_the_loop_process_loses_nothing(tmp_path: Path) -> None:
    """The logging process outlives the killed loop process and ships every row in the ring."""
    out = tmp_path / "plant.rrd"
    p = _child("plant", "rid-kill-iso", out, 100_000, "paced", isolate=True)
    seen = _run_until(p, 1200)
    p.send_signal(signal.SIGKILL)
    rest, _ = p.communicate(timeout=30)
    seen = max([seen] + [int(x) for x in rest.split() if x.isdigit()])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # the logging process finishes on its own
        try:
            RrdReader(out).store()
            break
        except Exception:
            time.sleep(0.2)
    t, v = read_scalars(out, "exp/v 1/plant/state")
    np.testing.assert_array_equal(t, np.arange(len(t)))
    np.testing.assert_array_equal(v[:, 0], t * 1.5)
    assert int(t[-1]) >= seen  # every row printed as appended was shipped
    RrdReader(out).store()  # and the footer is there: it closed cleanly


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_isolated_signal_mid_block_keeps_everything(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "plant.rrd"
    p = _child("plant", "rid-sig-iso", out, 100_000, "paced", isolate=True)
    _run_until(p, 333)
    time.sleep(0.013)
    p.send_signal(sig)
    rest, err = p.communicate(timeout=30)
    assert p.returncode != 0
    last = int(rest.split("last")[-1].split()[0])
    t, _ = read_scalars(out, "exp/v 1/plant/state")
    assert int(t[-1]) in (last - 1, last), err
    np.testing.assert_array_equal(t, np.arange(len(t)))
    RrdReader(out).store()


def test_isolated_recorder_ships_several_times_a_second(tmp_path: Path) -> None:
    """A live viewer sees what the file sees: 1.5 s of paced 1 kHz rows arrive in chunks of at
    most max_latency_s (0.1 s) of data, not in one piece at the end."""
    path = tmp_path / "p.rrd"
    rec = RigRecorder("plant", "rid-rate", path, None, {"plant/x": ["x"]}, PERIOD, isolate=True)
    t0 = time.perf_counter()
    for k in range(1500):
        rec.append(k, {"plant/x": (float(k),)})
        while time.perf_counter() < t0 + (k + 1) * PERIOD:
            time.sleep(2e-4)
    rec.close()
    sizes = []
    for ch in RrdReader(path).stream():
        if ch.entity_path == "/plant/x" and not ch.is_static:
            sizes.append(ch.to_record_batch().num_rows)
    assert sum(sizes) == 1500
    assert len(sizes) >= 6, sizes  # at least 4 shipments a second


def test_shared_groups_are_one_entity_per_side_and_read_back_exactly(tmp_path: Path) -> None:
    """The layout's fixed groups (hil.log.layout.SHARED_GROUPS) are columns of one entity per side
    and variant (a recording's size is mostly per-entity overhead); read back by group path they
    are exactly what was appended, on both timelines; the law and the friction stay entities."""
    from hil.log.layout import SHARED_GROUPS, controller_groups, plant_groups, prefixed

    variant = "windup/Tt=1.5 fast"
    groups = {**prefixed(variant, controller_groups(["e", "I"])), **prefixed(variant, plant_groups(["z"]))}
    rng = np.random.default_rng(7)
    n = 300
    data = {g: rng.standard_normal((n, len(names))) for g, names in groups.items()}
    path = tmp_path / "offline.rrd"
    rec = RigRecorder("offline", "rid-shared", path, None, groups, PERIOD, block=128)
    for k in range(n):
        rec.append(k, {g: data[g][k] for g in groups})
    rec.close()
    merged = merge_recordings([path], tmp_path / "m.rrd")
    ents = set(list_entities(merged))
    assert {normalize_entity(f"{variant}/ctrl"), normalize_entity(f"{variant}/plant")} <= ents
    assert normalize_entity(f"{variant}/plant/friction") in ents and normalize_entity(f"{variant}/ctrl/law") in ents
    assert not {normalize_entity(f"{variant}/{g}") for g in SHARED_GROUPS} & ents
    every = read_all_scalars(merged)
    assert set(every) == {normalize_entity(g) for g in groups}
    for g in groups:
        t, v = read_scalars(merged, g)
        np.testing.assert_array_equal(t, np.arange(n))
        np.testing.assert_array_equal(v, data[g])
        np.testing.assert_array_equal(every[normalize_entity(g)][1], data[g])
        ts, _ = read_scalars(merged, g, timeline="sim_time")
        np.testing.assert_array_equal(ts, np.arange(n) * 1_000_000)
