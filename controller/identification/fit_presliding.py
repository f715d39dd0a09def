"""Bristle stiffness sigma0 and damping sigma1 from the pre-sliding response (pure numpy/scipy).

Below break-away the LuGre contact is a spring-damper: for small z the linearised motion is
m x'' + (sigma1 + sigma2) x' + sigma0 x = F (Canudas de Wit et al. 1995, Sec. III.A), so the steady
displacement under a step F is F / sigma0 and the decay of the ringing gives the damping. The response
is not quite linear (the spring softens as z approaches g(v)/sigma0, and the contact creeps), so the fit
is an output-error fit of the full model: the measured force sequence drives a LuGre simulation whose
static map (Fc, Fs, vs, delta, sigma2) and mass come from the other experiments, and sigma0, sigma1 are
chosen to match the measured positions. The start values come from the steady displacements
(sigma0 ~ F / dx) and a damping ratio of one half.

Encoder resolution: the displacement must span many counts (F / sigma0 >> 1 count), otherwise sigma0 is
only bounded from below; ``resolved`` says whether it did.
"""

from __future__ import annotations

import math

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.fit_stats import FitResult, nonlinear_fit
from controller.identification.lugre_sim import LuGreModel, simulate

NAMES = ("sigma0", "sigma1")


def steady_stiffness(data: Series, steps) -> tuple[np.ndarray, np.ndarray]:
    """For every nonzero step: (force change, displacement change) from the end of the previous step to
    the end of this one (the last fifth of each step averaged)."""
    dF, dx = [], []
    prev_x = prev_f = None
    for s in steps:
        a, b = data.index(s.end - 0.2 * (s.end - s.start)), data.index(s.end)
        xm = float(np.nanmean(data.x[a : b + 1]))
        if prev_x is not None and s.force != prev_f:
            dF.append(s.force - prev_f)
            dx.append(xm - prev_x)
        prev_x, prev_f = xm, s.force
    return np.array(dF), np.array(dx)


def fit_presliding(
    data: Series, steps, static: dict[str, float], mass: float, resolution: float, substeps: int | None = None
) -> FitResult:
    """Fit (sigma0, sigma1) to the measured positions of the pre-sliding experiment.

    ``static``: Fc, Fs, vs, delta, sigma2 of the fitted static map; ``resolution``: one encoder count."""
    dF, dx = steady_stiffness(data, steps)
    good = np.abs(dx) > 0
    span_counts = float(np.max(np.abs(dx)) / resolution) if len(dx) else 0.0
    if good.sum() == 0 or span_counts < 3:
        # no measurable displacement: the contact is stiffer than the encoder can tell
        s0 = float(np.max(np.abs(dF)) / resolution) if len(dF) else math.nan
        res = FitResult(
            NAMES, np.array([s0, 2 * 0.5 * math.sqrt(max(s0, 0) * mass)]), np.array([math.nan, math.nan]), math.nan, 0
        )
        res.extra.update(resolved=False, span_counts=span_counts)
        return res
    s0_init = float(np.median(np.abs(dF[good] / dx[good])))
    a = data.index(steps[0].start)
    b = min(data.index(steps[-1].end), len(data.u))
    u = data.u[a:b]
    x_meas = data.x[a : b + 1] - data.x[a]
    seen = np.isfinite(x_meas)
    v0 = float(data.v[a])
    if not (np.isfinite(x_meas[0]) and np.isfinite(v0)):
        raise ValueError("pre-sliding: the sample at the start of the steps is missing; run it again")
    if substeps is None:
        substeps = max(1, math.ceil(data.dt / 2e-4))  # well inside the stuck contact's period 2 pi sqrt(m/sigma0)
    scale = max(float(np.nanmax(np.abs(x_meas))), resolution)

    def model(p: np.ndarray) -> LuGreModel:
        return LuGreModel(mass, p[0], p[1], static["sigma2"], static["Fc"], static["Fs"], static["vs"], static["delta"])

    def residuals(p: np.ndarray) -> np.ndarray:
        x_sim, _ = simulate(model(p), u, data.dt, substeps, v0=v0)
        return (x_sim[seen] - x_meas[seen]) / scale

    best = None
    for zeta in (0.5, 0.15, 1.5):
        p0 = np.array([s0_init, 2 * zeta * math.sqrt(s0_init * mass)])
        res = nonlinear_fit(
            residuals, p0, NAMES, bounds=([s0_init / 20, 0.0], [s0_init * 20, np.inf]), diff_step=1e-4, max_nfev=200
        )
        if best is None or res.extra["cost"] < best.extra["cost"]:
            best = res
    assert best is not None
    best.rms *= scale
    x_fit, _ = simulate(model(best.values), u, data.dt, substeps, v0=v0)
    best.extra.update(
        resolved=True,
        span_counts=span_counts,
        sigma0_steady=s0_init,
        t=np.arange(len(x_meas)) * data.dt + a * data.dt,
        x=x_meas,
        x_fit=x_fit,
        u=u,
    )
    return best
