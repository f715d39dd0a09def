"""The control laws' defaults are the textbook settings docs/theory.md states, and their bounds the physics.

PID (Åström & Hägglund 2006, docs/theory.md §pid-discrete): b = 1 (the error itself in P), c = 0 (no
derivative kick), N = 10 (the middle of 3..20), no integral (Ti = inf) and no derivative (Td = 0)
unless asked, the tracking time Tt = sqrt(Ti Td), or Ti without derivative action, no anti-windup,
no deadzone, no feed-forward. The LuGre observer's model (docs/theory.md §comp-lugre-observer)
defaults to Table I of Canudas de Wit et al. (1995), the same set as the plant's LuGre model.
Compensators default to no deadband, no prior and no phase.
"""

from __future__ import annotations

import inspect
import math

import pytest

from controller.laws.base import Measurement
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import LuGreObserver
from controller.laws.pid import PID
from plant_emulator.friction.lugre import LuGreParams


def defaults(cls) -> dict[str, object]:
    return {
        k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if p.default is not inspect._empty
    }


def meas(y: float, v: float = 0.0) -> Measurement:
    return Measurement(t=0.0, position=y, velocity=v, applied_torque=0.0, saturated=False)


def test_pid_defaults_are_the_textbook_settings() -> None:
    d = defaults(PID)
    assert (d["Ti"], d["Td"], d["N"], d["b"], d["c"]) == (math.inf, 0.0, 10.0, 1.0, 0.0)
    assert (d["antiwindup"], d["Tt"], d["deadzone"], d["u_ff"], d["derivative"]) == ("none", None, 0.0, 0.0, "filter")


@pytest.mark.parametrize(("Ti", "Td"), [(0.5, 0.1), (0.4, 0.0)])
def test_the_default_tracking_time_is_sqrt_ti_td_or_ti(Ti: float, Td: float) -> None:
    h, K = 0.01, 2.0
    Tt = math.sqrt(Ti * Td) if Td > 0 else Ti
    a = PID(h, K, Ti, Td, antiwindup="tracking", source="model", u_min=-1.0, u_max=1.0)
    b = PID(h, K, Ti, Td, antiwindup="tracking", Tt=Tt, source="model", u_min=-1.0, u_max=1.0)
    other = PID(h, K, Ti, Td, antiwindup="tracking", Tt=2 * Tt, source="model", u_min=-1.0, u_max=1.0)
    ua, ub, uo = [], [], []
    for k in range(200):
        y = 0.002 * k
        ua.append(a.update(1.0, meas(y)))
        ub.append(b.update(1.0, meas(y)))
        uo.append(other.update(1.0, meas(y)))
    assert ua == ub
    assert a.I == b.I != other.I  # the tracking time matters while saturated: the default is not just any


def test_pid_without_settings_is_proportional_to_the_error() -> None:
    pid = PID(0.01, 3.0)
    for y in (0.0, 0.3, -0.2, 1.7):
        assert pid.update(1.0, meas(y, v=5.0)) == pytest.approx(3.0 * (1.0 - y))


def test_the_lugre_observer_defaults_to_table_one_as_the_plant_model_does() -> None:
    d = defaults(LuGreObserver)
    table = LuGreParams()
    assert (d["sigma0"], d["sigma1"], d["sigma2"], d["Fc"], d["Fs"], d["vs"]) == (
        1e5,
        math.sqrt(1e5),
        0.4,
        1.0,
        1.5,
        1e-3,
    )
    assert (d["sigma0"], d["sigma1"], d["sigma2"], d["Fc"], d["Fs"], d["vs"]) == (
        table.sigma0,
        table.sigma1,
        table.sigma2,
        table.Fc,
        table.Fs,
        table.vs,
    )
    assert d["k"] == 0.0


def test_compensators_default_to_no_deadband_prior_or_phase() -> None:
    assert defaults(CoulombFeedforward) == {"sign_of": "velocity", "deadband": 0.0}
    assert defaults(AdaptiveCoulomb) == {"v_eps": 0.0, "a0": 0.0}
    assert defaults(Knocker) == {"deadband": 0.0}
    assert defaults(Dither) == {"waveform": "sine", "phase": 0.0}


def test_zero_is_allowed_where_it_switches_a_part_off_and_small_values_everywhere() -> None:
    h = 0.01
    PID(h, 1.0, Ti=1e-9, Td=0.0, N=1e-9, deadzone=0.0)
    PID(h, 1.0, Ti=1.0, antiwindup="tracking", Tt=1e-9, u_min=-1.0, u_max=1.0)
    for bad in ({"Ti": 0.0}, {"Td": -1e-9}, {"N": 0.0}, {"deadzone": -1e-9}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PID(h, 1.0, **bad)  # type: ignore[arg-type]
    LuGreObserver(h, sigma0=1e-9, sigma1=0.0, sigma2=0.0, Fc=1e-9, Fs=1e-9, vs=1e-9, k=0.0)
    for bad in ({"sigma0": 0.0}, {"sigma1": -1e-9}, {"sigma2": -1e-9}, {"vs": 0.0}, {"k": -1e-9}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            LuGreObserver(h, **bad)
    with pytest.raises(ValueError, match="Fc"):
        LuGreObserver(h, Fc=0.0, Fs=0.0)
    with pytest.raises(ValueError, match="Fs"):
        LuGreObserver(h, Fc=1.0, Fs=0.999)
    CoulombFeedforward(h, 0.0, deadband=0.0)
    AdaptiveCoulomb(h, k=1e-9, mass=1e-9, v_eps=0.0)
    Knocker(h, a=0.0, tau=h, hk=2 * h, deadband=0.0)
    Dither(h, amplitude=0.0, frequency=1e-9)
    for make, name in (
        (lambda: CoulombFeedforward(h, -1e-9), "Fc"),
        (lambda: CoulombFeedforward(h, 1.0, deadband=-1e-9), "deadband"),
        (lambda: AdaptiveCoulomb(h, k=0.0, mass=1.0), "k"),
        (lambda: AdaptiveCoulomb(h, k=1.0, mass=0.0), "mass"),
        (lambda: AdaptiveCoulomb(h, k=1.0, mass=1.0, v_eps=-1e-9), "v_eps"),
        (lambda: AdaptiveCoulomb(h, k=1 / h, mass=1.0), "k"),  # k dt < 1
        (lambda: Knocker(h, a=-1e-9, tau=h, hk=2 * h), "a"),
        (lambda: Knocker(h, a=1.0, tau=0.0, hk=2 * h), "tau"),
        (lambda: Knocker(h, a=1.0, tau=h, hk=0.0), "hk"),
        (lambda: Dither(h, amplitude=-1e-9, frequency=1.0), "amplitude"),
        (lambda: Dither(h, amplitude=1.0, frequency=0.0), "frequency"),
    ):
        with pytest.raises(ValueError, match=name):
            make()
    assert AdaptiveCoulomb(h, k=0.999 / h, mass=1.0).k == pytest.approx(0.999 / h)
