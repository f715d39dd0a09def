"""``hil report RUN`` (rebuild report.html and the figures) and ``hil view RUN`` (open the viewer).

The viewer is the project's own: the ``rerun`` binary of the rerun-sdk wheel installed next to
this interpreter, so ``hil view`` works without an activated venv and always matches the SDK
version that wrote the recording.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
from pathlib import Path

FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="rebuild OUT/report.html and the PNG figures of a finished run",
        description="Draw the lecture's figures of a run (PNG) and write report.html with "
        "the comparison table, from the run's summary.json and traces.",
        formatter_class=FORMATTER,
    )
    p.add_argument("runs", type=Path, nargs="+", help="run folders (runs/...)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "view",
        help="open a run's recording in the Rerun viewer",
        description="Open RUN/recording.rrd (or an .rrd file) in the Rerun viewer of this "
        "environment (no activated venv needed).",
        formatter_class=FORMATTER,
    )
    p.add_argument("run", type=Path, help="run folder or .rrd file")
    p.add_argument(
        "--web", action="store_true", help="serve the web viewer on http://127.0.0.1:9090 instead of opening a window"
    )
    p.set_defaults(func=cmd_view)


def cmd_report(args: argparse.Namespace) -> int:
    from hil.run.report import ReportError, write_report

    rc = 0
    for run in args.runs:
        try:
            print(f"report: {write_report(run)}")
        except ReportError as exc:
            print(f"hil report: error: {exc}", file=sys.stderr)
            rc = 2
    return rc


def viewer_executable() -> str | None:
    from hil.log.rerun_log import _rerun_cli

    return _rerun_cli()


def recording_of(run: Path) -> Path:
    from hil.config import ConfigError

    rrd = run / "recording.rrd" if run.is_dir() else run
    if not rrd.is_file():
        parts = sorted(run.glob("*/*.rrd")) if run.is_dir() else []
        hint = f" (per-process files: {', '.join(map(str, parts[:3]))})" if parts else ""
        raise ConfigError(f"{run}: no recording.rrd{hint}")
    return rrd


def view_command(rrd: Path, web: bool = False) -> list[str]:
    from hil.config import ConfigError

    exe = viewer_executable()
    if exe is None:
        raise ConfigError("the Rerun viewer is not installed in this environment (pip install rerun-sdk==0.41.0)")
    return [exe, "--web-viewer", str(rrd)] if web else [exe, str(rrd)]


def cmd_view(args: argparse.Namespace) -> int:
    from hil.config import ConfigError

    rrd = recording_of(args.run)
    if not args.web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError(
            f"no display (DISPLAY and WAYLAND_DISPLAY unset): try `hil view --web {args.run}` "
            "and open http://127.0.0.1:9090 in a browser"
        )
    cmd = view_command(rrd, args.web)
    print(f"viewer: {' '.join(cmd)}", flush=True)
    try:
        return subprocess.call(cmd, env={**os.environ, "RERUN_ANALYTICS": "0"})
    except KeyboardInterrupt:
        return 0


def view_hint(target: Path) -> str:
    """The command that opens a run's recording, runnable from this shell without an activated venv."""
    hil = Path(sys.executable).with_name("hil")
    exe = str(hil) if hil.exists() else f"{sys.executable} -m hil.cli"
    with contextlib.suppress(ValueError):  # another drive (Windows): keep it absolute
        exe = os.path.relpath(exe) if not os.path.relpath(exe).startswith("..") else exe
    return f"{exe} view {target}"
