"""The lecture's friction experiments as pure simulations returning numpy arrays.

Every function drives a FrictionModel the way the rig's mechanics do (per step: f_ext held,
``v1, F = model.step(v, f_ext, m, dt)``, ``x1 = x + dt*v1``), so results carry over to the emulator.
Arrays have one entry per grid point t_k = k dt (k = 0..N); ``F[k]`` and ``u[k]`` are the friction and
the external force applied over the step ending at t_k (entry 0 repeats entry 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True)
class Trace:
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    F: np.ndarray
    u: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)


def _steps(t_end: float, dt: float) -> int:
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    if not t_end > 0:
        raise ValueError(f"t_end: must be > 0, got {t_end!r}")
    return round(t_end / dt)


def _finish(
    t: np.ndarray, x: list[float], v: list[float], F: list[float], u: list[float], **extra: np.ndarray
) -> Trace:
    F = [F[0] if F else 0.0, *F]
    u = [u[0] if u else 0.0, *u]
    return Trace(t, np.array(x), np.array(v), np.array(F), np.array(u), extra)


def simulate_force(
    model: FrictionModel,
    force: Callable[[float], float],
    *,
    t_end: float,
    dt: float,
    mass: float = 1.0,
    v0: float = 0.0,
    x0: float = 0.0,
    reset: bool = True,
) -> Trace:
    """Mass pushed by an external force u(t) (held over each step): pre-sliding, break-away."""
    n = _steps(t_end, dt)
    if reset:
        model.reset(v0)
    t = np.arange(n + 1) * dt
    x, v = x0, v0
    xs, vs, Fs, us = [x], [v], [], []
    for k in range(n):
        u = force(t[k])
        v, F = model.step(v, u, mass, dt)
        x += dt * v
        xs.append(x)
        vs.append(v)
        Fs.append(F)
        us.append(u)
    return _finish(t, xs, vs, Fs, us)


def presliding_force_profile(t: float, peak: float = 1.425) -> float:
    """Force profile of the 1995 paper's Fig. 2: ramp 0 -> peak over 10 s, hold 5 s, ramp to -peak
    over 20 s, hold 5 s, ramp back to +peak over 20 s (60 s in all; peak = 0.95 Fs by default)."""
    if t < 10.0:
        return peak * t / 10.0
    if t < 15.0:
        return peak
    if t < 35.0:  # no mutate(< -> <=): the profile is continuous at t = 35 (both give -peak)
        return peak * (1.0 - (t - 15.0) / 10.0)
    if t < 40.0:
        return -peak
    return peak * (-1.0 + min(t - 40.0, 20.0) / 10.0)


def simulate_velocity(model: FrictionModel, velocity: np.ndarray, *, dt: float, reset_v: float | None = 0.0) -> Trace:
    """Prescribed velocity v[k] over step k (mass = inf): frictional lag, Stribeck sweeps, Dahl paths.

    The model is first reset to velocity ``reset_v`` (0: at rest; None: keep its state).
    Returns N+1 grid points for N given velocities; x is the integrated displacement.
    """
    velocity = np.asarray(velocity, dtype=float)
    if reset_v is not None:
        model.reset(reset_v)
    t = np.arange(len(velocity) + 1) * dt
    x = 0.0
    xs, vs, Fs = [0.0], [float(velocity[0])], []
    for vk in velocity:
        vk = float(vk)
        _, F = model.step(vk, 0.0, math.inf, dt)
        x += dt * vk
        xs.append(x)
        vs.append(vk)
        Fs.append(F)
    return _finish(t, xs, vs, Fs, [0.0] * len(Fs))


def simulate_spring_pull(
    model: FrictionModel, *, m: float = 1.0, k: float = 2.0, vy: float = 0.1, t_end: float = 20.0, dt: float = 1e-3
) -> Trace:
    """Stick-slip (docs/theory.md §exp-stick-slip, 1995 paper Fig. 5): m x'' = k (y - x) - F, y = vy t, from rest.

    ``extra`` holds y and the spring force k (y - x).
    """
    n = _steps(t_end, dt)
    model.reset(0.0)
    t = np.arange(n + 1) * dt
    x = v = 0.0
    xs, vs, Fs, us = [x], [v], [], []
    for i in range(n):
        u = k * (vy * t[i] - x)
        v, F = model.step(v, u, m, dt)
        x += dt * v
        xs.append(x)
        vs.append(v)
        Fs.append(F)
        us.append(u)
    tr = _finish(t, xs, vs, Fs, us)
    y = vy * t
    return Trace(tr.t, tr.x, tr.v, tr.F, tr.u, {"y": y, "spring": k * (y - tr.x)})


def slip_onsets(t: np.ndarray, v: np.ndarray, threshold: float) -> np.ndarray:
    """Times at which v first rises through ``threshold`` after having been below it (linear interp.)."""
    above = v > threshold
    idx = np.nonzero(above[1:] & ~above[:-1])[0]
    frac = (threshold - v[idx]) / (v[idx + 1] - v[idx])
    return t[idx] + frac * (t[idx + 1] - t[idx])


def frictional_lag(
    model: FrictionModel, *, v0: float, a: float, w: float, dt: float, periods: int = 3, reset_v: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Unidirectional v(t) = v0 + a sin(w t) (Hess & Soom). Returns (v, F) over the last period."""
    if not abs(a) < v0:
        raise ValueError(f"a: must satisfy |a| < v0 = {v0!r} (unidirectional motion), got {a!r}")
    n_per = max(8, round(2 * math.pi / w / dt))
    steps = np.arange(periods * n_per)
    vel = v0 + a * np.sin(w * steps * dt)
    tr = simulate_velocity(model, vel, dt=dt, reset_v=v0 if reset_v is None else reset_v)
    return vel[-n_per:], tr.F[-n_per:]


def loop_area(v: np.ndarray, F: np.ndarray) -> float:
    """Signed area of the closed (v, F) loop (shoelace): > 0 counter-clockwise, < 0 clockwise."""
    return 0.5 * float(np.sum(v * np.roll(F, -1) - np.roll(v, -1) * F))


def breakaway_force(
    model: FrictionModel,
    rate: float,
    *,
    dt: float,
    mass: float = 1.0,
    v_detect: float = 1e-3,
    t_max: float | None = None,
) -> float:
    """Applied force u = rate t at which v first exceeds v_detect (1995 paper Fig. 4); nan if never."""
    if not rate > 0:
        raise ValueError(f"rate: must be > 0, got {rate!r}")
    if t_max is None:
        t_max = 10.0 / rate + 1.0
    model.reset(0.0)
    v = 0.0
    for k in range(_steps(t_max, dt)):
        u = rate * k * dt
        v, _ = model.step(v, u, mass, dt)
        if v > v_detect:
            return u
    return math.nan


def steady_state_sweep(
    model: FrictionModel, velocities: np.ndarray, *, dt: float, distance: float = 1e-3, min_steps: int = 200
) -> np.ndarray:
    """Simulated friction after sliding ``distance`` at each constant velocity (dynamic Stribeck curve)."""
    out = []
    for v in np.asarray(velocities, dtype=float):
        model.reset(0.0)
        n = min_steps if v == 0.0 else max(min_steps, math.ceil(distance / (abs(v) * dt)))
        F = 0.0
        for _ in range(n):
            _, F = model.step(float(v), 0.0, math.inf, dt)
        out.append(F)
    return np.array(out)
