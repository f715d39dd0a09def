"""The lecture's friction experiments as scenario files: run them like a user and check the physics.

Each scenario runs offline through ``hil.run.runner.run`` (frames still go through the DBC codec, so the
traces are what the bus would carry); the assertions read the traces the run wrote. One short
stick-slip variant also runs in lockstep over a private bus and must equal its offline run exactly.
Durations are cut (``RunRequest.duration``) to what each check needs.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.config import Section
from hil.log.rerun_log import LiveSpec
from hil.log.trace import load_trace
from hil.process.runtime import read_json, slug
from hil.run.runner import RunRequest, run
from hil.scenario import Scenario, load_scenarios
from plant_emulator.friction.experiments import breakaway_force, frictional_lag, loop_area, slip_onsets
from plant_emulator.friction.registry import build_friction, make_friction
from tests.rigutil import SCENARIOS, assert_same_traces, hil


def _offline(
    scenario: str, variants: list[str], out: Path, duration: float | None = None
) -> dict[str, tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]:
    """Run variants offline; {variant: (plant trace, controller trace)}, rows cut to the written ones."""
    result = run(
        RunRequest(
            SCENARIOS / scenario,
            mode="offline",
            variants=variants,
            out_dir=out,
            rerun=LiveSpec("off"),
            bus_log=False,
            duration=duration,
        ),
        echo=lambda *a: None,
    )
    assert result.ok, [v.problems for v in result.variants]
    out_traces = {}
    for v in variants:
        plant = load_trace(out / slug(v) / "plant.npz")
        ctrl = load_trace(out / slug(v) / "controller.npz")
        n = len(ctrl["t"])  # the plant has one more (partial) row: the final SYNC's sample
        out_traces[v] = ({k: a[:n] for k, a in plant.items()}, ctrl)
    return out_traces


def _scenario(name: str, variant: str) -> Scenario:
    return load_scenarios(SCENARIOS / name, [variant])[0]


def _friction_of(scn: Scenario):
    return build_friction(Section(dict(scn.friction), "plant.friction"))


# -- stick-slip through a spring (§exp-stick-slip, paper Fig. 5)--------------------------------------
STICKSLIP = "friction_stickslip.toml"


@pytest.fixture(scope="module")
def stickslip(tmp_path_factory) -> dict:
    # 16 s: two slip onsets for LuGre (7.5, 13.8 s) and model c (7.5, 15.1 s)
    return _offline(STICKSLIP, ["lugre", "model_c", "stribeck", "dahl"], tmp_path_factory.mktemp("ss"), 16.0)


def _model_c_period(m: float, k: float, vy: float, Fc: float, Fs: float) -> float:
    """Exact stick-slip period of model c (Fv = 0) on the pulled spring: a stick phase while the spring
    force rises from 2 Fc - Fs to Fs, and an undamped oscillator arc about the Coulomb level."""
    w = math.sqrt(k / m)
    t_stick = 2.0 * (Fs - Fc) / (k * vy)
    t_slip = (2.0 * math.pi - 2.0 * math.atan(w * (Fs - Fc) / (k * vy))) / w
    return t_stick + t_slip


def test_stickslip_lugre_and_model_c_stick_and_slip_periodically(stickslip: dict) -> None:
    periods = {}
    for name in ("lugre", "model_c", "stribeck"):
        plant, _ = stickslip[name]
        t, v = plant["t"], plant["v"]
        onsets = slip_onsets(t, v, 0.01)
        assert len(onsets) == 2, f"{name}: slip onsets {onsets}"
        # the first slip comes when the spring force reaches Fs = 1.5 N: t = Fs / (k dy/dt) = 7.5 s
        assert onsets[0] == pytest.approx(7.5, abs=0.1), name
        # between the slips it really sticks (LuGre: creeps below 1e-4 m/s, the static maps: v = 0)
        between = (t > onsets[0] + 0.5) & (t < onsets[1])
        assert np.min(np.abs(v[between])) < 1e-4, name
        assert 0.3 < np.max(v) < 0.5, name  # the paper's slip speed peaks a bit under 0.4 m/s (LuGre)
        periods[name] = onsets[1] - onsets[0]
    c = _friction_of(_scenario(STICKSLIP, "model_c")).params
    exact = _model_c_period(1.0, 2.0, 0.1, c.Fc, c.Fs)
    assert exact == pytest.approx(7.611, abs=1e-3)
    assert periods["model_c"] == pytest.approx(exact, rel=2e-3)
    # LuGre vs the static Stribeck map with the same steady-state curve: nearly the same period;
    # vs model c (no Stribeck, no viscous term): similar, about 16 % shorter
    assert periods["lugre"] == pytest.approx(periods["stribeck"], rel=0.05)
    assert periods["lugre"] == pytest.approx(periods["model_c"], rel=0.2)
    lugre, _ = stickslip["lugre"]
    assert np.max(lugre["friction"]) > 1.4  # stiction: friction well above Fc before each slip


def test_stickslip_dahl_has_no_stiction_and_no_stick(stickslip: dict) -> None:
    plant, _ = stickslip["dahl"]
    t, v, F = plant["t"], plant["v"], plant["friction"]
    Fc = _friction_of(_scenario(STICKSLIP, "dahl")).params.Fc
    assert np.max(np.abs(F)) <= Fc * (1 + 1e-9)  # bounded by Fc: no break-away peak
    onsets = slip_onsets(t, v, 0.01)
    assert len(onsets) >= 1
    # once started, the mass never comes back to rest: it keeps the undamped spring-mass oscillation
    # of its start (Dahl has no damping) with v between about 4e-4 and 0.2 m/s
    assert np.min(v[t > onsets[0]]) > 1e-4


# -- pre-sliding displacement (paper Fig. 2) --------------------------------------------------------
PRESLIDING = "friction_presliding.toml"


@pytest.fixture(scope="module")
def presliding(tmp_path_factory) -> dict:
    # 26 s: the first ramp, the hold and the way back to u = 0 (at t = 25 s)
    return _offline(PRESLIDING, ["lugre", "dahl", "model_c"], tmp_path_factory.mktemp("ps"), 26.0)


def _at(t: np.ndarray, x: np.ndarray, when: float) -> float:
    return float(np.interp(when, t, x))


@pytest.mark.parametrize("variant, stiffness", [("lugre", "sigma0"), ("dahl", "sigma")])
def test_presliding_is_a_spring_of_stiffness_sigma0(presliding: dict, variant: str, stiffness: str) -> None:
    plant, ctrl = presliding[variant]
    t, x, u = plant["t"], plant["x"], plant["applied"]
    p = _friction_of(_scenario(PRESLIDING, variant)).params
    sigma0, Fs = getattr(p, stiffness), p.Fs if variant == "lugre" else p.Fc
    small = (u > 0.002) & (u <= 0.03) & (t < 1.0)
    k0 = np.polyfit(x[small], u[small], 1)[0]
    assert k0 == pytest.approx(sigma0, rel=0.03)
    # quasi-static loading: x = -(Fs/sigma0) ln(1 - F/Fs), 4.49e-5 m at F = 0.95 Fs (t = 10 s)
    assert _at(t, x, 10.0) == pytest.approx(-(Fs / sigma0) * math.log(1 - 1.425 / Fs), rel=0.02)
    assert np.max(np.abs(x)) < 1e-4  # tens of micrometres: below break-away, it never slides
    # the encoder (1 nm) sees it: the controller's position is the truth rounded to a count
    assert np.max(np.abs(ctrl["position"] - x)) <= 0.5e-9 + 1e-15


def test_presliding_lugre_hysteresis_creep_and_model_c_rigid(presliding: dict) -> None:
    plant, _ = presliding["lugre"]
    t, x = plant["t"], plant["x"]
    x10 = _at(t, x, 10.0)
    assert _at(t, x, 15.0) > x10 * 1.005  # creep while the force is held below Fs (LuGre drift)
    assert _at(t, x, 25.0) > 0.5 * x10  # back at u = 0: a permanent displacement (hysteresis)
    mc, _ = presliding["model_c"]
    assert np.all(mc["x"] == 0.0)  # rigid stick: no pre-sliding displacement at all


# -- break-away force vs force rate (paper Fig. 4) --------------------------------------------------
BREAKAWAY = "friction_breakaway.toml"
RATES = {"lugre r=0.1": 0.1, "lugre r=0.3": 0.3, "lugre r=1": 1.0, "lugre r=3": 3.0, "lugre r=10": 10.0}


def _first_crossing(t: np.ndarray, v: np.ndarray, u: np.ndarray, level: float) -> float:
    """The applied force (interpolated) when v first rises above ``level``; nan if never."""
    above = np.nonzero(v > level)[0]
    if not len(above):
        return math.nan
    i = int(above[0])
    f = (level - v[i - 1]) / (v[i] - v[i - 1])
    return float(u[i - 1] + f * (u[i] - u[i - 1]))


def test_breakaway_force_falls_with_the_force_rate_and_tends_to_Fs(tmp_path: Path) -> None:
    runs = _offline(BREAKAWAY, [*RATES, "model_c r=10"], tmp_path)
    Fs, vs = 1.5, 1e-3
    forces = []
    for name, rate in RATES.items():
        plant, _ = runs[name]
        force = _first_crossing(plant["t"], plant["v"], plant["applied"], vs)
        # the same experiment as a pure simulation (force held per 1 ms, like the drive)
        sim = breakaway_force(make_friction("lugre"), rate, dt=1e-4, v_detect=vs)
        assert force == pytest.approx(sim, rel=0.01), name
        forces.append(force)
    assert all(b < a for a, b in itertools.pairwise(forces)), forces
    assert forces[0] == pytest.approx(Fs, rel=0.01)  # slow ramp: break-away close to Fs
    assert forces[-1] < 0.9 * Fs  # fast ramp: clearly lower
    # model c holds exactly up to Fs at any rate: it starts moving within one 1 ms step of Fs
    plant, _ = runs["model_c r=10"]
    moving = np.nonzero(plant["v"] > 0)[0]
    assert Fs < plant["applied"][moving[0] - 1] <= Fs + 10.0 * 1e-3


# -- frictional lag with an imposed velocity (paper Fig. 3) -----------------------------------------
LAG = "friction_lag.toml"


def _lag_loop(ctrl: dict[str, np.ndarray], w: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(v, F) over the last period, F = applied force - inertia force m dv/dt (m = 1) per period."""
    v, u = ctrl["velocity"], ctrl["applied"]
    F = u[1:] - (v[1:] - v[:-1]) / dt  # applied over period k-1 -> k, reported at sample k
    vm = 0.5 * (v[1:] + v[:-1])
    n = round(2 * math.pi / w / dt)
    return vm[-n:], F[-n:]


