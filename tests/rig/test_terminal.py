"""What a user sees in the terminal: nodes that say what they wait for and how they ended, a
compare that survives failed runs, and one-line errors (never a traceback) for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rigutil import ROOT, SCENARIOS, hil

WINDUP = str(SCENARIOS / "windup.toml")


def test_plant_without_controller_says_it_waits_then_why_it_ended(private_bus: str, tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            WINDUP,
            "--bus",
            private_bus,
            "--startup-timeout",
            "3",
            "--out",
            str(tmp_path),
            "--rerun",
            "off",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        lines = []
        while True:
            line = proc.stdout.readline()
            assert line, f"the plant ended without saying it waits: {lines}"
            lines.append(line)
            if "waiting for a controller" in line:
                break
        # the wait is announced while the plant is still waiting, not after the fact
        assert proc.poll() is None
        assert private_bus in line and "up to 3 s" in line
        assert any(f"bus {private_bus}" in x and "mode lockstep" in x for x in lines)
        rest = proc.stdout.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3
    last = rest.strip().splitlines()[-1]
    assert "no SYNC from a controller within 3 s" in last and str(tmp_path) in last
    assert json.loads((tmp_path / "plant.json").read_text())["exit"] in last


def test_compare_marks_failed_and_empty_runs_and_checks_only_when_asked(tmp_path: Path) -> None:
    good = tmp_path / "good"
    hil(
        "run", WINDUP, "--mode", "offline", "--variant", "Tt=1", "--duration", "2", "--rerun", "off", "--out", str(good)
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.json").write_text("{not json")
    res = hil("compare", str(good), str(empty), str(broken), str(tmp_path / "missing"), check=False)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    rows = res.stdout.splitlines()
    # one table: a header, a rule, a row for the good run's variant and one for each failed run
    assert rows[0].split()[:3] == ["run", "mode", "variant"]
    good_row = next(r for r in rows if r.startswith(str(good)))
    assert "offline" in good_row and "Tt=1" in good_row and "None" not in good_row
    assert any(r.startswith(str(empty)) and "empty folder" in r for r in rows)
    assert any(r.startswith(str(broken)) and "not a summary.json" in r for r in rows)
    checked = hil("compare", str(good), str(empty), "--check", check=False)
    assert checked.returncode == 1
    assert hil("compare", str(good), "--check", check=False).returncode == 0


@pytest.mark.parametrize(
    "args",
    [
        ("view", "/nonexistent"),
        ("report", "/nonexistent"),
        ("compare", "/nonexistent"),
        ("scenarios", "/nonexistent"),
        ("check", "/nonexistent.toml"),
        ("plant", "/nonexistent.toml"),
    ],
)
def test_bad_paths_give_one_line_errors(args: tuple[str, ...]) -> None:
    res = hil(*args, check=False, timeout=60)
    out = res.stdout + res.stderr
    assert "Traceback" not in out
    assert "nonexistent" in out


def test_report_rebuilds_the_figures(tmp_path: Path) -> None:
    hil(
        "run",
        WINDUP,
        "--mode",
        "offline",
        "--variant",
        "Tt=1",
        "--duration",
        "2",
        "--rerun",
        "off",
        "--out",
        str(tmp_path),
    )
    for png in tmp_path.glob("*.png"):
        png.unlink()
    res = hil("report", str(tmp_path))
    assert "report.html" in res.stdout
    assert (tmp_path / "output.png").is_file() and (tmp_path / "variants.png").is_file()


def test_every_help_shows_defaults() -> None:
    for cmd in ("run", "plant", "controller", "scenarios"):
        text = hil(cmd, "--help").stdout
        assert "(default:" in text, cmd
    assert "(default: lockstep)" in hil("plant", "--help").stdout
    assert "register(" not in hil("vcan", "--help").stdout
