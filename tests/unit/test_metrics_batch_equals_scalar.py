"""The run figures of hil/metrics.py and their batched twin hil/batch_metrics.py agree, column by column.

hil/batch_metrics.py states that "each figure follows its scalar definition; only summation order may
differ": two implementations of one definition, so on the same traces they must give the same figures
to round-off. The synthetic runs cover each branch the figures have: a step with a limit cycle just
above two encoder counts, a tracked sine with reversals and a lag, a saturating command, a law with
its own actuator model, and a body that breaks away.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from hil.batch_metrics import summarize_batch
from hil.metrics import summarize


def runs(n_cycles: int = 3000, dt: float = 1e-3) -> tuple[dict, dict, np.ndarray, np.ndarray]:
    t = np.arange(n_cycles) * dt
    res = np.array([1e-6, 1e-5, 1e-4, 1e-6])
    lim = np.array([2.0, 0.5, 1.0, np.inf])
    ref = np.stack(
        [
            np.ones_like(t),
            0.3 * np.sin(2 * math.pi * t / 1.2),
            np.where(t < 1.5, 1.0, -1.0),
            np.where(t < 0.1, 0.0, 0.5),
        ],
        axis=1,
    )
    y = np.stack(
        [
            1 - np.exp(-t / 0.1) + 2.5e-6 * np.sin(2 * math.pi * t / 0.05),  # 2.5 counts of 1e-6: a cycle
            0.3 * np.sin(2 * math.pi * (t - 0.05) / 1.2) * 0.95,
            np.where(t < 1.5, 1 - np.exp(-t / 0.3), (1 - np.exp(-1.5 / 0.3)) * np.exp(-(t - 1.5) / 0.2) - 1.0),
            np.where(t < 0.1, 0.0, 0.5 * (1 - np.exp(-(t - 0.1) / 0.05))) + 0.001 * np.cos(2 * math.pi * t / 0.3),
        ],
        axis=1,
    )
    v = np.gradient(y, dt, axis=0)
    command = 3.0 * (ref - y)
    applied = np.clip(command, -lim, lim)
    controller = {
        "t": t,
        "reference": ref,
        "position": y,
        "velocity": v,
        "law_I": np.cumsum(ref - y, axis=0) * dt,
        "law_v": command,
        "law_u": np.clip(command, -0.8, 0.8),
        "law_adaptive_coulomb.a_hat": np.cumsum(np.abs(v), axis=0) * 1e-3,
    }
    plant = {
        "t": t,
        "x": y.copy(),
        "v": np.where(np.abs(v) < 1e-3, 0.0, v),
        "applied": applied,
        "saturated": (np.abs(command) > lim).astype(float),
        "command": command,
        "friction": 0.4 * np.tanh(v / 1e-3),
        "f_ext": applied - 0.1 * y,
    }
    return controller, plant, res, lim


@pytest.mark.parametrize("signal", ["position", "velocity"])
def test_every_figure_agrees_with_the_batched_one(signal: str) -> None:
    controller, plant, res, lim = runs()
    kw: dict[str, Any] = {"signal": signal, "settle_band": 0.05, "steady_window": 0.3, "stuck_velocity": 1e-4}
    batch = summarize_batch(controller, plant, torque_limit=lim, resolution=res, **kw)
    for i in range(res.size):
        column = {k: (v[:, i] if v.ndim == 2 else v) for k, v in controller.items()}
        pcol = {k: (v[:, i] if v.ndim == 2 else v) for k, v in plant.items()}
        scalar = summarize(column, pcol, torque_limit=float(lim[i]), resolution=float(res[i]), **kw)
        assert set(scalar) == set(batch)
        for key, value in scalar.items():
            assert float(batch[key][i]) == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), (signal, i, key)
    if signal == "position":
        assert batch["limit_cycle_amp"][0] == pytest.approx(2.5e-6, rel=0.05)  # above two counts: a cycle
        assert math.isfinite(batch["reversal_error"][1]) and batch["saturated_frac"][2] > 0


def test_the_defaults_agree_too() -> None:
    controller, plant, _, _ = runs(1500)
    batch = summarize_batch(controller, plant)
    for i in range(4):
        column = {k: (v[:, i] if v.ndim == 2 else v) for k, v in controller.items()}
        pcol = {k: (v[:, i] if v.ndim == 2 else v) for k, v in plant.items()}
        for key, value in summarize(column, pcol).items():
            assert float(batch[key][i]) == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), (i, key)
