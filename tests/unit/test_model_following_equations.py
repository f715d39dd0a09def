"""Model following is its equations, and the composite laws refuse what they cannot run.

Model following (Åström & Wittenmark 1997, ch. 5; docs/theory.md §aw-state-feedback with a reference
model): the model x_m(k+1) = Phi x_m + Gamma u_m, u_m = sat(Lm (N r - x_m), +-model_limit); the loop
v = L (x_m - xhat) + u_m (feed-forward) - q, u = sat(v); the observer and the integral state as in the
state feedback law, the integral error being y - C x_m. Written out here and run against the law.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.laws.batch.base import BatchMeasurement
from controller.laws.batch.build import batch_law
from controller.laws.cascade import Cascade
from controller.laws.model_following import ModelFollowing
from controller.laws.pid import PID
from controller.laws.state_feedback import double_integrator
from tests.observer_reference import ObserverAndIntegral, meas


@pytest.mark.parametrize(
    ("antiwindup", "Li", "feedforward", "feedback"),
    [("tracking", 2.0, True, "position"), ("hold", 2.0, False, "position"), ("none", 0.0, True, "velocity")],
)
def test_model_following_is_its_equations(antiwindup: str, Li: float, feedforward: bool, feedback: str) -> None:
    rng = np.random.default_rng(len(antiwindup))
    h, lim, mlim, Tt = 0.01, 0.6, 0.4, 0.2
    Phi, Gamma = double_integrator(h, 1.3)
    L, K, Lm = rng.uniform(0.5, 3, 2), rng.uniform(0.1, 0.5, 2), rng.uniform(0.5, 2, 2)
    C, N = np.array([1.0, 0.1]), np.array([1.0, 0.05])
    law = ModelFollowing(
        h, Phi, Gamma, L, K, Lm, C, N=N, Li=Li, feedforward=feedforward, model_limit=mlim,
        antiwindup=antiwindup, Tt=Tt, source="model", u_min=-lim, u_max=lim, feedback=feedback,
    )  # fmt: skip
    ref = ObserverAndIntegral(Phi, Gamma, K, C, Li, h, Tt, antiwindup)
    xhat, xm, q, pending = np.zeros(2), np.zeros(2), 0.0, None
    for k in range(150):
        r = 1.0 if k < 80 else -0.3
        y = 0.003 * k + rng.uniform(-0.01, 0.01)
        if pending is not None:
            yp, ymp, vp, up = pending
            xhat, q = ref.step(xhat, q, y=yp, e=yp - ymp, v=vp, u=up)
        um = min(max(float(Lm @ (N * r - xm)), -mlim), mlim)
        v = float(L @ (xm - xhat)) + (um if feedforward else 0.0) - q
        u = min(max(v, -lim), lim)
        pending = (y, float(C @ xm), v, u)
        m = meas(0.0, y) if feedback == "velocity" else meas(y)
        assert law.update(r, m) == pytest.approx(u, rel=1e-9, abs=1e-12), k
        sig = law.signals()
        assert sig["u_m"] == pytest.approx(um, abs=1e-12) and sig["q"] == pytest.approx(q, abs=1e-12)
        assert sig["x_m0"] == pytest.approx(xm[0], abs=1e-12) and sig["x_hat1"] == pytest.approx(xhat[1], abs=1e-12)
        xm = Phi @ xm + Gamma * um
    law.reset()
    assert law.q == 0.0 and np.all(law.x_m == 0.0) and np.all(law.x_hat == 0.0)


def test_model_following_defaults() -> None:
    Phi, Gamma = double_integrator(0.01)
    law = ModelFollowing(0.01, Phi, Gamma, [1.0, 0.5], [0.2, 0.1], [1.0, 1.0])
    assert np.array_equal(law.C, [1.0, 0.0]) and np.array_equal(law.N, [1.0, 0.0])
    assert law.feedforward and law.antiwindup == "tracking" and law.Li == 0.0 and law.model_limit == np.inf


def test_a_batch_of_one_law_is_that_law() -> None:
    law, twin = PID(0.01, 2.0, 0.5, 0.05), PID(0.01, 2.0, 0.5, 0.05)
    batch = batch_law([law])
    for k in range(20):
        y = 0.01 * k
        got = batch.update(
            np.array([1.0]), BatchMeasurement(0.0, np.array([y]), np.zeros(1), np.zeros(1), np.zeros(1, bool))
        )
        assert got[0] == pytest.approx(twin.update(1.0, meas(y)))


def test_cascade_needs_one_rate_position_outside_and_velocity_inside() -> None:
    outer, inner = PID(0.01, 1.0), PID(0.01, 1.0, feedback="velocity")
    Cascade(outer, inner)
    with pytest.raises(ValueError, match=r"inner\.dt"):
        Cascade(outer, PID(0.02, 1.0, feedback="velocity"))
    with pytest.raises(ValueError, match=r"outer\.feedback"):
        Cascade(PID(0.01, 1.0, feedback="velocity"), inner)
    with pytest.raises(ValueError, match=r"inner\.feedback"):
        Cascade(outer, PID(0.01, 1.0))
