"""State feedback with observer and integral action is its equations (docs/theory.md §aw-state-feedback).

v = L (Nx r - xhat) - q, u = sat(v); xhat(k+1) = Phi xhat + Gamma u + K (y - C xhat) (the naive form
feeds v), q(k+1) = q + Li h (y - r) + (h/Tt)(v - u) (tracking) or q held on saturated samples (hold).
The zero-order-hold model of m x'' = u is Phi = [[1, h], [0, 1]], Gamma = [h^2/(2m), h/m]; placement
puts the (augmented) closed-loop eigenvalues where asked.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from controller.laws.state_feedback import StateFeedbackObserver, double_integrator, gains_by_placement
from tests.observer_reference import ObserverAndIntegral, meas


@pytest.mark.parametrize("antiwindup", ["none", "tracking", "hold"])
@pytest.mark.parametrize("Li", [0.0, 3.0])
def test_state_feedback_is_its_equations(antiwindup: str, Li: float) -> None:
    rng = np.random.default_rng(len(antiwindup) + int(Li))
    h, lim, Tt = 0.01, 0.8, 0.3
    Phi, Gamma = double_integrator(h, 2.0)
    L, K, C, Nx = rng.uniform(0.5, 3.0, 2), rng.uniform(0.1, 0.5, 2), np.array([1.0, 0.2]), np.array([1.0, 0.1])
    law = StateFeedbackObserver(
        h, Phi, Gamma, L, K, C, Li=Li, Nx=Nx, antiwindup=antiwindup, Tt=Tt, source="model", u_min=-lim, u_max=lim
    )
    ref = ObserverAndIntegral(Phi, Gamma, K, C, Li, h, Tt, antiwindup)
    xhat, q, pending = np.zeros(2), 0.0, None
    for k in range(200):
        r = 1.0 if k < 100 else -0.5
        y = 0.004 * k + rng.uniform(-0.01, 0.01)
        if pending is not None:
            yp, rp, vp, up = pending
            xhat, q = ref.step(xhat, q, y=yp, e=yp - rp, v=vp, u=up)
        v = float(L @ (Nx * r - xhat)) - q
        u = min(max(v, -lim), lim)
        pending = (y, r, v, u)
        assert law.update(r, meas(y)) == pytest.approx(u, rel=1e-9, abs=1e-12), k
        sig = law.signals()
        assert sig["q"] == pytest.approx(q, rel=1e-9, abs=1e-12)
        assert (sig["x_hat0"], sig["x_hat1"]) == (pytest.approx(xhat[0], abs=1e-12), pytest.approx(xhat[1], abs=1e-12))
    law.reset()
    assert law.q == 0.0 and np.all(law.x_hat == 0.0)


def test_defaults_and_velocity_feedback() -> None:
    Phi, Gamma = double_integrator(0.01)
    law = StateFeedbackObserver(0.01, Phi, Gamma, [1.0, 0.5], [0.2, 0.1], feedback="velocity")
    assert np.array_equal(law.C, [1.0, 0.0]) and np.array_equal(law.Nx, [1.0, 0.0])
    assert law.antiwindup == "tracking" and law.Tt == np.inf and law.Li == 0.0
    assert law.update(2.0, meas(5.0, v=0.3)) == pytest.approx(2.0)  # xhat = 0: v = L0 * r
    law.update(2.0, meas(5.0, v=0.3))
    # the innovation is the velocity; the observer is fed the applied torque (0 here), the default source
    assert law.x_hat[0] == pytest.approx(0.2 * 0.3)


def test_the_double_integrator_is_the_zoh_of_m_x_ddot_equals_u() -> None:
    for h, m in ((0.01, 1.0), (0.1, 3.0)):
        Phi, Gamma = double_integrator(h, m)
        M = np.zeros((3, 3))
        M[0, 1], M[1, 2] = 1.0, 1.0 / m
        E = scipy.linalg.expm(M * h)
        assert np.allclose(Phi, E[:2, :2]) and np.allclose(Gamma, E[:2, 2])
    with pytest.raises(ValueError, match="mass"):
        double_integrator(0.01, 0.0)


@pytest.mark.parametrize("integral", [False, True])
def test_placement_puts_the_closed_loop_poles(integral: bool) -> None:
    h = 0.01
    Phi, Gamma = double_integrator(h, 1.5)
    C = np.array([1.0, 0.0])
    poles = [0.9, 0.95, 0.97][: 3 if integral else 2]
    L, Li = gains_by_placement(Phi, Gamma, C, h, poles, integral)
    if integral:
        A = np.block([[Phi - np.outer(Gamma, L), -Gamma[:, None] * Li], [h * C[None, :], np.ones((1, 1))]])
    else:
        A = Phi - np.outer(Gamma, L)
        assert Li == 0.0
    assert np.allclose(sorted(np.linalg.eigvals(A).real), sorted(poles), atol=1e-7)
    with pytest.raises(ValueError, match="poles: expected"):
        gains_by_placement(Phi, Gamma, C, h, poles[:-1], integral)
