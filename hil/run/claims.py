"""What the lecture claims, and what the rig shows: every claim, the scenario that shows it, and a
check of the claim on the traces of an offline run.

    python -m hil.run.claims                      runs every claim's scenario, prints the table
    python -m hil.run.claims --write docs/lecture-claims.md

The document is generated from the runs, and tests/scenarios/test_lecture_claims.py regenerates it
from its own runs and compares, so its text cannot drift from the code. Each check tests physics
(a steady state against its formula, an ordering the argument predicts), never a stored number.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.log.trace import load_trace
from hil.scenario import Scenario, load_scenarios

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@dataclass
class Variant:
    """One variant's run: its scenario, the table's figures, and the traces."""

    scn: Scenario
    metrics: dict[str, float]
    folder: Path

    def plant(self) -> dict[str, np.ndarray]:
        return load_trace(self.folder / "plant.npz")

    def controller(self) -> dict[str, np.ndarray]:
        return load_trace(self.folder / "controller.npz")

    def __getitem__(self, key: str) -> float:
        return self.metrics[key]


Runs = dict[str, Variant]


@dataclass
class Finding:
    """The claim's checks (name -> held?) and the figure the document prints."""

    checks: dict[str, bool] = field(default_factory=dict)
    figure: str = ""

    @property
    def holds(self) -> bool:
        return bool(self.checks) and all(self.checks.values())


@dataclass(frozen=True)
class Claim:
    key: str
    text: str  #: what the lecture says
    scenario: str  #: file stem in scenarios/
    check: Callable[[Runs], Finding]


def g(x: float) -> str:
    """Three significant digits: enough to read, few enough to be stable across machines."""
    if not math.isfinite(x):
        return "-"
    if x != 0 and abs(x) < 1e-5:
        return "0 (< 1e-5)"  # a residual of rounding: its digits are not a result
    return f"{x:.3g}"


def pct(x: float) -> str:
    # below 0.01 % an overshoot is round-off of the design's arithmetic, which moves with the numpy
    # and scipy releases (0 % with one, 0.001 % with the next): the document must not
    if abs(x) < 0.01:
        return "< 0.01 %"
    return f"{x:.2g} %" if abs(x) < 10 else f"{x:.3g} %"


# -- the checks ------------------------------------------------------------------------------------
def small_tt_noise(r: Runs) -> Finding:
    noisy = ["Tt=0.1", "Tt=0.3", "Tt=1", "Tt=sqrt Ti Td", "Tt=Ti"]
    err = [abs(r[n]["steady_error"]) for n in noisy]
    load = r["Tt=0.1"].scn.mechanics.load_force
    clean = r["Tt=0.1 no noise"]
    # at rest the integrator alone must cancel the load: I = -load
    off = [abs(r[n]["integrator_mean"] + load) for n in noisy]
    f = Finding()
    f.checks["steady error falls as Tt grows"] = all(a > b for a, b in itertools.pairwise(err))
    f.checks["smallest Tt: largest integrator offset from -load"] = off[0] == max(off)
    f.checks["without noise the integrator balances the load"] = abs(clean["integrator_mean"] + load) < 1e-3
    f.checks["without noise no steady error"] = abs(clean["steady_error"]) < 1e-4
    f.figure = (
        f"steady error (true position) {g(err[0])} at Tt = 0.1, {g(err[2])} at Tt = 1, {g(err[-1])} at "
        f"Tt = Ti; the integrator rests at {g(r['Tt=0.1']['integrator_mean'])} N instead of "
        f"{g(-load)} N at Tt = 0.1 ({g(clean['integrator_mean'])} N without noise)"
    )
    return f


def tt_rules(r: Runs) -> Finding:
    o1, osq, oti = (r[n]["overshoot_pct"] for n in ("Tt=1", "Tt=sqrt Ti Td", "Tt=Ti"))
    f = Finding()
    f.checks["Tt = Ti overshoots more than sqrt(Ti Td)"] = oti > osq
    f.checks["sqrt(Ti Td) overshoots more than Tt = 1"] = osq > 2 * o1
    f.checks["the default Tt is sqrt(Ti Td)"] = r["default"]["overshoot_pct"] == osq
    f.figure = f"overshoot {pct(oti)} (Tt = Ti), {pct(osq)} (Tt = sqrt(Ti Td)), {pct(o1)} (Tt = 1)"
    return f


