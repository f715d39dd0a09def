"""PID with anti-windup: the properties of issue 5 (docs/theory.md §exp-windup, §aw-tracking,
§aw-clamping, §pid-discrete)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_laws_sim import DoubleIntegrator, overshoot, simulate

from controller.laws.base import Measurement
from controller.laws.pid import PID
from controller.laws.registry import build_law
from hil.config import ConfigError, Section

# the §exp-windup reconstruction: G(s) = 1/s^2, PID with all three poles at -w, derivative on y, |u| <= 0.1.
H, W = 0.01, 0.5
B4 = dict(K=3 * W**2, Ti=3 / W, Td=1 / W, N=10.0, b=1.0, c=0.0)
ULIM = 0.1
N_B4 = 8000  # 80 s


def unit_step(t: float) -> float:
    return 1.0


def run_b4(limits=(-ULIM, ULIM), n=N_B4, **kw):
    return simulate(PID(H, **B4, **kw), DoubleIntegrator(), unit_step, n, limits)


def test_every_antiwindup_equals_plain_pid_exactly_while_unsaturated():
    wide = (-100.0, 100.0)
    plain = run_b4(wide)
    assert np.max(np.abs(plain["u"])) < 10.0  # saturation never active
    variants = [
        dict(antiwindup="tracking", Tt=1.0, source="applied"),
        dict(antiwindup="tracking", Tt=0.1, source="model", u_min=-100.0, u_max=100.0),
        dict(antiwindup="clamping", source="applied"),
        dict(antiwindup="clamping", source="model", u_min=-100.0, u_max=100.0),
    ]
    for kw in variants:
        out = run_b4(wide, **kw)
        np.testing.assert_array_equal(out["x"], plain["x"], err_msg=str(kw))
        np.testing.assert_array_equal(out["u"], plain["u"], err_msg=str(kw))


def test_tracking_reduces_overshoot_and_overshoot_does_not_decrease_with_Tt():
    none = overshoot(run_b4()["x"])
    tracked = [overshoot(run_b4(antiwindup="tracking", Tt=Tt)["x"]) for Tt in (0.1, 1.0, 2.0, 3.0)]
    assert all(o < none for o in tracked)
    assert all(b >= a for a, b in itertools.pairwise(tracked)), tracked
    # the lecture's windup figure: the plain PID overshoots a lot
    assert none > 2 * tracked[-1]


def test_clamping_reduces_overshoot():
    assert overshoot(run_b4(antiwindup="clamping")["x"]) < overshoot(run_b4()["x"])


def test_infinite_Tt_equals_no_antiwindup():
    plain = run_b4()
    inf_tt = run_b4(antiwindup="tracking", Tt=math.inf)
    np.testing.assert_array_equal(inf_tt["x"], plain["x"])
    np.testing.assert_array_equal(inf_tt["sig.I"], plain["sig.I"])


@pytest.mark.parametrize("source", ["applied", "model"])
@pytest.mark.parametrize("antiwindup", ["tracking", "clamping"])
def test_measured_actuator_output_equals_actuator_model_when_limits_match(source, antiwindup):
    applied = run_b4(antiwindup=antiwindup, Tt=1.0, source="applied")
    model = run_b4(antiwindup=antiwindup, Tt=1.0, source="model", u_min=-ULIM, u_max=ULIM)
    assert np.any(applied["u"] != applied["ua"])  # the drive limit was active
    np.testing.assert_array_equal(model["x"], applied["x"])
    np.testing.assert_array_equal(model["sig.I"], applied["sig.I"])


def test_saturated_tracking_pi_settles_at_ulim_plus_K_Tt_e_over_Ti():
    K, Ti, Tt, e = 2.0, 3.0, 0.5, 0.4
    pid = PID(H, K=K, Ti=Ti, antiwindup="tracking", Tt=Tt, source="model", u_min=-1.0, u_max=0.5)
    meas = Measurement(0.0, 0.0, 0.0)
    for _ in range(5000):  # 50 s = 100 Tt
        u = pid.update(e, meas)
    assert u == 0.5
    assert pid.signals()["v"] == pytest.approx(0.5 + K * Tt * e / Ti, rel=1e-9)


@pytest.mark.parametrize("Td", [0.0, 1.0])
def test_p_and_pd_with_tracking_do_not_wind_up(Td):
    # Ti = inf: no integrator, hence no tracking either (DiscretePIDs.jl #4).
    pid = PID(H, K=5.0, Td=Td, antiwindup="tracking", Tt=0.2, source="model", u_min=-0.1, u_max=0.1)
    meas = Measurement(0.0, 0.0, 0.0)
    for _ in range(10000):
        pid.update(1.0, meas)
    assert pid.I == 0.0
    assert pid.signals()["v"] == pytest.approx(5.0)


@pytest.mark.parametrize("antiwindup", ["none", "tracking", "clamping"])
def test_zero_gain_gives_zero_and_no_nan(antiwindup):
    pid = PID(H, K=0.0, Ti=2.0, Td=1.0, antiwindup=antiwindup, u_min=-1.0, u_max=1.0)
    out = simulate(pid, DoubleIntegrator(), unit_step, 1000, (-1.0, 1.0))
    assert np.all(out["u"] == 0.0)


def test_reverse_acting_gain_mirrors_the_direct_loop():
    direct = simulate(PID(H, **B4, antiwindup="tracking", Tt=1.0), DoubleIntegrator(), unit_step, 3000, (-ULIM, ULIM))
    gains = dict(B4, K=-B4["K"])
    reverse = simulate(
        PID(H, **gains, antiwindup="tracking", Tt=1.0), DoubleIntegrator(gain=-1.0), unit_step, 3000, (-ULIM, ULIM)
    )
    np.testing.assert_array_equal(reverse["x"], direct["x"])
    np.testing.assert_array_equal(reverse["u"], -direct["u"])


def test_set_K_and_set_b_are_bumpless():
    pid = PID(H, K=2.0, Ti=math.inf, b=0.5)
    meas = Measurement(0.0, 0.3, 0.0)
    v0 = pid.update(1.0, meas)
    pid.set_K(7.0)
    assert pid.update(1.0, meas) == pytest.approx(v0, abs=1e-12)
    pid.set_b(1.0)
    assert pid.update(1.0, meas) == pytest.approx(v0, abs=1e-12)
    # and the new gain acts on later changes of the error
    assert pid.update(1.0, Measurement(0.0, 0.4, 0.0)) == pytest.approx(v0 - 7.0 * 0.1, abs=1e-12)


def test_limits_can_change_at_run_time():
    pid = PID(H, K=10.0, u_min=-1.0, u_max=1.0)
    meas = Measurement(0.0, 0.0, 0.0)
    assert pid.update(1.0, meas) == 1.0
    pid.set_limits(-0.2, 0.3)
    assert pid.update(1.0, meas) == 0.3
    with pytest.raises(ValueError, match="u_min"):
        pid.set_limits(1.0, 0.0)


def test_deadzone_integral_stops_inside_eta():
    eta = 0.05
    pid = PID(H, K=1.0, Ti=1.0, deadzone=eta)
    for y in (0.97, 1.04, 1.0, 0.951):  # |e| <= eta
        pid.update(1.0, Measurement(0.0, y, 0.0))
    pid.update(1.0, Measurement(0.0, 1.0, 0.0))
    assert pid.I == 0.0
    pid.update(1.0, Measurement(0.0, 0.8, 0.0))  # e = 0.2 -> integrates e - eta
    pid.update(1.0, Measurement(0.0, 0.8, 0.0))
    assert math.isclose(pid.I, H * (0.2 - eta), rel_tol=1e-12)


def test_zero_deadzone_equals_plain_integral_exactly():
    a = run_b4(antiwindup="tracking", Tt=1.0)
    b = run_b4(antiwindup="tracking", Tt=1.0, deadzone=0.0)
    np.testing.assert_array_equal(a["x"], b["x"])


def test_measured_velocity_derivative_matches_the_paper_pid():
    # the §exp-hunting form: u = -Kv v - Kp (x - xr) - Ki int(x - xr): K = Kp, Ti = Kp/Ki, Td = Kv/Kp.
    Kv, Kp, Ki = 6.0, 3.0, 4.0
    pid = PID(H, K=Kp, Ti=Kp / Ki, Td=Kv / Kp, derivative="velocity")
    u0 = pid.update(1.0, Measurement(0.0, 0.2, 0.5))
    u1 = pid.update(1.0, Measurement(H, 0.25, 0.4))
    assert u0 == pytest.approx(-Kv * 0.5 - Kp * (0.2 - 1.0))
    assert u1 == pytest.approx(-Kv * 0.4 - Kp * (0.25 - 1.0) - Ki * H * (0.2 - 1.0))


def test_derivative_filter_on_measurement_gives_no_set_point_kick():
    pid = PID(H, K=1.0, Td=1.0, N=10.0, c=0.0)
    meas = Measurement(0.0, 0.0, 0.0)
    pid.update(0.0, meas)
    pid.update(1.0, meas)
    assert pid.D == 0.0
    weighted = PID(H, K=1.0, Td=1.0, N=10.0, c=1.0)
    weighted.update(0.0, meas)
    weighted.update(1.0, meas)
    assert math.isclose(weighted.D, 1.0 * 1.0 * 10.0 / (1.0 + 10.0 * H), rel_tol=1e-12)  # K Td N/(Td + N h)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        (dict(K=math.nan), "K"),
        (dict(K=1.0, Ti=0.0), "Ti"),
        (dict(K=1.0, Td=-1.0), "Td"),
        (dict(K=1.0, N=0.0), "N"),
        (dict(K=1.0, Ti=1.0, Tt=0.0), "Tt"),
        (dict(K=1.0, antiwindup="x"), "antiwindup"),
        (dict(K=1.0, Ti=1.0, antiwindup="tracking", source="model"), "u_min"),
        (dict(K=1.0, deadzone=-0.1), "deadzone"),
        (dict(K=1.0, u_min=1.0, u_max=0.0), "u_min"),
    ],
)
def test_bad_parameters_name_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"^{name}: .*got"):
        PID(H, **kw)


def pid_table(**extra):
    return {"law": "pid", "K": 0.75, "Ti": 6.0, "Td": 2.0, "antiwindup": "tracking", "Tt": 1.0, **extra}


def test_build_law_pid_equals_direct_construction():
    law = build_law(Section(pid_table(N=10.0), "controller"), H)
    assert isinstance(law, PID) and law.name == "pid"
    a = simulate(law, DoubleIntegrator(), unit_step, 2000, (-ULIM, ULIM))
    b = simulate(PID(H, **B4, antiwindup="tracking", Tt=1.0), DoubleIntegrator(), unit_step, 2000, (-ULIM, ULIM))
    np.testing.assert_array_equal(a["x"], b["x"])


def test_build_law_pid_defaults():
    law = build_law(Section({"law": "pid", "K": 2.0}, "controller"), H)
    assert (law.Ti, law.Td, law.N, law.b, law.c, law.antiwindup) == (math.inf, 0.0, 10.0, 1.0, 0.0, "none")
    assert law.Tt == math.inf and law.source == "applied" and law.feedback == "position"
    law = build_law(Section({"law": "pid", "K": 2.0, "Ti": 4.0, "Td": 1.0}, "controller"), H)
    assert law.Tt == pytest.approx(2.0)  # sqrt(Ti Td)


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        (pid_table(Kp=1.0), "controller.Kp"),
        (pid_table(Ti=-1.0), "controller.Ti"),
        (pid_table(Tt=0.0), "controller.Tt"),
        (pid_table(antiwindup="backcalc"), "controller.antiwindup"),
        (pid_table(source="model"), "controller.u_min"),
        (pid_table(K="big"), "controller.K"),
        ({"law": "pidd", "K": 1.0}, "controller.law"),
        ({"law": "pid"}, "controller.K"),
    ],
)
def test_build_law_rejects_bad_keys_and_values_naming_them(table, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        build_law(Section(table, "controller"), H)
