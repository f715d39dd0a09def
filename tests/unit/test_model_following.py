"""State feedback with a reference model (the lecture's slide): the plant follows the model exactly
with the feed-forward u_m, the observer is fed the actuator output, the registry builds it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.laws.base import Measurement
from controller.laws.registry import build_law
from hil.config import ConfigError, Section

H = 0.01


def _law(**over):
    table = dict(
        law="model_following",
        poles=[math.exp(-3 * H)] * 2,
        observer_poles=[math.exp(-9 * H)] * 2,
        model_poles=[math.exp(-2 * H)] * 2,
        model_limit=0.4,
        source="model",
        u_min=-0.5,
        u_max=0.5,
    )
    table.update(over)
    return build_law(Section(table, "controller"), H)


def _simulate(law, steps: int, load: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact ZOH double integrator the law was designed for, driven by the law (plus a load)."""
    Phi, Gamma = law.Phi, law.Gamma
    x = np.zeros(2)
    ys, yms, us = [], [], []
    u_prev = 0.0
    for k in range(steps):
        u = law.update(
            1.0,
            Measurement(t=k * H, position=float(x[0]), velocity=float(x[1]), applied_torque=u_prev, saturated=False),
        )
        ys.append(x[0])
        yms.append(law.signals()["x_m0"])
        us.append(u)
        x = Phi @ x + Gamma * (u + load)
        u_prev = u
    return np.array(ys), np.array(yms), np.array(us)


def test_with_feedforward_the_plant_follows_the_model_exactly() -> None:
    law = _law()
    y, ym, u = _simulate(law, 1500)
    assert np.max(np.abs(u)) <= 0.4 + 1e-12  # the model's input is the only input: within its limit
    np.testing.assert_allclose(y, ym, atol=1e-9)  # x - x_m = 0 stays 0: nothing for the feedback to do
    assert ym[-1] == pytest.approx(1.0, abs=1e-3)


def test_without_feedforward_the_feedback_lags_the_model() -> None:
    y, ym, _ = _simulate(_law(feedforward=False), 1500)
    assert np.max(np.abs(y - ym)) > 0.01  # against 1e-9 with the feed-forward


def test_integral_action_removes_a_load_error_and_none_leaves_it() -> None:
    y0, _, _ = _simulate(_law(), 4000, load=0.05)
    y1, _, _ = _simulate(_law(integral=True, poles=[math.exp(-3 * H)] * 3, Tt=1.0), 4000, load=0.05)
    assert abs(y0[-1] - 1.0) > 1e-3
    assert abs(y1[-1] - 1.0) < 1e-5


def test_bad_keys_are_named() -> None:
    with pytest.raises(ConfigError, match=r"controller\.model_poles"):
        _law(model_poles=[0.9])
    with pytest.raises(ConfigError, match=r"controller\.Tt"):
        _law(integral=True, poles=[0.97] * 3)
    with pytest.raises(ConfigError, match=r"controller\.poles"):
        _law(poles=[0.97] * 3)  # three poles without integral action
