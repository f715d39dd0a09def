"""Observer-form anti-windup of a general state-space controller (docs/theory.md §aw-observer) and the RST
form (§aw-rst)."""

from __future__ import annotations

import numpy as np
import pytest
from test_laws_sim import DoubleIntegrator, simulate

from controller.laws.base import Measurement
from controller.laws.pid import PID
from controller.laws.placement import feedback_gain, observer_gain, poly_from_roots
from controller.laws.rst import RST
from controller.laws.statespace import StateSpaceController

H = 0.01
K, TI, TT = 0.3, 4.0, 1.5
LIM = (-0.1, 0.1)


def unit_step(t: float) -> float:
    return 1.0


def pi_statespace(**kw) -> StateSpaceController:
    """The discrete PI  I(k+1) = I + (K h/Ti)(r - y),  v = I + K (r - y)  as (F, G, H, C, D, E)."""
    bi = K * H / TI
    return StateSpaceController(H, F=[[1.0]], G=[-bi], H=[bi], C=[1.0], D=-K, E=K, **kw)


def tracking_pi() -> PID:
    return PID(H, K=K, Ti=TI, antiwindup="tracking", Tt=TT)


def pi_rst(**kw) -> RST:
    """The same PI as polynomials in q^-1: (1 - q^-1) u = (K + (bi - K) q^-1) (r - y)."""
    bi = K * H / TI
    return RST(H, R=[1.0, -1.0], S=[K, bi - K], T=[K, bi - K], **kw)


def test_observer_form_pi_equals_tracking_pi_for_matching_gain():
    # discrete counterpart of K_aw = Ti/(K Tt): the gain on (u - v) is h/Tt, eig(F - K C) = 1 - h/Tt
    ref = simulate(tracking_pi(), DoubleIntegrator(), unit_step, 6000, LIM)
    assert np.any(ref["u"] != ref["ua"])
    by_gain = simulate(pi_statespace(aw_gain=[H / TT]), DoubleIntegrator(), unit_step, 6000, LIM)
    by_pole = simulate(pi_statespace(aw_poles=[1 - H / TT]), DoubleIntegrator(), unit_step, 6000, LIM)
    for out in (by_gain, by_pole):
        np.testing.assert_allclose(out["x"], ref["x"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(out["u"], ref["u"], rtol=0, atol=1e-9)


def test_statespace_antiwindup_changes_nothing_while_unsaturated():
    wide = (-100.0, 100.0)
    plain = simulate(pi_statespace(), DoubleIntegrator(), unit_step, 3000, wide)
    aw = simulate(pi_statespace(aw_gain=[0.05]), DoubleIntegrator(), unit_step, 3000, wide)
    np.testing.assert_array_equal(aw["x"], plain["x"])


def test_saturated_statespace_controller_has_the_chosen_eigenvalues():
    F = np.array([[1.0, 0.1], [0.0, 0.9]])
    ctrl = StateSpaceController(
        H, F=F, G=[0.0, 1.0], C=[1.0, 0.5], D=-1.0, aw_poles=[0.5, 0.6], source="model", u_min=-0.1, u_max=0.1
    )
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(ctrl.F0).real), [0.5, 0.6], atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvals(ctrl.F0).imag, 0.0, atol=1e-12)
    complex_poles = StateSpaceController(H, F=F, G=[0.0, 1.0], C=[1.0, 0.5], aw_poly=[1.0, -1.0, 0.5])
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(complex_poles.F0)), np.sqrt(0.5), atol=1e-12)


def test_pole_placement_helpers_place_the_poles():
    Phi = np.array([[1.0, H], [0.0, 1.0]])
    Gamma = np.array([H * H / 2, H])
    poles = [0.9 + 0.05j, 0.9 - 0.05j]
    L = feedback_gain(Phi, Gamma, poly_from_roots(poles))
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(Phi - np.outer(Gamma, L))), np.sort_complex(poles), atol=1e-9
    )
    C = np.array([1.0, 0.0])
    Kobs = observer_gain(Phi, C, poly_from_roots([0.8, 0.7]))
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(Phi - np.outer(Kobs, C)).real), [0.7, 0.8], atol=1e-9)
    with pytest.raises(ValueError, match="poles: complex poles"):
        poly_from_roots([0.5 + 0.1j, 0.4])
    with pytest.raises(ValueError, match=r"C: .*not observable"):
        observer_gain(Phi, np.array([0.0, 0.0]), poly_from_roots([0.5, 0.5]))


