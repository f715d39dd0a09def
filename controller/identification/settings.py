"""The ``[identify]`` table of a scenario: the safety envelope and the shape of the programme.

Keys (units of the scenario: m, m/s, N for a linear axis; rad, rad/s, Nm for a rotary one)::

    travel = [lo, hi]          positions the axis may occupy (absolute, as the encoder reports them)
    torque_ceiling             |command| above this aborts the experiment to zero torque
    lookahead = 0.05           s: abort when x + v * lookahead would leave the travel
    rest = 0.2                 s of zero torque between experiments' parts (the contact relaxes)
    # inertia: velocity relay (torque steps)
    step_torques               torque levels of the relay, e.g. [2.0, 4.0]
    step_speed                 the relay reverses the torque when |v| passes this speed
    step_duration = 0.5        s per torque level
    # static map: velocity staircase under a PI velocity loop
    speeds = [v_min, v_max]    slowest and fastest plateau (log-spaced, both directions)
    speeds_per_decade = 3
    plateau_time = 0.3         s, shortest plateau
    plateau_travel = 1e-4      each plateau lasts at least this travel (the contact needs a few
                               bristle lengths Fs/sigma0 to reach steady sliding)
    accel = 1.0                acceleration of the staircase reference between plateaus
    velocity_gain = 0          K of the PI velocity loop; 0: inertia / dt from the relay (dead-beat)
    # break-away: torque ramps
    ramp_rates = [2, 8, 32]    torque rates (each in both directions)
    ramp_limit                 the ramp stops here if the axis has not broken away
    breakaway_velocity = 1e-3  the axis counts as sliding above this speed
    # pre-sliding: small torques, +F, 0, -F, 0 for each level
    presliding_fractions = [0.2, 0.4, 0.6]   of the smallest break-away force measured
    presliding_forces = []     explicit levels instead (then the fractions are not used)
    presliding_hold = 0.1      s per step
    # realtime
    max_missing = 0.25         share of samples (missed periods) up to which an experiment is still fitted
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hil.config import ConfigError, Section


@dataclass(frozen=True)
class IdentifySettings:
    travel: tuple[float, float]
    torque_ceiling: float
    step_torques: tuple[float, ...]
    step_speed: float
    speeds: tuple[float, float]
    ramp_limit: float
    lookahead: float = 0.05
    rest: float = 0.2
    step_duration: float = 0.5
    speeds_per_decade: int = 3
    plateau_time: float = 0.3
    plateau_travel: float = 1e-4
    accel: float = 1.0
    velocity_gain: float = 0.0
    ramp_rates: tuple[float, ...] = (2.0, 8.0, 32.0)
    breakaway_velocity: float = 1e-3
    presliding_fractions: tuple[float, ...] = (0.2, 0.4, 0.6)
    presliding_forces: tuple[float, ...] = ()
    presliding_hold: float = 0.1
    max_missing: float = 0.25

    @property
    def safety(self) -> dict[str, Any]:
        """The keys every programme law checks each period."""
        return {"travel": list(self.travel), "torque_ceiling": self.torque_ceiling, "lookahead": self.lookahead}


def _positive_list(s: Section, name: str, default: Any = None, *, min_length: int = 1) -> tuple[float, ...]:
    values = (
        s.numbers(name, default, min_length=min_length)
        if default is not None
        else s.numbers(name, min_length=min_length)
    )
    for i, v in enumerate(values):
        if not v > 0:
            raise ConfigError(f"{s.key(name)}[{i}]: must be > 0, got {v!r}")
    return tuple(values)


def read_settings(table: Any, where: str = "identify") -> IdentifySettings:
    """Validate an ``[identify]`` table; every error names the dotted key and the value."""
    if table is None:
        raise ConfigError(
            f"{where}: the scenario has no [identify] table (travel, torque_ceiling, ... "
            "are required before anything moves)"
        )
    s = Section(table, where)
    travel = s.numbers("travel", length=2)
    s.check(travel[0] < travel[1], "travel", f"expected [lo, hi] with lo < hi, got {travel!r}")
    ceiling = s.number("torque_ceiling", min=0, min_exclusive=True)
    st = IdentifySettings(
        travel=(travel[0], travel[1]),
        torque_ceiling=ceiling,
        step_torques=_positive_list(s, "step_torques"),
        step_speed=s.number("step_speed", min=0, min_exclusive=True),
        speeds=tuple(_positive_list(s, "speeds", min_length=2)),  # type: ignore[arg-type]
        ramp_limit=s.number("ramp_limit", min=0, min_exclusive=True),
        lookahead=s.number("lookahead", 0.05, min=0),
        rest=s.number("rest", 0.2, min=0),
        step_duration=s.number("step_duration", 0.5, min=0, min_exclusive=True),
        speeds_per_decade=s.integer("speeds_per_decade", 3, min=1, max=20),
        plateau_time=s.number("plateau_time", 0.3, min=0, min_exclusive=True),
        plateau_travel=s.number("plateau_travel", 1e-4, min=0),
        accel=s.number("accel", 1.0, min=0, min_exclusive=True),
        velocity_gain=s.number("velocity_gain", 0.0, min=0),
        ramp_rates=_positive_list(s, "ramp_rates", [2.0, 8.0, 32.0]),
        breakaway_velocity=s.number("breakaway_velocity", 1e-3, min=0, min_exclusive=True),
        presliding_fractions=_positive_list(s, "presliding_fractions", [0.2, 0.4, 0.6]),
        presliding_forces=_positive_list(s, "presliding_forces", [], min_length=0),
        presliding_hold=s.number("presliding_hold", 0.1, min=0, min_exclusive=True),
        max_missing=s.number("max_missing", 0.25, min=0, max=0.9),
    )
    s.done()
    s.check(
        len(st.speeds) == 2 and st.speeds[0] < st.speeds[1],
        "speeds",
        f"expected [v_min, v_max] with v_min < v_max, got {list(st.speeds)!r}",
    )
    for name in ("step_torques", "presliding_forces"):
        for i, f in enumerate(getattr(st, name)):
            s.check(f <= ceiling, f"{name}[{i}]", f"must not exceed torque_ceiling = {ceiling:g}, got {f!r}")
    s.check(
        st.ramp_limit <= ceiling, "ramp_limit", f"must not exceed torque_ceiling = {ceiling:g}, got {st.ramp_limit!r}"
    )
    for i, f in enumerate(st.presliding_fractions):
        s.check(f < 1.0, f"presliding_fractions[{i}]", f"must be < 1 (below break-away), got {f!r}")
    s.check(st.step_speed > st.speeds[0], "step_speed", "must be above the slowest staircase speed")
    s.check(math.isfinite(st.travel[0]) and math.isfinite(st.travel[1]), "travel", "must be finite")
    return st
