"""Run one command inside a user-mode Linux guest that has SocketCAN vcan, for kernels without CAN.

The guest boots Debian's ``linux.uml`` with the host's root filesystem mounted through hostfs, so it
sees the same files, Python and virtual environment. A generated init script (PID 1) mounts proc/sys,
loads the CAN modules shipped with the package, creates the vcan interfaces and runs the command with
the carried environment in the caller's working directory.

How results come back: the command's stdout and stderr are redirected to two files in a host temp
dir; hostfs writes through to the host at once, so the host tails both files while the guest runs and
copies new bytes to the caller's streams (live output). The command's exit status is written to a
status file, because the guest's own exit code never reaches the host. A host-side deadline kills the
whole process group of linux.uml when the guest hangs. Everything generated lives in one temp dir
that is removed afterwards.
"""

from __future__ import annotations

import codecs
import contextlib
import io
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from hil.vcan import uml_shim

DEBIAN_PACKAGES = ("user-mode-linux", "can-utils", "kmod", "iproute2")
INSTALL_HINT = "apt-get install -y --no-install-recommends " + " ".join(DEBIAN_PACKAGES)

# Modules the vcan tier needs; the optional ones (gateway, vxcan pairs) only warn when missing.
REQUIRED_MODULES = ("can", "can-raw", "can-bcm", "vcan")
OPTIONAL_MODULES = ("can-gw", "vxcan")
_MODULE_FILES = ("net/can/can.ko", "net/can/can-raw.ko", "net/can/can-bcm.ko", "drivers/net/can/vcan.ko")

# Environment carried into the guest: the brief's list plus what keeps tools and pytest behaving alike.
CARRIED_ENV = (
    "PATH",
    "VIRTUAL_ENV",
    "PYTHONPATH",
    "CI",
    "HOME",
    "USER",
    "LOGNAME",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "TERM",
    "TZ",
    "COLUMNS",
    "NO_COLOR",
    "FORCE_COLOR",
    "PYTHONHASHSEED",
    "PYTHONDONTWRITEBYTECODE",
    "PYTHONUNBUFFERED",
    "PYTHONWARNINGS",
    "PYTEST_ADDOPTS",
    "GITHUB_ACTIONS",
)
CARRIED_PREFIXES = ("CANHIL_",)
_GUEST_SYSTEM_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
_IFACE_RE = re.compile(r"^[A-Za-z0-9_.-]{1,15}$")


class UmlError(RuntimeError):
    """The guest could not be found, built, booted or set up. The message says what to do."""


class UmlTimeout(UmlError):
    """The guest did not finish within the deadline and was killed."""


@dataclass(frozen=True)
class UmlSetup:
    """A usable user-mode Linux kernel and its CAN modules."""

    kernel: Path
    version: str
    modules: Path  # .../modules/<version>

    def describe(self) -> str:
        return f"{self.kernel} {self.version}, CAN modules in {self.modules}"


