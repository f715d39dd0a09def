"""The identification programme: which experiments run, in which order, for how long, with what input.

Each experiment is one scenario variant whose ``[controller]`` table selects a programme law
(controller.identification.laws); the fit reads the same plan back to know where each plateau, ramp and
step lies in the trace. Timing depends only on the settings and the control period, never on what was
measured, so a recorded bus log can be cut into the same pieces later. Two stages:

1. ``relay`` (torque steps at speeds far above the Stribeck region: inertia, viscous and Coulomb friction)
   and ``breakaway`` (torque ramps at several rates, both directions: break-away force vs rate);
2. ``staircase`` (PI velocity loop on log-spaced speeds in both directions: the static map) and
   ``presliding`` (torques below break-away: bristle stiffness and damping). Stage 2 needs stage 1's
   inertia (the velocity loop's gain) and break-away force (the pre-sliding levels).

The experiments are those of Canudas de Wit et al. (1995), Sec. II-III, and of the survey by
Armstrong-Hélouvry, Dupont & Canudas de Wit (1994), Sec. 2 (experimental friction identification).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from controller.identification.resolution import Quanta
from controller.identification.settings import IdentifySettings

#: share of the torque ceiling one velocity quantum may move the velocity loop's command by: a loop
#: designed for a fine encoder (dead-beat, K = m / dt) turns a coarse velocity field (MIT's 24 mm/s)
#: into torque jumps of tens of newtons
QUANTUM_TORQUE_SHARE = 0.1


@dataclass(frozen=True)
class Plateau:
    start: float  #: s, the reference reaches the speed
    end: float  #: s, the reference leaves it
    speed: float  #: signed


@dataclass(frozen=True)
class Ramp:
    start: float  #: s, the ramp starts from zero torque
    end: float  #: s, latest end (at ramp_limit)
    rate: float  #: signed torque rate


@dataclass(frozen=True)
class Step:
    start: float
    end: float
    force: float


@dataclass
class Experiment:
    name: str
    stage: int
    purpose: str
    duration: float
    law: dict[str, Any]
    plateaus: tuple[Plateau, ...] = ()
    ramps: tuple[Ramp, ...] = ()
    steps: tuple[Step, ...] = ()
    notes: list[str] = field(default_factory=list)


STAGE1 = ("relay", "breakaway")
STAGE2 = ("staircase", "presliding")


@dataclass
class Stage:
    """One scenario variant: its experiments back to back (one process pair, one run on the bus)."""

    name: str
    experiments: list[Experiment]
    offsets: list[int]  #: first control period of each experiment
    periods: int
    dt: float

    @property
    def duration(self) -> float:
        return self.periods * self.dt

    @property
    def law(self) -> dict[str, Any]:
        return {
            "law": "ident_sequence",
            "parts": [e.law for e in self.experiments],
            "offsets": [k * self.dt for k in self.offsets],
        }


def periods(duration: float, dt: float) -> int:
    """Control periods of an experiment (its duration rounded up to whole periods)."""
    return math.ceil(duration / dt - 1e-9)


def stages(experiments: list[Experiment], dt: float) -> list[Stage]:
    """The experiments grouped by stage, each experiment starting on a whole control period."""
    out = []
    for number, names in ((1, STAGE1), (2, STAGE2)):
        parts = [e for e in experiments if e.name in names]
        offsets, k = [], 0
        for e in parts:
            offsets.append(k)
            k += periods(e.duration, dt)
        out.append(Stage(f"stage{number}", parts, offsets, k, dt))
    return out


def staircase_speeds(st: IdentifySettings) -> list[float]:
    """Log-spaced speeds from the fastest to the slowest (both ends included)."""
    lo, hi = st.speeds
    n = max(2, round(math.log10(hi / lo) * st.speeds_per_decade) + 1)
    return [hi * (lo / hi) ** (i / (n - 1)) for i in range(n)]


def relay(st: IdentifySettings, dt: float) -> Experiment:
    n = len(st.step_torques)
    duration = (n + 1) * st.step_duration + st.rest
    law = {
        "law": "ident_relay",
        "torques": list(st.step_torques),
        "speed": st.step_speed,
        "level_duration": st.step_duration,
        **st.safety,
    }
    notes = [
        f"torque ±{u:g} reversed at |v| = {st.step_speed:g}, {st.step_duration:g} s each" for u in st.step_torques
    ] + [f"then brake with ∓{min(st.step_torques):g} to rest"]
    return Experiment("relay", 1, "inertia, viscous and Coulomb friction (fast sliding)", duration, law, notes=notes)


def breakaway(st: IdentifySettings, dt: float) -> Experiment:
    ramps, t = [], 0.0
    for rate in sorted(st.ramp_rates):
        for sign in (1.0, -1.0):
            start = t + st.rest
            end = start + st.ramp_limit / rate
            ramps.append(Ramp(start, end, sign * rate))
            t = end + dt
    duration = t + st.rest
    law = {
        "law": "ident_ramps",
        "starts": [r.start for r in ramps],
        "rates": [r.rate for r in ramps],
        "ramp_limit": st.ramp_limit,
        "breakaway_velocity": st.breakaway_velocity,
        **st.safety,
    }
    notes = [
        f"ramp {r.rate:+g}/s from {r.start:.3f} s up to ±{st.ramp_limit:g} (stops at |v| > {st.breakaway_velocity:g})"
        for r in ramps
    ]
    return Experiment("breakaway", 1, "break-away force vs torque rate", duration, law, ramps=tuple(ramps), notes=notes)


def loop_gain(delay: int) -> float:
    """K dt / m of the velocity loop: the proportional loop on m v' = u with ``delay`` periods of
    transport delay, z^d (z - 1) + g = 0, has a double root at z = d / (d + 1) for g = d^d / (d + 1)^(d + 1):
    1 (dead-beat) without delay, 1/4 with one period, 4/27 with two, 27/256 with three."""
    return float(delay**delay / (delay + 1) ** (delay + 1))


def staircase(
    st: IdentifySettings,
    dt: float,
    inertia: float | None,
    delay: int = 0,
    quanta: Quanta | None = None,
    friction: float | None = None,
) -> Experiment:
    speeds = staircase_speeds(st)
    times, values, plateaus = [0.0], [0.0], []
    t, v_prev = 0.0, 0.0
    for sign in (1.0, -1.0):
        for v in speeds:
            target = sign * v
            t += max(0.02, abs(target - v_prev) / st.accel)
            hold = max(st.plateau_time, st.plateau_travel / v)
            times += [t, t + hold]
            values += [target, target]
            plateaus.append(Plateau(t, t + hold, target))
            t += hold
            v_prev = target
    t += max(0.02, abs(v_prev) / st.accel)
    times.append(t)
    values.append(0.0)
    duration = t + st.rest
    K: float | None = st.velocity_gain
    g = loop_gain(delay)
    if st.velocity_gain <= 0:
        # dead-beat for the identified inertia without delay; with d periods of transport delay in the
        # loop (CiA 402 applies a torque at the next SYNC; realtime adds more) the critically damped gain
        K = g * inertia / dt if inertia is not None else None
    Ti = 2.0 * (delay + 1) ** 2 * dt
    coarse = ""
    if quanta is not None and K is not None and inertia is not None and st.velocity_gain <= 0:
        gain_limit = QUANTUM_TORQUE_SHARE * st.torque_ceiling / quanta.velocity
        if gain_limit < K:
            # a slower, critically damped PI (m s^2 + K s + K / Ti, Ti = 4 m / K): one velocity quantum
            # moves the command by a tenth of the ceiling; the plateaus' means still hold the speed
            K, Ti = gain_limit, 4.0 * inertia / gain_limit
            coarse = f" (limited by the velocity quantum {quanta.velocity:.3g})"
    law = {"law": "ident_staircase", "times": times, "speeds": values, "K": K, "Ti": Ti, **st.safety}
    if friction is not None:
        law["friction"] = friction
    gain = f"K = {K:.4g}" if K is not None else f"K = {'' if delay == 0 else f'{g:.3g} '}inertia / dt (from stage 1)"
    ff = f"{friction:.4g}" if friction is not None else "Coulomb friction (from stage 1)"
    notes = [f"PI velocity loop, {gain}{coarse}, Ti = {Ti:.4g} s, feed-forward {ff} sgn v; accel {st.accel:g}"] + [
        f"plateau {p.speed:+.3g} for {p.end - p.start:.2f} s" for p in plateaus
    ]
    return Experiment(
        "staircase",
        2,
        "static map F_ss(v): Fc, Fs, vs, Stribeck exponent, sigma2",
        duration,
        law,
        plateaus=tuple(plateaus),
        notes=notes,
    )


def feed_forward(coulomb: float, breakaway_force: float) -> float:
    """The staircase's Coulomb feed-forward from stage 1: the relay's Coulomb force, kept within
    [0, smallest break-away force] (a feed-forward above break-away would move a standing axis by itself;
    a poor relay estimate must not push it there)."""
    if not (math.isfinite(coulomb) and math.isfinite(breakaway_force)):
        return 0.0
    return min(max(coulomb, 0.0), breakaway_force)


def presliding_levels(st: IdentifySettings, breakaway_force: float | None) -> list[float] | None:
    if st.presliding_forces:
        return list(st.presliding_forces)
    if breakaway_force is None:
        return None
    return [f * breakaway_force for f in st.presliding_fractions]


def presliding(st: IdentifySettings, dt: float, breakaway_force: float | None) -> Experiment:
    levels = presliding_levels(st, breakaway_force)
    n = len(st.presliding_forces or st.presliding_fractions)
    h = st.presliding_hold
    steps, t = [], st.rest
    for i in range(n):
        f = levels[i] if levels is not None else math.nan
        for force in (f, 0.0, -f, 0.0):
            steps.append(Step(t, t + h, force))
            t += h
    law = {
        "law": "ident_steps",
        "starts": [s.start for s in steps],
        "forces": [s.force for s in steps] if levels is not None else None,
        **st.safety,
    }
    if levels is not None:
        notes = [f"±{f:.4g} for {h:g} s, with {h:g} s at zero after each" for f in levels]
    else:
        notes = [f"±{f:g} × the smallest break-away force (stage 1), {h:g} s each" for f in st.presliding_fractions]
    return Experiment(
        "presliding", 2, "bristle stiffness sigma0 and damping sigma1", t, law, steps=tuple(steps), notes=notes
    )


def plan(
    st: IdentifySettings,
    dt: float,
    inertia: float | None = None,
    breakaway_force: float | None = None,
    delay: int = 0,
    quanta: Quanta | None = None,
    friction: float | None = None,
) -> list[Experiment]:
    """Every experiment in programme order. Stage-2 laws need ``inertia`` and ``breakaway_force``
    (their tables hold None until stage 1 is fitted; timings do not depend on them); ``delay``: periods
    of transport delay the drive protocol adds to the loop (1 for CiA 402's synchronous RPDO); ``quanta``:
    the feedback's resolution on the profile's wire (the velocity loop's gain respects it); ``friction``:
    the staircase's Coulomb feed-forward (stage 1's Coulomb force, see :func:`feed_forward`)."""
    return [
        relay(st, dt),
        breakaway(st, dt),
        staircase(st, dt, inertia, delay, quanta, friction),
        presliding(st, dt, breakaway_force),
    ]


def describe(experiments: list[Experiment], st: IdentifySettings) -> str:
    """The dry-run text: every experiment with its torques, speeds, durations and the total time."""
    lines = [
        f"safety: travel [{st.travel[0]:g}, {st.travel[1]:g}], torque ceiling {st.torque_ceiling:g}, "
        f"abort when x + v * {st.lookahead:g} s leaves the travel or |u| > ceiling"
    ]
    total = 0.0
    for e in experiments:
        total += e.duration
        lines.append(f"stage {e.stage}  {e.name:10s} {e.duration:7.2f} s  {e.purpose}")
        lines += [f"    {n}" for n in e.notes]
    lines.append(f"total: {total:.2f} s in {len(experiments)} experiments, two runs (stage 1, then stage 2)")
    return "\n".join(lines)
