"""Figures and maps pinned from first principles, so that a flipped sign or a changed bound fails a test.

Issue 15, "tests that catch mistakes": hand-made mutants survived the host tier or were caught only by
luck — the Karnopp window doubled, the codec's decode offset sign flipped, the default settling band
2 % -> 5 %, PID clamping's condition inverted, the derivative filter pole changed, the deadzone's
negative side, overshoot measured from y0 instead of the reference. Each test here states the exact
value a correct implementation must give and why.
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import cantools
import numpy as np
import pytest

from controller.laws.base import Measurement
from controller.laws.checks import deadzone, sat
from controller.laws.pid import PID
from hil import metrics
from hil.scenario import MetricsConfig
from hil.wire.codec import DbcCodec, SignalRangeError
from plant_emulator.friction.karnopp import Karnopp, KarnoppParams

# -- metrics on synthetic traces -------------------------------------------------------------------


def first_order_step(tau: float, dt: float, n: int, y0: float = 0.0, r: float = 1.0):
    t = np.arange(n) * dt
    return t, np.full(n, r), r + (y0 - r) * np.exp(-t / tau)


def test_overshoot_of_an_underdamped_second_order_step_is_its_formula() -> None:
    zeta, wn, dt = 0.3, 2.0, 1e-4
    t = np.arange(int(20 / dt)) * dt
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    expected = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))  # 37.23 %
    assert metrics.overshoot_percent(np.ones_like(t), y) == pytest.approx(expected, rel=1e-6)


def test_overshoot_is_measured_from_the_start_towards_the_final_reference() -> None:
    # from y0 = 2 to r = 3 with a peak of 3.25: 25 % of the step of 1 (not 125 %: not from y0)
    y = np.array([2.0, 2.5, 3.25, 3.1, 3.0])
    assert metrics.overshoot_percent(np.full(5, 3.0), y) == pytest.approx(25.0)
    # a downward step overshoots below the reference: 3 -> 2, trough 1.8
    y = np.array([3.0, 2.5, 1.8, 2.0, 2.0])
    assert metrics.overshoot_percent(np.full(5, 2.0), y) == pytest.approx(20.0)
    # never passing the reference: 0, not negative
    assert metrics.overshoot_percent(np.full(4, 1.0), np.array([0.0, 0.5, 0.9, 0.99])) == 0.0
    assert math.isnan(metrics.overshoot_percent(np.full(3, 1.0), np.ones(3)))  # no step
    assert math.isnan(metrics.overshoot_percent(np.zeros(0), np.zeros(0)))


@pytest.mark.parametrize("band", [0.02, 0.05, 0.1])
def test_settling_time_of_a_first_order_step_is_tau_ln_one_over_band(band: float) -> None:
    tau, dt = 0.5, 1e-3
    t, r, y = first_order_step(tau, dt, 10_000)
    exact = tau * math.log(1 / band)  # |y - r| = e^(-t/tau) <= band from here on
    got = metrics.settling_time(t, r, y, band)
    assert exact <= got <= exact + dt + 1e-12  # the first sample inside the band for good


def test_the_default_settling_band_is_two_percent() -> None:
    tau, dt = 0.5, 1e-3
    t, r, y = first_order_step(tau, dt, 10_000)
    assert MetricsConfig().settle_band == 0.02
    two = metrics.settling_time(t, r, y, 0.02)
    assert metrics.settling_time(t, r, y) == two
    ctrl = {"t": t, "reference": r, "position": y}
    assert metrics.summarize(ctrl, {})["settling_s"] == two
    assert two == pytest.approx(tau * math.log(50), abs=dt)


def test_settling_time_edges() -> None:
    t = np.arange(5.0)
    assert math.isnan(metrics.settling_time(t, np.ones(5), np.array([0, 0.5, 1, 1, 1.5])))  # leaves at the end
    assert metrics.settling_time(t, np.full(5, 1.0), np.array([0.0, 1.0, 1.0, 1.0, 1.0])) == 1.0
    assert math.isnan(metrics.settling_time(t, np.ones(5), np.ones(5)))  # no step


def test_iae_of_a_first_order_step_is_the_rectangle_rule_sum() -> None:
    tau, dt, n = 0.2, 1e-3, 5000
    t, r, y = first_order_step(tau, dt, n)
    exact = dt * (1 - math.exp(-n * dt / tau)) / (1 - math.exp(-dt / tau))  # sum of dt e^(-k dt/tau)
    assert metrics.iae(t, r, y) == pytest.approx(exact, rel=1e-9)
    assert math.isnan(metrics.iae(t[:1], r[:1], y[:1]))


def test_limit_cycle_of_a_sine_on_a_ramp_is_its_amplitude_and_period() -> None:
    dt, amp, period = 1e-3, 0.3, 0.25
    t = np.arange(0, 10, dt)
    # a drift plus the cycle; a cosine over whole periods has no linear trend of its own to remove
    x = 2.0 * t + amp * np.cos(2 * math.pi * t / period)
    a, p = metrics.limit_cycle(t, x, window=0.5)
    assert a == pytest.approx(amp, rel=1e-3)
    assert p == pytest.approx(period, rel=1e-3)
    a, p = metrics.limit_cycle(t, 0.5 * t, window=0.5)  # no oscillation: settled
    assert a == 0.0 and math.isnan(p)


def test_limit_cycle_uses_only_the_last_window() -> None:
    dt = 1e-3
    t = np.arange(0, 10, dt)
    x = np.where(t < 5, 0.2 * np.sin(2 * math.pi * t / 0.5), 0.05 * np.cos(2 * math.pi * t / 0.2))
    a, p = metrics.limit_cycle(t, x, window=0.4)  # the last 4 s: the small, fast cycle only
    assert a == pytest.approx(0.05, rel=1e-2) and p == pytest.approx(0.2, rel=1e-2)


def test_tracking_errors_and_fractions() -> None:
    ref = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 0.0, 2.0, 5.0])
    rms, worst = metrics.tracking_errors(ref, y)
    assert rms == pytest.approx(math.sqrt((0 + 1 + 0 + 4) / 4)) and worst == 2.0
    assert metrics.time_fraction(np.array([1.0, 0.0, np.nan, 1.0])) == pytest.approx(2 / 3)


def test_reversal_error_is_the_worst_error_right_after_each_reversal() -> None:
    t = np.arange(0, 4, 0.01)
    ref = np.where(t < 2, t, 4 - t)  # up, then down at t = 2
    y = ref.copy()
    y[(t >= 2) & (t < 2.2)] = ref[(t >= 2) & (t < 2.2)] + 0.3  # stuck for a moment after reversing
    y[t < 0.5] += 1.0  # a large error long before the reversal does not count
    (rev,) = metrics.reversal_times(t, ref)
    assert rev == pytest.approx(2.0, abs=0.011)
    assert metrics.reversal_error(t, ref, y, window=0.25) == pytest.approx(0.3)


def test_breakaway_force_and_windup_area() -> None:
    plant = {
        "v": np.array([0.0, 0.0, 1e-4, 2e-3, 1e-2]),
        "f_ext": np.array([0.5, 1.0, 1.4, -1.6, 1.0]),
        "t": np.arange(5) * 0.1,
        "command": np.array([2.0, 2.0, 0.5, -3.0, 0.0]),
        "applied": np.array([1.0, 1.0, 0.5, -1.0, 0.0]),
    }
    assert metrics.breakaway_force(plant, 1e-3) == 1.6  # |F| when |v| first exceeds 1e-3
    assert metrics.windup_area({}, plant) == pytest.approx((1 + 1 + 0 + 2 + 0) * 0.1)
    assert metrics.integrator_peak({"law_I": np.array([0.1, -0.7, 0.3])}) == 0.7


# -- the codec on a DBC with offsets and negative scales, byte for byte against cantools ---------------

OFFSET_DBC = """VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 291 Offsets: 8 A
 SG_ Temp : 0|12@1+ (0.5,-40) [-40|2007.5] "degC" B
 SG_ Neg : 12|12@1- (-0.25,10) [-501.75|522] "x" B
 SG_ Flip : 24|8@1+ (-2,100) [-410|100] "y" B
 SG_ Big : 32|16@1- (0.01,-250) [-577.68|77.67] "z" B
 SG_ Tail : 48|16@1+ (-0.001,3) [-62.535|3] "w" B
