"""The realtime knobs, one at a time, on the echo pair and on the rig as users run it (interleaved).

Each round runs every knob setting once (the echo pair, then the rig with the recording and the bus
log), so a burst of load on a shared machine spreads over all settings alike; the table gives the
median over the rounds and the spread (min-max) of each figure. What the figures said is written up
in docs/realtime.md.

python -m bench knobs [--seconds 15] [--rounds 3] [--only NAME,...]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path

from bench.bench_rig import SCENARIO, load, machine, rig_run
from bench.echo_pair import private_bus, run_pair
from hil.process.realtime import Knobs


@dataclass(frozen=True)
class Setting:
    name: str
    knobs: Knobs
    pair_cpu: str = ""  # the echo pair's roles are master/echo
    wait: str = "sleep"  # the master's deadline wait (scenario [realtime] wait)
    poll_us: float = 0.0  # the echo pair's master polls the socket this long before sleeping


SETTINGS = [
    Setting("baseline", Knobs()),
    Setting("rt-priority 50", Knobs(rt_priority=50)),
    Setting("cpu pinned (ctrl 0, plant 1)", Knobs(cpu="controller=0,plant=1"), "master=0,echo=1"),
    Setting("cpu pinned + log on 0", Knobs(cpu="controller=0,plant=1,log=0"), "master=0,echo=1,log=0"),
    Setting("gc freeze", Knobs(gc="freeze")),
    Setting("gc off in loop", Knobs(gc="off")),
    Setting("hybrid wait (spin 200 µs)", Knobs(), wait="hybrid"),
    Setting("poll socket 300 µs (pair)", Knobs(), poll_us=300.0),
    Setting("GIL switch 200 µs", Knobs(switch_us=200)),
    Setting("rt-priority 50 + GIL 200 µs", Knobs(rt_priority=50, switch_us=200)),
]


def _scenario(folder: Path, wait: str) -> Path:
    """bench_1khz with its [realtime] wait set (the scenario key is the rig's only wait option)."""
    if wait == "sleep":
        return SCENARIO
    path = folder / f"bench_1khz_{wait}.toml"
    path.write_text(SCENARIO.read_text() + f'\n[realtime]\nwait = "{wait}"\n')
    return path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench knobs", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", default="", help="comma-separated setting names (substring match)")
    ap.add_argument("--no-rig", action="store_true", help="the echo pair only")
    args = ap.parse_args(argv)
    chosen = [s for s in SETTINGS if not args.only or any(w in s.name for w in args.only.split(","))]
    print("== realtime knobs ==")
    print(f"machine: {machine()}")
    figs: dict[str, list[tuple[float, ...]]] = {s.name: [] for s in chosen}
    with tempfile.TemporaryDirectory(prefix="canhil-knobs-") as tmp:
        base = Path(tmp)
        for rnd in range(args.rounds):
            print(f"round {rnd + 1}/{args.rounds} (load {load()})", flush=True)
            for s in chosen:
                pk = Knobs(s.knobs.rt_priority, s.pair_cpu, s.knobs.gc, s.knobs.switch_us)
                p = run_pair(args.seconds, 1000.0, private_bus(), pk, wait=s.wait, poll_us=s.poll_us)
                row: tuple[float, ...] = (
                    p.overruns,
                    p.rtt_us.get("p50", float("nan")),
                    p.rtt_us.get("p99", float("nan")),
                )
                if not args.no_rig and not s.poll_us:
                    r = rig_run(
                        s.name,
                        "realtime",
                        args.seconds,
                        private_bus(),
                        base / f"{rnd}-{len(figs[s.name])}-{s.name.split()[0]}",
                        s.knobs,
                        recording=True,
                        bus_log=True,
                        scenario=_scenario(base, s.wait),
                    )
                    row += (r.overruns, r.rtt_p50, r.rtt_p99)
                else:
                    row += (float("nan"),) * 3
                figs[s.name].append(row)
                print(f"  {s.name:30s} " + " ".join(f"{x:7.0f}" for x in row), flush=True)
    print(f"\nmedian [min-max] over {args.rounds} round(s) of {args.seconds:g} s at 1 kHz; load now {load()}")
    heads = ("pair overruns", "pair p50", "pair p99", "rig overruns", "rig p50", "rig p99")
    print(f"  {'setting':30s} " + " ".join(f"{h:>20s}" for h in heads))
    for name, rows in figs.items():
        cells = []
        for col in zip(*rows, strict=True):
            ok = [x for x in col if x == x]
            cells.append(
                f"{statistics.median(ok):7.0f} [{min(ok):.0f}-{max(ok):.0f}]".rjust(20) if ok else "-".rjust(20)
            )
        print(f"  {name:30s} " + " ".join(cells))


if __name__ == "__main__":
    main()
