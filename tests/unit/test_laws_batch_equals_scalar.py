"""The batch laws (controller/laws/batch/) are N scalar laws, sample for sample, to round-off.

The batch form promises "operation for operation" the scalar law: so N scalar laws with random
numbers of one structure, driven by the same random measurements, give the batch law's commands and
signals column by column, for every structure the batch form has (each PID anti-windup, source,
feedback and derivative form; open loop; each compensator on a PID). Laws that differ in structure
are refused naming what differs.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from controller.laws.base import ControlLaw, Measurement
from controller.laws.batch import base as bbase
from controller.laws.batch.base import BatchMeasurement, NotBatchable
from controller.laws.batch.build import batch_law
from controller.laws.checks import deadzone as deadzone_scalar
from controller.laws.checks import sign as sign_scalar
from controller.laws.composite import CompensatedLaw
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.open_loop import OpenLoop
from controller.laws.pid import PID

H = 0.01
N_POINTS = 5


def run_both(laws: list[ControlLaw], steps: int = 120, seed: int = 0) -> None:
    rng = random.Random(seed)
    batch = batch_law(laws)
    n = len(laws)
    for k in range(steps):
        r = np.array([math.sin(0.05 * k + i) + (k > steps // 2) for i in range(n)])
        y = np.array([rng.uniform(-1, 1) for _ in range(n)])
        v = np.array([rng.choice([0.0, rng.uniform(-1, 1)]) for _ in range(n)])
        applied = np.array([rng.uniform(-2, 2) for _ in range(n)])
        saturated = np.array([rng.random() < 0.3 for _ in range(n)])
        t = k * H
        got = batch.update(r, BatchMeasurement(t, y, v, applied, saturated))
        want = [
            law.update(float(r[i]), Measurement(t, float(y[i]), float(v[i]), float(applied[i]), bool(saturated[i])))
            for i, law in enumerate(laws)
        ]
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12), k
        sig = batch.signals()
        for i, law in enumerate(laws):
            for key, value in law.signals().items():
                assert key in sig, key
                assert np.asarray(sig[key])[i] == pytest.approx(value, rel=1e-12, abs=1e-12), (k, key)


def pids(rng: random.Random, **structure: Any) -> list[ControlLaw]:
    out: list[ControlLaw] = []
    for _ in range(N_POINTS):
        lim = rng.uniform(0.3, 1.5)
        kw = dict(structure)
        if kw.get("antiwindup", "none") != "none" or "source" in kw:
            kw |= {"u_min": -lim * rng.uniform(0.5, 1.0), "u_max": lim}
        if kw.get("antiwindup") in ("tracking",):
            kw["Tt"] = rng.uniform(0.05, 0.5)
        out.append(
            PID(
                H,
                rng.uniform(0.5, 4.0),
                rng.uniform(0.05, 1.0) if structure.get("integral", True) else math.inf,
                rng.choice([0.0, rng.uniform(0.01, 0.2)]),
                rng.uniform(3.0, 20.0),
                rng.uniform(0.0, 1.0),
                rng.uniform(0.0, 1.0),
                deadzone=rng.choice([0.0, rng.uniform(0.0, 0.2)]),
                u_ff=rng.uniform(-0.3, 0.3),
                **{k: v for k, v in kw.items() if k != "integral"},
            )
        )
    return out


@pytest.mark.parametrize(
    "structure",
    [
        {},
        {"integral": False},
        {"antiwindup": "tracking", "source": "model"},
        {"antiwindup": "tracking", "source": "applied"},
        {"antiwindup": "clamping", "source": "model"},
        {"antiwindup": "clamping", "source": "applied"},
        {"antiwindup": "clamping", "source": "model", "integral": False},
        {"feedback": "velocity"},
        {"derivative": "velocity"},
    ],
)
def test_batch_pid_is_n_scalar_pids(structure: dict[str, Any]) -> None:
    run_both(pids(random.Random(str(structure)), **structure))


def test_batch_open_loop_is_n_scalar_open_loops() -> None:
    for command in ("zero", "reference"):
        run_both([OpenLoop(H, command) for _ in range(3)])

    def scaled_sine(a: float) -> Callable[[float], float]:
        return lambda t: a * math.sin(t)

    run_both([OpenLoop(H, "profile", profile=scaled_sine(a)) for a in (0.5, 1.0, 2.0)])


COMPENSATORS: dict[str, Callable[[random.Random], Any]] = {
    "coulomb-velocity": lambda g: CoulombFeedforward(H, g.uniform(0, 1), "velocity", deadband=g.uniform(0, 0.3)),
    "coulomb-reference": lambda g: CoulombFeedforward(H, g.uniform(0, 1), "reference", deadband=g.uniform(0, 0.3)),
    "coulomb-reference-velocity": lambda g: CoulombFeedforward(H, g.uniform(0, 1), "reference_velocity"),
    "adaptive": lambda g: AdaptiveCoulomb(H, g.uniform(1, 50), g.uniform(0.5, 2), g.uniform(0, 0.2), g.uniform(0, 1)),
    "knocker": lambda g: Knocker(
        H, g.uniform(0, 1), g.choice([H, 2 * H]), g.choice([4 * H, 5 * H]), g.uniform(0, 0.05)
    ),
    "dither-sine": lambda g: Dither(H, g.uniform(0, 1), g.uniform(1, 20), "sine", g.uniform(0, 6)),
    "dither-square": lambda g: Dither(H, g.uniform(0, 1), g.uniform(1, 20), "square", g.uniform(0, 6)),
}


@pytest.mark.parametrize("kind", list(COMPENSATORS))
def test_batch_compensated_pid_is_n_scalar_ones(kind: str) -> None:
    rng = random.Random(kind)
    bases = pids(rng, antiwindup="tracking", source="applied")
    laws: list[ControlLaw] = [CompensatedLaw(b, [COMPENSATORS[kind](rng)]) for b in bases]
    run_both(laws, seed=len(kind))


def test_two_compensators_add() -> None:
    rng = random.Random(3)
    bases = pids(rng)
    laws: list[ControlLaw] = [
        CompensatedLaw(b, [COMPENSATORS["coulomb-velocity"](rng), COMPENSATORS["dither-sine"](rng)]) for b in bases
    ]
    run_both(laws)


def test_structures_that_differ_are_refused_naming_what() -> None:
    rng = random.Random(1)
    with pytest.raises(ValueError, match="at least one"):
        batch_law([])
    with pytest.raises(NotBatchable, match=r"controller\.law differs"):
        batch_law([PID(H, 1.0), OpenLoop(H)])
    for key, a, b in (
        ("controller.antiwindup", {"antiwindup": "tracking"}, {"antiwindup": "clamping"}),
        ("controller.source", {"antiwindup": "tracking", "source": "model"}, {"antiwindup": "tracking"}),
        ("controller.feedback", {}, {"feedback": "velocity"}),
        ("controller.derivative", {}, {"derivative": "velocity"}),
    ):
        kw_a: dict[str, Any] = a | ({"u_min": -1.0, "u_max": 1.0} if "antiwindup" in a else {})
        kw_b: dict[str, Any] = b | ({"u_min": -1.0, "u_max": 1.0} if "antiwindup" in b else {})
        with pytest.raises(NotBatchable, match=key):
            batch_law([PID(H, 1.0, 1.0, **kw_a), PID(H, 1.0, 1.0, **kw_b)])
    with pytest.raises(NotBatchable, match="integral action"):
        batch_law([PID(H, 1.0, 1.0), PID(H, 1.0)])
    with pytest.raises(NotBatchable, match="dt"):
        batch_law([PID(H, 1.0), PID(2 * H, 1.0)])
    with pytest.raises(NotBatchable, match="compensation differs"):
        batch_law(
            [
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["knocker"](rng)]),
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["adaptive"](rng)]),
            ]
        )
    with pytest.raises(NotBatchable, match=r"dither\.waveform"):
        batch_law(
            [
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["dither-sine"](rng)]),
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["dither-square"](rng)]),
            ]
        )
    with pytest.raises(NotBatchable, match=r"coulomb\.sign_of"):
        batch_law(
            [
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["coulomb-velocity"](rng)]),
                CompensatedLaw(PID(H, 1.0), [COMPENSATORS["coulomb-reference"](rng)]),
            ]
        )


def test_the_elementwise_helpers_are_the_scalar_ones() -> None:
    xs = [-2.0, -0.5, -0.1, 0.0, 0.1, 0.5, 2.0]
    for eta in (0.0, 0.1, 0.5):
        assert bbase.deadzone(np.array(xs), np.full(len(xs), eta)).tolist() == [deadzone_scalar(x, eta) for x in xs]
        assert bbase.sign(np.array(xs), eta).tolist() == [sign_scalar(x, eta) for x in xs]
    assert bbase.sat(np.array(xs), np.full(7, -1.0), np.full(7, 1.0)).tolist() == [max(-1.0, min(1.0, x)) for x in xs]
