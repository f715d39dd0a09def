"""Host side of hil.vcan.iface / hil.vcan.uml: detection, error messages, real UML boots (status, output, timeout)."""

from __future__ import annotations

import errno
import os
import socket
import subprocess
import sys
import tempfile

import pytest

from hil.vcan import cli as cli_vcan
from hil.vcan import iface as vcan
from hil.vcan import testrun, uml

PACKAGES = "user-mode-linux can-utils kmod iproute2"


# --- detection and messages (no guest) ---------------------------------------------------------


def _no_af_can(*args, **kwargs):
    raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")


def test_native_detection_false_when_kernel_lacks_can(monkeypatch):
    monkeypatch.setattr(socket, "socket", _no_af_can)
    assert vcan.native_socketcan_available() is False
    st = vcan.vcan_status()
    assert not st.native and "errno 97" in st.native_reason


def test_native_detection_true_when_af_can_opens(monkeypatch):
    class FakeSocket:
        def __init__(self, *args):
            pass

        def close(self):
            pass

    monkeypatch.setattr(socket, "socket", FakeSocket)
    assert vcan.native_socketcan_available() is True


def test_vcan_up_without_kernel_can_names_commands_and_fallback(monkeypatch):
    monkeypatch.setattr(socket, "socket", _no_af_can)
    with pytest.raises(vcan.VcanError) as e:
        vcan.vcan_up("vcan0")
    msg = str(e.value)
    assert "sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set up vcan0" in msg
    assert "hil vcan exec" in msg


def test_ip_permission_error_names_sudo_commands():
    proc = subprocess.CompletedProcess(["ip"], 2, "", "RTNETLINK answers: Operation not permitted\n")
    msg = str(vcan._explain_ip_failure("vcan3", proc, "creating vcan3"))
    assert "needs root" in msg
    assert "sudo ip link add dev vcan3 type vcan" in msg and "--uml" in msg


def test_missing_uml_kernel_names_debian_packages(tmp_path):
    with pytest.raises(uml.UmlError) as e:
        uml.find_uml(kernel=tmp_path / "nonexistent" / "linux.uml")
    assert PACKAGES in str(e.value) and "nonexistent" in str(e.value)


def test_missing_uml_kernel_via_env_reaches_status_and_exec(monkeypatch, tmp_path):
    monkeypatch.setenv("CANHIL_UML_KERNEL", str(tmp_path / "nonexistent"))
    monkeypatch.setattr(socket, "socket", _no_af_can)
    st = vcan.vcan_status()
    assert st.backend is None and PACKAGES in st.uml_reason
    with pytest.raises(vcan.VcanError, match="user-mode-linux"):
        vcan.vcan_exec(["true"])


def test_missing_modules_name_debian_packages(tmp_path):
    fake = tmp_path / "linux.uml"
    fake.write_text("#!/bin/sh\necho 6.1.999\n")
    fake.chmod(0o755)
    with pytest.raises(uml.UmlError) as e:
        uml.find_uml(kernel=fake, modules_root=tmp_path / "modules")
    assert "6.1.999" in str(e.value) and PACKAGES in str(e.value)


