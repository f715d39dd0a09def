"""One node process for every variant of a run: ``hil serve plant|controller``, started by ``hil run``.

Starting a Python process with numpy, python-can, cantools and Rerun costs a second or more; a run of
seven short variants paid that fourteen times. A served node pays it once: ``hil run`` writes one
request per variant on the node's stdin — the same arguments ``hil plant``/``hil controller`` would
get, and the variant's log file — and the node runs that variant exactly as a fresh process would
(its own bus connection, recorder, trace and result file; its stdout and stderr go to the variant's
log), then answers on the reply pipe with the variant's exit code.

A variant that did not end cleanly (exit code other than 0: stopped, peer gone, an error, a crash)
ends the process after its answer, so the next variant gets a fresh one and nothing of a broken run
carries over. End of stdin (``hil run`` is done, or died) ends it too; so do SIGINT/SIGTERM between
variants (the lifeline, :mod:`hil.process.lifeline`, still applies: the node dies with ``hil run``).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import traceback
from collections.abc import Callable

from hil.process import timeline
from hil.process.runtime import install_stop_handlers

EXIT_CRASH = 1  # what an uncaught exception makes of a fresh process's exit code


def serve(role: str, run_variant: Callable[[list[str]], int], reply_fd: int, requests=None) -> int:
    """Run the requested variants one after another; the exit code of the last, or 0 at end of input."""
    stream = requests if requests is not None else sys.stdin.buffer
    timeline.mark(role, "serving")
    code = 0
    while True:
        install_stop_handlers()  # a finished variant left them shielded (hil.process.node_io)
        try:
            line = stream.readline()
        except KeyboardInterrupt:  # Ctrl-C / SIGTERM / the lifeline while idle
            return 130
        if not line.strip():
            return code  # end of input: hil run is done with us
        request = json.loads(line)
        code = _run_one(role, request, run_variant)
        _answer(reply_fd, {"code": code})
        if code != 0:
            return code


def _run_one(role: str, request: dict, run_variant: Callable[[list[str]], int]) -> int:
    timeline.mark(role, "variant start", variant=request.get("variant", ""))
    log_fd = _redirect(request["log"])
    try:
        return int(run_variant(list(request["argv"])))
    except KeyboardInterrupt:
        return 130
    except BaseException:
        traceback.print_exc()  # to the variant's log, as a fresh process's traceback would be
        return EXIT_CRASH
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.close(log_fd)  # fd 1 and 2 keep the log open until the next variant's
        timeline.mark(role, "variant end", variant=request.get("variant", ""))


def _redirect(log: str) -> int:
    """stdout and stderr (the file descriptors, so also what Rerun's native side prints) to ``log``."""
    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    return fd


def _answer(fd: int, data: dict) -> None:
    with contextlib.suppress(OSError):  # hil run is gone: the next read of stdin ends us
        os.write(fd, (json.dumps(data) + "\n").encode())
