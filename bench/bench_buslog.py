"""Bus-log benchmark: is ``bus.log`` the bus in one order with every frame, at 1 kHz in realtime?

Runs ``hil run`` on the 1 kHz bench scenario as users run it (Rerun recording saved, bus log on) in
realtime for ``--seconds`` on a unixcan channel of its own (or ``--bus``), then a short lockstep run,
and prints for each: frames the two nodes sent, frames in the log, frames the logger reported lost,
and the order figures of ``hil.log.bus_order`` (timestamp falls and the largest, SYNCs overtaken by
the next SYNC, unanswered SYNCs, orphan answers, SYNC gaps), with the load average next to them.

In realtime an answer after the next SYNC is something the bus really did (the drive answered after
the deadline; the controller counted an overrun), so overtakes are printed next to the overruns.

Figures only: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import uuid
from pathlib import Path

from bench.bench_rig import SCENARIO, machine
from hil.log.bus_order import check_bus_log
from hil.log.rerun_log import LiveSpec
from hil.run.runner import RunOutcome, RunRequest, run


def sent_by_nodes(res: RunOutcome) -> int | None:
    """Frames the controller and the plant handed to the bus (None where the interface has no count)."""
    total = 0
    for v in res.variants:
        for side in (v.controller, v.plant):
            sent = (side.get("bus_counters") or {}).get("sent")
            if sent is None:
                return None
            total += int(sent)
    return total


def one_run(bus: str, mode: str, seconds: float, folder: Path, rerun: str) -> None:
    load_before = os.getloadavg()
    res = run(
        RunRequest(SCENARIO, mode=mode, bus=bus, out_dir=folder, rerun=LiveSpec(rerun), bus_log=True, duration=seconds),
        echo=lambda *_: None,
    )
    load_after = os.getloadavg()
    log = (res.bus_log or {}).get("path")
    lost = (res.bus_log or {}).get("lost")
    print(
        f"\n{mode} at 1 kHz for {seconds:g} s over {bus} (recording {rerun}, bus log on); "
        f"load average 1 min {load_before[0]:.2f} before, {load_after[0]:.2f} after"
    )
    if not log or not Path(log).exists():
        print(f"  no bus log written ({(res.bus_log or {}).get('error')})")
        return
    order = check_bus_log(log, lost=lost)
    sent = sent_by_nodes(res)
    v = res.variants[0]
    logged = order.frames
    missing = "unknown" if sent is None else str(sent - logged)
    print(f"  frames sent by the nodes {sent}; in bus.log {logged}; missing from the log {missing}")
    print(f"  frames the logger reported lost {'unknown' if lost is None else lost}")
    print(
        f"  timestamps backwards {order.backwards} (max {order.max_backwards_s * 1e3:.3f} ms); "
        f"SYNCs {order.syncs}: overtaken by the next SYNC {order.sync_overtakes}, unanswered {order.unanswered}, "
        f"orphan answers {order.orphan_answers}, gaps {order.sync_gaps}"
    )
    one_order = order.backwards == 0 and order.orphan_answers == 0 and (sent is None or sent == logged)
    print(
        f"  controller: {v.controller.get('cycles_done')} cycles, overruns {v.controller.get('overruns')}; "
        f"run ok={v.ok}"
    )
    print(
        f"  log: one order, nothing missing: {'yes' if one_order else 'NO'}; every SYNC answered before the "
        f"next: {'yes' if order.in_order else 'no'}"
        + ("" if order.in_order or mode != "realtime" else " (in realtime: answers after their deadline, see overruns)")
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_buslog")
    ap.add_argument("--bus", help="bus spec (default: a unixcan channel of this benchmark alone)")
    ap.add_argument("--seconds", type=float, default=60.0, help="realtime run length [s]")
    ap.add_argument("--lockstep-seconds", type=float, default=5.0, help="simulated time of the lockstep run")
    ap.add_argument("--rerun", default="save", help="recording mode of the runs (save | off)")
    args = ap.parse_args(argv)
    bus = args.bus or f"unixcan:bl{uuid.uuid4().hex[:10]}"
    print("== bus-log benchmark ==")
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory(prefix="canhil-buslog-") as tmp:
        one_run(bus, "realtime", args.seconds, Path(tmp) / "realtime", args.rerun)
        if args.lockstep_seconds > 0:
            one_run(bus, "lockstep", args.lockstep_seconds, Path(tmp) / "lockstep", args.rerun)


if __name__ == "__main__":
    main()
