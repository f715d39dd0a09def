"""Programme laws: the experiments of an identification as control laws (pure, one call per period).

Every programme law enforces the safety envelope of the ``[identify]`` table itself, each period, before
its command leaves: when the measured position, or where it would be ``lookahead`` seconds on at the
measured velocity, lies outside ``travel``, or when the law would command more than ``torque_ceiling``,
the experiment is aborted and the command is zero from then on (latched; ``aborted`` is logged as
1 = travel, 2 = torque). The drive's own watchdog and the controller process's stop on lost feedback come
on top.

    ident_relay      torque ±U reversed whenever |v| passes ``speed`` (several U, then brake to rest)
    ident_ramps      torque ramps u = rate (t - start) until |v| > breakaway_velocity or |u| > ramp_limit
    ident_staircase  PI velocity loop (feedback = measured velocity) on a piecewise-linear speed reference,
                     with a Coulomb feed-forward
    ident_steps      piecewise-constant torque (pre-sliding steps)
    ident_sequence   several of these back to back (one stage of the programme in one run)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import replace

from controller.laws.base import ControlLaw, Measurement
from controller.laws.pid import PID
from controller.reference import piecewise
from hil.config import ConfigError, Section

NOT_ABORTED, ABORT_TRAVEL, ABORT_TORQUE = 0, 1, 2


class ProgrammeLaw(ControlLaw):
    """The safety envelope around an experiment's ``command``."""

    def __init__(self, dt: float, travel: tuple[float, float], torque_ceiling: float, lookahead: float) -> None:
        super().__init__(dt)
        if not travel[0] < travel[1]:
            raise ValueError(f"travel: expected [lo, hi] with lo < hi, got {list(travel)!r}")
        if not torque_ceiling > 0:
            raise ValueError(f"torque_ceiling: must be > 0, got {torque_ceiling!r}")
        self.travel, self.ceiling, self.lookahead = travel, torque_ceiling, lookahead

    def reset(self) -> None:
        self.aborted = NOT_ABORTED
        self.u = 0.0

    def command(self, meas: Measurement) -> float:
        raise NotImplementedError

    def update(self, reference: float, meas: Measurement) -> float:
        if self.aborted:
            self.u = 0.0
            return 0.0
        lo, hi = self.travel
        ahead = meas.position + meas.velocity * self.lookahead
        if not (lo <= meas.position <= hi and lo <= ahead <= hi):
            self.aborted, self.u = ABORT_TRAVEL, 0.0
            return 0.0
        u = self.command(meas)
        if not abs(u) <= self.ceiling:  # NaN aborts too
            self.aborted, self.u = ABORT_TORQUE, 0.0
            return 0.0
        self.u = u
        return u

    def signals(self) -> dict[str, float]:
        return {"u": self.u, "aborted": float(self.aborted)}


class Relay(ProgrammeLaw):
    """Torque steps that keep the axis sliding fast: +U until v > speed, then -U until v < -speed, ...
    for ``level_duration`` per level; then brake with the smallest level until the velocity changes sign."""

    name = "ident_relay"

    def __init__(self, dt: float, torques: list[float], speed: float, level_duration: float, **safety) -> None:
        super().__init__(dt, **safety)
        if not torques or not all(u > 0 for u in torques):
            raise ValueError(f"torques: expected positive levels, got {torques!r}")
        self.torques, self.speed, self.level_duration = list(torques), speed, level_duration
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.direction = 1.0
        self.brake: float | None = None

    def command(self, meas: Measurement) -> float:
        level = int(meas.t / self.level_duration + 1e-9)
        v = meas.velocity
        if level < len(self.torques):
            if self.direction > 0 and v > self.speed:
                self.direction = -1.0
            elif self.direction < 0 and v < -self.speed:
                self.direction = 1.0
            return self.direction * self.torques[level]
        if self.brake is None:
            self.brake = -math.copysign(1.0, v) if v != 0.0 else 0.0
        if self.brake == 0.0 or v * self.brake >= 0.0:
            self.brake = 0.0  # stopped (or reversed): zero torque for good
            return 0.0
        return self.brake * min(self.torques)


