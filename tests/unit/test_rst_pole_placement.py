"""controller/laws/rst_design.py against independent references and the identities of pole placement.

The matrix exponential and the zero-order-hold sampling agree with scipy's (``scipy.linalg.expm``,
``scipy.signal.cont2discrete``) on random processes; the Diophantine solution satisfies
A R + B S = P with the minimal degrees (Åström & Wittenmark 1997, ch. 5); the designed loop has the
specified characteristic polynomial, integral action (R(1) = 0) and unit static gain; the anti-windup
polynomial spans R (none) to A_o and is the polynomial of the given roots.
"""

from __future__ import annotations

import cmath
import math
import warnings

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from controller.laws.rst_design import (
    antiwindup_polynomial,
    continuous_poles,
    design,
    expm,
    poly_from_roots,
    solve_diophantine,
    zoh,
)


@pytest.mark.parametrize("norm", [0.0, 0.1, 0.3, 1.0, 7.0, 60.0])
def test_expm_is_scipys(norm: float) -> None:
    rng = np.random.default_rng(int(norm * 10))
    for n in (1, 2, 3):
        M = rng.normal(size=(n, n))
        M *= norm / max(np.max(np.sum(np.abs(M), axis=1)), 1e-300)
        assert np.allclose(expm(M), scipy.linalg.expm(M), rtol=1e-11, atol=1e-13), (norm, M)


PROCESSES = [
    ([1.0], [1.0, 0.0, 0.0]),  # double integrator
    ([2.0], [0.5, 1.0]),  # first-order lag, den not monic
    ([1.0, 3.0], [1.0, 2.0, 5.0]),  # a zero, complex poles
    ([4.0], [1.0, 1.2, 3.0, 0.7]),  # third order
    ([0.0, 1.0], [2.0, 0.0, 1.0, 0.0]),  # a leading zero in num, poles at 0 and +-j/sqrt 2
]


@pytest.mark.parametrize(("num", "den"), PROCESSES)
@pytest.mark.parametrize("h", [0.01, 0.3])
def test_zoh_is_scipys(num: list[float], den: list[float], h: float) -> None:
    B, A = zoh(num, den, h)
    with warnings.catch_warnings():  # scipy's own note on a leading zero of num
        warnings.simplefilter("ignore")
        nd, dd, _ = scipy.signal.cont2discrete((num, den), h, method="zoh")
    nd, dd = np.atleast_1d(np.squeeze(nd)), np.atleast_1d(np.squeeze(dd))
    n = len(den) - 1
    nd = np.pad(nd, (n + 1 - nd.size, 0))  # both in q^-1, leading coefficient first
    assert A[0] == pytest.approx(1.0)
    assert np.allclose(A, dd / dd[0], rtol=1e-9, atol=1e-12)
    assert np.allclose(B, nd / dd[0], rtol=1e-7, atol=1e-14)
    assert B[0] == 0.0  # one sample of delay through the hold


def test_zoh_refuses_improper_or_degenerate_processes() -> None:
    with pytest.raises(ValueError, match="process_den"):
        zoh([1.0], [2.0], 0.1)
    with pytest.raises(ValueError, match="process_num"):
        zoh([1.0, 0.0], [1.0, 1.0], 0.1)
    with pytest.raises(ValueError, match="process_num"):
        zoh([0.0], [1.0, 1.0], 0.1)
    with pytest.raises(ValueError, match="dt"):
        zoh([1.0], [1.0, 1.0], 0.0)
    B, A = zoh([1.0], [0.0, 1.0, 1.0], 0.1)  # a leading zero of den is not a degree
    assert A.size == 2 and np.array_equal(B, zoh([1.0], [1.0, 1.0], 0.1)[0])


@pytest.mark.parametrize("zeta", [0.2, 0.7, 1.0, 1.5, 3.0])
def test_continuous_poles_are_exp_of_the_roots(zeta: float) -> None:
    omega, h = 4.0, 0.05
    s = np.roots([1.0, 2 * zeta * omega, omega**2])
    expected = sorted((cmath.exp(r * h) for r in s), key=lambda z: (z.real, z.imag))
    got = sorted(continuous_poles(omega, zeta, h), key=lambda z: (z.real, z.imag))
    assert np.allclose(got, expected, rtol=1e-7, atol=1e-9)
    p = poly_from_roots(got)
    assert np.allclose(
        p, [1.0, -2 * math.exp(-zeta * omega * h) * _cosh_or_cos(zeta, omega, h), math.exp(-2 * zeta * omega * h)]
    )
    for bad in ((0.0, 1.0), (1.0, 0.0), (-1.0, 1.0)):
        with pytest.raises(ValueError, match="omega, zeta"):
            continuous_poles(*bad, h)


def _cosh_or_cos(zeta: float, omega: float, h: float) -> float:
    w = omega * math.sqrt(abs(1 - zeta * zeta)) * h
    return math.cosh(w) if zeta > 1 else math.cos(w)


def test_poly_from_roots_needs_conjugate_pairs() -> None:
    assert np.allclose(poly_from_roots([0.5, 0.25]), [1.0, -0.75, 0.125])
    assert np.allclose(poly_from_roots([0.5 + 0.5j, 0.5 - 0.5j]), [1.0, -1.0, 0.5])
    with pytest.raises(ValueError, match="conjugate pairs"):
        poly_from_roots([0.5 + 0.5j, 0.5 + 0.5j])