def test_frictional_lag_loops_widen_with_frequency(tmp_path: Path) -> None:
    variants = {"lugre w=1": 1.0, "lugre w=10": 10.0, "lugre w=25": 25.0}
    runs = _offline(LAG, [*variants, "dahl w=25"], tmp_path)
    dt = 1e-3
    areas = []
    for name, w in variants.items():
        _, ctrl = runs[name]
        n = round(2 * math.pi / w / dt)
        # the velocity loop imposes the velocity: tracking error within 3 % of the 1e-3 m/s amplitude
        assert np.max(np.abs(ctrl["velocity"] - ctrl["reference"])[-n:]) < 3e-5, name
        v, F = _lag_loop(ctrl, w, dt)
        area = loop_area(v, F)
        # what the model gives for exactly that velocity (prescribed, infinitely stiff rig)
        v_ref, F_ref = frictional_lag(make_friction("lugre"), v0=1.5e-3, a=1e-3, w=w, dt=1e-4, periods=2)
        assert area == pytest.approx(loop_area(v_ref, F_ref), rel=0.05), name
        areas.append(area)
    assert all(a < 0 for a in areas)  # clockwise: F higher while v rises than while it falls
    assert -areas[0] < -areas[1] < -areas[2], areas
    assert abs(areas[2]) > 10 * abs(areas[0])  # nearly collapsed at w = 1 compared with w = 25
    _, ctrl = runs["dahl w=25"]
    v, F = _lag_loop(ctrl, 25.0, dt)
    assert abs(loop_area(v, F)) < 0.01 * abs(areas[2])  # rate independent: no loop
    assert np.max(np.abs(F - 1.0)) < 1e-3  # F = Fc in unidirectional sliding


