"""A child of ``hil run`` dies with it: no node may keep driving after its supervisor is gone.

``hil run`` starts the two node processes in a process group of their own (so a terminal's Ctrl-C
reaches only the runner, which then stops both at once, hil.run.node_pool). A ``kill -9`` of the
runner gives it no chance to do so; without a lifeline the children would keep commanding torque to
the end of the variant. Two layers:

- Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``: the kernel sends SIGTERM when the parent dies; SIGTERM
  is the node's clean stop (zero torque, flush).
- everywhere: a daemon thread that polls ``getppid()``; a change means the parent died (the process
  was re-parented to init or a subreaper), and the node sends itself SIGTERM. This also covers the race
  of a parent that died before ``prctl`` ran.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time

ENV_PARENT = "CANHIL_PARENT_PID"  # set by hil run for its children
_PR_SET_PDEATHSIG = 1
_POLL_S = 0.1


def child_env(env: dict[str, str]) -> dict[str, str]:
    """The environment for a supervised child: it learns who its supervisor is."""
    return {**env, ENV_PARENT: str(os.getpid())}


def bind_to_parent(parent: int | None = None, sig: int = signal.SIGTERM) -> bool:
    """Arrange for ``sig`` when the parent ``parent`` (default: from $CANHIL_PARENT_PID) dies.

    Returns False when this process is not a supervised child (no parent pid known)."""
    if parent is None:
        text = os.environ.get(ENV_PARENT, "")
        if not text.isdigit():
            return False
        parent = int(text)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent:  # it died before prctl took effect
        os.kill(os.getpid(), sig)
        return True
    threading.Thread(target=_watch, args=(parent, sig), name="lifeline", daemon=True).start()
    return True


def _watch(parent: int, sig: int) -> None:
    while os.getppid() == parent:
        time.sleep(_POLL_S)
    os.kill(os.getpid(), sig)