def integral_on_drifting_friction(r: Runs) -> Finding:
    pd = r["PD"]
    ctrl = pd.scn.controller
    K, Td, m = ctrl["K"], ctrl["Td"], pd.scn.mechanics.inertia
    Fc = pd.scn.friction["Fc"]
    plant = pd.plant()
    n = len(plant["t"])
    window = plant["friction_level"][int(n * (1 - pd.scn.metrics.steady_window)) :]
    predicted = Fc * float(np.mean(window)) / K  # P alone pushes the friction: K e = Fc(t)
    ti_min = m / (K * Td)  # Routh: m s^3 + K Td s^2 + K s + K/Ti
    pid = {name: v for name, v in r.items() if name.startswith("Ti=")}
    stable = {n: v for n, v in pid.items() if v.scn.controller["Ti"] > 1.3 * ti_min}
    near = {n: v for n, v in pid.items() if ti_min < v.scn.controller["Ti"] <= 1.3 * ti_min}
    unstable = {n: v for n, v in pid.items() if v.scn.controller["Ti"] < ti_min}
    f = Finding()
    f.checks["PD error equals Fc(t)/K"] = abs(pd["steady_error"] - predicted) < 0.05 * predicted
    f.checks["moderate Ti removes most of it"] = all(
        v["steady_rms_error"] < 0.1 * pd["steady_rms_error"] for v in stable.values() if v.scn.controller["Ti"] <= 2.0
    )
    best = min(v["steady_rms_error"] for v in stable.values())
    f.checks["near the Routh limit the error grows again (phase lag)"] = bool(near) and all(
        v["steady_rms_error"] > 2 * best for v in near.values()
    )
    f.checks["below m/(K Td) the loop is unstable"] = bool(unstable) and all(
        v["steady_rms_error"] > pd["steady_rms_error"] for v in unstable.values()
    )
    best_name = min(stable, key=lambda k: stable[k]["steady_rms_error"])
    f.figure = (
        f"PD: steady error {g(pd['steady_error'])} (Fc/K predicts {g(predicted)}); steady RMS error "
        + ", ".join(f"{g(v['steady_rms_error'])} ({n})" for n, v in pid.items())
        + f"; best {best_name}; unstable below Ti = m/(K Td) = {g(ti_min)} s"
    )
    return f


def _last_motion(v: Variant, speed: float) -> float:
    p = v.plant()
    moving = np.nonzero(np.abs(p["v"]) > speed)[0]
    return float(p["t"][moving[-1]]) if moving.size else 0.0


def deadzone_settles(r: Runs) -> Finding:
    dz = r["deadzone eta=0.08"]
    eta = dz.scn.controller["deadzone"]
    rest = dz.scn.metrics.rest_velocity
    window_start = dz.scn.duration * (1 - dz.scn.metrics.steady_window)
    last = _last_motion(dz, rest)
    f = Finding()
    f.checks["eta exceeds the PID's hunting half-amplitude"] = eta > r["PID"]["limit_cycle_amp"]
    f.checks["the last slip is before the figures' window"] = last < window_start
    f.checks["the last slip comes after 100 s (a 100 s run stops too early)"] = last > 100.0
    f.checks["at rest with |e| < eta"] = dz["limit_cycle_amp"] == 0.0 and abs(dz["final_error"]) < eta
    f.figure = (
        f"eta = {g(eta)} > PID half-amplitude {g(r['PID']['limit_cycle_amp'])}; last slip at "
        f"{last:.0f} s, then at rest with error {g(dz['final_error'])}, below eta"
    )
    return f


def _levels(scn: Scenario) -> tuple[float, float]:
    """(Fc, Fs) of the scenario's friction model (Fs = Fc for a model without a static level)."""
    from hil.config import Section
    from plant_emulator.friction.registry import build_friction

    params = getattr(build_friction(Section(scn.friction, "plant.friction")), "params", None)
    fc = float(getattr(params, "Fc", 0.0))
    return fc, float(getattr(params, "Fs", fc))


