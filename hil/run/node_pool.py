"""``hil run``'s side of served nodes: one plant and one controller process for all variants of a run.

:class:`ServedNode` is one ``hil serve ROLE`` process (see :mod:`hil.process.serve`). Per variant it
looks to the runner like a ``subprocess.Popen`` of a fresh ``hil plant``/``hil controller``:
``poll()`` is None while the variant runs and then the variant's exit code (or the process's, if it
died), ``send_signal`` reaches the process, ``pid`` names it. :class:`NodePool` keeps one per role
and starts a new one when the last variant did not end cleanly (the node then leaves by itself).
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

    def __init__(self, role: str, env: dict[str, str], log: Path) -> None:
        self.role = role
        read_end, write_end = os.pipe()
        timeline.mark("run", "spawn", node=role)
        with open(log, "a") as out:  # until the first request: what start-up prints goes to the first log
            try:
                self.proc = subprocess.Popen(
                    [sys.executable, "-m", "hil.cli", "serve", role, "--reply-fd", str(write_end)],
                    stdin=subprocess.PIPE,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=env,
                    start_new_session=True,  # a terminal's Ctrl-C reaches only hil run, which stops us in order
                    pass_fds=(write_end,),
                )
            finally:
                os.close(write_end)
        self._replies = read_end
        self._buffer = b""
        self.returncode: int | None = None  # of the current variant
        self.variants = 0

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
        return self.returncode == 0 and self.proc.poll() is None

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

    def start(self, role: str, argv: list[str], log: Path, variant: str) -> ServedNode:
        node = self.nodes.get(role)
        if node is not None and not (self.reuse and node.reusable):
            node.close()
            node = None
        if node is None:
            node = self.nodes[role] = ServedNode(role, self.env, log)
        node.start(argv, log, variant)
        return node

    def close(self) -> None:
        for node in self.nodes.values():
            with contextlib.suppress(Exception):
                node.close()
        self.nodes.clear()
