"""Offline benchmark: the rig's offline run against the barest loop of the same physics and control.

The baseline is what the arithmetic costs in plain Python: one function, local floats, no frames, no
traces (only the per-period position kept, to check the trajectory), the same LuGre exp-z step and
symplectic Euler mechanics, the same encoder quantisation, the same wire quantisation of the torque
(the DBC's 1e-6 N scale), the same torque limit and the same discrete PID. It must give the rig's
offline trajectory: that is checked here first (bit for bit), which is also what makes the comparison
fair. Then both run interleaved, several times, in the same process; CPU time (``time.process_time``),
so other load on a shared machine weighs on both alike. Figures only: nothing here passes or fails.
``fused`` is the share of periods the profile's fused offline step ran (hil/wire/profiles/canhil_offline.py;
the rest went through the sides one by one), so a figure says which path it measured.

    python -m bench offline [--repeat N] [--duration S]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from controller.laws.pid import PID
from controller.laws.registry import build_law
from hil.config import Section
from hil.run.offline import run_offline
from hil.scenario import Scenario, load_scenarios
from plant_emulator.friction.lugre import LuGre
from plant_emulator.friction.registry import build_friction

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
TORQUE_SCALE = 1e-06  # dbc/canhil.dbc: Torque_Cmd and Applied_Torque, N per bit
CASES = (  # (label, file, variant, duration [s])
    ("hunting", "control_hunting.toml", "PID", 100.0),
    ("windup Tt=1", "windup.toml", "Tt=1", 80.0),
)


# -- the bare loops: one function each, plain floats ---------------------------------------------------
def bare_hunting(
    cycles: int,
    substeps: int,
    dt: float,
    cpu: float,
    torque_limit: float,
    mass: float,
    sigma0: float,
    sigma1: float,
    sigma2: float,
    Fc: float,
    dF: float,
    vs: float,
    K: float,
    Td: float,
    b: float,
    c: float,
    bi: float,
    r_final: float,
) -> list[float]:
    """PID (derivative from the measured velocity, no anti-windup) on a unit mass with LuGre friction
    (Stribeck exponent 2, constant sigma1); step reference at t = 0. Returns x at each period start."""
    h = dt / substeps
    x = v = z = 0.0
    integral = 0.0
    pending: float | None = None
    r_old = 0.0
    first = True
    xs = []
    for k in range(cycles):
        xs.append(x)
        # encoder: counts, then the master's SI units
        y = math.floor(x * cpu + 0.5) / cpu
        v_meas = round(v * cpu) / cpu
        r = r_final if k * dt >= 0.0 else 0.0
        if pending is not None:
            integral = integral + pending
        if first:
            r_old, first = r, False
        P = K * (b * r - y)
        D = K * Td * (c * (r - r_old) / dt - v_meas)
        u = P + integral + D + 0.0
        e = r - y
        pending = bi * (e if e != 0.0 else 0.0)
        r_old = r
        # the wire's torque resolution, then the drive's limit
        u = round(u / TORQUE_SCALE) * TORQUE_SCALE + 0
        tau = torque_limit if u > torque_limit else -torque_limit if u < -torque_limit else u
        f_ext = tau + 0.0 + 0.0
        for _ in range(substeps):
            speed = v if v >= 0.0 else -v
            rr = speed / vs
            g = Fc + dF * math.exp(-(rr * rr))
            ah = sigma0 * speed / g * h
            zss = g / sigma0 if v >= 0.0 else -g / sigma0
            z1 = z - (zss - z) * math.expm1(-ah) if ah > 0.0 else z + h * v
            zdot = (z1 - z) / h
            F = sigma0 * z1 + sigma1 * zdot + sigma2 * v
            z = z1
            v = v + h * (f_ext - F) / mass
            x += h * v
    return xs


def bare_windup(
    cycles: int,
    substeps: int,
    dt: float,
    cpu: float,
    torque_limit: float,
    mass: float,
    K: float,
    b: float,
    c: float,
    ad: float,
    bd: float,
    bi: float,
    ao: float,
    r_final: float,
) -> list[float]:
    """PID (filtered derivative, tracking anti-windup fed the torque the drive reports) on a
    frictionless mass; step reference at t = 0. Returns x at each period start."""
    h = dt / substeps
    x = v = 0.0
    integral = D = 0.0
    pending = False
    inc = v_prev = 0.0
    r_old = y_old = 0.0
    first = True
    applied = 0.0  # over the previous period, as the drive reports it
    xs = []
    for k in range(cycles):
        xs.append(x)
        y = math.floor(x * cpu + 0.5) / cpu
        reported = round(applied / TORQUE_SCALE) * TORQUE_SCALE + 0
        r = r_final if k * dt >= 0.0 else 0.0
        if pending:
            integral = integral + inc + ao * (reported - v_prev)
        if first:
            r_old, y_old, first = r, y, False
        P = K * (b * r - y)
        D = ad * D + bd * ((c * r - y) - (c * r_old - y_old))
        u = P + integral + D + 0.0
        e = r - y
        inc, v_prev, pending = bi * e, u, True
        r_old, y_old = r, y
        u = round(u / TORQUE_SCALE) * TORQUE_SCALE + 0
        applied = torque_limit if u > torque_limit else -torque_limit if u < -torque_limit else u
        f_ext = applied + 0.0 + 0.0
        for _ in range(substeps):
            v = v + h * f_ext / mass
            x += h * v
    return xs


# -- the same experiments' parameters, read from the scenarios -------------------------------------
def _law(scn: Scenario) -> PID:
    law = build_law(Section(scn.controller, "controller"), scn.dt)
    assert isinstance(law, PID), f"{scn.label}: the bare loop is a PID, the scenario's law is {law.name}"
    return law


def _step_final(scn: Scenario) -> float:
    ref = scn.reference
    assert ref.get("kind") == "step" and ref.get("t0", 0.0) == 0.0 and ref.get("initial", 0.0) == 0.0, ref
    return 0.0 + float(ref.get("amplitude", 1.0))


def _common(scn: Scenario) -> dict[str, Any]:
    return dict(
        cycles=scn.cycles,
        substeps=scn.substeps,
        dt=scn.dt,
        cpu=scn.drive.encoder_counts_per_unit,
        torque_limit=scn.drive.torque_limit,
        mass=scn.mechanics.inertia,
    )


def hunting_args(scn: Scenario) -> dict[str, Any]:
    fr = build_friction(Section(scn.friction, "plant.friction"))
    assert isinstance(fr, LuGre) and fr.params.d == 2.0 and fr.params.vd == 0.0, scn.friction
    law = _law(scn)
    assert law.derivative == "velocity" and law.antiwindup == "none" and law.eta == 0.0 and law.u_ff == 0.0
    p = fr.params
    return dict(
        _common(scn),
        sigma0=p.sigma0,
        sigma1=p.sigma1,
        sigma2=p.sigma2,
        Fc=p.Fc,
        dF=p.Fs - p.Fc,
        vs=p.vs,
        K=law.K,
        Td=law.Td,
        b=law.b,
        c=law.c,
        bi=law.bi,
        r_final=_step_final(scn),
    )


def windup_args(scn: Scenario) -> dict[str, Any]:
    assert scn.friction.get("model") == "none", scn.friction
    law = _law(scn)
    assert law.derivative == "filter" and law.antiwindup == "tracking" and law.source == "applied"
    assert law.eta == 0.0 and law.u_ff == 0.0 and math.isinf(law.u_min) and math.isinf(law.u_max)
    return dict(
        _common(scn), K=law.K, b=law.b, c=law.c, ad=law.ad, bd=law.bd, bi=law.bi, ao=law.ao, r_final=_step_final(scn)
    )


BARE: dict[str, tuple[Callable[..., list[float]], Callable[[Scenario], dict[str, Any]]]] = {
    "hunting": (bare_hunting, hunting_args),
    "windup Tt=1": (bare_windup, windup_args),
}


def cpu_seconds(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def compare(label: str, scn: Scenario, repeat: int) -> dict[str, float]:
    bare, make_args = BARE[label]
    kwargs = make_args(scn)
    xs = bare(**kwargs)
    rig = run_offline(scn)  # also the warm-up: imports, DBC load, codec compilation
    fused = rig.fused_cycles / scn.cycles
    x_rig = rig.plant.trace.column("x")
    n_diff = sum(1 for a, b in zip(xs, x_rig, strict=True) if a != b)
    worst = max(abs(a - b) for a, b in zip(xs, x_rig, strict=True))
    one_period = replace(scn, duration=1.0 / scn.rate_hz)
    t_bare, t_rig, t_setup = [], [], []
    for _ in range(repeat):  # interleaved: a load spike hits both
        t_bare.append(cpu_seconds(lambda: bare(**kwargs)))
        t_rig.append(cpu_seconds(lambda: run_offline(scn)))
        t_setup.append(cpu_seconds(lambda: run_offline(one_period)))
    ratios = [r / b for r, b in zip(t_rig, t_bare, strict=True)]
    return dict(
        cycles=scn.cycles,
        substeps=scn.cycles * scn.substeps,
        bare=min(t_bare),
        rig=min(t_rig),
        setup=min(t_setup),
        ratio=statistics.median(ratios),
        ratio_min=min(ratios),
        ratio_max=max(ratios),
        n_diff=n_diff,
        worst=worst,
        fused=fused,
    )


def figures(repeat: int = 5, duration: float | None = None) -> dict[str, dict[str, float]]:
    """Every case's figures (CPU seconds, ratio, trajectory check), for ``python -m bench rig`` to fold in."""
    out = {}
    for label, file, variant, default in CASES:
        (scn,) = load_scenarios(SCENARIOS / file, [variant])
        out[label] = compare(label, replace(scn, duration=duration or default), repeat)
    return out


