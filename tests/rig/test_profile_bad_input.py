"""Bad profile input gets one line naming the file, the table and the key (no traceback, exit 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.rigutil import SCENARIOS, hil


@pytest.mark.parametrize(
    ("profile", "table", "expect"),
    [
        ("mit", "[profile.mit]\ntmax = 3\n", "[profile.mit] (variant 'Tt=1'): unknown MIT profile setting(s) tmax"),
        ("mit", "[profile.mit]\nt_max = -1\n", "profile setting t_max: expected a finite number > 0, got -1"),
        (
            "odrive-0.6",
            '[profile."odrive-0.6"]\nunits_per_turn = 0\n',
            "profile setting units_per_turn: expected a finite number > 0, got 0",
        ),
        ("odrive-0.5", '[profile]\n"odrive-0.5" = 3\n', "profile.odrive-0.5 must be a table of options, got 3"),
    ],
)
def test_bad_profile_options_in_the_scenario(tmp_path: Path, profile: str, table: str, expect: str) -> None:
    scn = tmp_path / "windup.toml"
    scn.write_text((SCENARIOS / "windup.toml").read_text() + "\n" + table)
    for mode in ("offline", "lockstep"):
        res = hil(
            "run",
            str(scn),
            "--profile",
            profile,
            "--variant",
            "Tt=1",
            "--duration",
            "1",
            "--rerun",
            "off",
            "--mode",
            mode,
            "--bus",
            "unixcan:never-used",
            check=False,
        )
        assert res.returncode == 2, res.stdout + res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert line.startswith("hil: error: ") and str(scn) in line and expect in line, line


@pytest.mark.parametrize(
    ("profile", "node", "expect"),
    [
        ("odrive-0.6", "64", "node id (--node): expected an integer 0..63, got 64"),
        ("mit", "0", "motor_id and master_id must differ, both are 0"),
    ],
)
def test_bad_node_id(profile: str, node: str, expect: str) -> None:
    res = hil(
        "run",
        str(SCENARIOS / "windup.toml"),
        "--profile",
        profile,
        "--node",
        node,
        "--variant",
        "Tt=1",
        "--duration",
        "1",
        "--rerun",
        "off",
        "--mode",
        "offline",
        check=False,
    )
    assert res.returncode == 2 and expect in res.stderr.strip().splitlines()[-1], res.stderr


def test_an_unquoted_dotted_profile_name_is_not_silently_ignored(tmp_path: Path) -> None:
    scn = tmp_path / "windup.toml"
    scn.write_text((SCENARIOS / "windup.toml").read_text() + "\n[profile.odrive-0.6]\ntorque_ceiling = 0.5\n")
    res = hil(
        "run",
        str(scn),
        "--profile",
        "odrive-0.6",
        "--variant",
        "Tt=1",
        "--duration",
        "1",
        "--rerun",
        "off",
        "--mode",
        "offline",
        check=False,
    )
    assert res.returncode == 2
    assert "[profile.odrive-0]: no drive profile 'odrive-0'" in res.stderr and "quote names" in res.stderr