def test_cli_status_exit_code_reflects_availability(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("CANHIL_UML_KERNEL", str(tmp_path / "nonexistent"))
    monkeypatch.setattr(socket, "socket", _no_af_can)
    assert cli_vcan.main(["vcan", "status"]) == 1
    out = capsys.readouterr().out
    assert "native SocketCAN: no" in out and "user-mode Linux:  no" in out


def test_guest_env_carries_only_relevant_variables():
    env = {
        "PATH": "/x/bin",
        "VIRTUAL_ENV": "/v",
        "CI": "true",
        "HOME": "/h",
        "CANHIL_FOO": "1",
        "SECRET": "s",
    }
    g = uml.guest_env(env)
    assert g["PATH"].startswith("/x/bin:") and "/usr/sbin" in g["PATH"]
    assert g["VIRTUAL_ENV"] == "/v" and g["CI"] == "true" and g["HOME"] == "/h" and g["CANHIL_FOO"] == "1"
    assert g["CANHIL_IN_UML"] == "1"
    assert "SECRET" not in g


def test_bad_interface_name_rejected_before_boot():
    with pytest.raises(vcan.VcanError, match="bad interface name"):
        vcan.vcan_exec(["true"], ifaces=("vcan0; reboot",), backend="uml")


def test_amx_host_without_compiler_gets_clear_error(monkeypatch):
    monkeypatch.setattr(uml.uml_shim, "find_compiler", lambda: None)
    monkeypatch.setattr(uml.uml_shim, "host_has_amx", lambda: True)
    monkeypatch.setattr(socket, "socket", _no_af_can)
    try:
        uml.find_uml()
    except uml.UmlError:
        pytest.skip("no user-mode Linux here")
    assert not vcan.vcan_status().uml
    with pytest.raises(vcan.VcanError, match="apt-get install -y gcc"):
        vcan.vcan_exec(["true"])


def test_guest_memory_size_parsing():
    assert uml._mem_bytes("2G") == 2 << 30 and uml._mem_bytes("1536M") == 1536 << 20
    with pytest.raises(uml.UmlError):
        uml._mem_bytes("lots")


# --- the test runner's bookkeeping (no pytest run) ---------------------------------------------


def test_testrun_splits_own_options_and_marker():
    opts, rest = testrun.parse_args(["--allow-no-vcan", "-x", "-m", "slow", "tests/unit", "--tier=host"])
    assert opts.allow_no_vcan and opts.tier == "host" and opts.marker == "slow"
    assert rest == ["-x", "tests/unit"]
    assert testrun.marker_for("host", "slow") == "(slow) and not vcan"
    assert testrun.marker_for("vcan", None) == "vcan"


# --- real user-mode Linux boots ----------------------------------------------------------------


def _uml_or_skip() -> uml.UmlSetup:
    if os.environ.get("CANHIL_IN_UML") == "1":
        pytest.skip("already inside a user-mode Linux guest")
    try:
        setup = uml.find_uml()
    except uml.UmlError as e:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must have user-mode Linux: {e}")
        pytest.skip(str(e))
    st = vcan.vcan_status()
    if not st.uml:
        pytest.skip(st.shim_note)
    return setup


class Recorder:
    """A binary sink that also lets the test react to output as it streams in."""

    def __init__(self, on_data=None):
        self.data = b""
        self.on_data = on_data

    def write(self, b: bytes) -> None:
        self.data += b
        if self.on_data:
            self.on_data(self.data)

    def flush(self) -> None:
        pass


GUEST_SCRIPT = r"""
echo "started"
# Wait for the host to answer through hostfs: only works if "started" reached the host while we run.
i=0
while [ ! -e "$1/go" ]; do i=$((i+1)); [ $i -gt 3000 ] && { echo "no go file" >&2; exit 99; }; sleep 0.1; done
echo "in_uml=$CANHIL_IN_UML foo=$CANHIL_FOO secret=${SECRET_X:-unset} pwd=$PWD venv=$VIRTUAL_ENV"
ip -br link show vcan0 | cut -d' ' -f1
ip -br link show vcan1 | cut -d' ' -f1
echo "to-stderr" >&2
exit 7
"""


@pytest.fixture(scope="module")
def guest_run(tmp_path_factory):
    """One UML boot shared by the checks below: exit status, live output, environment, cwd, ifaces."""
    _uml_or_skip()
    d = tmp_path_factory.mktemp("guest")
    env = dict(os.environ, CANHIL_FOO="a b'c", SECRET_X="hidden", VIRTUAL_ENV="/some/venv")

    def on_out(data: bytes) -> None:
        if b"started" in data:
            (d / "go").touch()

    out, err = Recorder(on_out), Recorder()
    rc = vcan.vcan_exec(["sh", "-c", GUEST_SCRIPT, "sh", str(d)], ifaces=("vcan0", "vcan1"), timeout=120,
                        env=env, cwd=d, backend="uml", stdout=out, stderr=err)  # fmt: skip
    return rc, out.data.decode(), err.data.decode(), d


def test_uml_exit_status_propagates(guest_run):
    assert guest_run[0] == 7


def test_uml_output_streams_live_and_separately(guest_run):
    _, out, err, _ = guest_run
    assert out.startswith("started\n")  # and the guest saw our go file, so it was live
    assert "to-stderr" in err and "to-stderr" not in out
    assert "no go file" not in err


def test_uml_carries_env_and_cwd_and_ifaces(guest_run):
    _, out, _, d = guest_run
    assert f"in_uml=1 foo=a b'c secret=unset pwd={d} venv=/some/venv" in out
    assert "vcan0\nvcan1\n" in out


def test_uml_exit_status_of_trivial_command():
    _uml_or_skip()
    assert vcan.vcan_exec(["sh", "-c", "exit 7"], backend="uml", stdout=Recorder(), stderr=Recorder()) == 7


@pytest.mark.slow
def test_uml_hang_is_killed_at_timeout_and_cleaned_up(monkeypatch, tmp_path):
    _uml_or_skip()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    started: list[int] = []
    real_popen = subprocess.Popen

    def spy(*args, **kwargs):
        p = real_popen(*args, **kwargs)
        started.append(p.pid)
        return p

    monkeypatch.setattr(uml.subprocess, "Popen", spy)
    out = Recorder()
    with pytest.raises(vcan.VcanTimeout, match="did not finish within 15 s"):
        vcan.vcan_exec(["sh", "-c", "echo sleeping; sleep 1000"], timeout=15, backend="uml", stdout=out,
                       stderr=Recorder())  # fmt: skip
    assert b"sleeping" in out.data  # killed while the command ran, not during boot
    assert started and all(uml._live_members(pid) == [] for pid in started)  # nothing of the guest runs on
    assert list(tmp_path.iterdir()) == []  # the generated init script, shim and logs are gone


def test_cli_exec_reports_setup_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("CANHIL_UML_KERNEL", str(tmp_path / "nonexistent"))
    monkeypatch.setattr(socket, "socket", _no_af_can)
    assert cli_vcan.main(["vcan", "exec", "--", sys.executable, "-c", "pass"]) == 1
    assert PACKAGES in capsys.readouterr().err