def dither_map(r: Runs) -> Finding:
    base = r["no dither"]["limit_cycle_amp"]
    cells = {n: v for n, v in r.items() if n.startswith("a=")}
    amp = {n: v["limit_cycle_amp"] for n, v in cells.items()}
    fc, fs = _levels(next(iter(cells.values())).scn)

    def a_of(v: Variant) -> float:
        return v.scn.controller["compensation"]["dither"]["amplitude"]

    big = [v for v in cells.values() if a_of(v) > fs]
    small = [v for v in cells.values() if a_of(v) < fs - fc]
    f = Finding()
    f.checks["every dither reduces hunting"] = all(a < 0.5 * base for a in amp.values())
    f.checks["no dither removes it"] = all(a > 1e-3 for a in amp.values())
    f.checks["amplitude above Fs: the mass never sticks"] = bool(big) and all(v["stuck_frac"] < 0.05 for v in big)
    f.checks["amplitude below Fs - Fc: it still sticks"] = bool(small) and all(v["stuck_frac"] > 0.3 for v in small)
    best = min(amp, key=lambda name: amp[name])
    f.figure = (
        f"hunting half-amplitude {g(base)} without dither; {g(min(amp.values()))}..{g(max(amp.values()))} "
        f"over the map (best {best}); never at rest once a > Fs = {g(fs)}"
    )
    return f


def _rest_errors(v: Variant) -> list[float]:
    """Position error at the end of each rest (|v| below the rest velocity for > 0.5 s) in the second
    half of the run: the successive points a stick-slip motion stops at."""
    p = v.plant()
    t, x, vel = p["t"], p["x"], p["v"]
    target = v.controller()["reference"][-1]
    still = np.abs(vel) < v.scn.metrics.rest_velocity
    out, start = [], None
    for i in range(len(t)):
        if still[i] and start is None:
            start = i
        elif not still[i] and start is not None:
            if t[i] - t[start] > 0.5 and t[start] > t[-1] / 2:
                out.append(float(target - x[i - 1]))
            start = None
    return out


def simplest_hunting_model(r: Runs) -> Finding:
    hunts: dict[str, bool] = {}
    stiction: dict[str, bool] = {}
    for name, v in r.items():
        fc, fs = _levels(v.scn)
        stiction[name] = fs > fc
        rests = _rest_errors(v)
        # hunting: the rest points do not shrink (a decaying stick-slip converges onto the set-point)
        hunts[name] = len(rests) >= 2 and abs(rests[-1]) > 0.01 and abs(rests[-1]) > 0.8 * abs(rests[0])
    order = list(r)  # the file lists the models simplest first
    simplest = next((n for n in order if hunts[n]), None)
    f = Finding()
    f.checks["models without Fs > Fc do not hunt"] = not any(hunts[n] for n in order if not stiction[n])
    f.checks["models with Fs > Fc hunt"] = all(hunts[n] for n in order if stiction[n])
    f.checks["some model hunts"] = simplest is not None
    f.figure = (
        (
            f"simplest model that hunts: {simplest} (limit cycle {g(r[simplest]['limit_cycle_amp'])}, "
            f"LuGre {g(r['lugre']['limit_cycle_amp'])}); no hunting with " + ", ".join(n for n in order if not hunts[n])
        )
        if simplest
        else "no model hunts"
    )
    return f


def _lag(K: float, Ti: float, m: float, w: float = 1.0) -> float:
    """|1/(1 + C(jw)/(j w m))| of the velocity loop with C = K (1 + 1/(Ti s))."""
    s = 1j * w
    C = K * (1 + (1 / (Ti * s) if math.isfinite(Ti) else 0))
    return float(abs(1 / (1 + C / (m * s))))


def fair_velocity_comparison(r: Runs) -> Finding:
    f = Finding()
    parts = []
    for base, est in (("P", "P + estimation"), ("PI", "PI + estimation")):
        b, e = r[base], r[est]
        f.checks[f"{est} beats {base} on RMS, reversal error and sticking"] = (
            e["rms_error"] < b["rms_error"]
            and e["reversal_error"] < b["reversal_error"]
            and e["stuck_frac"] < b["stuck_frac"]
        )
        c = e.scn.controller
        lag = _lag(c["K"], c.get("Ti", math.inf), e.scn.mechanics.inertia)
        ctrl = e.controller()
        late = ctrl["t"] > 4.0  # the estimate has converged (a_hat within 2 %)
        rms = float(np.sqrt(np.mean((ctrl["reference"][late] - ctrl["velocity"][late]) ** 2)))
        f.checks[f"{est}: RMS error is the linear loop's lag"] = abs(rms - lag / math.sqrt(2)) < 0.25 * lag
        parts.append(f"{est} RMS {g(rms)} after convergence, linear lag {g(lag / math.sqrt(2))}")
    f.checks["PI beats P + estimation on RMS (loop gain, not friction)"] = (
        r["PI"]["rms_error"] < r["P + estimation"]["rms_error"]
    )
    f.figure = "; ".join(parts) + (
        f"; PI {g(r['PI']['rms_error'])} vs P + estimation {g(r['P + estimation']['rms_error'])}"
    )
    return f


