"""The state-space and RST laws are their anti-windup equations (docs/theory.md §aw-observer, §aw-rst).

Observer form (Åström & Wittenmark 1997, Sec. 9.4): x(k+1) = F x + G y + H r + K (u - v),
v = C x + D y + E r, u = sat(v). RST: Aaw v = T r - S y + (Aaw - R) u, u = sat(v), with R made monic
(every polynomial divided by R's leading coefficient) and Aaw = R meaning no anti-windup. Both are
written out here and run against the laws on random controllers with the law's own saturation model.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.laws.base import Measurement
from controller.laws.rst import RST
from controller.laws.statespace import StateSpaceController, antiwindup_gain


def meas(y: float, v: float = 0.0) -> Measurement:
    return Measurement(t=0.0, position=y, velocity=v, applied_torque=0.0, saturated=False)


def signals(rng: np.random.Generator, n: int = 150) -> tuple[np.ndarray, np.ndarray]:
    r = np.where(np.arange(n) < n // 2, 1.0, -0.5)
    return r, np.cumsum(rng.uniform(-0.05, 0.06, size=n))


@pytest.mark.parametrize("seed", range(6))
def test_statespace_is_the_observer_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 1 + seed % 3
    F = rng.uniform(-0.5, 0.5, size=(n, n)) / n + 0.5 * np.eye(n)
    G, C, H, K = (rng.normal(size=n) for _ in range(4))
    D, E, lim = rng.normal(), rng.normal(), rng.uniform(0.2, 1.0)
    feedback = "velocity" if seed == 5 else "position"
    law = StateSpaceController(
        0.01, F, G, C, D, H, E, aw_gain=K, source="model", u_min=-lim, u_max=lim, feedback=feedback
    )
    r, y = signals(rng)
    x = np.zeros(n)
    pending = None
    for rk, yk in zip(r, y, strict=True):
        if pending is not None:
            yp, rp, vp, up = pending
            x = F @ x + G * yp + H * rp + K * (up - vp)
        v = C @ x + D * yk + E * rk
        u = min(max(v, -lim), lim)
        pending = (yk, rk, v, u)
        m = meas(0.0, yk) if feedback == "velocity" else meas(yk)
        assert law.update(float(rk), m) == pytest.approx(u, rel=1e-9, abs=1e-12)
        sig = law.signals()
        assert sig["v"] == pytest.approx(v, rel=1e-9, abs=1e-12)
        assert all(sig[f"x{i}"] == pytest.approx(x[i], rel=1e-9, abs=1e-12) for i in range(n))
    assert np.allclose(law.F0, F - np.outer(K, C))
    law.reset()
    assert np.all(law.x == 0.0) and law.signals()["v"] == 0.0


def test_the_antiwindup_gain_from_its_poles_or_polynomial() -> None:
    F = np.array([[1.0, 0.1], [0.0, 1.0]])
    C = np.array([1.0, 0.0])
    K = antiwindup_gain(F, C, poles=[0.5, 0.6])
    assert np.allclose(sorted(np.linalg.eigvals(F - np.outer(K, C)).real), [0.5, 0.6])
    assert np.allclose(antiwindup_gain(F, C, poly=[1.0, -1.1, 0.3]), K)
    assert np.array_equal(antiwindup_gain(F, C), np.zeros(2))  # none given: no anti-windup
    assert np.array_equal(antiwindup_gain(F, C, gain=[0.1, 0.2]), [0.1, 0.2])
    with pytest.raises(ValueError, match="at most one"):
        antiwindup_gain(F, C, gain=[0.1, 0.2], poles=[0.5, 0.6])
    with pytest.raises(ValueError, match="at most one"):
        antiwindup_gain(F, C, poles=[0.5, 0.6], poly=[1.0, -1.1, 0.3])
    with pytest.raises(ValueError, match="aw_poles: expected 2"):
        antiwindup_gain(F, C, poles=[0.5])
    with pytest.raises(ValueError, match="aw_gain: expected 2"):
        antiwindup_gain(F, C, gain=[0.1])
    with pytest.raises(ValueError, match="F: expected a square"):
        StateSpaceController(0.01, [[1.0, 0.0]], [1.0], [1.0])
    with pytest.raises(ValueError, match="G: expected 1"):
        StateSpaceController(0.01, [[0.5]], [1.0, 2.0], [1.0])


@pytest.mark.parametrize("seed", range(6))
def test_rst_is_its_antiwindup_difference_equation(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    nr = seed % 3
    R = np.r_[rng.uniform(0.5, 2.0), rng.uniform(-0.5, 0.5, size=nr)]  # not monic: normalised
    S, T = rng.normal(size=1 + seed % 2), rng.normal(size=1 + (seed + 1) % 3)
    Aaw = None if seed % 2 else np.r_[1.0, rng.uniform(-0.3, 0.3, size=nr)]
    lim = rng.uniform(0.3, 1.0)
    law = RST(
        0.01, list(R), list(S), list(T), None if Aaw is None else list(Aaw), source="model", u_min=-lim, u_max=lim
    )
    Rm, Sm, Tm = R / R[0], S / R[0], T / R[0]
    A = Rm if Aaw is None else Aaw
    r, y = signals(rng)
    vs: list[float] = []
    us: list[float] = []

    def past(seq, k: int, i: int) -> float:
        return float(seq[k - i]) if k - i >= 0 else 0.0  # zero initial histories

    for k in range(len(r)):
        v = sum(Tm[i] * past(r, k, i) for i in range(Tm.size)) - sum(Sm[i] * past(y, k, i) for i in range(Sm.size))
        v += sum(-A[i] * past(vs, k, i) + (A[i] - Rm[i]) * past(us, k, i) for i in range(1, A.size))
        u = min(max(v, -lim), lim)
        vs.append(v)
        us.append(u)
        assert law.update(float(r[k]), meas(float(y[k]))) == pytest.approx(u, rel=1e-9, abs=1e-12), k
        assert law.signals() == {"v": pytest.approx(v, rel=1e-9, abs=1e-12), "u": pytest.approx(u)}
    law.reset()
    assert law.update(0.0, meas(0.0)) == 0.0


def test_rst_refuses_what_it_cannot_run() -> None:
    with pytest.raises(ValueError, match="R: the leading coefficient"):
        RST(0.01, [0.0, 1.0], [1.0], [1.0])
    with pytest.raises(ValueError, match="Aaw: must be monic"):
        RST(0.01, [1.0, 0.5], [1.0], [1.0], [2.0, 0.5])
    with pytest.raises(ValueError, match="Aaw: must be monic"):
        RST(0.01, [1.0, 0.5], [1.0], [1.0], [1.0])
    with pytest.raises(ValueError, match="S: expected at least 1"):
        RST(0.01, [1.0], [], [1.0])
    with pytest.raises(ValueError, match="T: expected at least 1"):
        RST(0.01, [1.0], [1.0], [float("nan")])
