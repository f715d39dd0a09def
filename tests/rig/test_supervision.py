"""hil run as a supervisor: killed, interrupted twice, or crashing, it never leaves a lie or a live drive.

Issue 15, items 5 (double Ctrl-C loses results), 6 (kill -9 of hil run orphans both children) and
7 (a crash is recorded as success).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.log.recording import read_scalars
from hil.process.runtime import read_json
from tests.rigutil import ROOT, SCENARIOS

pytestmark = pytest.mark.bus
WINDUP = str(SCENARIOS / "windup.toml")


def start_run(out: Path, bus: str, duration: str = "60", mode: str = "realtime") -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("CANHIL_PARENT_PID", None)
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
            mode,
            "--duration",
            duration,
            "--bus",
            bus,
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def children_of(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc: no pgrep pattern that could match others)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            kids.append(int(entry.name))
    return kids


def descendants_of(pid: int) -> list[int]:
    """Every process below ``pid``: the nodes, their logging processes, the report's helper."""
    out: list[int] = []
    todo = [pid]
    while todo:
        kids = children_of(todo.pop())
        out += kids
        todo += kids
    return out


def role_of(pid: int) -> str | None:
    """The node role a child of hil run serves (`hil serve ROLE`), or None for its other helpers."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    for role in ("plant", "controller"):
        if b"serve" in argv and role.encode() in argv:
            return role
    return None


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_until_running(out: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until both processes record (their recordings exist and the controller's has cycles in it)."""
    folder = out / "Tt=1"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.stdout.read()}")
        ctrl = folder / "controller.rrd"
        if (folder / "plant.rrd").exists() and ctrl.exists() and ctrl.stat().st_size > 200_000:
            return
        time.sleep(0.05)
    raise AssertionError("the run never got going")


def test_sigkill_of_hil_run_takes_both_children_down_within_a_second(tmp_path: Path, private_bus: str) -> None:
    """Item 6: a kill -9 of the supervisor must not leave a drive or a controller running."""
    proc = start_run(tmp_path, private_bus)
    tree: list[int] = []
    try:
        wait_until_running(tmp_path, proc)
        # the two nodes, their logging processes (realtime) and the process that will draw the report
        tree = descendants_of(proc.pid)
        nodes = [k for k in tree if role_of(k)]
        assert sorted(map(role_of, nodes)) == ["controller", "plant"], tree
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and any(alive(k) for k in nodes):
            time.sleep(0.02)
        left = [k for k in nodes if alive(k)]
        # a logging process outlives its node to flush the recording, then leaves too: nothing stays
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and any(alive(k) for k in tree):
            time.sleep(0.02)
        stray = [k for k in tree if alive(k)]
    finally:
        for k in descendants_of(proc.pid) + tree:
            if alive(k):
                os.kill(k, signal.SIGKILL)
    assert not left, f"nodes still running 1 s after SIGKILL of hil run: {left}"
    assert not stray, f"processes of the run left behind: {stray}"
    # and they stopped the clean way (SIGTERM from the lifeline): their result files say so
    for role in ("plant", "controller"):
        assert "interrupted" in read_json(tmp_path / "Tt=1" / f"{role}.json")["exit"]


@pytest.mark.parametrize("trial", [(2, 0), (3, 1), (2, 2), (3, 3)])
def test_two_or_three_interrupts_keep_summary_and_recording(
    tmp_path: Path, private_bus: str, trial: tuple[int, int]
) -> None:
    """Item 5: Ctrl-C pressed two or three times at random moments while the run stops."""
    count, seed = trial
    rng = random.Random(seed)
    proc = start_run(tmp_path, private_bus)
    wait_until_running(tmp_path, proc)
    time.sleep(rng.uniform(0.0, 0.5))
    for _ in range(count):
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
        time.sleep(rng.uniform(0.0, 0.3))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    summary = read_json(tmp_path / "summary.json")
    assert summary["interrupted"] is True and summary["ok"] is False and "interrupted" in summary["reason"]
    (variant,) = summary["variants"]
    ctrl = variant["controller"]
    assert "interrupted" in ctrl["exit"] and ctrl["cycles_done"] > 0
    t, _ = read_scalars(tmp_path / "recording.rrd", "/Tt=1/ctrl/position", "cycle")
    assert len(t) > 0
    assert not descendants_of(proc.pid)


def test_a_crash_of_the_runner_is_recorded_as_a_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Item 7: an exception inside the run used to leave ``"ok": true, "variants": []``."""
    from hil.run import runner

    def crash(*args, **kwargs):
        raise RuntimeError("the physics exploded")

    monkeypatch.setattr(runner, "_run_offline_variant", crash)
    with pytest.raises(RuntimeError):
        runner.run(
            runner.RunRequest(Path(WINDUP), mode="offline", variants=["Tt=1"], out_dir=tmp_path), echo=lambda *a: None
        )
    summary = read_json(tmp_path / "summary.json")
    assert summary["ok"] is False
    assert "the physics exploded" in summary["reason"]


def test_a_variant_that_did_not_complete_its_periods_is_not_a_success() -> None:
    """Item 7/11: processes that exit 0 after fewer periods than planned do not make a success."""
    from hil.run.runner import _incomplete
    from hil.scenario import load_scenarios

    scn = load_scenarios(Path(WINDUP), ["Tt=1"])[0]
    full = {"controller": {"cycles_done": scn.cycles}, "plant": {"periods": scn.cycles}}
    assert _incomplete(scn, full) == []
    short = {"controller": {"cycles_done": scn.cycles}, "plant": {"periods": 9, "exit": "controller finished"}}
    (problem,) = _incomplete(scn, short)
    assert f"9 of {scn.cycles} periods" in problem