def rst_antiwindup(r: Runs) -> Finding:
    ladder = ["Aaw=R", "blend 0.25", "blend 0.5", "blend 0.75", "Aaw=Ao", "Aaw fast"]
    over = [r[n]["overshoot_pct"] for n in ladder]
    area = [r[n]["windup_area"] for n in ladder]
    f = Finding()
    f.checks["Aaw = R winds up"] = over[0] > 15.0
    f.checks["overshoot does not grow from R toward Ao"] = all(b <= a + 0.01 for a, b in itertools.pairwise(over))
    f.checks["wind-up area shrinks from R through Ao to faster poles"] = all(b < a for a, b in itertools.pairwise(area))
    f.checks["every choice reaches the set-point"] = all(abs(r[n]["final_error"]) < 1e-3 for n in ladder)
    f.figure = (
        f"overshoot {pct(over[0])} (Aaw = R), {pct(over[1])} (blend 0.25), {pct(over[4])} (Ao); "
        f"wind-up area (integral of the excess v - u) {g(area[0])} -> {g(area[4])} (Ao) -> {g(area[5])} "
        f"(faster poles)"
    )
    return f


def _load_error_without_integral(v: Variant) -> float:
    """Steady r - x of the model-following law without integral action under a constant load d: plant
    at rest (u = -d), observer at its fixed point (I - Phi) xhat = Gamma u + K (x - xhat), x_m = [r, 0]."""
    from controller.laws.registry import build_law
    from hil.config import Section

    law: Any = build_law(Section(v.scn.controller, "controller"), v.scn.dt)  # a ModelFollowing
    d = sum(term.get("amplitude", 0.0) for term in v.scn.disturbance.get("load", []))
    u, h, r = -d, v.scn.dt, v.controller()["reference"][-1]
    L, K, G = law.L, law.K, law.Gamma
    dx = -G[1] * u / K[1]  # x - xhat: the observer's steady bias from the unmodelled load
    xh2 = -(G[0] * u + K[0] * dx) / h
    xh1 = r - (u + L[1] * xh2) / L[0]
    return float(r - (xh1 + dx))


def state_feedback_slide(r: Runs) -> Finding:
    f = Finding()
    predicted = _load_error_without_integral(r["no I"])
    f.checks["without integral action the load leaves its predicted error"] = abs(predicted) > 1e-3 and abs(
        r["no I"]["steady_error"] - predicted
    ) < 0.02 * abs(predicted)
    f.checks["integral action removes it"] = abs(r["I measured"]["steady_error"]) < 1e-5
    f.checks["a feasible reference model never saturates"] = (
        r["I measured"]["saturated_frac"] == 0.0 and r["I measured"]["overshoot_pct"] < 1.0
    )
    m, mod = r["sat - I measured"], r["sat - I modelled"]
    wrong, naive = r["sat - I wrong model"], r["sat - observer fed v"]
    same = abs(m["overshoot_pct"] - mod["overshoot_pct"]) < 0.5
    f.checks["a correct saturation model equals the measured torque"] = same
    f.checks["a wrong saturation model recovers worse"] = wrong["overshoot_pct"] > m["overshoot_pct"] + 1.0
    f.checks["the observer fed v winds up"] = naive["overshoot_pct"] > 3 * m["overshoot_pct"]
    # fed the actuator output, the observer follows the real state through the saturation
    err = {}
    for name, v in (("measured", m), ("wrong model", wrong), ("fed v", naive)):
        c, p = v.controller(), v.plant()
        n = min(len(c["t"]), len(p["x"]))
        err[name] = float(np.max(np.abs(c["law_x_hat0"][:n] - p["x"][:n])))
    f.checks["observer fed sat(v) tracks the true position while saturated"] = err["measured"] < 0.01 < err["fed v"]
    f.checks["a wrong saturation model misleads the observer"] = err["wrong model"] > 2 * err["measured"]
    f.figure = (
        f"load error {g(r['no I']['steady_error'])} without I (steady-state formula {g(predicted)}), "
        f"{g(r['I measured']['steady_error'])} with; "
        f"saturated: overshoot {pct(m['overshoot_pct'])} measured, {pct(mod['overshoot_pct'])} modelled, "
        f"{pct(wrong['overshoot_pct'])} wrong model, {pct(naive['overshoot_pct'])} observer fed v"
    )
    return f


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "small_tt_noise", "A very small Tt lets measurement noise reset the integrator", "windup_noise", small_tt_noise
    ),
    Claim("tt_rules", "Rules of thumb Tt = Ti and Tt = sqrt(Ti Td)", "windup_tt_rules", tt_rules),
    Claim(
        "integral_drift",
        "Integral action compensates slowly varying friction; a small Ti gives phase lag and instability",
        "friction_drift_ti",
        integral_on_drifting_friction,
    ),
    Claim(
        "deadzone",
        "A deadzone wider than the hunting stops it, with a steady error below eta",
        "control_hunting",
        deadzone_settles,
    ),
    Claim("dither", "Dither smooths friction and reduces hunting", "hunting_dither", dither_map),
    Claim(
        "simplest_model",
        "Pick the simplest friction model that shows the effect",
        "hunting_models",
        simplest_hunting_model,
    ),
    Claim(
        "velocity_fair",
        "Friction estimation removes the sticking of a velocity loop",
        "control_velocity",
        fair_velocity_comparison,
    ),
    Claim("rst_aw", "RST anti-windup: Aaw = Ao is the usual choice, Aaw = R is none", "rst_design", rst_antiwindup),
    Claim(
        "state_feedback",
        "State feedback with a reference model; the observer needs sat(v), measured or modelled",
        "state_feedback_model",
        state_feedback_slide,
    ),
)


