"""State feedback + observer with and without integral action (docs/theory.md §aw-state-feedback), and the
cascade (§aw-cascade)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_laws_sim import DoubleIntegrator, overshoot, simulate

from controller.laws.cascade import Cascade
from controller.laws.pid import PID
from controller.laws.placement import observer_gain, poly_from_roots
from controller.laws.state_feedback import StateFeedbackObserver, double_integrator, gains_by_placement

H = 0.01
LIM = (-0.5, 0.5)
PHI, GAMMA = double_integrator(H, 1.0)
C = np.array([1.0, 0.0])
K_OBS = observer_gain(PHI, C, poly_from_roots([math.exp(-8 * H)] * 2))


def unit_step(t: float) -> float:
    return 1.0


def law(integral: bool = True, **kw) -> StateFeedbackObserver:
    poles = [math.exp(-1.5 * H)] * (3 if integral else 2)
    L, Li = gains_by_placement(PHI, GAMMA, C, H, poles, integral)
    return StateFeedbackObserver(H, PHI, GAMMA, L, K_OBS, C, Li=Li, **kw)


def observer_error(out):
    return np.max(np.abs(out["sig.x_hat0"] - out["x"]) + np.abs(out["sig.x_hat1"] - out["v"]))


def test_placed_gains_give_the_closed_loop_poles():
    p = math.exp(-1.5 * H)
    L, Li = gains_by_placement(PHI, GAMMA, C, H, [p] * 3, True)
    Phi_a = np.block([[PHI, np.zeros((2, 1))], [H * C[None, :], np.ones((1, 1))]])
    closed = Phi_a - np.outer(np.append(GAMMA, 0.0), np.append(L, Li))
    np.testing.assert_allclose(np.poly(np.linalg.eigvals(closed)).real, np.poly([p] * 3), atol=1e-9)


@pytest.mark.parametrize("integral", [False, True])
def test_every_variant_equals_the_naive_controller_while_unsaturated(integral):
    wide = (-100.0, 100.0)
    naive = simulate(law(integral, antiwindup="none"), DoubleIntegrator(), unit_step, 3000, wide)
    assert np.max(np.abs(naive["u"])) < 50
    for kw in (
        dict(antiwindup="tracking", Tt=0.5),
        dict(antiwindup="hold"),
        dict(antiwindup="tracking", Tt=0.5, source="model", u_min=-100.0, u_max=100.0),
    ):
        out = simulate(law(integral, **kw), DoubleIntegrator(), unit_step, 3000, wide)
        np.testing.assert_array_equal(out["x"], naive["x"], err_msg=str(kw))


def test_observer_fed_the_saturated_input_keeps_tracking_the_plant():
    good = simulate(law(antiwindup="tracking", Tt=0.5), DoubleIntegrator(), unit_step, 3000, LIM)
    naive = simulate(law(antiwindup="none"), DoubleIntegrator(), unit_step, 3000, LIM)
    assert np.any(good["u"] != good["ua"])
    assert observer_error(good) < 1e-9  # exact model, same initial state: the error stays at zero
    assert observer_error(naive) > 0.1


def test_tracking_reduces_overshoot_and_still_removes_the_error():
    good = simulate(law(antiwindup="tracking", Tt=0.5), DoubleIntegrator(), unit_step, 4000, LIM)
    naive = simulate(law(antiwindup="none"), DoubleIntegrator(), unit_step, 4000, LIM)
    assert overshoot(good["x"]) < overshoot(naive["x"])
    assert abs(good["x"][-1] - 1.0) < 1e-2


@pytest.mark.parametrize("antiwindup", ["tracking", "hold"])
def test_integral_state_stays_bounded_on_a_blocked_axis(antiwindup):
    # the axis cannot move (gain 0): the error stays 1 and u stays saturated for 60 s
    def run(**kw):
        return simulate(law(**kw), DoubleIntegrator(gain=0.0), unit_step, 6000, LIM)["sig.q"]

    q = run(antiwindup=antiwindup, Tt=0.5)
    naive = run(antiwindup="none")
    last = slice(-500, None)
    assert np.ptp(q[last]) < 1e-6  # settled
    assert np.ptp(naive[last]) > 1.0  # winds up linearly without anti-windup


def test_state_feedback_measured_and_model_input_agree_when_limits_match():
    a = simulate(law(antiwindup="tracking", Tt=0.5), DoubleIntegrator(), unit_step, 3000, LIM)
    b = simulate(
        law(antiwindup="tracking", Tt=0.5, source="model", u_min=LIM[0], u_max=LIM[1]),
        DoubleIntegrator(),
        unit_step,
        3000,
        LIM,
    )
    np.testing.assert_array_equal(a["x"], b["x"])


# --- cascade ------------------------------------------------------------------------------------

TORQUE = (-0.2, 0.2)


def big_step(t: float) -> float:
    return 2.0


def cascade(antiwindup: str, **outer_kw) -> Cascade:
    kw = dict(antiwindup="tracking", Tt=2.0) | outer_kw
    outer = PID(H, K=1.0, Ti=4.0, **kw)
    inner = PID(H, K=4.0, Ti=0.5, antiwindup="tracking", Tt=0.3, feedback="velocity")
    return Cascade(outer, inner, antiwindup)


def test_cascade_modes_are_identical_while_nothing_saturates():
    wide = (-100.0, 100.0)
    runs = [simulate(cascade(m), DoubleIntegrator(), big_step, 3000, wide) for m in ("none", "conditional", "tracking")]
    assert np.max(np.abs(runs[0]["u"])) < 50
    for out in runs[1:]:
        np.testing.assert_array_equal(out["x"], runs[0]["x"])


def test_conditional_cascade_freezes_the_outer_integrator_while_the_inner_loop_saturates():
    out = simulate(cascade("conditional"), DoubleIntegrator(), big_step, 3000, TORQUE)
    inner_sat = out["u"] != out["ua"]
    assert inner_sat.sum() > 100
    I = out["sig.outer.I"]
    frozen = inner_sat[:-1]  # saturated at k-1 -> no update of the outer integrator at k
    np.testing.assert_array_equal(I[1:][frozen], I[:-1][frozen])


def test_cascade_antiwindup_bounds_the_outer_integrator_and_the_overshoot():
    runs = {
        m: simulate(cascade(m), DoubleIntegrator(), big_step, 6000, TORQUE) for m in ("none", "conditional", "tracking")
    }
    peak_none = np.max(np.abs(runs["none"]["sig.outer.I"]))
    for m in ("conditional", "tracking"):
        assert np.max(np.abs(runs[m]["sig.outer.I"])) < 0.5 * peak_none, m
        assert overshoot(runs[m]["x"], 2.0) < overshoot(runs["none"]["x"], 2.0), m


def test_cascade_checks_its_loops():
    outer = PID(H, K=1.0, Ti=4.0)
    with pytest.raises(ValueError, match=r"inner\.feedback"):
        Cascade(outer, PID(H, K=1.0), "conditional")
    with pytest.raises(ValueError, match=r"outer\.antiwindup"):
        Cascade(outer, PID(H, K=1.0, feedback="velocity"), "tracking")
