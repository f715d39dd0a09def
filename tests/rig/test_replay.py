"""A bus log written by `hil run` (candump -l format) decodes back into the frames the rig sent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.recording import read_scalars, read_text_logs
from hil.log.trace import load_trace
from tests.rigutil import SCENARIOS, hil

pytestmark = pytest.mark.bus


def test_bus_log_replays_into_a_recording_with_the_commands_sent(tmp_path: Path, private_bus: str) -> None:
    hil(
        "run",
        str(SCENARIOS / "windup.toml"),
        "--variant",
        "Tt=1",
        "--duration",
        "3",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path),
        "--rerun",
        "off",
    )
    log = tmp_path / "bus.log"
    first = log.read_text().splitlines()[0].split()
    assert first[0].startswith("(") and "#" in first[2]  # can-utils' "(time) iface id#data"
    with log.open("a") as f:
        f.write("(9999999999.000000) x 101#0102\n")  # a TorqueCmd of the wrong length
        f.write("(9999999999.000001) x 5A5#00\n")  # an id the DBC does not know
    res = hil("replay", str(log), "-o", str(tmp_path / "replay.rrd"))
    assert "TorqueCmd" in res.stdout and "unknown id 0x5A5" in res.stdout and "1 frame(s) did not decode" in res.stdout
    _, cmd = read_scalars(tmp_path / "replay.rrd", "/bus/TorqueCmd", "frame")
    ctrl = load_trace(tmp_path / "Tt=1" / "controller.npz")
    n = len(ctrl["command"])
    # the commands on the wire are the controller's, rounded to the DBC's 1e-6 N
    np.testing.assert_allclose(cmd[:n, 0], ctrl["command"], atol=5e-7)
    np.testing.assert_array_equal(cmd[:n, 1], np.arange(n) % 256)  # rolling counter
    assert cmd[n, 2] == 0  # the run ended with Enable = 0
    logs = [text for text, _ in read_text_logs(tmp_path / "replay.rrd", "/**")]
    assert any("TorqueCmd: frame of 2 bytes" in t for t in logs)


def test_replay_of_a_missing_log_is_a_clear_error(tmp_path: Path) -> None:
    res = hil("replay", str(tmp_path / "nope.log"), check=False)
    assert res.returncode == 2 and "does not exist" in res.stderr
