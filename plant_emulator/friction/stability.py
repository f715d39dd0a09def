"""Largest fixed physics step at which a friction model on a given mass is numerically stable.

Every model with a pre-sliding spring updates its internal deflection first and then the velocity
with the resulting force (symplectic Euler), while its damping term uses the velocity at the step
start (explicit). Linearised at rest, with stiffness k and damping c (both per the model's step):

    z1 = z + h v,    v1 = v - (h/m) (k z1 + c v)

With q = h^2 k/m and d = h c/m the step matrix [[1, 1], [-q, 1 - q - d]] (state (z, h v)) has
trace 2 - q - d and determinant 1 - d; the Jury conditions |det| < 1 and |trace| < 1 + det give
d < 2 and q + 2 d < 4, i.e.

    h < h_crit = 4 m / (c + sqrt(c^2 + 4 k m))       (c = 0: 2 sqrt(m/k); k = 0: 2 m/c)

Above h_crit the rest state is unstable; the bounded nonlinear force then leaves a limit cycle (the
fake oscillation of LuGre on a light body) or the run diverges. ``SAFETY`` = 0.5 covers the tangent
stiffness and damping of the exponential bristle updates, which rise up to 2x after a reversal
from sliding (dz/dx = 1 - sgn(v) z/zss in [0, 2]): h_crit(2k, 2c) >= h_crit(k, c)/2.

Models that integrate their stiff part implicitly (static maps, model c, Karnopp: viscous term
implicit; Armstrong: stick implicit) have no such limit: ``math.inf``.
"""

from __future__ import annotations

import math

from plant_emulator.friction.armstrong import Armstrong
from plant_emulator.friction.base import FrictionModel
from plant_emulator.friction.bliman_sorine import BlimanSorine1, BlimanSorine2
from plant_emulator.friction.bristle import Bristle
from plant_emulator.friction.dahl import Dahl
from plant_emulator.friction.lugre import LuGre
from plant_emulator.friction.reset_integrator import ResetIntegrator
from plant_emulator.friction.sliding import SlidingStickModel
from plant_emulator.friction.static import NoFriction

#: fraction of the linear bound h_crit that max_stable_step returns (see module docstring)
SAFETY = 0.5


def critical_step(stiffness: float, damping: float, mass: float) -> float:
    """h_crit of the linearised update z1 = z + h v, v1 = v - (h/m)(k z1 + c v) (no safety factor)."""
    if stiffness <= 0.0 and damping <= 0.0:
        return math.inf
    # rationalised root of (k/m) h^2 + (2 c/m) h - 4 = 0: no cancellation when c^2 >> 4 k m
    return 4.0 * mass / (damping + math.sqrt(damping * damping + 4.0 * stiffness * mass))


def rest_stiffness_damping(model: FrictionModel) -> tuple[float, float] | None:
    """(k, c) of ``model``'s step linearised at rest, or None if its step is unconditionally stable.

    Raises NotImplementedError for a model without a derived bound (so a new model cannot pass
    scenario validation silently; tests/unit/test_friction_stability.py checks the registry).
    """
    if isinstance(model, LuGre):
        lugre = model.params
        # z1 = z + h v at rest (exp update, a h -> 0); F = s0 z1 + s1 (z1 - z)/h + s2 v, s1(0) = s1
        return lugre.sigma0, lugre.sigma1 + lugre.sigma2
    if isinstance(model, Dahl):
        dahl = model.params
        # dF/dx = sigma u^alpha, u = 1 at F = 0 and up to 2 after a reversal: SAFETY covers 2^alpha
        # up to alpha = 2 (undamped: h_crit ~ k^-1/2); beyond, scale k so the cover still holds
        return dahl.sigma * max(1.0, 2.0**dahl.alpha / 4.0), 0.0
    if isinstance(model, ResetIntegrator):
        reset = model.params
        # stuck: F = (1 + a) s0 z1 + s1 (z1 - z)/h with z1 = z + h v
        return (1.0 + reset.a) * reset.sigma0, reset.sigma1
    if isinstance(model, Bristle):
        bristle = model.params
        # all n bristles bonded: F = n s0 (x1 - b) + s1 v, x1 = x + h v
        return bristle.n * bristle.sigma0, bristle.sigma1
    if isinstance(model, BlimanSorine1):
        bs1 = model.params
        # X1 = X + (f1/eps) h v at X = 0 (exact exponential in the path variable)
        return bs1.f1 / bs1.eps_f, 0.0
    if isinstance(model, BlimanSorine2):
        bs2 = model.params
        # fast element f1/(eta eps); the slow negative element only softens it: left out (conservative)
        return bs2.f1 / (bs2.eta * bs2.eps_f), 0.0
    if isinstance(model, Armstrong | SlidingStickModel | NoFriction):
        # Armstrong: implicit stick, implicit Fv in slip; sliding family: implicit Fv, clamped Coulomb
        return None
    raise NotImplementedError(f"no step-size bound derived for friction model {type(model).__name__} ({model.name!r})")


def max_stable_step(model: FrictionModel, mass: float) -> float:
    """Largest fixed physics step [s] for ``model`` on ``mass`` (with SAFETY); math.inf if unlimited.

    ``mass = math.inf`` (prescribed velocity) never limits the step.
    """
    if not mass > 0.0:
        raise ValueError(f"mass: must be > 0, got {mass!r}")
    kc = rest_stiffness_damping(model)
    if kc is None or math.isinf(mass):
        return math.inf
    return SAFETY * critical_step(kc[0], kc[1], mass)


def min_substeps(model: FrictionModel, mass: float, dt: float) -> int:
    """Fewest physics substeps per control period ``dt`` that keep h = dt/N within max_stable_step."""
    if not dt > 0.0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    h_max = max_stable_step(model, mass)
    if math.isinf(h_max):
        return 1
    n = max(1, math.ceil(dt / h_max))
    if n > 1 and dt / (n - 1) <= h_max:  # ceil of a quotient that rounded up past an integer
        n -= 1
    return n


def check_step(
    model: FrictionModel, mass: float, h: float, substeps: int | None = None, key: str = "plant.friction"
) -> str | None:
    """None if the physics step ``h`` is stable for ``model`` on ``mass``, else a message for ``key``.

    With ``substeps`` (the scenario's current value; the control period is h*substeps) the message
    names the scenario.substeps needed; without it, how many pieces h must be split into.
    """
    if not h > 0.0:
        raise ValueError(f"h: must be > 0, got {h!r}")
    h_max = max_stable_step(model, mass)
    if h <= h_max:
        return None
    head = (
        f"{key} ({model.name}): physics step h = {h:.3g} s is too large for inertia {mass:.3g} "
        f"(stable below ~{h_max:.3g} s = {SAFETY:g} x the linear limit {h_max / SAFETY:.3g} s; "
    )
    if substeps is not None:
        n = min_substeps(model, mass, h * substeps)
        return head + f"raise scenario.substeps to at least {n})"
    return head + f"use at least {min_substeps(model, mass, h)} substeps per step of {h:.3g} s)"


__all__ = ["SAFETY", "check_step", "critical_step", "max_stable_step", "min_substeps", "rest_stiffness_damping"]