# -- running and rendering -------------------------------------------------------------------------
def run_scenario(stem: str, out: Path) -> Runs:
    """Every variant offline; the figures are those ``hil run`` prints (the runner's own metrics on the
    saved traces), without writing a Rerun recording."""
    from hil.process.runtime import slug
    from hil.run.offline import run_offline
    from hil.run.runner import _metrics

    runs: Runs = {}
    for scn in load_scenarios(SCENARIOS / f"{stem}.toml"):
        folder = out / stem / slug(scn.variant)
        folder.mkdir(parents=True, exist_ok=True)
        res = run_offline(scn)
        res.plant.trace.save(folder / "plant.npz")
        res.controller.trace.save(folder / "controller.npz")
        runs[scn.variant] = Variant(scn, _metrics(scn, folder), folder)
    return runs


def evaluate(out: Path, claims: tuple[Claim, ...] = CLAIMS) -> dict[str, Finding]:
    runs: dict[str, Runs] = {}
    findings = {}
    for c in claims:
        if c.scenario not in runs:
            runs[c.scenario] = run_scenario(c.scenario, out)
        findings[c.key] = c.check(runs[c.scenario])
    return findings


HEADER = """# What the lecture claims, and what the rig shows

Generated by `python -m hil.run.claims --write docs/lecture-claims.md` from offline runs of the
scenarios; `tests/scenarios/test_lecture_claims.py` checks every claim on the traces and that this
file matches its runs. The table of each scenario: `hil run scenarios/<file>.toml --mode offline`.

| lecture claim | scenario | what the run shows | holds |
|---|---|---|---|
"""


def render(findings: dict[str, Finding], claims: tuple[Claim, ...] = CLAIMS) -> str:
    lines = [HEADER.rstrip("\n")]
    for c in claims:
        f = findings[c.key]
        if "|" in f.figure or "|" in c.text:
            raise ValueError(f"claim {c.key}: a '|' would break the Markdown table")
        lines.append(f"| {c.text} | `scenarios/{c.scenario}.toml` | {f.figure} | {'yes' if f.holds else 'NO'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.run.claims", description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="write the document here (e.g. docs/lecture-claims.md)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="claims-") as tmp:
        findings = evaluate(Path(tmp))
    text = render(findings)
    for c in CLAIMS:
        for name, ok in findings[c.key].checks.items():
            if not ok:
                print(f"claim {c.key}: does not hold: {name}", file=sys.stderr)
    if args.write:
        args.write.write_text(text)
    else:
        sys.stdout.write(text)
    return 0 if all(f.holds for f in findings.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
