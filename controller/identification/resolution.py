"""What a drive protocol's feedback resolution lets the programme identify (pure).

A protocol carries position, velocity and torque in fixed-point fields (MIT mode: 16-bit position over
±p_max, 12-bit velocity over ±v_max); one step of a field is its *quantum*. From the quanta follow:

* the velocity of a plateau, measured either as the mean of the reported velocity (resolution: one
  velocity quantum, since a steady speed does not dither the field) or as the least-squares slope of the
  reported positions over the plateau's window (resolution: position quantum / window); the finer wins;
* the slowest speed the staircase resolves: the one whose window spans ``SPAN`` resolution steps (1 %);
* whether the pre-sliding displacement F / sigma0 spans enough position quanta for sigma0 and sigma1.

A parameter the resolution cannot support is reported as not identifiable, with the reason and the
quantum, instead of as a number. The quanta come from the profile (``MasterSide.feedback_quanta``), so
the same rules hold for any coarse drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SPAN = 100.0  #: resolution steps a plateau's velocity must span to count as resolved (1 %)
PRESLIDING_QUANTA = 3.0  #: position quanta the pre-sliding displacement must span for sigma0
STRIBECK_CI = 0.5  #: a Stribeck velocity whose 95 % half-width exceeds this share of it is not pinned down


@dataclass(frozen=True)
class Quanta:
    """The feedback's resolution in scenario units (see ``hil.wire.profile.FeedbackQuanta``)."""

    position: float
    velocity: float
    torque: float | None = None
    position_range: tuple[float, float] | None = None


def slope_is_finer(q: Quanta, window: float) -> bool:
    """Is the position slope over ``window`` seconds a finer velocity than the reported velocity?"""
    return q.position / window < q.velocity


def velocity_resolution(q: Quanta, window: float) -> float:
    """The resolution of a plateau's velocity over ``window`` seconds (the finer of the two measures)."""
    return min(q.velocity, q.position / window)


def slowest_resolvable_speed(q: Quanta, window: float) -> float:
    """The slowest plateau speed measured to 1 / SPAN with a ``window`` of seconds."""
    return SPAN * velocity_resolution(q, window)


def slope(x, dt: float) -> float:
    """Least-squares slope of samples ``x`` (nan: missing) taken every ``dt``: a line through quantised
    positions, whose error is a fraction of one quantum over the window."""
    import numpy as np

    x = np.asarray(x, dtype=float)
    t = np.arange(len(x)) * dt
    seen = np.isfinite(x)
    if seen.sum() < 2:
        return math.nan
    t, x = t[seen], x[seen]
    tc = t - t.mean()
    return float(tc @ (x - x.mean()) / (tc @ tc))


@dataclass(frozen=True)
class NotIdentifiable:
    """A parameter the protocol's resolution cannot support: why, and the quantum that decides it."""

    reason: str
    quantum: float
    quantum_name: str  #: "position", "velocity" or "torque"
    unit: str

    def as_dict(self) -> dict:
        return {
            "identifiable": False,
            "reason": self.reason,
            "quantum": self.quantum,
            "quantum_of": self.quantum_name,
            "unit": self.unit,
        }


def presliding_unresolved(q: Quanta, span: float, unit: str) -> NotIdentifiable | None:
    """sigma0 and sigma1 need the pre-sliding displacement (``span``, the largest steady displacement
    measured) to cover PRESLIDING_QUANTA position quanta."""
    if span >= PRESLIDING_QUANTA * q.position:
        return None
    return NotIdentifiable(
        f"the pre-sliding displacement F/sigma0 ({span:.3g} {unit} measured) is below "
        f"{PRESLIDING_QUANTA:g} position quanta of {q.position:.3g} {unit}",
        q.position,
        "position",
        unit,
    )


def stribeck_unresolved(
    slowest: float, rise: float, noise: float, unit: str, force_unit: str, q: Quanta, not_held: int = 0
):
    """The Stribeck part (Fs, vs, delta) needs a resolved plateau where friction rises above the
    Coulomb-viscous line: ``rise`` is that excess at the slowest resolved plateau (``slowest``), ``noise``
    the force resolution there; ``not_held``: slower plateaus the velocity loop did not hold."""
    if rise > max(3 * noise, 1e-12):
        return None
    loop = f" ({not_held} slower plateau(s) not held by the velocity loop)" if not_held else ""
    return NotIdentifiable(
        f"the slowest resolvable staircase speed {slowest:.3g} {unit}{loop} is above the Stribeck velocity "
        f"(friction there is Fc + sigma2 v within {max(3 * noise, 0.0):.3g} {force_unit}); velocity resolution "
        f"{q.velocity:.3g} {unit} reported, position quantum {q.position:.3g}",
        q.velocity,
        "velocity",
        unit,
    )


def stribeck_unpinned(vs: float, ci95: float, slowest: float, unit: str, q: Quanta) -> NotIdentifiable | None:
    """The Stribeck fit ran but its plateaus do not pin vs down (95 % half-width ``ci95`` above
    STRIBECK_CI of ``vs``, or none): the rise of friction at the slowest plateau (``slowest``) is of the
    order of the plateaus' scatter (realtime: the loop held none of the slower plateaus, and jitter moves
    each plateau's force by about 0.1 %), so Fs, vs and delta trade off against Fc and sigma2."""
    if math.isfinite(ci95) and ci95 <= STRIBECK_CI * abs(vs):
        return None
    return NotIdentifiable(
        f"the staircase's plateaus do not pin the Stribeck part down (vs = {vs:.3g} ± {ci95:.3g} {unit}, 95 %): "
        f"at the slowest resolved and held plateau, {slowest:.3g} {unit}, friction hardly rises above Fc + sigma2 v",
        q.velocity,
        "velocity",
        unit,
    )
