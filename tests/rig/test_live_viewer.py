"""Watching live: both processes of a run stream into a running viewer endpoint.

The "viewer" is Rerun's own headless proxy (`rerun --save FILE --port N`, bound to loopback),
which writes everything it receives; the test reads that file back.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from hil.log.recording import read_scalars, recording_ids
from hil.log.rerun_log import _rerun_cli
from hil.log.trace import load_trace
from tests.rigutil import SCENARIOS, hil

pytestmark = pytest.mark.bus


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_both_processes_stream_into_a_running_viewer(tmp_path: Path, private_bus: str) -> None:
    cli = _rerun_cli()
    if cli is None:
        pytest.fail("the rerun CLI of rerun-sdk is missing")
    port = _free_port()
    live = tmp_path / "live.rrd"
    viewer = subprocess.Popen(
        [cli, "--save", str(live), "--port", str(port), "--bind", "127.0.0.1"],
        env={**os.environ, "RERUN_ANALYTICS": "0"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        end = time.monotonic() + 30
        while not _listening(port):
            assert viewer.poll() is None and time.monotonic() < end, "rerun proxy did not start"
            time.sleep(0.1)
        hil(
            "run",
            str(SCENARIOS / "windup.toml"),
            "--variant",
            "Tt=1",
            "--duration",
            "4",
            "--bus",
            private_bus,
            "--out",
            str(tmp_path / "run"),
            "--rerun",
            f"connect=rerun+http://127.0.0.1:{port}/proxy",
        )
        time.sleep(1.0)
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(timeout=30)
    assert len(recording_ids(live)) == 1
    ctrl = load_trace(tmp_path / "run" / "Tt=1" / "controller.npz")
    t, pos = read_scalars(live, "/Tt=1/ctrl/position", "cycle")
    np.testing.assert_array_equal(pos[:, 1], ctrl["position"][t])
    assert len(t) == len(ctrl["t"])
    tp, _ = read_scalars(live, "/Tt=1/plant/position", "cycle")
    assert len(tp) >= len(t) - 1  # the emulator streamed too, into the same recording