def test_unsaturated_rst_equals_R_u_equals_T_r_minus_S_y():
    # Aaw = Ao (here q^2-form roots 0.3, 0.4); limits never reached
    law = RST(H, R=[1.0, -1.2, 0.2], S=[0.5, -0.3, 0.1], T=[0.3], Aaw=[1.0, -0.7, 0.12], source="model")
    rng = np.random.default_rng(1)
    r, y = rng.normal(size=200), rng.normal(size=200)
    u = np.array([law.update(r[k], Measurement(k * H, y[k], 0.0)) for k in range(200)])
    # residual R u - T r + S y with zero initial history
    pad = np.concatenate([[0.0, 0.0], u]), np.concatenate([[0.0, 0.0], y])
    up, yp = pad
    lhs = up[2:] - 1.2 * up[1:-1] + 0.2 * up[:-2]
    rhs = 0.3 * r - (0.5 * yp[2:] - 0.3 * yp[1:-1] + 0.1 * yp[:-2])
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)


def test_rst_with_Aaw_equal_R_is_the_controller_without_antiwindup():
    plain = PID(H, K=K, Ti=TI)  # ignores saturation: the same PI without anti-windup
    ref = simulate(plain, DoubleIntegrator(), unit_step, 6000, LIM)
    out = simulate(pi_rst(), DoubleIntegrator(), unit_step, 6000, LIM)
    explicit = simulate(pi_rst(Aaw=[1.0, -1.0]), DoubleIntegrator(), unit_step, 6000, LIM)
    np.testing.assert_allclose(out["x"], ref["x"], atol=1e-9, rtol=0)
    np.testing.assert_array_equal(explicit["x"], out["x"])


def test_rst_with_first_order_Aaw_equals_tracking_pi():
    # Aaw = 1 - (1 - h/Tt) q^-1 gives  v(k) = (1 - h/Tt) v(k-1) + (h/Tt) u(k-1) + ..., the tracking PI
    ref = simulate(tracking_pi(), DoubleIntegrator(), unit_step, 6000, LIM)
    out = simulate(pi_rst(Aaw=[1.0, -(1 - H / TT)]), DoubleIntegrator(), unit_step, 6000, LIM)
    np.testing.assert_allclose(out["x"], ref["x"], atol=1e-9, rtol=0)


def test_saturated_rst_poles_are_the_roots_of_Aaw():
    a = 0.8
    law = RST(H, R=[1.0, -1.0], S=[1.0, -0.9], T=[1.0, -0.9], Aaw=[1.0, -a], source="model", u_min=-0.1, u_max=0.1)
    meas = Measurement(0.0, 0.0, 0.0)
    v = [law.update(1.0, meas) and law.signals()["v"] for _ in range(40)]
    dev = np.diff(v)  # constant input, constant u: v(k) - v(k-1) shrinks by the root of Aaw
    np.testing.assert_allclose(dev[2:] / dev[1:-1], a, rtol=1e-9)


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        (dict(R=[0.0, 1.0], S=[1.0], T=[1.0]), "R:"),
        (dict(R=[1.0, -1.0], S=[1.0], T=[1.0], Aaw=[1.0, 0.1, 0.2]), "Aaw:"),
        (dict(R=[1.0, -1.0], S=[float("nan")], T=[1.0]), "S:"),
    ],
)
def test_rst_bad_polynomials_are_named(kw, needle):
    with pytest.raises(ValueError, match=needle):
        RST(H, **kw)


def test_statespace_bad_shapes_are_named():
    with pytest.raises(ValueError, match="G: expected 2"):
        StateSpaceController(H, F=np.eye(2), G=[1.0], C=[1.0, 0.0])
    with pytest.raises(ValueError, match="aw_poles: expected 2"):
        StateSpaceController(H, F=np.eye(2), G=[1.0, 0.0], C=[1.0, 0.0], aw_poles=[0.5])