# -- the Stribeck curve from a velocity staircase ---------------------------------------------------
STRIBECK = "friction_stribeck.toml"


def _plateaus(scn: Scenario) -> list[tuple[float, float, float]]:
    """(start, end, velocity) of the last 40 % of every plateau of the staircase reference."""
    times, values = scn.reference["times"], scn.reference["values"]
    return [
        (a + 0.6 * (b - a), b, va)
        for a, b, va, vb in zip(times, times[1:], values, values[1:], strict=False)
        if va == vb
    ]


@pytest.mark.parametrize("variant", ["lugre", "lugre reverse"])
def test_measured_stribeck_curve_equals_the_models_steady_state_force(tmp_path: Path, variant: str) -> None:
    scn = _scenario(STRIBECK, variant)
    _, ctrl = _offline(STRIBECK, [variant], tmp_path)[variant]
    model = _friction_of(scn)
    t = ctrl["t"]
    measured = {}
    for a, b, v in _plateaus(scn):
        w = (t >= a) & (t < b)
        assert np.mean(ctrl["velocity"][w]) == pytest.approx(v, rel=1e-3)
        force = float(np.mean(ctrl["applied"][w]))
        assert force == pytest.approx(model.steady_state_force(v), abs=2e-4), f"v = {v}"
        measured[abs(v)] = abs(force)
    assert len(measured) == 14
    # the Stribeck shape itself: about Fs at creep speed, Fc + sigma2 v when fast
    assert measured[1e-4] > 1.49 and measured[5e-3] < 1.005
    assert measured[0.1] == pytest.approx(1.04, abs=1e-4)