class Ramps(ProgrammeLaw):
    """Torque ramps from zero, one per slot; a ramp ends (zero torque) at break-away or at ramp_limit.
    ``breakaway`` logs the torque applied when |v| first exceeded breakaway_velocity in the current ramp."""

    name = "ident_ramps"

    def __init__(
        self, dt: float, starts: list[float], rates: list[float], ramp_limit: float, breakaway_velocity: float, **safety
    ) -> None:
        super().__init__(dt, **safety)
        if len(starts) != len(rates) or not starts:
            raise ValueError(f"rates: expected one rate per start ({len(starts)}), got {len(rates)}")
        self.starts, self.rates = list(starts), list(rates)
        self.ramp_limit, self.v_break = ramp_limit, breakaway_velocity
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.slot = -1
        self.done = True
        self.breakaway = math.nan
        self.previous = 0.0

    def command(self, meas: Measurement) -> float:
        t = meas.t + 1e-9
        while self.slot + 1 < len(self.starts) and t >= self.starts[self.slot + 1]:
            self.slot += 1
            self.done, self.previous, self.breakaway = False, 0.0, math.nan
        if self.slot < 0 or self.done:
            return 0.0
        if abs(meas.velocity) > self.v_break:
            self.done, self.breakaway = True, self.previous  # the torque that was acting
            return 0.0
        u = self.rates[self.slot] * (meas.t - self.starts[self.slot])
        if abs(u) > self.ramp_limit:
            self.done = True
            return 0.0
        self.previous = u
        return u

    def signals(self) -> dict[str, float]:
        return {**super().signals(), "slot": float(self.slot), "breakaway": self.breakaway}


class Staircase(ProgrammeLaw):
    """PI velocity loop on a piecewise-linear speed reference (times, speeds); zero after the last time.

    ``friction``: a Coulomb feed-forward, friction * sgn(target). Without it the integrator alone has to
    wind from one direction's friction through to the other's break-away force when the reference
    reverses; a loop slowed for a delay (realtime: Ti of 0.2 to 0.3 s at 100 Hz) or a coarse velocity
    quantum needed seconds for that and left the second direction stuck. The plateaus' mean force is the
    friction whatever the feed-forward (the mean acceleration is zero there)."""

    name = "ident_staircase"

    def __init__(
        self, dt: float, times: list[float], speeds: list[float], K: float, Ti: float, friction: float = 0.0, **safety
    ) -> None:
        super().__init__(dt, **safety)
        self.reference = piecewise(times, speeds)
        self.end = times[-1]
        self.pi = PID(dt, K, Ti, feedback="velocity")
        self.friction = friction
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.pi.reset()
        self.target = 0.0

    def command(self, meas: Measurement) -> float:
        if meas.t > self.end:
            return 0.0
        self.target = self.reference(meas.t)
        return self.pi.update(self.target, meas) + self.friction * ((self.target > 0) - (self.target < 0))

    def signals(self) -> dict[str, float]:
        return {**super().signals(), "target": self.target}


class Steps(ProgrammeLaw):
    """Piecewise-constant torque: forces[i] from starts[i] on (zero before the first start)."""

    name = "ident_steps"

    def __init__(self, dt: float, starts: list[float], forces: list[float], **safety) -> None:
        super().__init__(dt, **safety)
        if len(starts) != len(forces) or not starts:
            raise ValueError(f"forces: expected one force per start ({len(starts)}), got {len(forces)}")
        self.starts, self.forces = list(starts), list(forces)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.slot = -1

    def command(self, meas: Measurement) -> float:
        t = meas.t + 1e-9
        while self.slot + 1 < len(self.starts) and t >= self.starts[self.slot + 1]:
            self.slot += 1
        return 0.0 if self.slot < 0 else self.forces[self.slot]

    def signals(self) -> dict[str, float]:
        return {**super().signals(), "slot": float(self.slot)}


def _safety(s: Section) -> dict:
    travel = s.numbers("travel", length=2)
    s.check(travel[0] < travel[1], "travel", f"expected [lo, hi] with lo < hi, got {travel!r}")
    return {
        "travel": (travel[0], travel[1]),
        "torque_ceiling": s.number("torque_ceiling", min=0, min_exclusive=True),
        "lookahead": s.number("lookahead", 0.05, min=0),
    }


def _build(s: Section, make: Callable[[], ControlLaw]) -> ControlLaw:
    try:
        return make()
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(f"{s.path}.{err}") from err


