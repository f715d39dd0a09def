"""./dev and ./dev test: their own usage, bad commands rejected, the vcan tier's packages handled."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from hil.vcan import syspkgs, testrun

ROOT = Path(__file__).resolve().parents[2]


def _dev(*args: str) -> subprocess.CompletedProcess:
    # help and bad commands are answered before the venv is touched
    return subprocess.run(["bash", str(ROOT / "dev"), *args], capture_output=True, text=True, timeout=30)


def test_dev_help_and_bad_command() -> None:
    res = _dev("--help")
    assert res.returncode == 0 and "usage: ./dev COMMAND" in res.stdout and "demo" in res.stdout
    bad = _dev("bogus")
    assert bad.returncode == 2
    assert "unknown command 'bogus'" in bad.stderr and "usage: ./dev COMMAND" in bad.stderr


def test_test_runner_help_is_its_own_and_printed_once(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        testrun.parse_args(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.count("usage: ./dev test") == 1
    assert "--tier" in out and "--allow-no-vcan" in out and "--vcan-timeout" in out


def test_a_normal_user_is_told_the_one_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(syspkgs, "missing", lambda: ["user-mode-linux", "can-utils"])
    monkeypatch.setattr(syspkgs.os, "geteuid", lambda: 1000)
    said: list[str] = []
    assert syspkgs.ensure(said.append) is False
    assert "sudo apt-get install -y --no-install-recommends user-mode-linux can-utils" in said[0]
    assert "user-mode Linux" in said[0]  # and why


def test_root_installs_what_is_missing_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[list[str]] = []
    monkeypatch.setattr(syspkgs, "missing", lambda: ["kmod"])
    monkeypatch.setattr(syspkgs.os, "geteuid", lambda: 0)
    monkeypatch.setattr(syspkgs.shutil, "which", lambda name: f"/usr/bin/{name}")
    monkeypatch.setattr(
        syspkgs.subprocess, "run", lambda cmd, **kw: calls.append(cmd) or subprocess.CompletedProcess(cmd, 0)
    )
    said: list[str] = []
    assert syspkgs.ensure(said.append) is True
    assert calls == [["apt-get", "update"], ["apt-get", "install", "-y", "--no-install-recommends", "kmod"]]
    assert said and "installing kmod" in said[0]


def test_nothing_missing_does_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(syspkgs, "missing", lambda: [])
    said: list[str] = []
    assert syspkgs.ensure(said.append) is True and not said
