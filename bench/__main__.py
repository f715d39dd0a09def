"""``python -m bench`` (or ``./dev bench``): every benchmark of the project, figures only.

    python -m bench            rig (realtime 1 kHz, lockstep, offline), bus, friction models
    python -m bench rig|bus|friction|sweep [ARGS]   one of them
"""

from __future__ import annotations

import importlib
import sys

SUITES = {"rig": "bench.bench_rig", "bus": "bench.bench_bus", "friction": "bench.bench_friction",
          "sweep": "bench.bench_sweep"}


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    names = [argv[0]] if argv and argv[0] in SUITES else list(SUITES)
    rest = argv[1:] if argv and argv[0] in SUITES else []
    for name in names:
        mod = importlib.import_module(SUITES[name])
        print(f"\n######## {name} ########", flush=True)
        sys.argv = [SUITES[name], *rest]  # each suite parses its own arguments
        mod.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
