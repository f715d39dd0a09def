"""SocketCAN vcan for tests and tools: natively where the kernel has CAN, else in a user-mode Linux guest.

Public API: :func:`native_socketcan_available`, :func:`vcan_up`, :func:`vcan_down`, :func:`vcan_exec`,
:func:`vcan_status`, and the errors :class:`VcanError` / :class:`VcanTimeout`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shlex
import signal
import socket
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from hil.vcan import uml, uml_shim
from hil.vcan.uml import DEBIAN_PACKAGES, INSTALL_HINT, UmlError, UmlSetup, UmlTimeout, find_uml

__all__ = [
    "DEBIAN_PACKAGES",
    "VcanError",
    "VcanStatus",
    "VcanTimeout",
    "native_socketcan_available",
    "vcan_down",
    "vcan_exec",
    "vcan_status",
    "vcan_up",
]

BACKENDS = ("auto", "native", "uml")
# Exit status for a command killed at its deadline, as coreutils' timeout(1) uses.
TIMEOUT_EXIT = 124


class VcanError(RuntimeError):
    """vcan is not available or could not be set up. The message says how to fix it."""


class VcanTimeout(VcanError):
    """The command (or its guest) ran past the timeout and was killed."""


def _manual_commands(name: str) -> str:
    return f"sudo modprobe vcan; sudo ip link add dev {name} type vcan; sudo ip link set up {name}"


def _native_probe() -> tuple[bool, str]:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except AttributeError:
        return False, "this Python has no AF_CAN support"
    except OSError as e:
        if e.errno == errno.EAFNOSUPPORT:
            return (
                False,
                f"the kernel has no SocketCAN (socket(AF_CAN) failed: errno {e.errno}, {e.strerror})",
            )
        return False, f"socket(AF_CAN) failed: {e}"
    s.close()
    return True, "the kernel supports SocketCAN (AF_CAN socket opened)"


def native_socketcan_available() -> bool:
    """True when this kernel can open an AF_CAN raw socket (vcan interfaces may still be missing)."""
    return _native_probe()[0]


def iface_exists(name: str) -> bool:
    return os.path.exists(f"/sys/class/net/{name}")


def _iface_is_up(name: str) -> bool:
    try:
        with open(f"/sys/class/net/{name}/flags") as f:
            return bool(int(f.read().strip(), 16) & 0x1)  # IFF_UP
    except (OSError, ValueError):
        return False


def _iface_kind(name: str) -> str:
    out = subprocess.run(["ip", "-d", "link", "show", "dev", name], capture_output=True, text=True)
    lines = out.stdout.splitlines()
    # `ip -d` prints the link kind as the first word of the third line ("    vcan ...").
    return lines[2].split()[0] if len(lines) > 2 and lines[2].split() else ""


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(["ip", *args], capture_output=True, text=True)
    except FileNotFoundError as e:
        raise VcanError("'ip' not found; install iproute2 (apt-get install -y iproute2)") from e


def _explain_ip_failure(name: str, proc: subprocess.CompletedProcess[str], action: str) -> VcanError:
    msg = (proc.stderr or proc.stdout).strip()
    low = msg.lower()
    if "not permitted" in low or "permission" in low:
        why = f"{action} needs root (CAP_NET_ADMIN)"
    elif "unknown device type" in low or "not supported" in low:
        why = "the vcan kernel module is missing (on Ubuntu: sudo apt-get install linux-modules-extra-$(uname -r))"
    else:
        why = f"{action} failed"
    return VcanError(
        f"{why}: ip said {msg!r}. Set it up by hand with:\n    {_manual_commands(name)}\n"
        f"or run the work inside a user-mode Linux guest: hil vcan exec --uml -- COMMAND"
    )


def vcan_up(name: str = "vcan0") -> None:
    """Create (if missing) and bring up vcan interface NAME on this kernel. Raises VcanError if it cannot."""
    ok, why = _native_probe()
    if not ok:
        raise VcanError(
            f"cannot create {name}: {why}. On a machine whose kernel has CAN run:\n"
            f"    {_manual_commands(name)}\n"
            f"Here, run the work in a user-mode Linux guest instead: hil vcan exec -- COMMAND "
            f"(needs: {' '.join(DEBIAN_PACKAGES)})"
        )
    if iface_exists(name) and _iface_is_up(name):
        return
    if not iface_exists(name):
        if os.geteuid() == 0:
            # Loading the module is what `sudo modprobe vcan` would do; ignore failure, `ip` explains it.
            with contextlib.suppress(OSError):
                subprocess.run(["modprobe", "vcan"], capture_output=True)
        proc = _ip("link", "add", "dev", name, "type", "vcan")
        if proc.returncode != 0 and not iface_exists(name):
            raise _explain_ip_failure(name, proc, f"creating {name}")
    proc = _ip("link", "set", "up", name)
    if proc.returncode != 0:
        raise _explain_ip_failure(name, proc, f"bringing {name} up")


def vcan_down(name: str = "vcan0") -> None:
    """Delete vcan interface NAME (no-op if absent). Refuses to touch an interface that is not vcan."""
    if not iface_exists(name):
        return
    kind = _iface_kind(name)
    if kind != "vcan":
        raise VcanError(f"refusing to delete {name}: it is a {kind or 'non-vcan'} interface, not vcan")
    proc = _ip("link", "del", "dev", name)
    if proc.returncode != 0:
        err = _explain_ip_failure(name, proc, f"deleting {name}")
        raise VcanError(str(err).replace(_manual_commands(name), f"sudo ip link del dev {name}"))


@dataclass
class VcanStatus:
    """What is available on this machine, and why (for `hil vcan status` and the test runner)."""

    native: bool
    native_reason: str
    native_ifaces: list[str] = field(default_factory=list)
    uml: bool = False
    uml_reason: str = ""
    shim_note: str = ""

    @property
    def backend(self) -> str | None:
        """What `vcan_exec(backend="auto")` would use, or None when nothing can provide vcan."""
        if self.native:
            return "native"
        return "uml" if self.uml else None

    def lines(self) -> list[str]:
        ifs = ", ".join(self.native_ifaces) or "none"
        out = [
            f"native SocketCAN: {'yes' if self.native else 'no'} - {self.native_reason}",
            f"native vcan interfaces: {ifs}" if self.native else "",
            f"user-mode Linux:  {'yes' if self.uml else 'no'} - {self.uml_reason}",
            f"UML ptrace shim:  {self.shim_note}" if self.shim_note else "",
            f"hil vcan exec uses: {({'native': 'the native kernel', 'uml': 'a user-mode Linux guest'}).get(self.backend or '', 'nothing (no vcan possible here)')}",  # noqa: E501
        ]
        return [line for line in out if line]


def vcan_status(*, kernel: str | None = None, modules_root: str | None = None) -> VcanStatus:
    """Detect native SocketCAN and the user-mode Linux fallback, with reasons."""
    ok, why = _native_probe()
    ifaces = []
    if ok and os.path.isdir("/sys/class/net"):
        for n in sorted(os.listdir("/sys/class/net")):
            with contextlib.suppress(OSError), open(f"/sys/class/net/{n}/type") as f:
                if f.read().strip() == "280":  # ARPHRD_CAN
                    ifaces.append(n + ("" if _iface_is_up(n) else " (down)"))
    st = VcanStatus(native=ok, native_reason=why, native_ifaces=ifaces)
    try:
        setup = find_uml(kernel, modules_root)
        st.uml, st.uml_reason = True, setup.describe()
    except UmlError as e:
        st.uml, st.uml_reason = False, str(e)
    if uml_shim.host_has_amx():
        cc = uml_shim.find_compiler()
        st.shim_note = (
            f"needed (CPU has AMX); built with {cc} at boot"
            if cc
            else "needed (CPU has AMX) but no C compiler: apt-get install -y gcc"
        )
        if not cc:
            st.uml = False
    return st


def _run_native(
    command: Sequence[str],
    ifaces: Iterable[str],
    timeout: float,
    env: Mapping[str, str] | None,
    cwd: str | os.PathLike[str] | None,
    stdout: Any,
    stderr: Any,
) -> int:
    for name in ifaces:
        vcan_up(name)  # no-op when it exists and is up
    # Own process group, so a timeout or Ctrl-C takes down the command's children too.
    proc = subprocess.Popen(
        list(command),
        env=None if env is None else dict(env),
        cwd=cwd,
        stdout=stdout,
        stderr=stderr,
        process_group=0,
    )
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise VcanTimeout(f"vcan exec: {shlex.join(command)!r} did not finish within {timeout:g} s; killed") from None
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    return 128 - rc if rc < 0 else rc  # a signal death reads like the shell's 128+N


def vcan_exec(
    command: list[str],
    ifaces: Sequence[str] = ("vcan0",),
    timeout: float = 600,
    env: Mapping[str, str] | None = None,
    cwd: str | os.PathLike[str] | None = None,
    *,
    backend: str = "auto",
    stdout: BinaryIO | Any = None,
    stderr: BinaryIO | Any = None,
    uml_setup: UmlSetup | None = None,
) -> int:
    """Run COMMAND where SocketCAN interfaces IFACES (vcan) exist; return its exit status.

    backend "auto": natively when this kernel has CAN (creating missing interfaces, which needs root;
    VcanError otherwise), else in a user-mode Linux guest that sees the same filesystem. "native" and
    "uml" force one. ENV (default os.environ) is the command's environment; in the guest only PATH,
    VIRTUAL_ENV, PYTHONPATH, CI, HOME, CANHIL_* and a few locale/terminal/pytest variables are carried,
    and CANHIL_IN_UML=1 is set. Output streams live to STDOUT/STDERR (default: the caller's). A command
    still running after TIMEOUT seconds (guest boot included) is killed and VcanTimeout raised.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not command:
        raise VcanError("no command given")
    if backend == "native" or (backend == "auto" and native_socketcan_available()):
        return _run_native(command, ifaces, timeout, env, cwd, stdout, stderr)
    try:
        return uml.run_in_uml(
            command,
            ifaces=ifaces,
            timeout=timeout,
            env=env,
            cwd=cwd,
            stdout=stdout,
            stderr=stderr,
            setup=uml_setup,
        )
    except UmlTimeout as e:
        raise VcanTimeout(str(e)) from None
    except UmlError as e:
        raise VcanError(str(e)) from None


__all__ += ["INSTALL_HINT", "TIMEOUT_EXIT"]
