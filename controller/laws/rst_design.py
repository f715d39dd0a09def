"""RST design by pole placement: solve the Diophantine equation A R + B S = A_m A_o (Åström and
Wittenmark, "Computer-Controlled Systems", 1997, ch. 5), numpy only.

Polynomials are coefficient arrays in the delay operator q^-1, leading coefficient first:
A = [1, a1, ..., an], B = [0, b1, ..., bn] (one sample of delay from the zero-order hold).

    process      B/A: a continuous transfer function sampled with a zero-order hold at h
    A R + B S = A_m A_o,   R = R_f R'   (R_f = 1 - q^-1 for integral action)
    T = A_o A_m(1) / B(1)                (unit static gain from r to y; the observer cancels in r -> y)

The minimal-degree solution (deg S = deg(A R_f) - 1, deg R' = deg B - 1) is the unique solution of
a Sylvester system. Anti-windup (Åström and Hägglund, "Advanced PID Control", 2006, ch. 3.5):
A_aw v = T r - S y + (A_aw - R) u with A_aw = R (none), A_o (the usual choice), or any monic
polynomial of R's degree with stable roots, e.g. the blend (1 - lam) R + lam A_o.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small, well-scaled matrices)."""
    norm = float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0
    k = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    A = M / 2.0**k
    out = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for i in range(1, 20):
        term = term @ A / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def zoh(num: Sequence[float], den: Sequence[float], h: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, A) in q^-1 of the continuous num(s)/den(s) (coefficients highest power first, strictly
    proper) sampled with a zero-order hold at period h."""
    den_ = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num_ = np.trim_zeros(np.asarray(num, dtype=float), "f")
    if den_.size < 2:
        raise ValueError(f"process_den: needs degree >= 1, got {list(den)!r}")
    if num_.size == 0 or num_.size >= den_.size:
        raise ValueError(
            f"process_num: must be nonzero and of lower degree than process_den (strictly "
            f"proper), got {list(num)!r} over {list(den)!r}"
        )
    if not h > 0:
        raise ValueError(f"dt: must be > 0, got {h!r}")
    n = den_.size - 1
    a = den_ / den_[0]
    b = np.concatenate([np.zeros(n - num_.size), num_ / den_[0]])
    # controllable companion form: x' = Ac x + Bc u, y = Cc x
    Ac = np.zeros((n, n))
    Ac[0, :] = -a[1:]
    Ac[1:, :-1] = np.eye(n - 1)
    Bc = np.zeros(n)
    Bc[0] = 1.0
    Cc = b
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = Ac * h, Bc * h
    E = expm(M)
    Phi, Gamma = E[:n, :n], E[:n, n]
    A = np.poly(Phi).real
    # B = A * (Markov parameters C Phi^(k-1) Gamma), truncated: no cancellation of O(1) numbers
    markov = np.zeros(n + 1)
    x = Gamma.copy()
    for k in range(1, n + 1):
        markov[k] = Cc @ x
        x = Phi @ x
    B = np.array([sum(A[i] * markov[k - i] for i in range(k)) for k in range(n + 1)])
    return B, A


def continuous_poles(omega: float, zeta: float, h: float) -> list[complex]:
    """The two discrete poles exp(s h) of s^2 + 2 zeta omega s + omega^2."""
    if not omega > 0 or not zeta > 0:
        raise ValueError(f"omega, zeta: must be > 0, got omega={omega!r}, zeta={zeta!r}")
    if zeta >= 1.0:
        d = omega * math.sqrt(zeta * zeta - 1.0)
        roots = [-zeta * omega + d, -zeta * omega - d]
        return [complex(math.exp(x * h)) for x in roots]
    s = complex(-zeta * omega, omega * math.sqrt(1.0 - zeta * zeta))
    z = complex(np.exp(s * h))
    return [z, z.conjugate()]


def poly_from_roots(roots: Sequence[complex]) -> np.ndarray:
    c = np.poly(np.asarray(roots, dtype=complex))
    if np.max(np.abs(c.imag), initial=0.0) > 1e-9:
        raise ValueError(f"poles: complex poles must come in conjugate pairs, got {list(roots)!r}")
    return c.real.copy()


def sylvester(a: np.ndarray, b: np.ndarray, nr: int, ns: int) -> np.ndarray:
    """Matrix M with M @ [r0..r_nr, s0..s_ns] = coefficients of a r + b s."""
    rows = max(a.size + nr, b.size + ns)
    M = np.zeros((rows, nr + 1 + ns + 1))
    for j in range(nr + 1):
        M[j : j + a.size, j] = a
    for j in range(ns + 1):
        M[j : j + b.size, nr + 1 + j] = b
    return M


def solve_diophantine(A: np.ndarray, B: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimal (R, S) with A R + B S = P: deg S = deg A - 1, deg R = deg B - 1 (B[0] = 0 so R is monic
    when A and P are). Raises when A and B have a common factor (the system is singular) or when P's
    degree exceeds deg A + deg B - 1."""
    A, B, P = (np.trim_zeros(np.asarray(x, dtype=float), "b") for x in (A, B, P))
    na, nb = A.size - 1, B.size - 1
    nr, ns = nb - 1, na - 1
    if P.size - 1 > na + nb - 1:
        raise ValueError(
            f"poles: A_m A_o has degree {P.size - 1}, at most deg A + deg B - 1 = {na + nb - 1} "
            f"can be placed with the minimal controller"
        )
    scale = float(np.max(np.abs(B))) if B.size else 0.0  # B is tiny at short h: solve with B / max|B|
    if scale == 0.0:
        raise ValueError("process: B = 0, nothing to control")
    M = sylvester(A, B / scale, nr, ns)
    rhs = np.zeros(M.shape[0])
    rhs[: P.size] = P
    if np.linalg.cond(M) > 1e12:
        raise ValueError("process: A and B have a common factor; the Diophantine equation has no solution")
    x = np.linalg.solve(M, rhs)
    return x[: nr + 1], x[nr + 1 :] / scale