def find_uml(
    kernel: str | os.PathLike[str] | None = None, modules_root: str | os.PathLike[str] | None = None
) -> UmlSetup:
    """Locate linux.uml and its CAN modules, or raise UmlError naming the Debian packages to install.

    KERNEL defaults to $CANHIL_UML_KERNEL, else ``linux.uml`` on PATH or in /usr/bin; MODULES_ROOT to
    $CANHIL_UML_MODULES, else /usr/lib/uml/modules (where Debian's user-mode-linux puts them).
    """
    kernel = kernel or os.environ.get("CANHIL_UML_KERNEL")
    if kernel:
        kpath = Path(kernel)
    else:
        found = _which("linux.uml")
        kpath = Path(found) if found else Path("/usr/bin/linux.uml")
    if not (kpath.is_file() and os.access(kpath, os.X_OK)):
        raise UmlError(f"user-mode Linux kernel not found at {kpath}; install it with: {INSTALL_HINT}")
    try:
        out = subprocess.run([str(kpath), "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise UmlError(f"{kpath} --version failed: {e}") from e
    version = out.stdout.strip().splitlines()[0].strip() if out.stdout.strip() else ""
    if not re.fullmatch(r"[0-9][\w.+-]*", version):
        raise UmlError(f"{kpath} --version printed {out.stdout!r}; is it a user-mode Linux kernel?")
    root = Path(modules_root or os.environ.get("CANHIL_UML_MODULES") or "/usr/lib/uml/modules")
    mdir = root / version
    missing = [f for f in _MODULE_FILES if not (mdir / "kernel" / f).is_file()]
    if not (mdir / "modules.dep").is_file():
        missing.append("modules.dep")
    if missing:
        raise UmlError(
            f"CAN modules for user-mode Linux {version} missing under {mdir} ({', '.join(missing)}); "
            f"install them with: {INSTALL_HINT}"
        )
    for tool, pkg in (("modprobe", "kmod"), ("ip", "iproute2")):
        if not _which(tool):
            raise UmlError(
                f"the guest needs '{tool}' from the host filesystem; install it with: "
                f"apt-get install -y {pkg}  (all: {INSTALL_HINT})"
            )
    return UmlSetup(kernel=kpath, version=version, modules=mdir)


def _which(name: str) -> str | None:
    # sbin is often missing from a non-root PATH, but the guest runs as root and has it.
    return shutil.which(name, path=os.environ.get("PATH", "") + os.pathsep + _GUEST_SYSTEM_PATH)


def guest_env(env: Mapping[str, str]) -> dict[str, str]:
    """The subset of ENV carried into the guest, plus what the guest itself adds."""
    out = {k: v for k, v in env.items() if k in CARRIED_ENV or k.startswith(CARRIED_PREFIXES)}
    out["PATH"] = (out["PATH"] + ":" if out.get("PATH") else "") + _GUEST_SYSTEM_PATH
    out.setdefault("PYTHONUNBUFFERED", "1")  # output goes to a file; unbuffered keeps it live
    out["CANHIL_IN_UML"] = "1"  # tests use it to know timing inside the guest is not representative
    return out


def _mem_bytes(mem: str) -> int:
    m = re.fullmatch(r"(\d+)([kKmMgG]?)", mem.strip())
    if not m:
        raise UmlError(f"bad guest memory size {mem!r} (e.g. 2G, 1536M)")
    return int(m.group(1)) * {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30}[m.group(2).lower()]


def _memory_dir(mem: str, workdir: Path) -> str | None:
    """None (UML's default, /dev/shm) when that has room for the guest's RAM, else our temp dir.

    Containers often have a 64 MB /dev/shm; a guest touching more RAM than that would die of SIGBUS.
    """
    need = _mem_bytes(mem)
    if os.environ.get("TMPDIR"):
        return None  # the user chose; UML honours it
    try:
        if shutil.disk_usage("/dev/shm").free >= need:
            return None
    except OSError:
        pass
    return str(workdir)


def _is_under(path: str | os.PathLike[str], top: str) -> bool:
    p = os.path.realpath(path)
    return p == top or p.startswith(top.rstrip("/") + "/")


def _init_script(
    *,
    workdir: Path,
    ifaces: Sequence[str],
    command: Sequence[str],
    cwd: str,
    env: Mapping[str, str],
    shm_tmpfs: bool,
) -> str:
    q = shlex.quote
    d = q(str(workdir))
    envs = " ".join(q(f"{k}={v}") for k, v in sorted(env.items()))
    links = "\n".join(
        f'ip link add dev {q(i)} type vcan && ip link set up {q(i)} || fail "creating vcan interface {i}"'
        for i in ifaces
    )
    # The guest kernel mounts its own devtmpfs on /dev, which has no shm directory.
    shm = "mkdir -p /dev/shm && mount -t tmpfs -o mode=1777 shm /dev/shm || fail 'mount /dev/shm'"
    shm = shm if shm_tmpfs else ""
    return f"""#!/bin/sh
# PID 1 of a user-mode Linux guest, generated by hil.vcan.uml. It must never exit (that panics the guest):
# every path ends in finish(), which powers the guest off.
PATH={_GUEST_SYSTEM_PATH}; export PATH
d={d}
status() {{ echo "$1" > "$d/status.tmp"; mv "$d/status.tmp" "$d/status"; }}
finish() {{ sync; echo o > /proc/sysrq-trigger; sleep 60; }}
fail() {{ echo "guest setup failed: $1" >&2; status "setup-failed $1"; finish; }}
exec >>"$d/setup.log" 2>&1
mount -t proc proc /proc || fail "mount /proc"
mount -t sysfs sys /sys || fail "mount /sys"
# tmpfs only where it hides nothing of the host the work needs: /dev/shm (checked) and our own tmp dir.
{shm}
mount -t tmpfs -o mode=1777 tmp "$d/tmp" || fail "mount tmpfs on $d/tmp"
ip link set lo up
modprobe -d "$d/modroot" -a {" ".join(REQUIRED_MODULES)} || fail "loading CAN modules"
modprobe -d "$d/modroot" -a {" ".join(OPTIONAL_MODULES)} || echo "warning: optional CAN modules missing"
{links}
cd {q(cwd)} || fail "cd {cwd}"
env -i {envs} {shlex.join(command)} </dev/null >>"$d/stdout" 2>>"$d/stderr"
status "exit $?"
finish
"""


class _Sink:
    """Copies bytes to a binary or text stream (or its .buffer), decoding only when it must."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        buf = getattr(stream, "buffer", None)
        self.binary = buf if buf is not None else (stream if _is_binary(stream) else None)
        self.decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")

    def write(self, data: bytes) -> None:
        if self.binary is not None:
            with contextlib.suppress(AttributeError):
                self.stream.flush()  # keep order with text already written to the wrapper
            self.binary.write(data)
            self.binary.flush()
        else:
            self.stream.write(self.decoder.decode(data))
            self.stream.flush()


def _is_binary(stream: Any) -> bool:
    # Anything that is not a text stream is taken to accept bytes (files opened "wb", BytesIO, sinks).
    return not isinstance(stream, io.TextIOBase)


class _Tail:
    def __init__(self, path: Path, sink: _Sink) -> None:
        path.touch()
        self.f = path.open("rb")
        self.sink = sink

    def pump(self) -> None:
        while chunk := self.f.read(65536):
            self.sink.write(chunk)

    def close(self) -> None:
        self.f.close()


def _live_members(pgid: int) -> list[int]:
    """Processes of group PGID that are not zombies yet (a zombie is dead; its reaper is not us)."""
    pids = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
                pids.append(int(entry.name))
    return pids


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL linux.uml's process group (UML runs one host process per guest address space) and wait
    until none of it is left running: SIGKILL is asynchronous, ptrace-stopped members die a bit later."""
    deadline = time.monotonic() + 10
    while True:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            break
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.05)
        if (proc.returncode is not None and not _live_members(proc.pid)) or time.monotonic() > deadline:
            break
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=30)


