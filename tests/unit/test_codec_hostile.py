"""A DBC or KCD file is data: names with quotes and newlines never become code (issue: code execution).

The files in tests/data/hostile/ carry a message name that, pasted into generated source, closes the
string literal and writes the file named by $CANHIL_PWNED at import of the generated module. Before the
fix, loading either file wrote it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from hil.wire.codec import DbcCodec, FrameLengthError, SignalRangeError

HOSTILE = Path(__file__).resolve().parents[1] / "data" / "hostile"


@pytest.mark.parametrize("name", ["injection.dbc", "injection.kcd"])
def test_hostile_names_are_not_executed(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    flag = tmp_path / "pwned"
    monkeypatch.setenv("CANHIL_PWNED", str(flag))
    codec = DbcCodec(HOSTILE / name)
    assert not flag.exists(), "loading the file ran code it carries"
    (msg,) = codec.messages.values()
    assert "\n" in msg.name and "'" in msg.name  # the hostile name survived as data
    # The codec still works and agrees with cantools byte for byte.
    ref = cantools.database.load_file(str(HOSTILE / name)).messages[0]
    for value in (-29.999, -1.5, 0.0, 0.0004, 12.345, 30.0):
        ours = msg.encode(value)
        assert ours == bytes(ref.encode({msg.signals[0]: value}, strict=True))
        assert msg.decode(ours)[0] == ref.decode(ours)[msg.signals[0]]
    with pytest.raises(SignalRangeError, match="Torque = 99"):
        msg.encode(99)
    with pytest.raises(FrameLengthError, match="frame of 2 bytes"):
        msg.decode(b"12")
    assert not flag.exists()


def test_hostile_dbc_through_replay_cli(tmp_path: Path) -> None:
    flag = tmp_path / "pwned"
    log = tmp_path / "bus.log"
    log.write_text("(1.000000) vcan0 123#DC05000000000000\n")
    env = {**os.environ, "CANHIL_PWNED": str(flag)}
    subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "replay",
            str(log),
            "--dbc",
            str(HOSTILE / "injection.dbc"),
            "-o",
            str(tmp_path / "out.rrd"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert not flag.exists(), "hil replay --dbc ran code from the DBC"
