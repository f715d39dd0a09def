"""Fuzz benchmark: N random frames of every kind into a running emulated drive (and controller side).

    python -m bench fuzz [--frames 1000000] [--seed 1] [--mode lockstep|realtime|both]

Frames from a seeded generator (``tests.fuzzkit.random_frame``: any id, DLC 0-64, RTR, extended, FD,
error frames, hostile float and integer patterns, plus well-formed frames with hostile values) go the
way the node loops hand them over; the invariants are checked after every frame (nothing invalid
applied, every frame counted exactly once as used, rejected or ignored). Prints: frames, crashes
(any exception), invariant violations, the tally, frames per second, and the resident memory growth
from after a warm-up of 20,000 frames to the end (baseline: the RSS at the end of the warm-up, in the
same run). Figures only.
"""

from __future__ import annotations

import argparse
import gc
import random
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.wire.profile import Frame
from tests.fuzzkit import DriveUnderFuzz, InvariantBroken, MasterUnderFuzz, random_frame, valid_controller_frames

WARMUP = 20_000


def rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def fuzz(mode: str, frames: int, seed: int) -> dict:
    rng = random.Random(seed)
    fz = DriveUnderFuzz(mode)
    master = MasterUnderFuzz(mode)
    known = (
        fz.codec.sync.frame_id,
        fz.codec.cmd.frame_id,
        fz.codec.fb.frame_id,
        fz.codec.status.frame_id,
        fz.codec.drive_hb.frame_id,
        fz.codec.ctrl_hb.frame_id,
    )
    crashes: list[str] = []
    broken: list[str] = []
    totals = {"frames": 0, "used": 0, "rejected": 0, "ignored": 0, "error_frames": 0, "runs": 1}
    rss0 = None
    t0 = time.perf_counter()
    limit = fz.scn.cycles - 10
    for i in range(frames):
        if i == WARMUP:
            gc.collect()
            rss0 = rss_kib()
            t0 = time.perf_counter()
        frame = valid_controller_frames(fz.codec, rng) if rng.random() < 0.2 else random_frame(rng, known)
        try:
            if frame is None:
                fz.census.count(Frame(0x001), "error")  # what the bus link does with an error frame
                totals["error_frames"] += 1
            else:
                fz.deliver(frame)
                master.deliver(frame)
            if i % 8 == 0:
                fz.next_period()
        except InvariantBroken as exc:
            broken.append(str(exc))
        except Exception:
            crashes.append(traceback.format_exc(limit=3))
        # a run has a planned length; and a fuzzed frame that looks like a second drive latches a fault,
        # after which nothing is applied any more: start the next run either way
        if (
            fz.plant.period >= limit
            or (mode == "realtime" and fz.node.trace.length >= limit)
            or fz.side.second_drive is not None
        ):
            _add(totals, fz)
            totals["runs"] += 1
            fz = DriveUnderFuzz(mode)  # a run has a planned length: start the next one
    _add(totals, fz)
    seconds = time.perf_counter() - t0
    gc.collect()
    rss1 = rss_kib()
    return {
        "mode": mode,
        "crashes": crashes,
        "broken": broken,
        "totals": totals,
        "seconds": seconds,
        "rate": (frames - WARMUP) / seconds if seconds > 0 else float("nan"),
        "rss_warm_kib": rss0,
        "rss_end_kib": rss1,
        "master_frames": master.frames,
        "master_used": master.used,
        "master_bad": master.bad,
        "master_ignored": master.census.total,
        "master_stopped": master.stopped,
    }


def _add(totals: dict, fz: DriveUnderFuzz) -> None:
    t = fz.tally
    totals["frames"] += t.frames
    totals["used"] += t.used
    totals["rejected"] += t.rejected
    totals["ignored"] += t.ignored


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mode", choices=["lockstep", "realtime", "both"], default="both")
    args = ap.parse_args(sys.argv[1:])
    modes = ["lockstep", "realtime"] if args.mode == "both" else [args.mode]
    for mode in modes:
        r = fuzz(mode, args.frames, args.seed)
        t = r["totals"]
        counted = t["used"] + t["rejected"] + t["ignored"]
        print(f"fuzz {mode}: {args.frames:,} frames (seed {args.seed}), {r['rate']:,.0f} frames/s")
        print(f"  crashes            {len(r['crashes'])}")
        print(f"  invariants broken  {len(r['broken'])}")
        print(
            f"  drive: checked {t['frames']:,} = used {t['used']:,} + rejected {t['rejected']:,} + ignored "
            f"{t['ignored']:,} ({'all counted' if counted == t['frames'] else 'NOT all counted'}); error frames "
            f"{t['error_frames']:,}; runs {t['runs']}"
        )
        print(
            f"  master: {r['master_frames']:,} frames = used {r['master_used']:,} + bad {r['master_bad']:,} + "
            f"ignored {r['master_ignored']:,} + stopped on a second drive {r['master_stopped']:,}"
        )
        if r["rss_warm_kib"]:
            print(
                f"  RSS {r['rss_warm_kib'] / 1024:.1f} MiB after {WARMUP:,} frames -> {r['rss_end_kib'] / 1024:.1f} "
                f"MiB at the end ({(r['rss_end_kib'] - r['rss_warm_kib']) / 1024:+.2f} MiB)"
            )
        for text in (r["crashes"] + r["broken"])[:5]:
            print("  " + text.strip().replace("\n", "\n  "))


if __name__ == "__main__":
    main()
