"""Fuzz benchmark: N random frames of every kind into the running emulated drive of every profile.

    python -m bench fuzz [--frames 1000000] [--seed 1] [--mode lockstep|realtime|both]
                         [--profile canhil|cia402|odrive-0.5|odrive-0.6|mit|all]

For each profile (default: all of canhil's own) and mode, the drive side on the real plant is started
and kept running by that profile's own master (tests.fuzzkit.ProfileDriveUnderFuzz: its start-up
handshake, then per period open, feedback, command), and fuzzed frames go between the master's, the
way the node loops hand them over: any id (the run's own ids often), DLC 0-64, RTR, extended, FD,
error frames, hostile float and integer patterns, and frames of the profile's own shape (id, length)
with hostile contents. After every fuzzed frame: nothing invalid applied (finite command; applied
torque finite, within the limit, zero unless enabled; a rejected or unaccepted frame never changes
the command), every frame counted exactly once (used or rejected by the drive, or in the census),
the bookkeeping bounded. canhil runs a second pass too (tests.fuzzkit.DriveUnderFuzz, with its
codec: the command changes only on a frame that decodes as a TorqueCmd; and its master side).

Prints per profile and mode: frames, crashes (any exception), invariant violations, the tally, frames
per second, runs (a fuzzed frame may end a run, e.g. as another drive with our node id: then the next
starts), and the resident memory growth from after a warm-up of 20,000 frames to the end (baseline:
the RSS at the end of the warm-up, in the same run). Figures only.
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

from hil.wire.profile import BUILTIN, Frame
from tests.fuzzkit import (
    DriveUnderFuzz,
    InvariantBroken,
    MasterUnderFuzz,
    ProfileDriveUnderFuzz,
    RunOver,
    random_frame,
    valid_controller_frames,
)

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


def fuzz_profile(profile: str, mode: str, frames: int, seed: int) -> dict:
    """``frames`` fuzzed frames into ``profile``'s drive, run after run (see the module's docstring)."""
    rng = random.Random(seed)
    fz = ProfileDriveUnderFuzz(profile, mode)
    crashes: list[str] = []
    broken: list[str] = []
    totals = {
        "frames": 0,
        "used": 0,
        "rejected": 0,
        "ignored": 0,
        "error_frames": 0,
        "runs": 1,
        "stopped": 0,
        "master_stops": 0,
    }
    ended: dict[str, int] = {}
    rss0 = None
    t0 = time.perf_counter()
    limit = fz.scn.cycles - 10

    def next_run(why: str | None) -> ProfileDriveUnderFuzz:
        _add(totals, fz)
        totals["stopped"] += fz.stopped
        totals["master_stops"] += fz.master_stops
        totals["runs"] += 1
        if why:
            key = why.split(":")[0][:60]
            ended[key] = ended.get(key, 0) + 1
        return ProfileDriveUnderFuzz(profile, mode)

    for i in range(frames):
        if i == WARMUP:
            gc.collect()
            rss0 = rss_kib()
            t0 = time.perf_counter()
        frame = fz.fuzz_frame(rng)
        try:
            if frame is None:
                fz.census.count(Frame(0x001), "error")  # what the bus link does with an error frame
                totals["error_frames"] += 1
            else:
                fz.deliver(frame)
            if i % 8 == 0:
                fz.next_period()
        except RunOver as over:
            fz = next_run(str(over))
            continue
        except InvariantBroken as exc:
            broken.append(str(exc))
        except Exception:
            crashes.append(traceback.format_exc(limit=4))
            fz = next_run("a crash")
            continue
        if fz.plant.period >= limit or (mode == "realtime" and fz.node.trace.length >= limit):
            fz = next_run(None)  # a run has a planned length: start the next one
    _add(totals, fz)
    totals["stopped"] += fz.stopped
    totals["master_stops"] += fz.master_stops
    seconds = time.perf_counter() - t0
    gc.collect()
    rss1 = rss_kib()
    return {
        "profile": profile,
        "mode": mode,
        "crashes": crashes,
        "broken": broken,
        "totals": totals,
        "ended": ended,
        "seconds": seconds,
        "rate": (frames - WARMUP) / seconds if seconds > 0 else float("nan"),
        "rss_warm_kib": rss0,
        "rss_end_kib": rss1,
    }


def _print_common(label: str, frames: int, seed: int, r: dict) -> None:
    t = r["totals"]
    counted = t["used"] + t["rejected"] + t["ignored"]
    print(f"fuzz {label}: {frames:,} frames (seed {seed}), {r['rate']:,.0f} frames/s", flush=True)
    print(f"  crashes            {len(r['crashes'])}")
    print(f"  invariants broken  {len(r['broken'])}")
    print(
        f"  drive: checked {t['frames']:,} = used {t['used']:,} + rejected {t['rejected']:,} + ignored "
        f"{t['ignored']:,} ({'all counted' if counted == t['frames'] else 'NOT all counted'}); error frames "
        f"{t['error_frames']:,}; runs {t['runs']}"
    )


def _print_tail(r: dict) -> None:
    if r["rss_warm_kib"]:
        print(
            f"  RSS {r['rss_warm_kib'] / 1024:.1f} MiB after {WARMUP:,} frames -> {r['rss_end_kib'] / 1024:.1f} "
            f"MiB at the end ({(r['rss_end_kib'] - r['rss_warm_kib']) / 1024:+.2f} MiB)"
        )
    for text in (r["crashes"] + r["broken"])[:5]:
        print("  " + text.strip().replace("\n", "\n  "))
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mode", choices=["lockstep", "realtime", "both"], default="both")
    ap.add_argument("--profile", choices=[*BUILTIN, "all"], default="all")
    args = ap.parse_args(sys.argv[1:])
    modes = ["lockstep", "realtime"] if args.mode == "both" else [args.mode]
    profiles = list(BUILTIN) if args.profile == "all" else [args.profile]
    for profile in profiles:
        for mode in modes:
            r = fuzz_profile(profile, mode, args.frames, args.seed)
            _print_common(f"{profile} {mode}", args.frames, args.seed, r)
            t = r["totals"]
            ended = ", ".join(f"{why} {n}" for why, n in sorted(r["ended"].items(), key=lambda x: -x[1])[:4])
            print(
                f"  runs ended early: {ended or 'none'}; by another drive with our id {t['stopped']:,}; "
                f"faults the master raised (and the harness went on past) {t['master_stops']:,}"
            )
            _print_tail(r)
        if profile != "canhil":
            continue
        for mode in modes:  # canhil with its codec: the stronger invariant, and its master side
            r = fuzz(mode, args.frames, args.seed)
            _print_common(f"canhil (codec) {mode}", args.frames, args.seed, r)
            print(
                f"  master: {r['master_frames']:,} frames = used {r['master_used']:,} + bad {r['master_bad']:,} + "
                f"ignored {r['master_ignored']:,} + stopped on a second drive {r['master_stopped']:,}"
            )
            _print_tail(r)


if __name__ == "__main__":
    main()