"""


@pytest.fixture(scope="module")
def offset_dbc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("dbc") / "offsets.dbc"
    path.write_text(OFFSET_DBC)
    return path


def test_offsets_and_negative_scales_encode_and_decode_like_cantools(offset_dbc: Path) -> None:
    db = cantools.database.load_file(str(offset_dbc))
    msg = db.get_message_by_name("Offsets")
    mc = DbcCodec(offset_dbc).message("Offsets")
    assert mc.compiled  # the precompiled path is what is tested, not the cantools fallback
    rng = random.Random(5)
    for _ in range(2000):
        raw = {
            "Temp": rng.randrange(0, 4096),
            "Neg": rng.randrange(-2048, 2048),
            "Flip": rng.randrange(0, 256),
            "Big": rng.randrange(-32768, 32768),
            "Tail": rng.randrange(0, 65536),
        }
        values = {s.name: raw[s.name] * s.scale + s.offset for s in msg.signals}
        values = {
            k: min(max(v, msg.get_signal_by_name(k).minimum), msg.get_signal_by_name(k).maximum)
            for k, v in values.items()
        }
        theirs = bytes(msg.encode(values, strict=True))
        assert mc.encode_dict(values) == theirs, values
        expected = msg.decode(theirs, decode_choices=False)
        got = dict(zip(mc.signals, mc.decode(theirs), strict=True))
        for name in mc.signals:
            assert got[name] == pytest.approx(expected[name], abs=1e-9), (name, raw)


def test_the_offset_has_its_sign(offset_dbc: Path) -> None:
    mc = DbcCodec(offset_dbc).message("Offsets")
    # raw 0 of every signal is its offset, physical = raw * scale + offset
    zero = mc.encode_dict({"Temp": -40.0, "Neg": 10.0, "Flip": 100.0, "Big": -250.0, "Tail": 3.0})
    assert zero == bytes(8)
    assert dict(zip(mc.signals, mc.decode(bytes(8)), strict=True)) == {
        "Temp": -40.0,
        "Neg": 10.0,
        "Flip": 100.0,
        "Big": -250.0,
        "Tail": 3.0,
    }
    # Temp raw 100 -> 100 * 0.5 - 40 = 10 degC; Flip raw 5 -> 5 * -2 + 100 = 90
    data = bytearray(8)
    data[0] = 100
    data[3] = 5
    got = dict(zip(mc.signals, mc.decode(bytes(data)), strict=True))
    assert got["Temp"] == 10.0 and got["Flip"] == 90.0
    with pytest.raises(SignalRangeError, match="Temp"):
        mc.encode_dict({"Temp": -41.0, "Neg": 10.0, "Flip": 100.0, "Big": -250.0, "Tail": 3.0})


# -- PID: clamping on both limits, the derivative filter's pole --------------------------------------


def meas(y: float, u_applied: float = 0.0, saturated: bool = False) -> Measurement:
    return Measurement(t=0.0, position=y, velocity=0.0, applied_torque=u_applied, saturated=saturated)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_clamping_holds_the_integrator_at_either_limit_when_it_pushes_outward(direction: float) -> None:
    h, K, Ti, lim = 0.01, 2.0, 0.5, 1.0
    pid = PID(h, K, Ti, antiwindup="clamping", source="model", u_min=-lim, u_max=lim)
    r = 10.0 * direction  # error 10: P alone (20) saturates at the limit on this side from sample 0
    for _ in range(50):
        u = pid.update(r, meas(0.0))
    assert u == direction * lim
    assert pid.I == 0.0  # every increment pushed further into the limit: none integrated


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_clamping_integrates_while_saturated_when_the_increment_points_back(direction: float) -> None:
    h, K, Ti, lim, n = 0.01, 2.0, 0.5, 1.0, 20
    pid = PID(h, K, Ti, antiwindup="clamping", source="model", u_min=-lim, u_max=lim)
    e = -0.1 * direction  # feed-forward holds v beyond the limit; the error pulls the other way
    for _ in range(n):
        u = pid.update(0.0, meas(-e), u_ff=5.0 * direction)
    assert u == direction * lim
    assert pytest.approx((n - 1) * K * h / Ti * e) == pid.I  # the last increment is pending


def test_clamping_integrates_normally_when_not_saturated() -> None:
    h, K, Ti = 0.01, 0.1, 1.0
    a = PID(h, K, Ti, antiwindup="clamping", source="model", u_min=-1.0, u_max=1.0)
    b = PID(h, K, Ti)
    for k in range(100):
        y = 0.001 * k
        assert a.update(0.5, meas(y)) == b.update(0.5, meas(y))


@pytest.mark.parametrize(("Td", "N"), [(0.1, 10.0), (0.05, 4.0), (0.2, 20.0)])
def test_derivative_decays_by_td_over_td_plus_n_h_per_sample(Td: float, N: float) -> None:
    h, K = 0.01, 3.0
    pid = PID(h, K, Td=Td, N=N)  # no integral, c = 0: D acts on -y
    pid.update(0.0, meas(0.0))
    pid.update(0.0, meas(-1.0))  # a unit step of y down: D jumps by K Td N / (Td + N h)
    d0 = pid.signals()["D"]
    assert d0 == pytest.approx(K * Td * N / (Td + N * h))
    pole = Td / (Td + N * h)
    for k in range(1, 20):
        pid.update(0.0, meas(-1.0))
        assert pid.signals()["D"] == pytest.approx(d0 * pole**k, rel=1e-12)


# -- the maps themselves ----------------------------------------------------------------------------


def test_deadzone_on_both_sides() -> None:
    assert deadzone(0.3, 0.1) == pytest.approx(0.2)
    assert deadzone(-0.3, 0.1) == pytest.approx(-0.2)  # shifted towards zero, not away
    assert deadzone(0.1, 0.1) == 0.0 and deadzone(-0.1, 0.1) == 0.0 and deadzone(-0.05, 0.1) == 0.0
    assert deadzone(-0.3, 0.0) == -0.3
    assert sat(2.0, -1.0, 1.0) == 1.0 and sat(-2.0, -1.0, 1.0) == -1.0 and sat(0.5, -1.0, 1.0) == 0.5


def test_pid_deadzone_integral_on_the_negative_side() -> None:
    h, K, Ti, eta = 0.01, 1.0, 0.1, 0.2
    pid = PID(h, K, Ti, deadzone=eta)
    pid.update(0.0, meas(0.5))  # e = -0.5
    pid.update(0.0, meas(0.5))
    assert pytest.approx(K * h / Ti * (-0.5 + eta)) == pid.I


@pytest.mark.parametrize("DV", [1e-4, 2e-3])
def test_karnopp_window_edge_is_dv(DV: float) -> None:
    m, dt, Fs, Fc = 1.0, 1e-3, 1.5, 1.0
    model = Karnopp(KarnoppParams(Fc=Fc, Fs=Fs, DV=DV))
    # just inside the window with |Fe| <= Fs: stuck, v reset to 0, F = Fe
    assert model.step(DV * 0.999, 1.0, m, dt) == (0.0, 1.0)
    assert model.step(-DV, -1.0, m, dt) == (0.0, -1.0)  # the edge itself is inside
    # just outside: sliding with Coulomb friction, v keeps moving
    v = DV * 1.001
    v1, F = model.step(v, 1.0, m, dt)
    assert pytest.approx(Fc) == F and v1 == pytest.approx(v + dt * (1.0 - Fc) / m)
    v1, F = model.step(-v, -1.0, m, dt)
    assert pytest.approx(-Fc) == F and v1 == pytest.approx(-v + dt * (-1.0 + Fc) / m)
    # inside the window, a force above Fs breaks away against F = Fs (Karnopp), from the current v
    v1, F = model.step(DV / 2, 2.0, m, dt)
    assert Fs == F and v1 == pytest.approx(DV / 2 + dt * (2.0 - Fs) / m)
    v1, F = model.step(-DV / 2, -2.0, m, dt)
    assert -Fs == F and v1 == pytest.approx(-DV / 2 + dt * (-2.0 + Fs) / m)