@dataclass(frozen=True)
class RSTDesign:
    A: np.ndarray
    B: np.ndarray
    Am: np.ndarray
    Ao: np.ndarray
    R: np.ndarray
    S: np.ndarray
    T: np.ndarray

    @property
    def closed_loop(self) -> np.ndarray:
        """A R + B S (equal to A_m A_o up to rounding)."""
        return polyadd(np.convolve(self.A, self.R), np.convolve(self.B, self.S))


def polyadd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.size, b.size)
    return np.pad(a, (0, n - a.size)) + np.pad(b, (0, n - b.size))


def design(B: np.ndarray, A: np.ndarray, Am: np.ndarray, Ao: np.ndarray, integral: bool = True) -> RSTDesign:
    """R, S, T for the process B/A with closed-loop polynomial Am and observer polynomial Ao."""
    Rf = np.array([1.0, -1.0]) if integral else np.array([1.0])
    ARf = np.convolve(A, Rf)
    P = np.convolve(Am, Ao)
    Rp, S = solve_diophantine(ARf, B, P)
    R = np.convolve(Rf, Rp)
    # R(0) is 1 up to rounding (B has no q^0 term); make it exactly monic, scaling S along
    S = S / R[0]
    R = R / R[0]
    R[0] = 1.0
    B1 = float(np.sum(B))
    if B1 == 0.0:
        raise ValueError("process: B(1) = 0 (a zero at z = 1), the static gain cannot be set by T")
    T = Ao * (float(np.sum(Am)) / B1)
    return RSTDesign(A=A, B=B, Am=Am, Ao=Ao, R=R, S=S, T=T)


def antiwindup_polynomial(
    d: RSTDesign, choice: str, blend: float = 1.0, poles: Sequence[complex] | None = None
) -> np.ndarray:
    """A_aw of R's degree: 'R' (no anti-windup), 'Ao' (padded to R's degree with roots at 0), 'blend'
    ((1 - blend) R + blend Ao: from none to Ao), 'poles' (a user polynomial from its roots)."""
    n = d.R.size
    Ao = np.pad(d.Ao, (0, max(0, n - d.Ao.size)))
    if Ao.size > n:
        raise ValueError(f"Aaw: A_o has degree {d.Ao.size - 1}, more than R's {n - 1}; use aw = 'poles'")
    if choice == "R":
        return d.R.copy()
    if choice == "Ao":
        return Ao
    if choice == "blend":
        if not 0.0 <= blend <= 1.0:
            raise ValueError(f"aw_blend: must be in [0, 1], got {blend!r}")
        out = (1.0 - blend) * d.R + blend * Ao
        out[0] = 1.0  # both are monic; keep it exact
        return out
    if choice == "poles":
        if poles is None or len(poles) != n - 1:
            raise ValueError(f"aw_poles: expected {n - 1} roots (the degree of R), got {poles!r}")
        if max(abs(complex(p)) for p in poles) >= 1.0:
            raise ValueError(f"aw_poles: must lie inside the unit circle, got {list(poles)!r}")
        return poly_from_roots(poles)
    raise ValueError(f"aw: expected one of 'R', 'Ao', 'blend', 'poles', got {choice!r}")
