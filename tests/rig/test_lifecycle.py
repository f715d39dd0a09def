"""What happens around a run: the shared recording, Ctrl-C, and a controller that dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil.log.recording import read_scalars, read_text_logs, recording_ids
from hil.log.trace import load_trace
from hil.process.runtime import read_json
from tests.rigutil import ROOT, SCENARIOS, hil

pytestmark = pytest.mark.bus
WINDUP = str(SCENARIOS / "windup.toml")


def test_recording_holds_both_processes_on_the_same_timeline(tmp_path: Path, private_bus: str) -> None:
    hil("run", WINDUP, "--variant", "Tt=1", "--duration", "6", "--bus", private_bus, "--out", str(tmp_path))
    rrd = tmp_path / "recording.rrd"
    assert len(recording_ids(rrd)) == 1  # two processes, one recording
    ctrl = load_trace(tmp_path / "Tt=1" / "controller.npz")
    plant = load_trace(tmp_path / "Tt=1" / "plant.npz")
    t_c, c_pos = read_scalars(rrd, "/Tt=1/ctrl/position", "cycle")
    t_p, p_pos = read_scalars(rrd, "/Tt=1/plant/position", "cycle")
    n = len(ctrl["t"])
    np.testing.assert_array_equal(t_c, np.arange(n))
    np.testing.assert_array_equal(c_pos[:, 0], ctrl["reference"])
    np.testing.assert_array_equal(c_pos[:, 1], ctrl["position"])
    # the emulator logged its truth for the same cycles the controller logged what it measured
    assert set(t_c) <= set(t_p)
    np.testing.assert_array_equal(p_pos[: len(t_p), 0], plant["x"][t_p])
    np.testing.assert_allclose(p_pos[t_c, 1], c_pos[:, 1])  # the encoder value is what the bus carried
    # every period of both, the last ones included (lockstep records a row once the next period opened)
    np.testing.assert_array_equal(t_p, np.arange(len(plant["t"])))
    t_f, friction = read_scalars(rrd, "/Tt=1/plant/friction", "cycle")
    np.testing.assert_array_equal(t_f, t_p)
    np.testing.assert_array_equal(friction[:, 0], plant["friction"])
    timing = load_trace(tmp_path / "Tt=1" / "timing.npz")
    t_t, rtt = read_scalars(rrd, "/Tt=1/timing/controller", "cycle")
    np.testing.assert_array_equal(t_t, t_c)
    np.testing.assert_array_equal(rtt[:, 0], timing["rtt_us"][:n])
    # and both are on the simulated-time timeline too
    t_sim, _ = read_scalars(rrd, "/Tt=1/ctrl/torque", "sim_time")
    np.testing.assert_allclose(np.asarray(t_sim, dtype=float) / 1e9, ctrl["t"], atol=1e-9)
    logs = [text for text, _ in read_text_logs(rrd, "/**")]
    assert any("controller exits: completed" in t for t in logs)
    assert any("plant exits: controller finished" in t for t in logs)
    for role in ("plant", "controller"):  # a clean run's node logs carry no warning (no footer notice)
        text = (tmp_path / "Tt=1" / f"{role}.log").read_text()
        assert "WARN" not in text and "write_footer" not in text, text


def _start_run(tmp_path: Path, bus: str, duration: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "run",
            WINDUP,
            "--variant",
            "Tt=1",
            "--mode",
            "realtime",
            "--duration",
            duration,
            "--bus",
            bus,
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _wait_for_cycles(folder: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the controller reports 200 cycles done in its log (the loop is running; the .rrd's size
    is no sign of that: the blueprint alone is 200 kB)."""
    from hil.process.talk import last_progress

    end = time.monotonic() + timeout
    log = folder / "controller.log"
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.stdout.read()}")
        done = last_progress(log)
        if done and done[0] >= 200:
            return
        time.sleep(0.1)
    raise AssertionError("the controller never got going")


