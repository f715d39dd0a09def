"""`hil identify` against the emulated drive: the identified axis is the emulated one.

The truth is the scenario's [plant]; the fit sees only what crossed the bus (encoder counts, the applied
torque the drive reports). Tolerances are those of issue 11.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.process.runtime import read_json
from hil.run.identify import IdentifyRequest, identify
from hil.run.identify_report import format_parameters, with_plant
from hil.run.runner import RunRequest, run
from hil.run.toml_out import dumps
from tests.rigutil import SCENARIOS, hil

TOLERANCE = {"m": 0.02, "Fc": 0.02, "Fs": 0.02, "sigma2": 0.02, "vs": 0.05, "sigma0": 0.10, "sigma1": 0.25}
IDENTIFY = SCENARIOS / "identify.toml"
MIT = SCENARIOS / "identify_mit.toml"  # the same truth, the programme planned for MIT mode's quanta


def _errors(parameters: dict, truth: dict) -> dict[str, float]:
    return {k: abs(parameters[k]["value"] - truth[k]) / truth[k] for k in TOLERANCE}


def _assert_within_tolerance(parameters: dict, truth: dict, label: str = "") -> None:
    errors = _errors(parameters, truth)
    bad = {k: f"{100 * e:.2f} % > {100 * TOLERANCE[k]:g} %" for k, e in errors.items() if e > TOLERANCE[k]}
    assert not bad, f"{label}: {bad}"
    for k in TOLERANCE:  # every parameter comes with a finite, positive 95 % interval
        lo, hi = parameters[k]["ci95"]
        assert math.isfinite(lo) and math.isfinite(hi) and lo < parameters[k]["value"] < hi, k


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("identify") / "lockstep"
    bus = f"unixcan:tid{np.random.default_rng().integers(1 << 40):x}"
    hil("identify", str(IDENTIFY), "--mode", "lockstep", "--bus", bus, "--out", str(out), timeout=600)
    return out


@pytest.mark.bus
def test_lockstep_identification_of_the_standard_set(lockstep_run: Path) -> None:
    s = read_json(lockstep_run / "summary.json")
    truth = {k: v["true"] for k, v in s["parameters"].items()}
    assert truth["sigma0"] == 1e5 and truth["Fs"] == 1.5 and truth["m"] == 1.0  # the LuGre standard set
    _assert_within_tolerance(s["parameters"], truth, "standard set, lockstep")
    # break-away force falls with the rate, measured and in the fitted model
    forces = [abs(b["measured"]) for b in s["breakaway"] if b["rate"] > 0]
    assert forces == sorted(forces, reverse=True)
    for b in s["breakaway"]:  # within 5 %, or one sample of the ramp (the detection's resolution)
        assert abs(b["predicted"] - b["measured"]) < 0.05 * abs(b["measured"]) + abs(b["rate"]) * 1e-3
    for name in ("stribeck.png", "presliding.png", "breakaway.png"):
        assert (lockstep_run / name).stat().st_size > 10_000
    # the identified scenario runs, and its plant is what the summary says
    ident = tomllib.loads((lockstep_run / "identified.toml").read_text())
    assert ident["plant"]["friction"]["sigma0"] == s["parameters"]["sigma0"]["value"]
    hil("check", str(lockstep_run / "identified.toml"))


@pytest.mark.bus
def test_lockstep_identification_equals_offline(lockstep_run: Path, tmp_path: Path) -> None:
    """Both stages exchange the same frames offline and over the bus, so every identified parameter and
    interval is the same to the bit: the offline tests of other axes below stand for lockstep."""
    identify(IdentifyRequest(scenario=IDENTIFY, mode="offline", out_dir=tmp_path / "o"), echo=lambda *a: None)
    assert (
        read_json(tmp_path / "o" / "summary.json")["parameters"]
        == read_json(lockstep_run / "summary.json")["parameters"]
    )


@pytest.mark.bus
def test_from_log_gives_the_live_parameters(lockstep_run: Path, tmp_path: Path) -> None:
    live = read_json(lockstep_run / "summary.json")["parameters"]
    hil("identify", str(IDENTIFY), "--from-log", str(lockstep_run / "bus.log"), "--out", str(tmp_path))
    replayed = read_json(tmp_path / "summary.json")["parameters"]
    for k, p in live.items():
        assert replayed[k]["value"] == pytest.approx(p["value"], rel=0.01), k


@pytest.mark.bus
def test_from_log_of_another_programme_is_a_one_line_error(lockstep_run: Path) -> None:
    res = hil("identify", str(IDENTIFY), "--from-log", str(lockstep_run / "stage1" / "bus.log"), check=False)
    assert res.returncode == 2 and "holds 1 run(s) (SYNC 0)" in res.stderr and "Traceback" not in res.stderr


def _hunting(plant: dict, folder: Path) -> tuple[float, float]:
    raw = tomllib.loads((SCENARIOS / "control_hunting.toml").read_text())
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "hunting.toml"
    path.write_text(dumps(with_plant(raw, plant)))
    res = run(
        RunRequest(scenario=path, mode="offline", variants=["PID"], out_dir=folder, rerun=_off()), echo=lambda *a: None
    )
    (v,) = res.variants
    return v.metrics["limit_cycle_amp"], v.metrics["limit_cycle_period_s"]


def _off():
    from hil.log.rerun_log import LiveSpec

    return LiveSpec(mode="off")


@pytest.mark.bus
def test_hunting_on_the_identified_plant_is_the_true_hunting(lockstep_run: Path, tmp_path: Path) -> None:
    identified = tomllib.loads((lockstep_run / "identified.toml").read_text())["plant"]
    true = tomllib.loads(IDENTIFY.read_text())["plant"]
    amp_i, per_i = _hunting(identified, tmp_path / "identified")
    amp_t, per_t = _hunting(true, tmp_path / "true")
    assert amp_t > 0.01 and math.isfinite(per_t)  # the true plant hunts
    assert amp_i == pytest.approx(amp_t, rel=0.05)
    assert per_i == pytest.approx(per_t, rel=0.05)


# -- other axes, offline ---------------------------------------------------------------------------
def _scenario_for(plant: dict, tmp: Path, name: str, **identify) -> Path:
    """scenarios/identify.toml with another [plant] and an [identify] table scaled to it (what a user
    sets from a rough idea of the axis: its friction level, its Stribeck speed, its bristle length)."""
    raw = tomllib.loads(IDENTIFY.read_text())
    raw = with_plant(raw, plant)
    f, m = plant["friction"], plant["inertia"]
    Fs = f.get("Fs", f.get("Fc", 1.0) + f.get("Fs_inf", 0.0))
    vs = f.get("vs", 1e-3)
    sigma0 = f.get("sigma0", 1e5)
    ident = raw["identify"]
    ident.update(
        step_torques=[Fs + 1.5 * m, Fs + 3.0 * m],
        torque_ceiling=2 * Fs + 4.0 * m,
        speeds=[vs / 10, min(0.1, 100 * vs)],
        plateau_travel=max(1e-4, 8 * Fs / sigma0),
        ramp_limit=1.5 * Fs,
        ramp_rates=[Fs, 4 * Fs, 16 * Fs],
        travel=[-2.0, 2.0],
    )
    ident.update(identify)
    path = tmp / f"{name}.toml"
    path.write_text(dumps(raw))
    return path


def _random_lugre(rng: np.random.Generator, dt: float = 1e-3) -> dict:
    while True:
        m = float(rng.uniform(0.5, 3.0))
        Fc = float(rng.uniform(0.5, 2.0))
        Fs = Fc * float(rng.uniform(1.2, 1.8))
        vs = float(rng.uniform(5e-4, 3e-3))
        # the velocity loop (dead-beat gain m/dt) must dominate the steepest falling slope of the
        # Stribeck curve, 0.86 (Fs - Fc)/vs, or the staircase cannot hold the speeds below vs
        if 0.86 * (Fs - Fc) / vs < 0.4 * m / dt:
            break
    sigma0 = float(rng.uniform(3e4, 2e5))
    zeta = float(rng.uniform(0.3, 0.8))
    sigma2 = float(rng.uniform(0.1, 1.0))
    sigma1 = 2 * zeta * math.sqrt(sigma0 * m) - sigma2
    return {
        "inertia": m,
        "friction": {
            "model": "lugre",
            "sigma0": sigma0,
            "sigma1": sigma1,
            "sigma2": sigma2,
            "Fc": Fc,
            "Fs": Fs,
            "vs": vs,
        },
    }


RANDOM_SETS = [_random_lugre(np.random.default_rng(20261215 + i)) for i in range(3)]


@pytest.mark.slow
@pytest.mark.parametrize("plant", RANDOM_SETS, ids=[f"set{i}" for i in range(len(RANDOM_SETS))])
def test_other_parameter_sets_and_inertias_offline(plant: dict, tmp_path: Path) -> None:
    path = _scenario_for(plant, tmp_path, "axis")
    outcome = identify(IdentifyRequest(scenario=path, mode="offline", out_dir=tmp_path / "out"), echo=lambda *a: None)
    s = read_json(tmp_path / "out" / "summary.json")
    truth = {"m": plant["inertia"], **{k: v for k, v in plant["friction"].items() if k != "model"}}
    assert outcome.truth == pytest.approx({**truth, "delta": 2.0})
    print(f"\n{plant}\n{format_parameters(outcome.identified, outcome.truth)}")  # pytest -s shows the table
    _assert_within_tolerance(s["parameters"], truth, str(plant))


STATIC_TRUTHS = {
    "stribeck tustin": {
        "inertia": 1.5,
        "friction": {"model": "stribeck", "Fc": 1.0, "Fs": 1.5, "Fv": 0.4, "vs": 1e-3, "d": 1.0},
    },
    # gamma = 0: static friction rises at once, so every slide has the long-dwell Stribeck level and the
    # steady-state map is the model's F_ss (with gamma > 0 it depends on how long the axis stood before)
    "armstrong": {
        "inertia": 1.0,
        "friction": {"model": "armstrong", "Fc": 1.0, "Fs_inf": 0.5, "Fv": 0.4, "vs": 1e-3, "gamma": 0.0},
    },
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(STATIC_TRUTHS))
def test_a_truth_the_fit_does_not_assume_is_reproduced_in_steady_state(name: str, tmp_path: Path) -> None:
    from hil.config import Section
    from hil.run.identify_fit import static_rms_error
    from plant_emulator.friction.registry import build_friction

    plant = STATIC_TRUTHS[name]
    path = _scenario_for(plant, tmp_path, "axis")
    outcome = identify(IdentifyRequest(scenario=path, mode="offline", out_dir=tmp_path / "out"), echo=lambda *a: None)
    assert outcome.truth is None  # not a LuGre: there is no true sigma0 to compare with
    speeds = outcome.identified.fits["static"].extra["v"]
    truth = build_friction(Section(copy.deepcopy(plant["friction"]), "plant.friction"))
    error = static_rms_error(outcome.identified, truth, speeds)
    print(f"\n{name}: static map RMS error {100 * error:.3f} % over {len(speeds)} speeds")
    assert error < 0.02
    m = outcome.identified.params["m"].value
    assert m == pytest.approx(plant["inertia"], rel=0.02)


# -- realtime, safety, dry run, bad input ----------------------------------------------------------
def _realtime_programme(tmp_path: Path, profile: str) -> Path:
    """The programme at 100 Hz (the shared host cannot hold 1 kHz) and shortened: one relay level, one
    ramp rate, one pre-sliding level, a staircase over the speeds the profile resolves (MIT: the
    speeds of scenarios/identify_mit.toml's fields, with a larger relay torque so its inertia windows of
    25 velocity quanta fit into 2.5 s)."""
    raw = tomllib.loads((MIT if profile == "mit" else IDENTIFY).read_text())
    raw["scenario"].update(rate_hz=100, substeps=50)
    raw["drive"]["watchdog_timeout"] = 2.0  # a loaded host may hold a command back (CiA 402: EMCY 0x8250)
    short = dict(ramp_rates=[8.0], presliding_fractions=[0.5], max_missing=0.6)  # missed periods are left out
    if profile == "mit":
        short.update(speeds=[0.2, 2.0], plateau_time=1.0, step_torques=[5.0], step_duration=2.5)
    else:
        # plateaus of 40 periods: the delay-tolerant loop settles in about 15
        short.update(speeds=[2e-3, 0.05], speeds_per_decade=6, plateau_time=0.4, step_torques=[3.0])
        short.update(step_speed=0.5, step_duration=1.5)
    raw["identify"].update(short)
    path = tmp_path / "realtime.toml"
    path.write_text(dumps(raw))
    return path


def _true_map(t: dict, v: float) -> float:
    sgn = math.copysign(1.0, v)
    return sgn * (t["Fc"] + (t["Fs"] - t["Fc"]) * math.exp(-(abs(v / t["vs"]) ** t["delta"]))) + t["sigma2"] * v


@pytest.mark.bus
@pytest.mark.parametrize(
    "profile",
    ["canhil", *(pytest.param(p, marks=pytest.mark.slow) for p in ("cia402", "odrive-0.5", "odrive-0.6", "mit"))],
)
def test_the_programme_in_realtime_through_each_drive_profile(profile: str, tmp_path: Path, private_bus: str) -> None:
    """Realtime over a bus (two processes, as `hil identify` starts them) through each drive protocol: the
    programme runs to its end and identifies what survives the wall clock. The host's load decides how
    late each command lands in the drive's period (up to a period, jittered, and some periods are
    missed), so the assertions are on the physics that does not depend on when within its period a
    torque acted, at tolerances a few times the worst of four runs per profile on the shared 2-core host
    (load average 2 to 8):

    - m from the relay's momentum balance over windows of constant torque (those near a reversal are
      left out): the sample instants still jitter, about 5 % per 20 ms window, averaged over ~50
      windows -> within 5 % (measured: up to 2.4 %);
    - Fc and each held plateau of the staircase against the true steady-state map: a plateau's mean
      force is the friction whatever the timing (zero mean acceleration, corrected for what is left) ->
      Fc within 2 %, each plateau within 2 % (measured: up to 0.22 % and 0.8 %). Through MIT the loop dithers
      between velocity quanta, so the velocity is known to a quantum at either end of a plateau's window
      T, the mean acceleration to q_v / T and the force to dF = m q_v / T + q_u (the torque quantum),
      0.07 N: each plateau within 2 dF, Fc within dF, sigma2 within 2 dF over its 1.8 m/s span
      (measured: up to 0.075 N, 3.4 %, 3.6 %; sigma2 v is 0.8 N at 2 m/s; elsewhere the staircase stays below
      0.05 m/s, 2 % of the force, and sigma2 is not asserted);
    - Fs, vs and delta are reported not identifiable: at 100 Hz the delay-tolerant loop's gain (15 to
      25 N s/m) is far below the Stribeck curve's steepest falling slope, 0.86 (Fs - Fc) / vs = 430 N s/m,
      so no plateau below about 2.5 vs is held (stick-slip or stuck: left out), and above it friction
      rises by 1 mN, less than the plateaus' scatter (through MIT no plateau near vs is resolvable);
    - sigma0 and sigma1 are not asserted: 100 Hz samples the 50 Hz bristle ringing at two points."""
    path = _realtime_programme(tmp_path, profile)
    out = tmp_path / "rt"
    args = ["identify", str(path), "--mode", "realtime", "--profile", profile, "--bus", private_bus, "--out", str(out)]
    res = hil(*args, timeout=400, check=False)
    assert res.returncode == 0, f"{profile}: {res.stderr[-2000:]}"
    assert "aborted" not in res.stderr and "Traceback" not in res.stderr
    for stage in ("stage1", "stage2"):  # each run went through the profile's own frames
        (run,) = read_json(out / stage / "summary.json")["variants"]
        assert run["plant"]["profile"] == run["controller"]["profile"] == profile
    summary = read_json(out / "summary.json")
    p = summary["parameters"]
    t = {k: v["true"] for k, v in p.items()}
    stair = summary["staircase"]
    speeds = [abs(v) for v in stair["velocity"]]
    assert len(speeds) >= 6 and min(stair["velocity"]) < 0 < max(stair["velocity"]), stair  # both directions
    assert p["m"]["value"] == pytest.approx(t["m"], rel=0.05)
    if profile == "mit":
        q, window = summary["quanta"], 0.4 * tomllib.loads(path.read_text())["identify"]["plateau_time"]
        dF = t["m"] * q["velocity"] / window + q["torque"]
        assert p["Fc"]["value"] == pytest.approx(t["Fc"], abs=dF)
        assert p["sigma2"]["value"] == pytest.approx(t["sigma2"], abs=2 * dF / (max(speeds) - min(speeds)))
        plateau = {"abs": 2 * dF}
    else:
        assert p["Fc"]["value"] == pytest.approx(t["Fc"], rel=0.02)
        plateau = {"rel": 0.02}
    for v, f in zip(stair["velocity"], stair["force"], strict=True):
        assert f == pytest.approx(_true_map(t, v), **plateau), (v, f)
    for k in ("Fs", "vs", "delta"):
        assert p[k]["identifiable"] is False and "value" not in p[k], (k, p[k])
    assert (out / "identified.toml").exists()


def test_dry_run_prints_the_programme_and_moves_nothing(tmp_path: Path) -> None:
    res = hil("identify", str(IDENTIFY), "--dry-run", "--out", str(tmp_path / "out"))
    for text in ("torque ceiling 6", "travel [-0.5, 0.5]", "torque ±3", "plateau +0.0001", "ramp +32/s", "total:"):
        assert text in res.stdout, text
    assert not (tmp_path / "out").exists()


def test_an_experiment_that_would_leave_the_travel_is_aborted(tmp_path: Path) -> None:
    path = tmp_path / "tight.toml"
    raw = tomllib.loads(IDENTIFY.read_text())
    raw["identify"]["travel"] = [-0.5, 0.002]  # the relay needs about 8 mm
    path.write_text(dumps(raw))
    res = hil("identify", str(path), "--mode", "offline", "--out", str(tmp_path / "out"), check=False)
    assert res.returncode == 3
    assert "relay (stage1) was aborted to zero torque" in res.stderr and "identify.travel" in res.stderr
    from hil.log.trace import load_trace

    tr = load_trace(tmp_path / "out" / "stage1" / "stage1" / "controller.npz")
    k = int(np.argmax(tr["law_aborted"] > 0))
    assert k > 0 and np.all(tr["command"][k:] == 0.0)
    assert np.max(tr["position"][:k]) <= 0.002


@pytest.mark.parametrize(
    "args, message",
    [
        (["--profile", "odrive"], "--profile: no drive profile 'odrive'"),
        (["--no-emulator", "--mode", "offline"], "--no-emulator: needs a bus"),
    ],
)
def test_bad_options_are_one_line_errors(args: list[str], message: str) -> None:
    res = hil("identify", str(IDENTIFY), *args, check=False)
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr


def test_scenario_without_identify_table_is_a_one_line_error() -> None:
    res = hil("identify", str(SCENARIOS / "windup.toml"), "--dry-run", check=False)
    assert res.returncode == 2 and "no [identify] table" in res.stderr and "Traceback" not in res.stderr


def test_hil_check_reports_a_bad_identify_key_with_file_and_variant(tmp_path: Path) -> None:
    raw = tomllib.loads(IDENTIFY.read_text())
    raw["identify"]["torque_ceiling"] = -2.0
    path = tmp_path / "bad.toml"
    path.write_text(dumps(raw))
    res = hil("check", str(path), check=False)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"{path} [variant 'base']: identify.torque_ceiling: must be > 0, got -2.0" in res.stderr


@pytest.mark.bus
def test_no_emulator_identifies_a_drive_that_is_already_on_the_bus(tmp_path: Path, private_bus: str) -> None:
    """`--no-emulator` starts only the controller; here the "real drive" is an emulator process started
    beforehand (and again after each stage, as a drive stays on the bus)."""
    import subprocess
    import sys
    import threading

    from tests.rigutil import ROOT

    stop = threading.Event()
    current: list[subprocess.Popen] = []

    def drive() -> None:
        n = 0
        while not stop.is_set():
            n += 1
            cmd = [
                sys.executable,
                "-m",
                "hil.cli",
                "plant",
                str(IDENTIFY),
                "--mode",
                "lockstep",
                "--bus",
                private_bus,
                "--out",
                str(tmp_path / f"drive{n}"),
                "--rerun",
                "off",
                "--startup-timeout",
                "120",
            ]
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            current[:] = [proc]
            proc.wait()

    thread = threading.Thread(target=drive, daemon=True)
    thread.start()
    try:
        hil(
            "identify",
            str(IDENTIFY),
            "--no-emulator",
            "--mode",
            "lockstep",
            "--bus",
            private_bus,
            "--out",
            str(tmp_path / "out"),
            timeout=600,
        )
    finally:
        stop.set()
        while thread.is_alive():  # the drive may just be starting again: stop whichever runs now
            for proc in current:
                proc.terminate()
            thread.join(timeout=5)
    s = read_json(tmp_path / "out" / "summary.json")["parameters"]
    assert "true" not in s["m"]  # nothing is known about a real drive
    truth = {"m": 1.0, "Fc": 1.0, "Fs": 1.5, "sigma2": 0.4, "vs": 1e-3, "sigma0": 1e5, "sigma1": math.sqrt(1e5)}
    _assert_within_tolerance(s, truth, "separately started drive")


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["odrive-0.5", "odrive-0.6", "cia402"])
def test_the_programme_through_each_drive_profile(profile: str, tmp_path: Path) -> None:
    """The same programme through another drive protocol (its own quantisation and timing: CiA 402
    applies a torque one SYNC later) identifies the standard set as well."""
    identify(
        IdentifyRequest(scenario=IDENTIFY, mode="offline", profile=profile, out_dir=tmp_path / "o"),
        echo=lambda *a: None,
    )
    s = read_json(tmp_path / "o" / "summary.json")
    truth = {k: v["true"] for k, v in s["parameters"].items() if v.get("true") is not None}
    _assert_within_tolerance(s["parameters"], truth, profile)


# -- a coarse drive: MIT mode --------------------------------------------------------------------
@pytest.mark.bus
def test_mit_mode_identifies_what_its_resolution_supports(tmp_path: Path, private_bus: str) -> None:
    """Through MIT mode in lockstep the programme runs to its end. m, Fc and sigma2 come out within
    tolerances set by the quanta: the plateau force is off by at most one torque quantum q_u (the firmware
    truncates the command and the reply), the same on every plateau, so Fc is within 2 q_u / Fc and sigma2
    within 2 q_u / (sigma2 * speed span); the inertia window spans 25 velocity quanta (4 % per window,
    averaged over the windows: 2 %). The Stribeck part and sigma0, sigma1 are reported not identifiable,
    with the quantum that decides it, and identified.toml keeps the input values there, marked."""
    out = tmp_path / "mit"
    res = hil(
        "identify", str(MIT), "--mode", "lockstep", "--profile", "mit", "--bus", private_bus, "--out", str(out),
        timeout=900,
    )  # fmt: skip
    summary = read_json(out / "summary.json")
    p, q = summary["parameters"], summary["quanta"]
    assert q["position"] == pytest.approx(25 / 65535) and q["velocity"] == pytest.approx(100 / 4095)
    truth = tomllib.loads(MIT.read_text())["plant"]
    f = truth["friction"]
    speeds = [abs(v) for v in summary["staircase"]["velocity"]]
    tol = {
        "m": 0.02,
        "Fc": 2 * q["torque"] / f["Fc"],
        "sigma2": 2 * q["torque"] / (f["sigma2"] * (max(speeds) - min(speeds))),
    }
    true = {"m": truth["inertia"], "Fc": f["Fc"], "sigma2": f["sigma2"]}
    for k, t in tol.items():
        assert abs(p[k]["value"] / true[k] - 1) < t, (k, p[k]["value"], t)
    # the slowest resolvable speed (100 position quanta over the plateau window) is far above vs
    for k in ("Fs", "vs", "delta"):
        assert p[k]["identifiable"] is False and "value" not in p[k]
        assert p[k]["quantum"] == pytest.approx(q["velocity"]) and "Stribeck velocity" in p[k]["reason"]
    for k in ("sigma0", "sigma1"):  # F / sigma0 is micrometres, one position quantum 0.38 mm
        assert p[k]["identifiable"] is False and p[k]["quantum"] == pytest.approx(q["position"])
        assert "pre-sliding displacement" in p[k]["reason"]
    assert "not identifiable: sigma0, sigma1" in res.stdout and "position quantum 0.000381" in res.stdout
    ident = tomllib.loads((out / "identified.toml").read_text())["plant"]["friction"]
    assert ident["sigma0"] == f["sigma0"] and ident["Fs"] == f["Fs"] and ident["Fc"] == p["Fc"]["value"]
    text = (out / "identified.toml").read_text()
    assert text.count("# not identified (input scenario's value)") == 5
    hil("check", str(out / "identified.toml"))


def test_a_travel_outside_the_mit_position_field_is_a_one_line_error(tmp_path: Path) -> None:
    raw = tomllib.loads(MIT.read_text())
    raw["identify"]["travel"] = [-20.0, 20.0]
    path = tmp_path / "wide.toml"
    path.write_text(dumps(raw))
    res = hil("identify", str(path), "--profile", "mit", "--dry-run", check=False)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "identify.travel: [-20.0, 20.0] leaves the position range [-12.5, 12.5]" in res.stderr


def test_a_breakaway_threshold_below_the_velocity_quantum_is_a_one_line_error(tmp_path: Path) -> None:
    """The standard scenario's 1 mm/s threshold is below MIT's 24 mm/s quantum (an axis at rest would count
    as sliding): said before anything moves, naming the key."""
    res = hil("identify", str(IDENTIFY), "--profile", "mit", "--mode", "offline", check=False)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "identify.breakaway_velocity: 0.001 is below two velocity quanta (0.0488) of profile mit" in res.stderr


@pytest.mark.slow
def test_a_stribeck_velocity_the_mit_quanta_resolve_is_identified(tmp_path: Path) -> None:
    """Through the same quanta as above, a truth whose Stribeck region lies where they resolve: vs = 0.2 m/s
    (8 velocity quanta) and a staircase from 0.1 m/s (above the slowest resolvable speed, 0.064 m/s over a
    0.6 s window) to 2 m/s, three plateaus a decade. Fs, vs and delta are then identified, to the issue's
    tolerances (Fs 2 %, vs 5 %); what stays under a quantum (sigma0, sigma1) stays not identifiable.
    Offline: the same frames as lockstep (equal bit for bit, tested above), without the two processes."""
    raw = tomllib.loads(MIT.read_text())
    raw["plant"]["friction"]["vs"] = 0.2
    # ramp_limit 3: with vs = 0.2 friction falls slowly past Fs, the axis reaches breakaway_velocity late
    raw["identify"].update(speeds=[0.1, 2.0], speeds_per_decade=3, ramp_limit=3.0)
    path = tmp_path / "mit_vs.toml"
    path.write_text(dumps(raw))
    outcome = identify(
        IdentifyRequest(scenario=path, mode="offline", profile="mit", out_dir=tmp_path / "o"), echo=lambda *a: None
    )
    summary = read_json(tmp_path / "o" / "summary.json")
    p, q = summary["parameters"], summary["quanta"]
    assert q["velocity"] == pytest.approx(100 / 4095)  # the AK80-9 fields, as in the lockstep test above
    print(f"\n{format_parameters(outcome.identified, outcome.truth)}")
    truth = {"m": 1.0, **{k: v for k, v in raw["plant"]["friction"].items() if k != "model"}}
    for k in ("m", "Fc", "Fs", "vs", "sigma2"):
        assert p[k].get("identifiable", True) and "value" in p[k], k
        assert p[k]["value"] == pytest.approx(truth[k], rel=TOLERANCE[k]), (k, p[k]["value"])
    assert p["delta"]["value"] == pytest.approx(2.0, rel=0.05)
    for k in ("sigma0", "sigma1"):
        assert p[k]["identifiable"] is False and p[k]["quantum"] == pytest.approx(q["position"])