@pytest.mark.parametrize("seed", range(6))
def test_the_diophantine_solution_is_the_minimal_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    na = 1 + seed % 3
    nb = 1 + (seed // 2) % 2
    A = np.r_[1.0, rng.normal(size=na)]
    B = np.r_[0.0, rng.normal(size=nb)] * 10.0 ** rng.uniform(-6, 0)  # tiny B: solved with B / max|B|
    P = np.r_[1.0, rng.normal(size=na + nb - 1)] if na + nb > 1 else np.array([1.0])
    R, S = solve_diophantine(A, B, P)
    assert R.size == nb and S.size == na  # deg R = deg B - 1, deg S = deg A - 1
    lhs = np.polyadd(np.convolve(A, R)[::-1], np.convolve(B, S)[::-1])[::-1]
    assert np.allclose(np.pad(lhs, (0, max(0, P.size - lhs.size))), np.pad(P, (0, max(0, lhs.size - P.size))))
    assert R[0] == pytest.approx(1.0)  # monic, since B[0] = 0


def test_the_diophantine_errors() -> None:
    A, B = np.array([1.0, -0.5]), np.array([0.0, 1.0])
    with pytest.raises(ValueError, match="at most deg A"):
        solve_diophantine(A, B, np.array([1.0, 0.1, 0.1]))
    assert solve_diophantine(A, B, np.array([1.0, 0.1]))[1] == pytest.approx([0.6])  # (1 - .5 q) + q s = 1 + .1 q
    with pytest.raises(ValueError, match="B = 0"):
        solve_diophantine(np.array([1.0, -0.5, 0.1]), np.zeros(2), np.array([1.0]))
    common = np.convolve([1.0, -0.5], [1.0, 0.2])
    with pytest.raises(ValueError, match="common factor"):
        solve_diophantine(common, np.convolve([0.0, 1.0], [1.0, -0.5]), np.array([1.0, 0.1, 0.0]))


@pytest.mark.parametrize("integral", [True, False])
def test_the_designed_loop_has_its_poles_integral_action_and_unit_gain(integral: bool) -> None:
    h = 0.01
    B, A = zoh([1.0], [1.0, 0.0, 0.0], h)
    Am = poly_from_roots(continuous_poles(10.0, 0.7, h))
    Ao = poly_from_roots([math.exp(-20 * h)] * (2 if integral else 1))
    d = design(B, A, Am, Ao, integral=integral)
    P = np.convolve(Am, Ao)
    assert np.allclose(d.closed_loop[: P.size], P, atol=1e-9) and np.allclose(d.closed_loop[P.size :], 0, atol=1e-9)
    assert d.R[0] == 1.0
    assert (abs(np.sum(d.R)) < 1e-12) == integral  # R(1) = 0: R contains 1 - q^-1
    # static gain r -> y: B(1) T(1) / (A(1) R(1) + B(1) S(1)) = 1
    gain = np.sum(B) * np.sum(d.T) / np.sum(d.closed_loop)
    assert gain == pytest.approx(1.0, rel=1e-9)
    assert np.allclose(d.T / d.T[0], Ao / Ao[0])  # T = A_o A_m(1) / B(1)
    if not integral:  # (with integral action a zero at 1 is a common factor with 1 - q^-1)
        with pytest.raises(ValueError, match=r"B\(1\) = 0"):
            design(np.array([0.0, 1.0, -1.0]), np.array([1.0, -0.5, 0.1]), Am, Ao, integral=False)


def test_antiwindup_spans_r_to_ao_and_places_given_roots() -> None:
    h = 0.01
    B, A = zoh([1.0], [1.0, 0.0, 0.0], h)
    Am = poly_from_roots(continuous_poles(10.0, 0.7, h))
    Ao = poly_from_roots([0.8, 0.8])
    d = design(B, A, Am, Ao)
    n = d.R.size
    assert np.array_equal(antiwindup_polynomial(d, "R"), d.R)
    ao = antiwindup_polynomial(d, "Ao")
    assert ao.size == n and np.allclose(ao[: Ao.size], Ao) and np.all(ao[Ao.size :] == 0)
    assert np.allclose(antiwindup_polynomial(d, "blend", 0.0), d.R)
    assert np.allclose(antiwindup_polynomial(d, "blend", 1.0), ao)
    half = antiwindup_polynomial(d, "blend", 0.5)
    assert half[0] == 1.0 and np.allclose(half[1:], (d.R[1:] + ao[1:]) / 2)
    for bad in (-1e-9, 1.0 + 1e-9):
        with pytest.raises(ValueError, match="aw_blend"):
            antiwindup_polynomial(d, "blend", bad)
    roots = [0.5] + [0.3] * (n - 2)
    assert np.allclose(antiwindup_polynomial(d, "poles", poles=roots), np.poly(roots))
    with pytest.raises(ValueError, match=f"expected {n - 1} roots"):
        antiwindup_polynomial(d, "poles", poles=roots[:-1])
    with pytest.raises(ValueError, match="expected"):
        antiwindup_polynomial(d, "poles")
    with pytest.raises(ValueError, match="unit circle"):
        antiwindup_polynomial(d, "poles", poles=[1.0] + [0.3] * (n - 2))
    with pytest.raises(ValueError, match="aw: expected"):
        antiwindup_polynomial(d, "nope")
    big = design(B, A, Am, poly_from_roots([0.8, 0.8]))
    too_long = type(big)(**{**big.__dict__, "Ao": np.ones(n + 1)})
    with pytest.raises(ValueError, match="use aw = 'poles'"):
        antiwindup_polynomial(too_long, "Ao")
