"""An LD_PRELOAD shim that lets Debian's user-mode Linux 6.1 run on CPUs with AMX.

UML saves and restores each guest process's FPU state with ptrace(PTRACE_SETREGSET, NT_X86_XSTATE)
using a buffer sized for AVX-512 (2696 bytes). On hosts with AMX the kernel insists on the full user
XSAVE size (11008 bytes with AMX tile data) and answers EFAULT, and the guest's init dies at once
("userspace - ptrace set fp regs failed, errno = 14", then "Attempted to kill init").

The shim wraps libc's ptrace(): only when that exact call fails with EFAULT does it retry with a
buffer of the size the kernel reports, holding UML's bytes and zeros after them. The XSAVE header is
UML's, so the components beyond UML's buffer (AMX tile config/data, which no guest process can enable)
are set to their init state. Every other call goes straight through, so the shim is harmless on hosts
that do not need it. It is built with the host C compiler at run time; it needs no libc headers.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

SHIM_SOURCE = r"""
#include <stdarg.h>
#include <stddef.h>
struct iovec { void *iov_base; size_t iov_len; };
extern void *dlsym(void *, const char *);
extern int *__errno_location(void);
extern void *memcpy(void *, const void *, size_t);
extern void *memset(void *, int, size_t);
#define RTLD_NEXT ((void *)-1L)
#define PTRACE_GETREGSET 0x4204
#define PTRACE_SETREGSET 0x4205
#define NT_X86_XSTATE 0x202
#define EFAULT 14
/* static, not on the stack: UML calls ptrace() on its small kernel stacks, one call at a time */
static unsigned char full_buf[65536] __attribute__((aligned(64)));

long ptrace(int request, ...)
{
    static long (*real)(int, ...);
    va_list ap;
    va_start(ap, request);
    int pid = va_arg(ap, int);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    if (!real)
        real = (long (*)(int, ...))dlsym(RTLD_NEXT, "ptrace");
    long r = real(request, pid, addr, data);
    if (r == -1 && *__errno_location() == EFAULT && request == PTRACE_SETREGSET
        && (long)addr == NT_X86_XSTATE && data) {
        struct iovec *iov = data;
        struct iovec full = { full_buf, sizeof full_buf };
        /* GETREGSET shrinks iov_len to the size the kernel wants for SETREGSET */
        if (real(PTRACE_GETREGSET, pid, addr, &full) == 0 && full.iov_len > iov->iov_len) {
            memset(full_buf, 0, full.iov_len);
            memcpy(full_buf, iov->iov_base, iov->iov_len);
            r = real(PTRACE_SETREGSET, pid, addr, &full);
        } else {
            *__errno_location() = EFAULT;
        }
    }
    return r;
}
"""

# The console line UML prints when it hits the problem the shim fixes.
FAILURE_SIGNATURE = "ptrace set fp regs failed"


def host_has_amx() -> bool:
    """True when the CPU advertises AMX, the case where UML 6.1 needs the shim."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return "amx_tile" in line.split()
    except OSError:
        pass
    return False


def find_compiler() -> str | None:
    """The C compiler to build the shim with: $CC, else cc or gcc on PATH."""
    for name in (os.environ.get("CC", ""), "cc", "gcc"):
        if name and (path := shutil.which(name)):
            return path
    return None


def build_shim(out_dir: Path) -> Path:
    """Compile the shim into OUT_DIR and return the .so path. Raises RuntimeError with the compiler output."""
    cc = find_compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC or install gcc: apt-get install gcc)")
    src = out_dir / "uml_xstate_shim.c"
    lib = out_dir / "uml_xstate_shim.so"
    src.write_text(SHIM_SOURCE, encoding="ascii")
    # -nostdlib: the symbols resolve against the libc linux.uml already loads, so no libc6-dev needed.
    proc = subprocess.run(
        [cc, "-O2", "-shared", "-fPIC", "-nostdlib", "-o", str(lib), str(src)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"building the UML ptrace shim with {cc} failed:\n{proc.stdout}{proc.stderr}")
    return lib