def _pid_of(role: str, runner: subprocess.Popen) -> int:
    """The runner's child serving ``role`` (hil run starts one `hil serve ROLE` for all variants)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if ppid == runner.pid and b"serve" in argv and role.encode() in argv:
            return int(entry.name)
    raise AssertionError(f"no {role} process found")


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_ctrl_c_stops_both_and_keeps_everything(tmp_path: Path, private_bus: str) -> None:
    proc = _start_run(tmp_path, private_bus, "60")
    _wait_for_cycles(tmp_path / "Tt=1", proc)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    summary = read_json(tmp_path / "summary.json")
    assert summary["interrupted"] is True
    plant = read_json(tmp_path / "Tt=1" / "plant.json")
    ctrl = read_json(tmp_path / "Tt=1" / "controller.json")
    assert "interrupted" in ctrl["exit"] and 0 < ctrl["cycles_done"] < ctrl["cycles_planned"]
    assert plant["final_state"] != "ENABLED"
    trace = load_trace(tmp_path / "Tt=1" / "controller.npz")
    done = trace["position"][: ctrl["cycles_done"]]
    assert np.isfinite(done).sum() == ctrl["cycles_done"] - ctrl["overruns"]  # overruns leave holes
    rrd = tmp_path / "recording.rrd"
    t, _ = read_scalars(rrd, "/Tt=1/ctrl/position", "cycle")
    assert len(t) > 0.9 * ctrl["cycles_done"]  # what was logged is in the merged recording


def test_ctrl_c_typed_in_a_terminal_stops_the_run_in_order(tmp_path: Path, private_bus: str) -> None:
    """A real terminal: hil run is the foreground job of a pseudo-terminal, ^C is typed on it; the line
    discipline signals the foreground group (hil run only), which stops both nodes at once."""
    import fcntl
    import pty
    import termios

    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("CANHIL_PARENT_PID", None)
    args = ["run", WINDUP, "--variant", "Tt=1", "--mode", "realtime", "--duration", "60"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", *args, "--bus", private_bus, "--out", str(tmp_path)],
        cwd=ROOT,
        env=env,
        stdin=slave,
        stdout=slave,
        stderr=slave,
        start_new_session=True,
        # the pty becomes the session's controlling terminal, hil run's group its foreground group
        preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0),
    )
    os.close(slave)
    seen = bytearray()

    def drain() -> None:  # keep the terminal's buffer from filling (hil run would block writing to it)
        import select

        while select.select([master], [], [], 0)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the slave side is closed: hil run is gone
                return
            if not chunk:
                return
            seen.extend(chunk)

    try:
        end = time.monotonic() + 60
        from hil.process.talk import last_progress

        while time.monotonic() < end and proc.poll() is None:
            drain()
            done = last_progress(tmp_path / "Tt=1" / "controller.log")
            if done and done[0] >= 200:
                break
            time.sleep(0.1)
        assert proc.poll() is None, seen.decode(errors="replace")
        pids = {role: _pid_of(role, proc) for role in ("plant", "controller")}
        os.write(master, b"\x03")  # ^C typed on the terminal
        end = time.monotonic() + 60
        while time.monotonic() < end and proc.poll() is None:
            drain()
            time.sleep(0.05)
        drain()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        os.close(master)
    text = seen.decode(errors="replace")
    assert proc.returncode == 130, text
    assert "interrupted (SIGINT)" in text
    folder = tmp_path / "Tt=1"
    for role in ("plant", "controller"):
        assert "interrupted" in read_json(folder / f"{role}.json")["exit"], role
        assert not _alive(pids[role]), f"{role} still running"
    summary = read_json(tmp_path / "summary.json")
    assert summary["interrupted"] is True and (tmp_path / "recording.rrd").exists()


def test_killed_controller_watchdog_zeroes_torque(tmp_path: Path, private_bus: str) -> None:
    proc = _start_run(tmp_path, private_bus, "60")
    folder = tmp_path / "Tt=1"
    _wait_for_cycles(folder, proc)
    os.kill(_pid_of("controller", proc), signal.SIGKILL)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out  # the run failed, and says why
    summary = read_json(tmp_path / "summary.json")
    (variant,) = summary["variants"]
    assert not variant["ok"] and any("controller exited with -9" in p for p in variant["problems"])
    plant_result = read_json(folder / "plant.json")
    assert plant_result["watchdog_trips"] == 1
    assert "controller silent" in plant_result["exit"]
    plant = load_trace(folder / "plant.npz")
    timeout = 0.1  # scenarios/windup.toml drive.watchdog_timeout
    t, applied, last = plant["t"], plant["applied"], plant["last_cmd_t"]
    ok = np.isfinite(t) & np.isfinite(last)
    t_last_cmd = np.nanmax(last[ok])
    late = t > t_last_cmd + timeout
    assert late.sum() > 10  # the emulator went on after the controller died
    assert np.all(applied[late] == 0.0), "torque applied after the watchdog timeout"
    assert np.any(applied[(t < t_last_cmd) & np.isfinite(applied)] != 0.0)  # it was driving before
    assert np.all(plant["fault_watchdog"][late] == 1.0)
    logs = [text for text, _ in read_text_logs(tmp_path / "recording.rrd", "/**")]
    assert any("watchdog" in text for text in logs)


def test_sigterm_to_the_runner_stops_both_processes_and_keeps_the_results(tmp_path: Path, private_bus: str) -> None:
    proc = _start_run(tmp_path, private_bus, "60")
    folder = tmp_path / "Tt=1"
    _wait_for_cycles(folder, proc)
    pids = {role: _pid_of(role, proc) for role in ("plant", "controller")}
    # both nodes in one process group, not the runner's: one killpg stops both at the same instant, and
    # a terminal's Ctrl-C (the foreground group) reaches only the runner
    groups = {role: os.getpgid(pid) for role, pid in pids.items()}
    assert groups["plant"] == groups["controller"] != os.getpgid(proc.pid), groups
    proc.terminate()  # SIGTERM to the runner alone (a service manager, a CI timeout)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert read_json(tmp_path / "summary.json")["interrupted"] is True
    for role in ("plant", "controller"):
        assert "interrupted" in read_json(folder / f"{role}.json")["exit"]
        assert not _alive(pids[role]), f"{role} still running"
    assert (tmp_path / "recording.rrd").exists()


def test_a_law_that_yields_nan_or_inf_never_reaches_the_drive(tmp_path: Path, private_bus: str) -> None:
    text = (SCENARIOS / "windup.toml").read_text().replace("K = 0.75", "K = 1e308")
    scenario = tmp_path / "inf.toml"
    scenario.write_text(text.replace("amplitude = 1.0", "amplitude = 10.0"))  # K * 10 overflows: inf - inf = nan
    res = hil(
        "run",
        str(scenario),
        "--variant",
        "Tt=1",
        "--duration",
        "2",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path / "bus"),
        "--rerun",
        "off",
        check=False,
    )
    assert res.returncode == 1
    ctrl = read_json(tmp_path / "bus" / "Tt=1" / "controller.json")
    assert "returned nan at cycle 0" in ctrl["exit"] and "not sent to the drive" in ctrl["exit"]
    plant = load_trace(tmp_path / "bus" / "Tt=1" / "plant.npz")
    assert np.all(np.nan_to_num(plant["applied"]) == 0.0)  # nothing was ever applied
    off = hil(
        "run",
        str(scenario),
        "--variant",
        "Tt=1",
        "--mode",
        "offline",
        "--out",
        str(tmp_path / "off"),
        "--rerun",
        "off",
        check=False,
    )
    assert off.returncode == 4 and "returned nan" in off.stderr and "Traceback" not in off.stderr


def test_default_blueprint_plots_entities_that_the_recording_has(tmp_path: Path) -> None:
    from hil.log.layout import blueprint_groups
    from hil.log.recording import list_entities
    from hil.log.rerun_log import rig_blueprint

    hil(
        "run",
        WINDUP,
        "--mode",
        "offline",
        "--variant",
        "Tt=1",
        "--variant",
        "no anti-windup",
        "--duration",
        "2",
        "--out",
        str(tmp_path),
    )
    entities = set(list_entities(tmp_path / "recording.rrd"))
    law = [k[4:] for k in load_trace(tmp_path / "Tt=1" / "controller.npz") if k.startswith("law_")]
    blueprint = rig_blueprint(["Tt=1", "no_anti-windup"], blueprint_groups(law))
    views = [v for c in blueprint.root_container.contents for v in c.contents if hasattr(v, "origin")]
    plotted = [p for v in views if type(v).__name__ == "TimeSeriesView" for p in v.contents]
    assert len(plotted) >= 18
    missing = sorted(set(plotted) - entities)
    assert not missing, f"blueprint plots entities the recording lacks: {missing}"


def test_a_killed_node_leaves_no_spill_file_and_its_spilled_rows_are_kept(tmp_path: Path, private_bus: str) -> None:
    """A node killed by SIGKILL cannot save its trace: the runner turns what reached the node's spill
    file into the .npz (rows bit for bit those of the offline run: lockstep == offline) and leaves
    no ``*.rows`` behind."""
    from hil.log.trace import SPILL_WINDOW
    from hil.process.talk import last_progress

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("CANHIL_PARENT_PID", None)
    # long enough that the kill comes mid-run however fast the lockstep loop is (a progress line every
    # 2 s: the first one past two spill windows may be many thousand cycles past them)
    common = ["--variant", "Tt=1", "--duration", "3000", "--rerun", "off"]
    out = tmp_path / "bus"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "run", WINDUP, *common, "--bus", private_bus, "--out", str(out)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    folder = out / "Tt=1"
    end = time.monotonic() + 240
    while time.monotonic() < end and proc.poll() is None:  # lockstep: well past one spill window
        done = last_progress(folder / "controller.log")
        if done and done[0] >= 2 * SPILL_WINDOW:
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.stdout.read()
    os.kill(_pid_of("controller", proc), signal.SIGKILL)
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, text
    assert not list(out.rglob("*.rows")), "a spill file left in the run folder"
    (variant,) = read_json(out / "summary.json")["variants"]
    assert any("controller.npz: recovered from controller.rows" in p for p in variant["problems"])
    hil("run", WINDUP, *common, "--mode", "offline", "--out", str(tmp_path / "off"))
    got = load_trace(folder / "controller.npz")
    want = load_trace(tmp_path / "off" / "Tt=1" / "controller.npz")
    n = len(got["t"])
    # the rows on disk at the kill, not the window in memory (half a window to a whole one, after a
    # spill), as far as the drive got (it stopped on its own: controller silent)
    periods = read_json(folder / "plant.json")["periods"]
    assert n >= SPILL_WINDOW and periods - SPILL_WINDOW - 2 <= n <= periods - SPILL_WINDOW // 2 + 2, (n, periods)
    assert got.keys() == want.keys()
    for col in got:
        assert got[col].tobytes() == want[col][:n].tobytes(), col
    assert (folder / "plant.npz").exists()  # the plant stopped on its own (controller silent) and saved