def run_in_uml(
    command: Sequence[str],
    *,
    ifaces: Iterable[str] = ("vcan0",),
    timeout: float = 600,
    env: Mapping[str, str] | None = None,
    cwd: str | os.PathLike[str] | None = None,
    stdout: BinaryIO | Any = None,
    stderr: BinaryIO | Any = None,
    setup: UmlSetup | None = None,
    mem: str | None = None,
) -> int:
    """Run COMMAND in a fresh UML guest with vcan IFACES up; return its exit status.

    stdout/stderr (default: sys.stdout/sys.stderr) receive the command's output while it runs.
    Raises UmlTimeout when the guest has not finished after TIMEOUT seconds (boot included) and
    UmlError when the guest cannot be booted or set up.
    """
    command = list(command)
    if not command:
        raise UmlError("no command given")
    ifaces = list(ifaces)
    for i in ifaces:
        if not _IFACE_RE.match(i):
            raise UmlError(f"bad interface name {i!r} (1-15 of A-Z a-z 0-9 _ . -)")
    setup = setup or find_uml()
    env = dict(os.environ if env is None else env)
    cwd = os.path.abspath(cwd or os.getcwd())
    mem = mem or os.environ.get("CANHIL_UML_MEM", "2G")
    out_sink = _Sink(stdout if stdout is not None else sys.stdout)
    err_sink = _Sink(stderr if stderr is not None else sys.stderr)

    with tempfile.TemporaryDirectory(prefix="canhil-uml-") as tmp:
        workdir = Path(tmp).resolve()
        if re.search(r"\s", str(workdir)):  # it goes onto the kernel command line
            raise UmlError(f"temp dir {workdir} contains whitespace; set TMPDIR to a plain path")
        (workdir / "tmp").mkdir()
        (workdir / "modroot" / "lib" / "modules").mkdir(parents=True)
        # modprobe -d wants DIR/lib/modules/<version>; the host itself may have no /lib/modules at all.
        (workdir / "modroot" / "lib" / "modules" / setup.version).symlink_to(setup.modules)
        needed: list[str | Path] = [
            workdir,
            cwd,
            sys.prefix,
            env.get("VIRTUAL_ENV") or sys.prefix,
            tempfile.gettempdir(),
        ]
        genv = guest_env(env)
        genv["TMPDIR"] = str(workdir / "tmp")  # guest-private tmpfs: fast, and no clash with host pytest
        genv["PWD"] = cwd
        init = workdir / "init.sh"
        init.write_text(
            _init_script(
                workdir=workdir,
                ifaces=ifaces,
                command=command,
                cwd=cwd,
                env=genv,
                shm_tmpfs=not any(_is_under(p, "/dev/shm") for p in needed),
            ),
            encoding="utf-8",
        )
        init.chmod(0o755)

        host_env = dict(os.environ)
        mem_dir = _memory_dir(mem, workdir)
        if mem_dir:
            host_env["TMPDIR"] = mem_dir  # where linux.uml puts the (sparse) file backing guest RAM
        shim_note = ""
        if uml_shim.find_compiler():
            lib = uml_shim.build_shim(workdir)
            host_env["LD_PRELOAD"] = " ".join(filter(None, [str(lib), host_env.get("LD_PRELOAD")]))
        elif uml_shim.host_has_amx():
            raise UmlError(
                "this CPU has AMX, which Debian's user-mode Linux 6.1 cannot run on without hil's ptrace "
                "shim, and no C compiler was found to build it: apt-get install -y gcc"
            )
        else:
            shim_note = " (ran without the ptrace shim: no C compiler; apt-get install -y gcc)"

        argv = [
            str(setup.kernel),
            f"mem={mem}",
            "root=/dev/root",
            "rootfstype=hostfs",
            "rootflags=/",
            "rw",
            f"init={init}",
            "con=null",
            "con0=fd:0,fd:1",
            f"uml_dir={workdir}",
            f"umid=canhil-{os.getpid()}",
            "quiet",
        ]
        tails = [_Tail(workdir / "stdout", out_sink), _Tail(workdir / "stderr", err_sink)]
        console_path = workdir / "console.log"
        deadline = time.monotonic() + timeout
        with console_path.open("wb") as console:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=console,
                stderr=subprocess.STDOUT,
                env=host_env,
                start_new_session=True,
            )
            try:
                while True:
                    try:
                        proc.wait(timeout=0.05)
                        break
                    except subprocess.TimeoutExpired:
                        pass
                    for t in tails:
                        t.pump()
                    if time.monotonic() > deadline:
                        _kill_group(proc)
                        for t in tails:
                            t.pump()
                        raise UmlTimeout(
                            f"vcan exec: {shlex.join(command)!r} did not finish within {timeout:g} s in the "
                            f"user-mode Linux guest; the guest was killed"
                        )
            finally:
                # Also on success: stragglers of our own process group must not outlive the guest.
                _kill_group(proc)
                for t in tails:
                    t.pump()
                    t.close()
        status_path = workdir / "status"
        status = status_path.read_text().strip() if status_path.exists() else ""
        if status.startswith("exit "):
            return int(status.split()[1])
        setup_log = (workdir / "setup.log").read_text(errors="replace") if (workdir / "setup.log").exists() else ""
        console_tail = "\n".join(console_path.read_text(errors="replace").splitlines()[-25:])
        hint = ""
        if uml_shim.FAILURE_SIGNATURE in console_tail:
            hint = "\nThis is the AMX/XSAVE problem of UML 6.1; hil's ptrace shim fixes it (needs gcc)."
        what = status or f"the guest stopped before the command finished (linux.uml exit {proc.returncode})"
        raise UmlError(
            f"user-mode Linux guest failed: {what}{shim_note}\n"
            f"--- guest setup log ---\n{setup_log.strip()}\n--- guest console (last lines) ---\n"
            f"{console_tail}{hint}"
        )
