"""``python -m bench`` (or ``./dev bench``): every benchmark of the project, figures only.

python -m bench            rig (beside the echo pair: realtime 1 kHz 60 s, lockstep), offline, bus, friction
python -m bench rig|offline|bus|friction|sweep [ARGS]   one of them
python -m bench offline [--repeat N]      offline runs against the bare loop of the same physics and PID
python -m bench startup [--baseline]      ./dev demo's wall time per phase, imports per process (named only)
python -m bench recording [--reps N]      lockstep with the recording on/off, recording size (idem)
python -m bench knobs --seconds 15 --rounds 3  realtime knobs one at a time, pair and rig (idem)
python -m bench soak --minutes N          long realtime run: memory, losses, overruns (not in the default set)
python -m bench fuzz --frames N           random frames into the drive: crashes, counts, memory (idem)
python -m bench supervision --trials 20   kill -9 / repeated Ctrl-C trials (idem)
python -m bench buslog --seconds 60       bus.log order and losses, realtime 1 kHz with logging on (idem)
python -m bench lockstep [--duration S]   CPU time per lockstep cycle of every process and thread (idem)
"""

from __future__ import annotations

import importlib
import sys

SUITES = {
    "rig": "bench.bench_rig",
    "offline": "bench.bench_offline",
    "bus": "bench.bench_bus",
    "friction": "bench.bench_friction",
    "sweep": "bench.bench_sweep",
}
# long runs: only when named
EXTRA = {
    "startup": "bench.bench_startup",
    "recording": "bench.bench_recording",
    "knobs": "bench.bench_knobs",
    "soak": "bench.bench_soak",
    "fuzz": "bench.bench_fuzz",
    "supervision": "bench.bench_supervision",
    "buslog": "bench.bench_buslog",
    "lockstep": "bench.bench_lockstep",
}


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    every = {**SUITES, **EXTRA}
    names = [argv[0]] if argv and argv[0] in every else list(SUITES)
    rest = argv[1:] if argv and argv[0] in every else []
    for name in names:
        mod = importlib.import_module(every[name])
        print(f"\n######## {name} ########", flush=True)
        sys.argv = [every[name], *rest]  # each suite parses its own arguments
        mod.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