def report(results: dict[str, dict[str, float]], repeat: int) -> None:
    load = os.getloadavg()
    print(
        f"offline vs the bare loop of the same physics and PID, CPU time, best of {repeat} (interleaved); "
        f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs"
    )
    print("  rig = run_offline as `hil run --mode offline` calls it; setup = its run of one period (DBC, traces)")
    print(
        f"  {'case':<13}{'cycles':>8}{'bare [s]':>10}{'rig [s]':>10}{'rig/bare':>10}{'(min..max)':>14}"
        f"{'setup [s]':>11}{'rig cycles/s':>14}{'substeps/s':>12}{'fused':>7}  trajectory"
    )
    for label, r in results.items():
        same = "bit for bit" if r["n_diff"] == 0 else f"{r['n_diff']:.0f} periods differ, max |dx| {r['worst']:.3g}"
        spread = f"({r['ratio_min']:.2f}..{r['ratio_max']:.2f})"
        print(
            f"  {label:<13}{r['cycles']:>8.0f}{r['bare']:>10.3f}{r['rig']:>10.3f}{r['ratio']:>10.2f}"
            f"{spread:>14}{r['setup']:>11.3f}{r['cycles'] / r['rig']:>14.0f}"
            f"{r['substeps'] / r['rig']:>12.0f}{r['fused']:>7.0%}  {same}"
        )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench offline")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved repetitions of each (default 5)")
    ap.add_argument("--duration", type=float, help="simulated seconds of every case (default: hunting 100, windup 80)")
    args = ap.parse_args(argv)
    report(figures(args.repeat, args.duration), args.repeat)


if __name__ == "__main__":
    main()
