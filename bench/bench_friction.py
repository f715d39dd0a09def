"""Friction-model benchmark: scalar and batched step rates, and stick-slip accuracy against Radau.

Run: ``python -m bench.bench_friction`` (also called from ``python -m bench``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from plant_emulator.friction import (
    BATCH_FRICTION_MODELS,
    FRICTION_MODELS,
    LuGre,
    LuGreParams,
    build_batch_friction,
    make_friction,
)
from plant_emulator.friction.experiments import simulate_spring_pull, slip_onsets
from plant_emulator.friction.reference import (
    lugre_spring_pull_explicit_euler,
    lugre_spring_pull_reference,
)

SCALAR_STEPS = 20_000
BATCH_N = 1000
BATCH_STEPS = 300
DT = 1e-3


def scalar_rate(name: str) -> float:
    """Steps per second of one scalar model under a sinusoidal push (stick and slip phases)."""
    model = make_friction(name)
    forces = [2.0 * math.sin(2 * math.pi * k * DT) for k in range(SCALAR_STEPS)]
    v = 0.0
    step = model.step
    t0 = time.perf_counter()
    for f in forces:
        v, _ = step(v, f, 1.0, DT)
    return SCALAR_STEPS / (time.perf_counter() - t0)


def batch_rate(name: str) -> float:
    """Element-steps per second of the batched model over N = BATCH_N parameter sets."""
    model = build_batch_friction(name, {}, BATCH_N)
    phase = np.linspace(0, 2 * math.pi, BATCH_N)
    v = np.zeros(BATCH_N)
    t0 = time.perf_counter()
    for k in range(BATCH_STEPS):
        v, _ = model.step(v, 2.0 * np.sin(2 * math.pi * k * DT + phase), 1.0, DT)
    return BATCH_N * BATCH_STEPS / (time.perf_counter() - t0)


def print_rates() -> None:
    print(f"friction step rates (dt = {DT:g} s; batch N = {BATCH_N})")
    print(f"{'model':<18}{'scalar steps/s':>16}{'us/step':>10}{'batch elem-steps/s':>21}")
    for name in FRICTION_MODELS:
        r = scalar_rate(name)
        b = f"{batch_rate(name):>21.3g}" if name in BATCH_FRICTION_MODELS else f"{'-':>21}"
        print(f"{name:<18}{r:>16.3g}{1e6 / r:>10.2f}{b}")


def print_accuracy(t_end: float = 20.0) -> None:
    p = LuGreParams()
    t_grid = np.arange(round(t_end / 1e-3) + 1) * 1e-3
    t0 = time.perf_counter()
    ref = lugre_spring_pull_reference(p, t_grid)
    t_ref = time.perf_counter() - t0
    on_ref = slip_onsets(ref["t"], ref["v"], 0.01)
    print(f"\nstick-slip, LuGre standard set, m = 1, k = 2, dy/dt = 0.1, {t_end:g} s")
    print(f"{'method':<28}{'max|x - x_ref| [m]':>20}{'max slip-time err [s]':>23}{'wall [s]':>10}")
    print(
        f"{'scipy Radau rtol 1e-9':<28}{'(reference)':>20}{'-':>23}{t_ref:>10.3f}"
        f"   ({int(ref['nfev'])} rhs evaluations)"
    )
    for dt in (1e-3, 1e-4):
        t0 = time.perf_counter()
        tr = simulate_spring_pull(LuGre(p), dt=dt, t_end=t_end)
        wall = time.perf_counter() - t0
        stride = round(1e-3 / dt)
        err_x = float(np.max(np.abs(tr.x[::stride] - ref["x"])))
        on = slip_onsets(tr.t, tr.v, 0.01)
        err_t = float(np.max(np.abs(on - on_ref))) if len(on) == len(on_ref) else math.nan
        print(f"{f'exp-z, {1 / dt:g} Hz':<28}{err_x:>20.3g}{err_t:>23.3g}{wall:>10.3f}")
    for dt in (1e-3, 3e-5):
        t0 = time.perf_counter()
        x = lugre_spring_pull_explicit_euler(p, dt=dt, t_end=t_end)
        wall = time.perf_counter() - t0
        xe = np.interp(t_grid, np.arange(len(x)) * dt, x)  # nan propagates if it diverged
        err_x = float(np.max(np.abs(xe - ref["x"]))) if np.all(np.isfinite(xe)) else math.inf
        label = "diverged" if not math.isfinite(err_x) else f"{err_x:.3g}"
        print(f"{f'explicit Euler, {1 / dt:g} Hz':<28}{label:>20}{'-':>23}{wall:>10.3f}")


def main() -> None:
    print_rates()
    print_accuracy()


if __name__ == "__main__":
    main()
