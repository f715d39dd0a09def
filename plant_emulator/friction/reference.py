"""Reference solutions for accuracy checks: stiff variable-step LuGre (scipy Radau) and explicit Euler.

Used by the tests and the benchmark only; scipy is imported lazily (it is a test/bench extra).
"""

from __future__ import annotations

import math

import numpy as np

from plant_emulator.friction.lugre import LuGreParams


def _lugre_force_and_zdot(p: LuGreParams, v: float, z: float) -> tuple[float, float]:
    g = p.g(v)
    zdot = v - p.sigma0 * abs(v) * z / g
    s1 = p.sigma1 * math.exp(-((v / p.vd) ** 2)) if p.vd > 0 else p.sigma1
    return p.sigma0 * z + s1 * zdot + p.sigma2 * v, zdot


def lugre_spring_pull_reference(
    p: LuGreParams,
    t_eval: np.ndarray,
    *,
    m: float = 1.0,
    k: float = 2.0,
    vy: float = 0.1,
    rtol: float = 1e-9,
    atol: float = 1e-12,
) -> dict[str, np.ndarray]:
    """Spring-pulled mass with LuGre friction, y = vy t continuous, integrated by Radau."""
    from scipy.integrate import solve_ivp

    def rhs(t: float, s: np.ndarray) -> list[float]:
        x, v, z = s
        F, zdot = _lugre_force_and_zdot(p, v, z)
        return [v, (k * (vy * t - x) - F) / m, zdot]

    sol = solve_ivp(
        rhs,
        (float(t_eval[0]), float(t_eval[-1])),
        [0.0, 0.0, 0.0],
        method="Radau",
        t_eval=t_eval,
        rtol=rtol,
        atol=[atol, atol, atol * 1e-5],
    )
    if not sol.success:
        raise RuntimeError(f"Radau reference failed: {sol.message}")
    return {"t": sol.t, "x": sol.y[0], "v": sol.y[1], "z": sol.y[2], "nfev": np.array(sol.nfev)}


def lugre_spring_pull_explicit_euler(
    p: LuGreParams, *, dt: float, t_end: float, m: float = 1.0, k: float = 2.0, vy: float = 0.1
) -> np.ndarray:
    """x(t) of the same experiment with forward Euler on (x, v, z): the scheme docs/theory.md §lugre-step
    warns against."""
    n = round(t_end / dt)
    x = v = z = 0.0
    xs = np.empty(n + 1)
    xs[0] = 0.0
    for i in range(n):
        F, zdot = _lugre_force_and_zdot(p, v, z)
        a = (k * (vy * i * dt - x) - F) / m
        x, v, z = x + dt * v, v + dt * a, z + dt * zdot
        xs[i + 1] = x
        if not math.isfinite(x) or abs(x) > 1e6:  # diverged: stop before overflow
            xs[i + 1 :] = math.nan
            break
    return xs
