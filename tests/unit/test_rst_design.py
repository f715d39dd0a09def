"""RST by pole placement: the Diophantine identity, the closed-loop poles, ZOH sampling, the law."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from controller.laws.base import Measurement
from controller.laws.registry import build_law
from controller.laws.rst_design import (
    antiwindup_polynomial,
    continuous_poles,
    design,
    poly_from_roots,
    solve_diophantine,
    zoh,
)
from hil.config import ConfigError, Section
from tests.rigutil import SCENARIOS

H = 0.01


def _double_integrator_design(am: float = 1.6, ao: float = 4.8):
    B, A = zoh([1.0], [1.0, 0.0, 0.0], H)
    Am = poly_from_roots(continuous_poles(am, 1.0, H))
    Ao = poly_from_roots(continuous_poles(ao, 1.0, H))
    return design(B, A, Am, Ao)


def test_zoh_of_the_double_integrator_and_a_first_order_lag() -> None:
    B, A = zoh([1.0], [1.0, 0.0, 0.0], H)
    np.testing.assert_allclose(A, [1.0, -2.0, 1.0], atol=1e-14)
    np.testing.assert_allclose(B, [0.0, H * H / 2, H * H / 2], rtol=1e-12)
    a = 3.0
    B1, A1 = zoh([2.0], [1.0, a], H)
    np.testing.assert_allclose(A1, [1.0, -math.exp(-a * H)], rtol=1e-13)
    np.testing.assert_allclose(B1, [0.0, 2.0 * (1 - math.exp(-a * H)) / a], rtol=1e-12)


def test_the_diophantine_identity_holds_and_the_closed_loop_has_the_specified_poles() -> None:
    d = _double_integrator_design()
    target = np.convolve(d.Am, d.Ao)
    np.testing.assert_allclose(d.closed_loop[: target.size], target, rtol=0, atol=1e-12)
    assert np.all(np.abs(d.closed_loop[target.size :]) < 1e-12)
    poles = np.sort_complex(np.roots(d.closed_loop[: target.size]))
    wanted = np.sort_complex(np.array(continuous_poles(1.6, 1.0, H) + continuous_poles(4.8, 1.0, H)))
    np.testing.assert_allclose(poles, wanted, atol=1e-6)  # double roots: sqrt(eps)-sensitive
    assert d.R[0] == pytest.approx(1.0, abs=1e-12)  # causal, monic
    assert sum(d.R) == pytest.approx(0.0, abs=1e-12)  # R(1) = 0: integral action
    # unit static gain r -> y: B(1) T(1) / (A R + B S)(1) = 1
    assert sum(d.B) * sum(d.T) / sum(d.closed_loop) == pytest.approx(1.0, rel=1e-9)


def test_a_third_order_process_with_complex_poles() -> None:
    h = 0.05
    B, A = zoh([2.0, 1.0], [1.0, 0.6, 4.0, 1.0], h)
    Am = poly_from_roots([*continuous_poles(2.0, 0.7, h), math.exp(-3 * h)])
    Ao = poly_from_roots([math.exp(-6 * h)] * 3)
    d = design(B, A, Am, Ao, integral=True)
    P = np.convolve(Am, Ao)
    np.testing.assert_allclose(d.closed_loop[: P.size], P, atol=1e-11)
    Rp, S = solve_diophantine(A, B, P[:6])  # without integral action: deg P <= 2 n - 1 = 5
    np.testing.assert_allclose((np.convolve(A, Rp)[:6] + np.pad(np.convolve(B, S), (0, 1))[:6]), P[:6], atol=1e-11)


def test_the_design_reproduces_the_typed_rst_of_the_statespace_scenario() -> None:
    raw = tomllib.loads((SCENARIOS / "control_statespace.toml").read_text())
    typed = {v["name"]: v["controller"] for v in raw["variant"]}
    d = _double_integrator_design()
    np.testing.assert_allclose(d.R, typed["RST Aaw=R"]["R"], rtol=1e-9)
    np.testing.assert_allclose(d.S, typed["RST Aaw=R"]["S"], rtol=1e-9)
    np.testing.assert_allclose(d.T, typed["RST Aaw=R"]["T"], rtol=1e-9)
    np.testing.assert_allclose(antiwindup_polynomial(d, "Ao"), typed["RST Aaw=Ao"]["Aaw"], rtol=1e-12)


def test_antiwindup_choices_span_from_R_to_Ao() -> None:
    d = _double_integrator_design()
    np.testing.assert_array_equal(antiwindup_polynomial(d, "blend", 0.0), d.R)
    np.testing.assert_allclose(antiwindup_polynomial(d, "blend", 1.0), d.Ao, atol=1e-15)
    half = antiwindup_polynomial(d, "blend", 0.5)
    assert half[0] == 1.0 and np.all(np.abs(np.roots(half)) < 1.0)
    with pytest.raises(ValueError, match="aw_poles"):
        antiwindup_polynomial(d, "poles", poles=[1.2, 0.5])


def test_common_factor_and_degree_errors() -> None:
    A = np.convolve([1.0, -0.5], [1.0, -0.9])
    B = np.convolve([0.0, 1.0], [1.0, -0.5])  # shares the root 0.5 with A
    with pytest.raises(ValueError, match="common factor"):
        solve_diophantine(A, B, [1.0, -1.0, 0.25])
    with pytest.raises(ValueError, match="degree"):
        solve_diophantine([1.0, -0.5], [0.0, 1.0], [1.0, 0.1, 0.1, 0.1])


def test_registry_builds_the_designed_law_and_names_bad_keys() -> None:
    base = dict(law="rst_design", am_omega=1.6, ao_omega=4.8, aw="Ao", source="model", u_min=-0.5, u_max=0.5)
    law = build_law(Section(dict(base), "controller"), H)
    d = _double_integrator_design()
    np.testing.assert_allclose(law.R, d.R, rtol=1e-12)
    # unsaturated, the law is R u = T r - S y: check one sample against the polynomials
    u = law.update(0.001, Measurement(t=0.0, position=0.0, velocity=0.0))
    assert u == pytest.approx(d.T[0] * 0.001, rel=1e-12)
    with pytest.raises(ConfigError, match=r"controller\.aw_blend"):
        build_law(Section(dict(base, aw="blend", aw_blend=1.5), "controller"), H)
    with pytest.raises(ConfigError, match=r"controller\.am_poles"):
        build_law(
            Section({k: v for k, v in base.items() if k != "am_omega"} | {"am_poles": [1.1, 0.5]}, "controller"), H
        )
    with pytest.raises(ConfigError, match=r"controller\.process_num"):
        build_law(
            Section(
                dict(base, process="transfer_function", process_num=[1.0, 0.0, 0.0], process_den=[1.0, 0.0, 0.0]),
                "controller",
            ),
            H,
        )