def relay_from_section(s: Section, dt: float) -> ControlLaw:
    kw = dict(
        torques=s.numbers("torques", min_length=1),
        speed=s.number("speed", min=0, min_exclusive=True),
        level_duration=s.number("level_duration", min=0, min_exclusive=True),
        **_safety(s),
    )
    return _build(s, lambda: Relay(dt, **kw))


def ramps_from_section(s: Section, dt: float) -> ControlLaw:
    starts = s.numbers("starts", min_length=1)
    kw = dict(
        starts=starts,
        rates=s.numbers("rates", length=len(starts)),
        ramp_limit=s.number("ramp_limit", min=0, min_exclusive=True),
        breakaway_velocity=s.number("breakaway_velocity", min=0, min_exclusive=True),
        **_safety(s),
    )
    return _build(s, lambda: Ramps(dt, **kw))


def staircase_from_section(s: Section, dt: float) -> ControlLaw:
    times = s.numbers("times", min_length=2)
    s.check(all(b > a for a, b in itertools.pairwise(times)), "times", "must be strictly increasing")
    kw = dict(
        times=times,
        speeds=s.numbers("speeds", length=len(times)),
        K=s.number("K", min=0, min_exclusive=True),
        Ti=s.number("Ti", min=0, min_exclusive=True),
        friction=s.number("friction", 0.0, min=0),
        **_safety(s),
    )
    return _build(s, lambda: Staircase(dt, **kw))


def steps_from_section(s: Section, dt: float) -> ControlLaw:
    starts = s.numbers("starts", min_length=1)
    kw = dict(starts=starts, forces=s.numbers("forces", length=len(starts)), **_safety(s))
    return _build(s, lambda: Steps(dt, **kw))


#: law name -> builder; merged into controller.laws.registry.LAWS
PROGRAMME_LAWS: dict[str, Callable[[Section, float], ControlLaw]] = {
    Relay.name: relay_from_section,
    Ramps.name: ramps_from_section,
    Staircase.name: staircase_from_section,
    Steps.name: steps_from_section,
}


class Sequence(ControlLaw):
    """Programme laws back to back: part i runs from offsets[i] on, seeing time from its own start.
    An abort of any part ends the whole sequence at zero torque."""

    name = "ident_sequence"

    def __init__(self, dt: float, parts: list[ProgrammeLaw], offsets: list[float]) -> None:
        super().__init__(dt)
        if len(parts) != len(offsets) or not parts:
            raise ValueError(f"offsets: expected one offset per part ({len(parts)}), got {len(offsets)}")
        if any(b <= a for a, b in itertools.pairwise(offsets)):
            raise ValueError(f"offsets: must be strictly increasing, got {offsets!r}")
        self.parts, self.offsets = parts, list(offsets)
        self.reset()

    def reset(self) -> None:
        for p in self.parts:
            p.reset()
        self.index = 0
        self.aborted = NOT_ABORTED
        self.u = 0.0

    def update(self, reference: float, meas: Measurement) -> float:
        if self.aborted:
            self.u = 0.0
            return 0.0
        while self.index + 1 < len(self.parts) and meas.t + 1e-9 >= self.offsets[self.index + 1]:
            self.index += 1
        part = self.parts[self.index]
        self.u = part.update(reference, replace(meas, t=meas.t - self.offsets[self.index]))
        self.aborted = part.aborted
        return self.u

    def signals(self) -> dict[str, float]:
        return {"u": self.u, "aborted": float(self.aborted), "part": float(self.index)}


def sequence_from_section(s: Section, dt: float) -> ControlLaw:
    raw = s.raw("parts")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{s.key('parts')}: expected a list of programme-law tables, got {raw!r}")
    parts: list[ProgrammeLaw] = []
    for i, item in enumerate(raw):
        sub = Section(item, f"{s.key('parts')}[{i}]")
        name = sub.choice("law", sorted(PROGRAMME_LAWS.keys() - {Sequence.name}))
        law = PROGRAMME_LAWS[name](sub, dt)
        assert isinstance(law, ProgrammeLaw)
        sub.done()
        parts.append(law)
    offsets = s.numbers("offsets", length=len(parts))
    return _build(s, lambda: Sequence(dt, parts, offsets))


PROGRAMME_LAWS[Sequence.name] = sequence_from_section
