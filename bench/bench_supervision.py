"""Supervision trials: what survives a kill -9 or repeated Ctrl-C, counted over many trials.

    python -m bench supervision [--trials 20] [--only runner-kill|interrupts|controller-kill]

- runner-kill: SIGKILL of ``hil run`` while both served nodes run; a trial passes when both nodes are
  gone within 1 s and no process of the run is left (their logging processes, which flush after their
  node, and the report's helper included).
- interrupts: 2 or 3 SIGINTs (alternating) at random moments while the run stops; a trial passes when
  summary.json and recording.rrd are present and readable and no process of the run is left.
- controller-kill: SIGKILL of the controller; a trial passes when the drive's applied torque is zero
  from watchdog timeout + one period after the last command on (from the plant's trace).

The test tier runs a handful of each (tests/rig/test_supervision.py, test_lifecycle.py); the figures
over 20 trials are this benchmark's. Realtime runs of scenarios/windup.toml (Tt=1, 100 Hz, watchdog
0.1 s) on a private unixcan channel each.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.log.recording import read_scalars  # noqa: E402
from hil.log.trace import load_trace  # noqa: E402
from hil.process.runtime import read_json  # noqa: E402
from tests.rig.test_supervision import (  # noqa: E402
    alive,
    children_of,
    descendants_of,
    role_of,
    start_run,
    wait_until_running,
)


def runner_kill(out: Path) -> tuple[bool, str]:
    proc = start_run(out, f"unixcan:b{uuid.uuid4().hex[:10]}")
    tree: list[int] = []
    try:
        wait_until_running(out, proc)
        # the served nodes (hil serve plant|controller), their logging processes, the report's helper
        tree = descendants_of(proc.pid)
        nodes = [k for k in tree if role_of(k)]
        roles = sorted(str(role_of(k)) for k in nodes)
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        nodes_gone = all_gone = None
        while time.monotonic() - t0 < 30.0:
            if nodes_gone is None and not any(alive(k) for k in nodes):
                nodes_gone = time.monotonic() - t0
            if not any(alive(k) for k in tree):
                all_gone = time.monotonic() - t0
                break
            time.sleep(0.005)
        left = [k for k in tree if alive(k)]
        ok = roles == ["controller", "plant"] and not left and nodes_gone is not None and nodes_gone <= 1.0
        ms = lambda x: "never" if x is None else f"{x * 1000:.0f} ms"  # noqa: E731
        return ok, (
            f"{len(tree)} processes ({', '.join(roles)} + {len(tree) - len(nodes)} helpers): nodes gone after "
            f"{ms(nodes_gone)}, all after {ms(all_gone)}, {len(left)} left"
        )
    finally:
        for k in tree:
            if alive(k):
                os.kill(k, signal.SIGKILL)


def interrupts(out: Path, count: int, rng: random.Random) -> tuple[bool, str]:
    proc = start_run(out, f"unixcan:b{uuid.uuid4().hex[:10]}")
    wait_until_running(out, proc)
    time.sleep(rng.uniform(0.0, 0.5))
    for _ in range(count):
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(rng.uniform(0.0, 0.3))
    try:
        proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        return False, "hil run did not end within 60 s"
    try:
        summary = read_json(out / "summary.json")
        t, _ = read_scalars(out / "recording.rrd", "/Tt=1/ctrl/position", "cycle")
    except Exception as exc:
        return False, f"{type(exc).__name__}: {exc}"
    left = descendants_of(proc.pid)
    ok = proc.returncode == 130 and summary["interrupted"] and len(t) > 0 and not left
    return ok, f"{count} SIGINTs, exit {proc.returncode}, {len(t)} cycles in the recording, {len(left)} left"


def controller_kill(out: Path) -> tuple[bool, str]:
    proc = start_run(out, f"unixcan:b{uuid.uuid4().hex[:10]}")
    wait_until_running(out, proc)
    kids = children_of(proc.pid)
    ctrl = [k for k in kids if b"controller" in Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")]
    if not ctrl:
        proc.kill()
        return False, "no controller process"
    os.kill(ctrl[0], signal.SIGKILL)
    proc.communicate(timeout=90)
    plant = load_trace(out / "Tt=1" / "plant.npz")
    t, applied, last = plant["t"], plant["applied"], plant["last_cmd_t"]
    okrows = np.isfinite(t) & np.isfinite(last)
    t_last = float(np.nanmax(last[okrows]))
    rows = np.flatnonzero((t > t_last) & np.isfinite(applied))
    if rows.size == 0:
        return False, "no period after the last command in the trace"
    driving = rows[applied[rows] != 0.0]
    zero_from = float(t[driving[-1] + 1]) if driving.size else float(t[rows[0]])
    latency = zero_from - t_last
    bound = 0.1 + 0.01  # watchdog timeout + one period (scenarios/windup.toml)
    return latency <= bound + 1e-9, f"torque zero from {latency * 1000:.0f} ms after the last command (bound 110 ms)"


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench supervision", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--only", choices=["runner-kill", "interrupts", "controller-kill"])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(sys.argv[1:])
    rng = random.Random(args.seed)
    kinds = [args.only] if args.only else ["runner-kill", "interrupts", "controller-kill"]
    for kind in kinds:
        passed = 0
        for i in range(args.trials):
            with tempfile.TemporaryDirectory(prefix="sup-") as tmp:
                out = Path(tmp) / "run"
                if kind == "runner-kill":
                    ok, what = runner_kill(out)
                elif kind == "interrupts":
                    ok, what = interrupts(out, 2 + i % 2, rng)
                else:
                    ok, what = controller_kill(out)
            passed += ok
            print(f"  {kind} {i + 1:2d}: {'pass' if ok else 'FAIL'}  {what}", flush=True)
        print(f"{kind}: {passed} of {args.trials} trials passed", flush=True)


if __name__ == "__main__":
    main()
