"""hil run starts one plant and one controller process for all variants of a run (hil serve), and a
variant served by a process that ran others before gives the traces a run of its own gives."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

from hil.process import timeline
from hil.process.runtime import read_json, slug
from tests.rigutil import ROOT, SCENARIOS, assert_same_traces

pytestmark = pytest.mark.bus
WINDUP = str(SCENARIOS / "windup.toml")


def run(scenario: str, out: Path, bus: str, *variants: str, marks: Path | None = None) -> int:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("CANHIL_PARENT_PID", None)
    env.pop("CANHIL_FRESH_NODES", None)
    if marks is not None:
        env[timeline.ENV] = str(marks)
    args = [a for v in variants for a in ("--variant", v)]
    cmd = [sys.executable, "-m", "hil.cli", "run", scenario, *args, "--duration", "3", "--bus", bus, "--out", str(out)]
    res = subprocess.run([*cmd, "--rerun", "off"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    return res.returncode


def pids_per_variant(marks: Path) -> dict[str, dict[str, int]]:
    """variant -> role -> pid of the process that ran it (from the run's timeline marks)."""
    out: dict[str, dict[str, int]] = defaultdict(dict)
    for r in timeline.read(marks):
        if r["what"] == "variant start":
            out[r["variant"]][r["role"]] = r["pid"]
    return dict(out)


def test_a_multi_variant_run_starts_each_process_once_with_the_traces_of_separate_runs(
    tmp_path: Path, private_bus: str
) -> None:
    variants = ("no anti-windup", "Tt=0.1", "Tt=1")
    marks = tmp_path / "marks.jsonl"
    assert run(WINDUP, tmp_path / "all", private_bus, *variants, marks=marks) == 0
    pids = pids_per_variant(marks)
    assert sorted(pids) == sorted(variants)
    for role in ("plant", "controller"):
        assert len({pids[v][role] for v in variants}) == 1, f"{role}: {pids}"
    spawned = [r for r in timeline.read(marks) if r["what"] == "spawn"]
    assert sorted(r["node"] for r in spawned) == ["controller", "plant"]
    for v in variants[1:]:  # the first variant is a fresh process's anyway
        alone = tmp_path / f"alone-{v}"
        assert run(WINDUP, alone, private_bus, v) == 0
        assert_same_traces(tmp_path / "all", alone, v, "a served and a fresh process")
    summary = read_json(tmp_path / "all" / "summary.json")
    assert summary["ok"] is True and [v["name"] for v in summary["variants"]] == list(variants)
    # the report, drawn by the process made ready during the run, is the one `hil report` draws
    html = (tmp_path / "all" / "report.html").read_text()
    pngs = sorted(p.name for p in (tmp_path / "all").glob("*.png"))
    assert pngs and all(v in html for v in variants)
    from hil.run.report import write_report

    again = tmp_path / "again"
    again.mkdir()
    (again / "summary.json").write_bytes((tmp_path / "all" / "summary.json").read_bytes())
    for v in variants:
        (again / slug(v)).mkdir()
        for role in ("controller", "plant"):
            (again / slug(v) / f"{role}.npz").write_bytes((tmp_path / "all" / slug(v) / f"{role}.npz").read_bytes())
    write_report(again)
    assert (again / "report.html").read_text() == html
    assert sorted(p.name for p in again.glob("*.png")) == pngs


def test_a_failed_variant_is_reported_and_the_next_one_runs_in_fresh_processes(
    tmp_path: Path, private_bus: str
) -> None:
    # the first variant's law overflows (K * 10 = inf, inf - inf = nan): the controller refuses to send it
    text = (SCENARIOS / "windup.toml").read_text().replace("amplitude = 1.0", "amplitude = 10.0")
    text = text.replace(
        'name = "no anti-windup"\ncontroller = { antiwindup = "none" }', 'name = "broken"\ncontroller = { K = 1e308 }'
    )
    assert 'name = "broken"' in text
    scenario = tmp_path / "broken.toml"
    scenario.write_text(text)
    marks = tmp_path / "marks.jsonl"
    assert run(str(scenario), tmp_path / "run", private_bus, "broken", "Tt=1", marks=marks) == 1
    summary = read_json(tmp_path / "run" / "summary.json")
    assert summary["ok"] is False and "broken" in summary["reason"]
    broken, fine = summary["variants"]
    assert not broken["ok"] and any("controller exited with 4" in p for p in broken["problems"])
    assert fine["ok"] and fine["controller"]["cycles_done"] == fine["controller"]["cycles_planned"]
    pids = pids_per_variant(marks)
    assert pids["broken"]["controller"] != pids["Tt=1"]["controller"]  # nothing of a failed run carries over
    alone = tmp_path / "alone"
    assert run(str(scenario), alone, private_bus, "Tt=1") == 0
    assert_same_traces(tmp_path / "run", alone, "Tt=1", "a run after a failed variant and a fresh one")


def test_the_pool_keeps_its_nodes_in_one_group_and_stops_them_with_one_signal(tmp_path: Path) -> None:
    """hil run stops its nodes with one killpg: both get the stop at the same instant, so neither can
    hear the other stop (a Done heartbeat) before its own signal lands. A node started after every
    member of the group left starts a new group."""
    import signal
    import time

    from hil.process.lifeline import child_env
    from hil.run.node_pool import NodePool, ServedNode

    marks = tmp_path / "marks.jsonl"
    env = child_env({**os.environ, "PYTHONUNBUFFERED": "1", timeline.ENV: str(marks)})
    pool = NodePool(env)
    try:
        for role in ("plant", "controller"):
            pool.nodes[role] = ServedNode(role, env, tmp_path / f"{role}.log", pool._live_group())
            pool.group = pool.nodes[role].group
        plant, ctrl = pool.nodes["plant"], pool.nodes["controller"]
        assert os.getpgid(plant.pid) == os.getpgid(ctrl.pid) == pool.group != os.getpgrp()
        end = time.monotonic() + 60
        while time.monotonic() < end and not (
            marks.exists() and len([r for r in timeline.read(marks) if r["what"] == "serving"]) == 2
        ):
            time.sleep(0.05)  # both waiting for a request (their stop handlers installed)
        pool.signal(signal.SIGTERM)
        assert plant.proc.wait(30) == 130 and ctrl.proc.wait(30) == 130  # both stopped the clean way
        assert plant.signalled and ctrl.signalled  # a signalled node never serves another variant
        assert pool._live_group() is None
        again = ServedNode("plant", env, tmp_path / "again.log", plant.group)  # that group is gone
        pool.nodes["plant"] = again
        assert again.group == again.pid == os.getpgid(again.pid)
    finally:
        pool.close()