def test_scenario_files_parse_and_say_what_they_are() -> None:
    for name in (STICKSLIP, PRESLIDING, BREAKAWAY, LAG, STRIBECK):
        raw = tomllib.loads((SCENARIOS / name).read_text())
        scns = load_scenarios(SCENARIOS / name)
        assert len(scns) == len(raw["variant"]) >= 3
        assert all(s.description for s in scns)


# -- lockstep over a real bus equals offline --------------------------------------------------------
@pytest.mark.bus
def test_stickslip_lockstep_over_bus_equals_offline(tmp_path: Path, private_bus: str) -> None:
    common = ["run", str(SCENARIOS / STICKSLIP), "--variant", "lugre short", "--duration", "3", "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"), "--no-bus-log")
    folder = slug("lugre short")
    assert_same_traces(tmp_path / "off", tmp_path / "bus", "lugre short")
    plant = load_trace(tmp_path / "bus" / folder / "plant.npz")
    ok = np.isfinite(plant["t"])
    # the compared run really stick-slips: two slips at the stiffer spring's ~1.45 s period
    onsets = slip_onsets(plant["t"][ok], plant["v"][ok], 0.01)
    assert len(onsets) >= 2 and np.diff(onsets)[0] == pytest.approx(1.45, rel=0.05)
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["ok"] and summary["mode"] == "lockstep" and summary["bus"] == private_bus
