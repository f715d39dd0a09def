"""``hil run``'s side of served nodes: one plant and one controller process for all variants of a run.

:class:`ServedNode` is one ``hil serve ROLE`` process (see :mod:`hil.process.serve`). Per variant it
looks to the runner like a ``subprocess.Popen`` of a fresh ``hil plant``/``hil controller``:
``poll()`` is None while the variant runs and then the variant's exit code (or the process's, if it
died), ``send_signal`` reaches the process, ``pid`` names it. :class:`NodePool` keeps one per role
and starts a new one when the last variant did not end cleanly (the node then leaves by itself).

**One process group for the nodes.** The pool's nodes share one process group of their own (not
the runner's): a terminal's Ctrl-C, which signals the foreground group, reaches only ``hil run``,
which then stops the nodes in order with :meth:`NodePool.signal` — one ``killpg``, so both get the
stop at the same instant. Signalled one after the other, the plant could stop and announce it on the
bus (its Done heartbeat) before the controller's own signal landed, and the controller would report
"the drive went away" instead of "interrupted".
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
from pathlib import Path

from hil.process import timeline


class ServedNode:
    """One node process that runs variant after variant, on request."""

    def __init__(self, role: str, env: dict[str, str], log: Path, group: int | None = None) -> None:
        """``group``: the process group to join (the pool's); None or a group that is gone: a new one."""
        self.role = role
        read_end, write_end = os.pipe()
        timeline.mark("run", "spawn", node=role)
        with open(log, "a") as out:  # until the first request: what start-up prints goes to the first log
            try:
                self.proc, self.group = self._spawn(role, env, out, write_end, group)
            finally:
                os.close(write_end)
        self._replies = read_end
        self._buffer = b""
        self.returncode: int | None = None  # of the current variant
        self.variants = 0
        self.signalled = False  # a stop reached it through its group: never reused for another variant

    @staticmethod
    def _spawn(role: str, env: dict[str, str], out, write_end: int, group: int | None) -> tuple[subprocess.Popen, int]:
        """The process and its process group."""
        argv = [sys.executable, "-m", "hil.cli", "serve", role, "--reply-fd", str(write_end)]
        for pgid in ([group] if group is not None else []) + [0]:
            try:
                proc = subprocess.Popen(
                    argv,
                    stdin=subprocess.PIPE,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=env,
                    # not the runner's group: a terminal's Ctrl-C reaches only hil run, which stops us
                    process_group=pgid,
                    pass_fds=(write_end,),
                )
                return proc, pgid or proc.pid
            except PermissionError:
                if pgid == 0:
                    raise
                # every member of the pool's group has left (and was reaped): this node starts a new one
        raise AssertionError("unreachable")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def reply_fileno(self) -> int:
        """The reply pipe: readable when the node answers (or leaves), for a runner that waits on it."""
        return self._replies

    def start(self, argv: list[str], log: Path, variant: str) -> None:
        """Run one variant: ``argv`` as for ``hil plant|controller`` (without the program), output to ``log``."""
        assert self.proc.stdin is not None
        self.returncode = None
        self.variants += 1
        request = {"argv": argv, "log": str(log), "variant": variant}
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()

    def poll(self) -> int | None:
        """The current variant's exit code once it has ended, else None."""
        if self.returncode is None:
            answer = self._read_answer()
            if answer is not None:
                self.returncode = int(answer["code"])
            elif self.proc.poll() is not None:
                self._read_answer()  # an answer written just before it left still counts
                self.returncode = self.returncode if self.returncode is not None else self.proc.returncode
        return self.returncode

    def _read_answer(self) -> dict | None:
        while b"\n" not in self._buffer:
            ready, _, _ = select.select([self._replies], [], [], 0)
            if not ready:
                return None
            chunk = os.read(self._replies, 4096)
            if not chunk:
                return None  # the process closed the pipe: it is gone (poll() tells how)
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    @property
    def reusable(self) -> bool:
        return self.returncode == 0 and not self.signalled and self.proc.poll() is None

    def send_signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def close(self, grace: float = 5.0) -> None:
        """End of the run: end of input ends the process; one that does not leave is killed."""
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            self.proc.wait(grace)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(grace)
        finally:
            os.close(self._replies)


class NodePool:
    """A served node per role, for the variants of one run."""

    def __init__(self, env: dict[str, str], reuse: bool = True) -> None:
        self.env = env
        self.reuse = reuse  # False: a fresh process per variant, as before (a baseline for bench startup)
        self.nodes: dict[str, ServedNode] = {}
        self.group: int | None = None  # the nodes' process group (that of the first node started)

    def start(self, role: str, argv: list[str], log: Path, variant: str) -> ServedNode:
        node = self.nodes.get(role)
        if node is not None and not (self.reuse and node.reusable):
            node.close()
            node = None
        if node is None:
            node = self.nodes[role] = ServedNode(role, self.env, log, self._live_group())
            self.group = node.group
        node.start(argv, log, variant)
        return node

    def signal(self, sig: int) -> None:
        """``sig`` to every node at the same instant (one ``killpg`` of their group). The nodes' own
        helpers share the group: a logging process ignores SIGINT and SIGTERM (it flushes after its
        node), so this is for stop signals only; SIGKILL goes to each node alone (``send_signal``)."""
        group = self._live_group()
        if group is None:
            return
        for node in self.nodes.values():
            node.signalled = True
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(group, sig)

    def _live_group(self) -> int | None:
        """The nodes' group while one of them is not yet reaped (until then its id cannot be reused)."""
        live = any(node.proc.returncode is None for node in self.nodes.values())
        return self.group if live else None

    def close(self) -> None:
        for node in self.nodes.values():
            with contextlib.suppress(Exception):
                node.close()
        self.nodes.clear()
