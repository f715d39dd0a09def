"""Bad files and folders on the command line: one line naming what is wrong, never a traceback.

Issue 15, item 9 (tracebacks instead of one-line errors; a NaN/inf timestamp silently dropping a whole
message series) and item 10 (an empty --out folder left behind when the bus or the DBC fails to open).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.rigutil import ROOT, SCENARIOS, hil

WINDUP = SCENARIOS / "windup.toml"


def one_line_error(res, *needles: str) -> None:
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1, res.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.mark.parametrize("command", ["run", "plant", "controller"])
def test_out_naming_an_existing_file(tmp_path: Path, command: str) -> None:
    target = tmp_path / "taken"
    target.write_text("not a folder")
    res = hil(command, str(WINDUP), "--out", str(target), "--bus", "virtual:x", check=False, timeout=60)
    one_line_error(res, "--out", str(target), "not a folder")


def test_non_utf8_scenario_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(WINDUP.read_bytes().replace(b'description = "', b'description = "caf\xe9 ', 1))
    line = WINDUP.read_bytes().split(b'description = "')[0].count(b"\n") + 1
    one_line_error(hil("check", str(path), check=False), str(path), f"line {line}", "UTF-8")


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ("scenario", "duration", "1e12"),
        ("plant", "load_force", "1e308"),
        ("plant", "x0", "-1e300"),
    ],
)
def test_absurd_magnitudes_fail_at_check_naming_the_key(tmp_path: Path, table: str, key: str, value: str) -> None:
    text = WINDUP.read_text()
    lines = text.splitlines()
    lines = [x for x in lines if not x.startswith(f"{key} =")] if table == "scenario" else lines
    start = lines.index(f"[{table}]")
    lines.insert(start + 1, f"{key} = {value}")
    path = tmp_path / "absurd.toml"
    path.write_text("\n".join(lines) + "\n")
    one_line_error(hil("check", str(path), check=False), f"{table}.{key}", str(path))


def test_duration_override_beyond_memory_is_refused(tmp_path: Path) -> None:
    res = hil("run", str(WINDUP), "--mode", "offline", "--duration", "1e12", "--out", str(tmp_path / "o"), check=False)
    one_line_error(res, "duration", "cycles")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("(1.000000) can0 123#00\n(1.100000) can0 12G#zz\n", "line 2"),
        ("(1.000000) can0 123#00\n\n(nan) can0 123#01\n", "line 3: timestamp nan"),
        ("(inf) can0 123#01\n", "line 1: timestamp inf"),
    ],
)
def test_replay_of_a_malformed_log_names_the_line(tmp_path: Path, content: str, needle: str) -> None:
    log = tmp_path / "bus.log"
    log.write_text(content)
    one_line_error(hil("replay", str(log), "-o", str(tmp_path / "x.rrd"), check=False), str(log), needle)


def test_replay_out_naming_a_folder(tmp_path: Path) -> None:
    log = tmp_path / "bus.log"
    log.write_text("(1.000000) can0 123#00\n")
    one_line_error(hil("replay", str(log), "-o", str(tmp_path), check=False), "is a folder")


@pytest.mark.parametrize("content", ['{"a": 1}', "[1, 2]", "not json", '{"variants": [{"name": 1}]}'])
def test_compare_of_something_that_is_not_a_summary(tmp_path: Path, content: str) -> None:
    """Named in its row, no traceback; like a failed run it fails only `--check`."""
    path = tmp_path / "summary.json"
    path.write_text(content)
    for check, rc in ((False, 0), (True, 1)):
        res = hil("compare", str(path), *(["--check"] if check else []), check=False)
        assert res.returncode == rc and "Traceback" not in res.stdout + res.stderr, res.stderr
        assert f"{path}: not a summary.json" in res.stdout


@pytest.mark.parametrize("command", ["run", "plant"])
def test_no_empty_out_folder_when_the_bus_does_not_open(tmp_path: Path, command: str) -> None:
    out = tmp_path / "fresh" / "run"
    res = hil(command, str(WINDUP), "--bus", "socketcan:vcan9", "--out", str(out), check=False, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert not out.exists(), list(out.iterdir())


def test_no_empty_out_folder_when_the_dbc_does_not_open(tmp_path: Path) -> None:
    dbc = tmp_path / "broken.dbc"
    dbc.write_text((ROOT / "dbc" / "canhil.dbc").read_text().replace("BO_ 641 DriveStatus", "BO_ 641 Status"))
    out = tmp_path / "run"
    res = hil("run", str(WINDUP), "--mode", "offline", "--dbc", str(dbc), "--out", str(out), check=False)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert not out.exists()
