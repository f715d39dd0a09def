"""``python -m hil.log.screenshot RUN [-o docs/viewer.png]``: a PNG of the Rerun viewer showing a run.

Remakes the README's viewer picture. The viewer renders without a display under Xvfb with Mesa's
software Vulkan (Debian/Ubuntu: ``apt-get install xvfb mesa-vulkan-drivers``); with a display
(``$DISPLAY``) it uses that one. The viewer opens the recording with its default blueprint, takes
the screenshot and quits.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

WINDOW = "1600x1000"


def screenshot_command(rrd: Path, out: Path, window: str = WINDOW) -> list[str]:
    from hil.log.rerun_log import _rerun_cli

    exe = _rerun_cli()
    if exe is None:
        raise SystemExit("screenshot: the Rerun viewer is not installed here (pip install rerun-sdk==0.41.0)")
    cmd = [exe, "--window-size", window, "--screenshot-to", str(out), str(rrd)]
    if os.environ.get("DISPLAY"):
        return cmd
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise SystemExit(
            "screenshot: no display and no xvfb-run; install them with "
            "`sudo apt-get install -y xvfb mesa-vulkan-drivers` (a virtual display and "
            "software Vulkan for the viewer)"
        )
    w, h = window.split("x")
    return [xvfb, "-a", "-s", f"-screen 0 {w}x{h}x24", *cmd]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m hil.log.screenshot",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("run", type=Path, help="run folder (with recording.rrd) or an .rrd file")
    ap.add_argument("-o", "--out", type=Path, default=Path("docs/viewer.png"), help="PNG to write")
    ap.add_argument("--window", default=WINDOW, help="viewer window size in logical points")
    ap.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds")
    args = ap.parse_args(argv)
    rrd = args.run / "recording.rrd" if args.run.is_dir() else args.run
    if not rrd.is_file():
        print(f"screenshot: error: {rrd} does not exist", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    runtime = tempfile.mkdtemp(prefix="rerun-xdg-")  # the viewer wants an XDG runtime dir
    env = {**os.environ, "RERUN_ANALYTICS": "0", "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", runtime)}
    cmd = screenshot_command(rrd, args.out.resolve(), args.window)
    print(f"screenshot: {' '.join(cmd)}", flush=True)
    try:
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        print(f"screenshot: error: the viewer did not finish within {args.timeout:g} s", file=sys.stderr)
        return 1
    finally:
        shutil.rmtree(runtime, ignore_errors=True)
    if res.returncode != 0 or not args.out.exists():
        tail = (res.stderr or res.stdout).strip().splitlines()[-3:]
        print(f"screenshot: error: the viewer exited with {res.returncode}: {' | '.join(tail)}", file=sys.stderr)
        return 1
    _to_logical_size(args.out, args.window)
    print(f"screenshot: {args.out}")
    return 0


def _to_logical_size(png: Path, window: str) -> None:
    """The viewer renders at twice the logical size under Xvfb; half the bytes for the README."""
    from PIL import Image  # pillow comes with matplotlib

    w, h = (int(x) for x in window.split("x"))
    with Image.open(png) as img:
        if img.size != (w, h):
            img.convert("RGB").resize((w, h), Image.Resampling.LANCZOS).save(png, optimize=True)


if __name__ == "__main__":
    sys.exit(main())
