"""The ``--rerun MODE`` option: what a rig process is asked to do with its Rerun logging.

Kept apart from :mod:`hil.log.rerun_log` because it imports no Rerun: every command line parses
``--rerun``, and ``import rerun`` costs a second or more of start-up that ``--rerun off``, ``hil
check`` or ``--help`` never need. :mod:`hil.log.rerun_log` re-exports all of it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Literal
from urllib.parse import urlsplit

from hil.keyvalue import key_value, number

DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_SERVE_PORT = 9876
_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")

# ---------------------------------------------------------------------------------------------
# (entity paths: hil.log.entity)


class RerunModeError(argparse.ArgumentTypeError, ValueError):
    """Bad ``--rerun`` value; the message names it (argparse shows it as-is)."""


Mode = Literal["save", "off", "connect", "serve"]


@dataclass(frozen=True)
class LiveSpec:
    """What ``--rerun MODE`` asked for.

    ``save`` (default): only the .rrd file.  ``off``: no logging at all, not even the file.
    ``connect[=URL]``: also push to a running viewer/proxy.  ``serve[=PORT]``: also host a gRPC
    server on 127.0.0.1 that a viewer can attach to while the process runs (it buffers history
    for late viewers, up to ``server_memory_limit``).
    """

    mode: Mode = "save"
    url: str | None = None  # connect: target; serve: the URL a viewer should open
    port: int | None = None  # serve only
    probe: bool = True  # connect: check the port first, drop the live sink if nobody listens

    @property
    def writes_file(self) -> bool:
        return self.mode != "off"

    @property
    def live(self) -> bool:
        return self.mode in ("connect", "serve")

    def __str__(self) -> str:
        """The option value that parses back to this spec (to pass on to child processes)."""
        if self.mode == "connect":
            return f"connect={self.url}"
        if self.mode == "serve":
            return f"serve={self.port}"
        return self.mode

    def for_peer(self) -> LiveSpec:
        """Spec for the *other* process of the run: with ``serve``, only one process may bind the
        port, so the peer pushes into that server instead (no probe: the server may start later)."""
        if self.mode == "serve":
            return LiveSpec("connect", url=self.url, probe=False)
        return self


def _port(text: str, what: str) -> int:
    return number(
        text,
        int,
        RerunModeError,
        f"--rerun {what}: port must be an integer, got {text!r}",
        low=1,
        high=65535,
        out_of_range=f"--rerun {what}: port must be in 1..65535, got {text!r}",
    )


def _connect_url(value: str) -> str:
    """Accept a full ``rerun+http://host:port/proxy`` URL, ``host:port`` or a bare port."""
    what = f"connect={value}"
    if value.isdigit():
        return f"rerun+http://127.0.0.1:{_port(value, what)}/proxy"
    if "://" not in value:
        host, sep, port = value.rpartition(":")
        if not sep or not host:
            raise RerunModeError(f"--rerun {what}: expected URL, HOST:PORT or PORT, got {value!r}")
        return f"rerun+http://{host}:{_port(port, what)}/proxy"
    parts = urlsplit(value)
    if parts.scheme not in _URL_SCHEMES:
        raise RerunModeError(
            f"--rerun {what}: URL scheme must be one of {', '.join(_URL_SCHEMES)}, got {parts.scheme!r}"
        )
    try:
        url_port = parts.port
    except ValueError:
        raise RerunModeError(f"--rerun {what}: bad port in URL {value!r}") from None
    if not parts.hostname:
        raise RerunModeError(f"--rerun {what}: URL has no host: {value!r}")
    if url_port is None:
        raise RerunModeError(f"--rerun {what}: URL needs an explicit port: {value!r}")
    return value


def parse_rerun_mode(text: str) -> LiveSpec:
    """Parse ``save | off | connect[=URL] | serve[=PORT]``.  Usable as an argparse ``type=``."""
    raw = text.strip()
    mode, value = key_value(raw)
    if mode in ("save", "off"):
        if value is not None:
            raise RerunModeError(f"--rerun {raw!r}: mode {mode!r} takes no value")
        return LiveSpec(mode)  # type: ignore[arg-type]
    if mode == "connect":
        if value == "":
            raise RerunModeError(f"--rerun {raw!r}: empty URL after 'connect='")
        return LiveSpec("connect", url=DEFAULT_CONNECT_URL if value is None else _connect_url(value))
    if mode == "serve":
        if value == "":
            raise RerunModeError(f"--rerun {raw!r}: empty port after 'serve='")
        port = DEFAULT_SERVE_PORT if value is None else _port(value, raw)
        return LiveSpec("serve", url=f"rerun+http://127.0.0.1:{port}/proxy", port=port)
    raise RerunModeError(f"--rerun: unknown mode {raw!r} (expected save, off, connect[=URL] or serve[=PORT])")


def add_rerun_argument(parser: argparse.ArgumentParser) -> None:
    """Add the shared ``--rerun MODE`` option (default ``save``) to a CLI parser."""
    parser.add_argument(
        "--rerun",
        type=parse_rerun_mode,
        default=LiveSpec(),
        metavar="MODE",
        help="save (default: .rrd only) | off | connect[=URL] (push to a running viewer, default "
        f"{DEFAULT_CONNECT_URL}) | serve[=PORT] (host a viewer endpoint on 127.0.0.1)",
    )


def new_recording_id() -> str:
    """A fresh id for one run; pass it to both processes (argv or env)."""
    import uuid

    return str(uuid.uuid4())
