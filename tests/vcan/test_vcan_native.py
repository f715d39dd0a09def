"""hil.vcan.iface's native path, on a kernel that has CAN (the UML guest, or a developer's machine as root)."""

from __future__ import annotations

import os

import pytest

from hil.vcan import cli as cli_vcan
from hil.vcan import iface as vcan

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(os.geteuid() != 0, reason="creating vcan interfaces needs root"),
]

NAME = "vcanhiltest9"  # unlikely to exist anywhere; deleted again by the test


@pytest.fixture
def scratch_iface(vcan_channel):
    vcan.vcan_down(NAME)
    yield NAME
    vcan.vcan_down(NAME)


def test_native_socketcan_detected(vcan_channel):
    assert vcan.native_socketcan_available()
    st = vcan.vcan_status()
    assert st.native and st.backend == "native"
    assert any(i.startswith(vcan_channel) for i in st.native_ifaces)


def test_vcan_up_and_down(scratch_iface):
    vcan.vcan_up(scratch_iface)
    assert vcan.iface_exists(scratch_iface)
    vcan.vcan_up(scratch_iface)  # idempotent
    vcan.vcan_down(scratch_iface)
    assert not vcan.iface_exists(scratch_iface)
    vcan.vcan_down(scratch_iface)  # absent: no-op


def test_vcan_down_refuses_non_vcan():
    with pytest.raises(vcan.VcanError, match="refusing"):
        vcan.vcan_down("lo")


def test_native_exec_creates_iface_and_returns_status(scratch_iface):
    rc = vcan.vcan_exec(["test", "-e", f"/sys/class/net/{scratch_iface}"], ifaces=(scratch_iface,))
    assert rc == 0
    assert vcan.vcan_exec(["sh", "-c", "exit 7"], ifaces=(scratch_iface,), backend="native") == 7


def test_native_exec_timeout_kills(vcan_channel):
    with pytest.raises(vcan.VcanTimeout):
        vcan.vcan_exec(["sleep", "600"], ifaces=(vcan_channel,), timeout=0.5, backend="native")


def test_cli_status_and_up_down(vcan_channel, scratch_iface, capsys):
    assert cli_vcan.main(["vcan", "status"]) == 0
    assert "native SocketCAN: yes" in capsys.readouterr().out
    assert cli_vcan.main(["vcan", "up", scratch_iface]) == 0
    assert vcan.iface_exists(scratch_iface)
    assert cli_vcan.main(["vcan", "down", scratch_iface]) == 0
    assert not vcan.iface_exists(scratch_iface)
    assert cli_vcan.main(["vcan", "down", "lo"]) == 1
    assert "refusing" in capsys.readouterr().err
