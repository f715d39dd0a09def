"""`hil vcan ...`: bring vcan interfaces up/down, show what is available, run a command with vcan.

    hil vcan status
    hil vcan up [NAME]            (default vcan0)
    hil vcan down [NAME]
    hil vcan exec [--iface vcan0 ...] [--timeout S] [--uml | --native] -- COMMAND...

`register(subparsers)` adds the group to the main `hil` parser; each command stores its handler in
`args.func`: call `args.func(args)`, it prints its own errors and returns the exit status.
`python -m hil.vcan.cli ...` runs the group on its own.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

from hil.vcan import iface as vcan


def _guarded(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Handlers report VcanError as a one-paragraph message and exit status 1, never a traceback."""

    @functools.wraps(func)
    def wrapper(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except vcan.VcanError as e:
            print(f"hil vcan: {e}", file=sys.stderr)
            return vcan.TIMEOUT_EXIT if isinstance(e, vcan.VcanTimeout) else 1

    return wrapper


@_guarded
def _status(args: argparse.Namespace) -> int:
    st = vcan.vcan_status()
    for line in st.lines():
        print(line)
    return 0 if st.backend else 1


@_guarded
def _up(args: argparse.Namespace) -> int:
    vcan.vcan_up(args.name)
    print(f"{args.name} is up")
    return 0


@_guarded
def _down(args: argparse.Namespace) -> int:
    vcan.vcan_down(args.name)
    print(f"{args.name} is gone")
    return 0


@_guarded
def _exec(args: argparse.Namespace) -> int:
    command = list(args.command)
    if command[:1] == ["--"]:
        command = command[1:]
    if not command:
        print("hil vcan exec: no COMMAND given (usage: hil vcan exec [OPTIONS] -- COMMAND...)", file=sys.stderr)
        return 2
    return vcan.vcan_exec(command, ifaces=tuple(args.iface or ["vcan0"]), timeout=args.timeout, backend=args.backend)


def register(subparsers: Any) -> None:
    """Add the `vcan` command group to an argparse subparsers object (from add_subparsers())."""
    p = subparsers.add_parser(
        "vcan",
        help="SocketCAN vcan: native, or in a user-mode Linux guest",
        description=__doc__.split("\n\n`register")[0],  # the usage part; the rest is for developers
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="vcan_command", metavar="{status,up,down,exec}", required=True)

    s = sub.add_parser("status", help="print native/UML availability and why")
    s.set_defaults(func=_status)

    for name, func, text in (
        ("up", _up, "create and bring up a vcan interface (native kernel)"),
        ("down", _down, "delete a vcan interface (native kernel)"),
    ):
        s = sub.add_parser(name, help=text)
        s.add_argument("name", nargs="?", default="vcan0", help="interface name (default vcan0)")
        s.set_defaults(func=func)

    s = sub.add_parser(
        "exec",
        help="run COMMAND with vcan available (natively or in a UML guest)",
        usage="%(prog)s [--iface NAME ...] [--timeout S] [--uml | --native] -- COMMAND...",
    )
    s.add_argument(
        "--iface",
        action="append",
        metavar="NAME",
        help="vcan interface to provide (repeatable; default vcan0)",
    )
    s.add_argument("--timeout", type=float, default=600.0, help="kill after S seconds, boot included (600)")
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--uml", dest="backend", action="store_const", const="uml", help="always use a user-mode Linux guest"
    )
    g.add_argument(
        "--native",
        dest="backend",
        action="store_const",
        const="native",
        help="never use a guest (fail if this kernel has no CAN)",
    )
    s.set_defaults(backend="auto", func=_exec)
    s.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")


def main(argv: Sequence[str] | None = None) -> int:
    """`hil`-style entry with only the vcan group: main(["vcan", "status"])."""
    parser = argparse.ArgumentParser(prog="hil")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    # Standalone: `python -m hil.vcan.cli exec -- true` works like `hil vcan exec -- true`.
    sys.exit(main(["vcan", *sys.argv[1:]]))
