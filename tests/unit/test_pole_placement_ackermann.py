"""Ackermann's formula (controller/laws/placement.py): the closed-loop matrices have the asked poles.

For random controllable (observable) pairs, eig(Phi - Gamma L) and eig(F - K C) are the roots of the
given monic polynomial (Ackermann 1972; Åström & Wittenmark 1997, ch. 4); pairs that are not
controllable (observable) are refused, as are polynomials that are not monic of the right degree.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.laws.checks import check_limits, deadzone, sat, sign
from controller.laws.placement import check_monic, feedback_gain, observer_gain, poly_from_roots


def sorted_roots(x: object) -> np.ndarray:
    return np.array(sorted(np.asarray(x, dtype=complex), key=lambda z: (round(z.real, 9), z.imag)))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_feedback_and_observer_gains_place_the_poles(n: int) -> None:
    rng = np.random.default_rng(n)
    roots = list(rng.uniform(-0.9, 0.9, size=n - n % 2)) + ([0.3] if n % 2 else [])
    if n >= 2:
        roots[:2] = [0.5 + 0.3j, 0.5 - 0.3j]
    poly = poly_from_roots(roots)
    for _ in range(3):
        Phi = rng.normal(size=(n, n))
        Gamma = rng.normal(size=n)
        L = feedback_gain(Phi, Gamma, poly)
        assert np.allclose(sorted_roots(np.linalg.eigvals(Phi - np.outer(Gamma, L))), sorted_roots(roots), atol=1e-6)
        C = rng.normal(size=n)
        K = observer_gain(Phi, C, poly)
        assert np.allclose(sorted_roots(np.linalg.eigvals(Phi - np.outer(K, C))), sorted_roots(roots), atol=1e-6)


def test_uncontrollable_and_unobservable_pairs_are_refused() -> None:
    Phi = np.diag([0.5, 0.8])
    poly = poly_from_roots([0.1, 0.2])
    with pytest.raises(ValueError, match="not controllable"):
        feedback_gain(Phi, np.array([1.0, 0.0]), poly)
    with pytest.raises(ValueError, match="not observable"):
        observer_gain(Phi, np.array([0.0, 1.0]), poly)


def test_polynomials() -> None:
    assert np.allclose(poly_from_roots([0.5, 0.25]), [1.0, -0.75, 0.125])
    with pytest.raises(ValueError, match="conjugate pairs"):
        poly_from_roots([0.5 + 0.5j, 0.5])
    # the tolerance is relative to the coefficients' size: large real polynomials are accepted
    assert poly_from_roots([1e4 + 1e3j, 1e4 - 1e3j])[2] == pytest.approx(1.01e8)
    assert check_monic("Aaw", [1.0, 0.2, 0.3], 2).tolist() == [1.0, 0.2, 0.3]
    for bad in ([2.0, 0.2, 0.3], [1.0, 0.2], [1.0, 0.2, 0.3, 0.1]):
        with pytest.raises(ValueError, match="Aaw: expected a monic polynomial"):
            check_monic("Aaw", bad, 2)


def test_the_scalar_maps_at_their_edges() -> None:
    assert check_limits(-1.0, 1.0) == (-1.0, 1.0)
    assert check_limits(-np.inf, np.inf) == (-np.inf, np.inf)
    for lo, hi in ((1.0, 1.0), (2.0, 1.0)):
        with pytest.raises(ValueError, match="u_min: must be < u_max"):
            check_limits(lo, hi)
    assert [sat(x, -1.0, 1.0) for x in (-2.0, -1.0, 0.3, 1.0, 2.0)] == [-1.0, -1.0, 0.3, 1.0, 1.0]
    assert [sign(x) for x in (-2.0, 0.0, 1e-300)] == [-1.0, 0.0, 1.0]
    assert [sign(x, 0.5) for x in (-0.6, -0.5, 0.5, 0.6)] == [-1.0, 0.0, 0.0, 1.0]
    assert [deadzone(x, 0.5) for x in (-0.6, -0.5, 0.5, 0.6)] == [pytest.approx(-0.1), 0.0, 0.0, pytest.approx(0.1)]
