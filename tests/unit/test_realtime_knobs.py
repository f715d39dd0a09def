"""The realtime knobs parse strictly, travel from ``hil run`` to both node processes, and do what they
say in the process that applies them (affinity of the loop's thread, the collector)."""

from __future__ import annotations

import gc
import os
import sys
import threading
from pathlib import Path

import pytest

from hil.cli import build_parser
from hil.config import ConfigError
from hil.process.realtime import Knobs, loop_section, parse_cpu_spec, pin_other_threads
from hil.run.runner import RunRequest, node_command
from hil.scenario import load_scenarios

ROOT = Path(__file__).resolve().parents[2]
CPUS = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]


def test_cpu_spec_parses_roles_ranges_and_joins() -> None:
    last = CPUS[-1]
    spec = parse_cpu_spec(f"controller={CPUS[0]},plant={last},log={CPUS[0]}-{last}")
    assert spec == {
        "controller": frozenset({CPUS[0]}),
        "plant": frozenset({last}),
        "log": frozenset(range(CPUS[0], last + 1)),
    }
    assert parse_cpu_spec(f"master={CPUS[0]}+{last}")["master"] == frozenset({CPUS[0], last})
    assert parse_cpu_spec("") == {} and parse_cpu_spec(None) == {}


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("controller", "not ROLE=CPUS"),
        ("arm=0", "unknown role 'arm'"),
        ("plant=x", "'x' is not like"),
        ("plant=3-1", "empty or negative"),
        ("plant=0,plant=0", "given twice"),
        ("plant=4096", "4096 not available"),
    ],
)
def test_a_bad_cpu_spec_is_one_line_naming_the_option_and_value(spec: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        Knobs(cpu=spec)
    text = str(err.value)
    assert text.startswith("--cpu: ") and words in text and "\n" not in text


def test_bad_gc_mode_and_priority_are_refused() -> None:
    with pytest.raises(ConfigError, match="--gc: expected one of on, freeze, off, got 'sometimes'"):
        Knobs(gc="sometimes")
    with pytest.raises(ConfigError, match="--rt-priority"):
        Knobs(rt_priority=100)


def test_knobs_reach_both_node_command_lines_and_parse_back() -> None:
    (scn,) = load_scenarios(ROOT / "scenarios" / "bench_1khz.toml")
    assert scn.source is not None
    req = RunRequest(
        scn.source,
        mode="realtime",
        rt_priority=7,
        cpu=f"controller={CPUS[0]},plant={CPUS[-1]}",
        gc="off",
        switch_us=300,
    )
    parser = build_parser()
    for role in ("plant", "controller"):
        cmd = node_command(role, scn, req, "unixcan:x", Path("out"), "rid", [scn.variant], True)
        args = parser.parse_args(cmd[3:])  # after "python -m hil.cli"
        assert args.role == role
        assert (args.rt_priority, args.cpu, args.gc, args.gil_switch_us) == (7, req.cpu, "off", 300.0)


def test_default_knobs_add_nothing_to_the_command_line() -> None:
    assert Knobs().args() == []
    assert Knobs(gc="freeze").args() == ["--gc", "freeze"]


def test_run_options_parse() -> None:
    args = build_parser().parse_args(["run", "s.toml", "--cpu", "controller=0", "--gc", "freeze", "--rt-priority", "3"])
    assert (args.cpu, args.gc, args.rt_priority) == ("controller=0", "freeze", 3)


def _in_thread(fn):
    """Run ``fn`` in a fresh thread (affinity is per thread: the test's own thread stays as it is)."""
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # re-raised in the test's thread
            box["error"] = exc

    t = threading.Thread(target=target)
    t.start()
    t.join()
    if "error" in box:
        raise box["error"]
    return box["value"]


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no affinity on this OS")
def test_loop_section_pins_the_loop_thread_only() -> None:
    cpu = CPUS[-1]
    before = os.sched_getaffinity(0)

    def inside():
        with loop_section(Knobs(cpu=f"plant={cpu}"), "plant") as got:
            return os.sched_getaffinity(0), str(got)

    mask, got = _in_thread(inside)
    assert mask == {cpu} and f"plant on CPU {cpu}" in got
    assert os.sched_getaffinity(0) == before  # the calling (test) thread was not touched


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no affinity on this OS")
def test_log_cpus_pin_every_other_thread() -> None:
    cpu = CPUS[0]
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        tid = other.native_id
        assert tid is not None
        mask = _in_thread(lambda: (pin_other_threads(frozenset({cpu})), os.sched_getaffinity(tid))[1])
        assert mask == {cpu}
    finally:
        stop.set()
        other.join()
        _in_thread(lambda: pin_other_threads(frozenset(CPUS)))  # the test's own threads were "other" too


def test_gc_off_disables_the_collector_in_the_loop_and_gives_it_back() -> None:
    assert gc.isenabled()
    with loop_section(Knobs(gc="off"), "controller") as got:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert "gc off in the loop" in str(got)
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_gc_freeze_keeps_the_collector_on() -> None:
    with loop_section(Knobs(gc="freeze"), "plant"):
        assert gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0


def test_priority_is_asked_for_only_when_given(monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[int] = []

    def fake(priority: int) -> str:
        asked.append(priority)
        return f"SCHED_FIFO {priority}"

    monkeypatch.setattr("hil.process.realtime.realtime_priority", fake)
    others: list[int] = []

    def fake_others(priority: int) -> int:
        others.append(priority)
        return 1

    monkeypatch.setattr("hil.process.realtime.prioritise_python_threads", fake_others)
    with loop_section(Knobs(), "controller") as got:
        assert got.priority == "SCHED_OTHER"
    with loop_section(Knobs(rt_priority=9), "controller") as got:
        assert got.priority == "SCHED_FIFO 9"
        assert "1 other Python thread(s) at FIFO 8" in str(got)
    assert asked == [9] and others == [8]  # the GIL's other holders one below the loop


def test_gil_switch_interval_is_set_for_the_loop_and_restored() -> None:
    before = sys.getswitchinterval()
    with loop_section(Knobs(switch_us=200), "controller") as got:
        assert sys.getswitchinterval() == pytest.approx(200e-6)
        assert "GIL switch 200 µs" in str(got)
    assert sys.getswitchinterval() == before
    assert Knobs(switch_us=200).args() == ["--gil-switch-us", "200"]
    with pytest.raises(ConfigError, match="--gil-switch-us"):
        Knobs(switch_us=-1)


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_a_node_refuses_a_bad_knob_in_one_line_before_opening_anything(
    role: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from hil.cli import main

    scenario = str(ROOT / "scenarios" / "bench_1khz.toml")
    code = main([role, scenario, "--bus", "unixcan:never-opened", "--gc", "on", "--cpu", "plant=4096"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("hil: error: --cpu:") and "\n" not in err
