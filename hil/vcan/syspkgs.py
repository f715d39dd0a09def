"""The vcan tier's system packages (Debian/Ubuntu): which are missing, and installing them as root.

On a kernel without CAN the vcan tier boots a user-mode Linux guest: it needs ``user-mode-linux``,
``can-utils``, ``kmod`` and ``iproute2``, and on CPUs with AMX a C compiler for the small ptrace
shim Debian's UML 6.1 needs there (:mod:`hil.vcan.uml_shim`). ``./dev test`` run as root installs
what is missing (saying so); as a normal user it prints the one command to run, and why.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

BASE = ("user-mode-linux", "can-utils", "kmod", "iproute2")


def _has_amx() -> bool:
    try:
        return "amx_tile" in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False


def needed() -> list[str]:
    pkgs = list(BASE)
    if _has_amx() and not (shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")):
        pkgs.append("gcc")
    return pkgs


def _installed(pkg: str) -> bool:
    res = subprocess.run(["dpkg-query", "-W", "-f=${Status}", pkg], capture_output=True, text=True)
    return res.returncode == 0 and "install ok installed" in res.stdout


def missing() -> list[str] | None:
    """The packages still to install; None where this is not a Debian/Ubuntu system (no dpkg)."""
    if shutil.which("dpkg-query") is None:
        return None
    return [p for p in needed() if not _installed(p)]


def ensure(echo=print) -> bool:
    """Install the missing packages as root; otherwise say what to run. True when nothing is missing."""
    todo = missing()
    if not todo:
        return True
    why = "the vcan tier runs the SocketCAN tests in a user-mode Linux guest where the kernel has no CAN"
    command = f"apt-get install -y --no-install-recommends {' '.join(todo)}"
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        echo(
            f"dev test: missing system packages {', '.join(todo)} ({why}); install them once with:\n    sudo {command}"
        )
        return False
    echo(f"dev test: installing {', '.join(todo)} ({why}): apt-get update && {command}")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    ok = subprocess.run(["apt-get", "update"], env=env).returncode == 0
    ok = ok and subprocess.run(["apt-get", "install", "-y", "--no-install-recommends", *todo], env=env).returncode == 0
    if not ok:
        echo(f"dev test: apt-get failed; the vcan tier may not run (try: {command})")
    return ok
