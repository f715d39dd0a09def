"""The realtime knobs reach both real node processes of ``hil run`` and change nothing but timing:
lockstep with the collector off and the loops pinned still equals offline sample for sample. The echo
pair (bench/echo_pair.py), the benchmarks' floor, accounts for every period."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bench.echo_pair import run_pair
from hil.process.realtime import Knobs
from hil.process.runtime import read_json
from tests.rigutil import SCENARIOS, assert_same_traces, hil

pytestmark = pytest.mark.bus
CPUS = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]


def test_knobs_reach_both_nodes_and_lockstep_still_equals_offline(tmp_path: Path, private_bus: str) -> None:
    common = ["run", str(SCENARIOS / "windup.toml"), "--variant", "Tt=1", "--duration", "3", "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    cpu = f"controller={CPUS[0]},plant={CPUS[-1]},log={CPUS[0]}"
    knobs = ["--cpu", cpu, "--gc", "off", "--rt-priority", "1"]
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"), *knobs)
    assert_same_traces(tmp_path / "off", tmp_path / "bus", "Tt=1")
    ctrl = read_json(tmp_path / "bus" / "Tt=1" / "controller.json")
    plant = read_json(tmp_path / "bus" / "Tt=1" / "plant.json")
    assert f"controller on CPU {CPUS[0]}" in ctrl["knobs"] and "gc off in the loop" in ctrl["knobs"]
    assert f"plant on CPU {CPUS[-1]}" in plant["knobs"] and "gc off in the loop" in plant["knobs"]
    # the priority is asked for in lockstep too; only a privileged process gets it
    fifo = hasattr(os, "geteuid") and os.geteuid() == 0
    for node in (ctrl, plant):
        assert node["knobs"].startswith("SCHED_FIFO 1, mlockall" if fifo else "SCHED_OTHER")
    assert ctrl["priority"] == ("SCHED_FIFO 1, mlockall" if fifo else "SCHED_OTHER")


def test_a_bad_cpu_spec_stops_hil_run_before_anything_runs(tmp_path: Path) -> None:
    res = hil("run", str(SCENARIOS / "windup.toml"), "--cpu", "arm=0", "--out", str(tmp_path / "x"), check=False)
    assert res.returncode != 0 and "--cpu: unknown role 'arm'" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "x").exists()


def test_echo_pair_accounts_for_every_period(private_bus: str) -> None:
    res = run_pair(0.3, 1000.0, private_bus, Knobs(gc="off"))
    assert not res.error
    # each period is an RTT sample or an overrun (skipped whole periods included), never neither
    assert res.rtt_us["n"] + res.overruns == res.cycles == 300
    assert res.echoed >= res.rtt_us["n"]  # every measured RTT is an echo the other process sent
    assert "gc off in the loop" in res.knobs
