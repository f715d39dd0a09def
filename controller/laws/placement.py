"""Pole placement for single-input / single-output pairs (Ackermann's formula), numpy only.

Used for the observer-form anti-windup gain (eig(F - K C)), observers and state feedback
(eig(Phi - Gamma L)). Eigenvalues are those of the discrete-time matrices (inside the unit circle).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def poly_from_roots(roots: Sequence[complex]) -> np.ndarray:
    """Monic characteristic polynomial [1, a1, ..., an]; complex roots must come in conjugate pairs."""
    coeffs = np.poly(np.asarray(roots, dtype=complex))
    if np.max(np.abs(coeffs.imag), initial=0.0) > 1e-9 * max(1.0, float(np.max(np.abs(coeffs.real)))):
        raise ValueError(f"poles: complex poles must come in conjugate pairs, got {list(roots)!r}")
    return coeffs.real.copy()


def check_monic(name: str, poly: Sequence[float], n: int) -> np.ndarray:
    p = np.asarray(poly, dtype=float)
    if p.shape != (n + 1,) or p[0] != 1.0:
        raise ValueError(f"{name}: expected a monic polynomial [1, a1, ..., a{n}] of degree {n}, got {list(poly)!r}")
    return p


def _poly_of_matrix(poly: np.ndarray, M: np.ndarray) -> np.ndarray:
    out = np.zeros_like(M)
    for coeff in poly:  # Horner
        out = out @ M + coeff * np.eye(M.shape[0])
    return out


def observer_gain(F: np.ndarray, C: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """K with char(F - K C) = poly, for F (n, n) and one output row C (n,)."""
    n = F.shape[0]
    O = np.vstack([C @ np.linalg.matrix_power(F, i) for i in range(n)])
    if np.linalg.matrix_rank(O) < n:
        raise ValueError(
            f"C: (F, C) is not observable, so the poles cannot be placed (F={F.tolist()!r}, C={C.tolist()!r})"
        )
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return _poly_of_matrix(poly, F) @ np.linalg.solve(O, e_n)


def feedback_gain(Phi: np.ndarray, Gamma: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """L with char(Phi - Gamma L) = poly, for Phi (n, n) and one input column Gamma (n,)."""
    n = Phi.shape[0]
    W = np.column_stack([np.linalg.matrix_power(Phi, i) @ Gamma for i in range(n)])
    if np.linalg.matrix_rank(W) < n:
        raise ValueError(
            f"Gamma: (Phi, Gamma) is not controllable, so the poles cannot be placed "
            f"(Phi={Phi.tolist()!r}, Gamma={Gamma.tolist()!r})"
        )
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return np.linalg.solve(W.T, e_n) @ _poly_of_matrix(poly, Phi)
