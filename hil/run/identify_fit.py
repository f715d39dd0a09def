"""From the measured traces of the programme's experiments to the identified axis (inertia + LuGre).

Order: stage 1 (relay: inertia; ramps: break-away forces) is fitted first because stage 2 needs it; the
final fit takes the static map from the staircase (Fc, Fs, vs, delta, sigma2), the inertia from the relay
at speeds far above the fitted Stribeck velocity, sigma0 and sigma1 from the pre-sliding response with
everything else fixed, and compares measured with predicted break-away forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controller.identification.fit_breakaway import measured_breakaway, predicted_breakaway
from controller.identification.fit_data import Series
from controller.identification.fit_inertia import fit_inertia
from controller.identification.fit_presliding import fit_presliding
from controller.identification.fit_static import fit_coulomb_viscous, fit_static_map, plateau_points, stribeck
from controller.identification.fit_stats import Estimate, FitResult
from controller.identification.lugre_sim import LuGreModel
from controller.identification.programme import Experiment
from controller.identification.resolution import (
    NotIdentifiable,
    Quanta,
    presliding_unresolved,
    slowest_resolvable_speed,
    stribeck_unpinned,
    stribeck_unresolved,
)
from controller.identification.settings import IdentifySettings

#: the identified parameters in the order they are reported, with their [plant.friction] key
PARAMETERS = ("m", "Fc", "Fs", "vs", "delta", "sigma2", "sigma0", "sigma1")
FRICTION_KEYS = {
    "sigma0": "sigma0",
    "sigma1": "sigma1",
    "sigma2": "sigma2",
    "Fc": "Fc",
    "Fs": "Fs",
    "vs": "vs",
    "delta": "d",
}


class IdentifyError(ValueError):
    """The experiments do not allow a fit (no motion, no break-away, an aborted experiment ...)."""


@dataclass
class StageOne:
    inertia: FitResult
    breakaway: list[float]

    @property
    def breakaway_min(self) -> float:
        finite = [abs(f) for f in self.breakaway if math.isfinite(f)]
        return min(finite) if finite else math.nan


@dataclass
class Identified:
    params: dict[str, Estimate]
    checks: dict[str, Estimate]
    breakaway: list[dict]
    fits: dict[str, FitResult]
    notes: list[str] = field(default_factory=list)
    #: parameters the protocol's resolution cannot support (not a number: the reason and the quantum)
    unidentified: dict[str, NotIdentifiable] = field(default_factory=dict)
    #: the input scenario's values, used in their place (identified.toml, the break-away prediction)
    assumed: dict[str, float] = field(default_factory=dict)

    def values(self) -> dict[str, float]:
        """Every parameter: identified, or the input scenario's value where it is not identifiable."""
        given = {k: self.assumed.get(k, math.nan) for k in self.unidentified}
        return {**{k: e.value for k, e in self.params.items()}, **given}

    def model(self) -> LuGreModel:
        p = self.values()
        return LuGreModel(
            p["m"], p["sigma0"], p["sigma1"], p["sigma2"], p["Fc"], max(p["Fs"], p["Fc"]), p["vs"], p["delta"]
        )

    def plant_table(self) -> dict:
        """``[plant]`` keys of the identified axis: inertia and a LuGre ``[plant.friction]`` (parameters
        that are not identifiable keep the input scenario's value)."""
        p = self.values()
        friction: dict[str, str | float] = {"model": "lugre"}
        for name, key in FRICTION_KEYS.items():
            if math.isfinite(p[name]):  # nan: not identifiable, no value given: the model's default applies
                friction[key] = float(p[name])
        if "Fs" in friction:
            friction["Fs"] = max(float(friction["Fs"]), float(friction["Fc"]))  # a map without a Stribeck peak: Fs = Fc
        return {"inertia": float(p["m"]), "friction": friction}


#: share of Fc below which the Stribeck term counts as died out (the relay's inertia windows start there)
STRIBECK_DEAD = 1e-3


def stribeck_dead_speed(sv: dict[str, float]) -> float:
    """The speed above which the fitted Stribeck term (Fs - Fc) exp(-|v/vs|^delta) stays below STRIBECK_DEAD
    of Fc: vs ln((Fs - Fc) / (STRIBECK_DEAD Fc))^(1/delta), 2.5 vs for the standard set's delta = 2, 6 vs
    for delta = 1 (0 when nothing is known of it: not identifiable, no input value)."""
    Fc, Fs, vs, d = (sv.get(k, math.nan) for k in ("Fc", "Fs", "vs", "delta"))
    if not all(math.isfinite(x) for x in (Fc, Fs, vs, d)) or d <= 0 or Fs - Fc <= STRIBECK_DEAD * abs(Fc):
        return 0.0
    return vs * math.log((Fs - Fc) / (STRIBECK_DEAD * abs(Fc))) ** (1.0 / d)


def _by_name(experiments: list[Experiment]) -> dict[str, Experiment]:
    return {e.name: e for e in experiments}


def _window(dt: float) -> int:
    """Periods per inertia window: about 10 ms (long against the encoder's quantisation of the velocity
    difference, short against a relay half-cycle)."""
    return max(2, round(0.01 / dt))


def _inertia_window(data: Series, min_speed: float, quanta: Quanta | None) -> int:
    """Periods per inertia window: about 10 ms, or longer where the velocity quantum is coarse: the
    velocity change over a window must span ``VELOCITY_SPAN`` quanta (a regressor with noise of the order
    of its own size biases the mass low)."""
    dt = data.dt
    window = _window(dt)
    if quanta is None:
        return window
    fast = np.abs(data.v) > min_speed
    lag = max(1, round(0.1 / dt))
    dv = np.abs(data.v[lag:] - data.v[:-lag])[fast[lag:] & fast[:-lag]]
    if not len(dv):
        return window
    accel = float(np.median(dv)) / (lag * dt)
    if accel <= 0:
        return window
    return max(window, math.ceil(VELOCITY_SPAN * quanta.velocity / (accel * dt)))


VELOCITY_SPAN = 25.0


def fit_stage_one(
    data: dict[str, Series], experiments: list[Experiment], st: IdentifySettings, quanta: Quanta | None = None
) -> StageOne:
    plan = _by_name(experiments)
    relay = data["relay"]
    try:
        inertia = fit_inertia(
            relay, min_speed=st.step_speed / 4, window=_inertia_window(relay, st.step_speed / 4, quanta)
        )
    except ValueError as exc:
        raise IdentifyError(str(exc)) from exc
    forces = measured_breakaway(data["breakaway"], plan["breakaway"].ramps, st.breakaway_velocity)
    one = StageOne(inertia, forces)
    if not math.isfinite(one.breakaway_min):
        raise IdentifyError(
            f"break-away: no ramp broke the axis away below identify.ramp_limit = "
            f"{st.ramp_limit:g}; raise it (it must stay below torque_ceiling)"
        )
    return one


def fit_programme(
    data: dict[str, Series],
    experiments: list[Experiment],
    st: IdentifySettings,
    resolution: float,
    units: dict[str, str],
    quanta: Quanta | None = None,
    assumed: dict[str, float] | None = None,
) -> Identified:
    """Every parameter with its 95 % interval, from the four experiments' traces. ``quanta``: the
    profile's feedback resolution (what it cannot resolve is reported not identifiable, and ``assumed``,
    the input scenario's values, stand in for it)."""
    plan = _by_name(experiments)
    f, v, p = units["force"], units["velocity"], units["position"]
    notes: list[str] = []
    q = quanta or Quanta(resolution, resolution)
    unidentified: dict[str, NotIdentifiable] = {}
    # static map
    stair = plan["staircase"]
    relay = data["relay"]
    try:  # stage 1's inertia: the plateaus' forces are corrected for what the axis still accelerates
        m0 = float(fit_inertia(relay, st.step_speed / 4, _inertia_window(relay, st.step_speed / 4, quanta)).values[0])
    except ValueError as exc:
        raise IdentifyError(str(exc)) from exc
    pts = plateau_points(data["staircase"], stair.plateaus, quanta=quanta, mass=m0)
    window = 0.4 * min(pl.end - pl.start for pl in stair.plateaus)
    v_res = slowest_resolvable_speed(q, window)
    keep = np.abs(pts.v) >= v_res if quanta is not None else np.full(len(pts.v), True)
    if not keep.all():
        notes.append(
            f"staircase: {int((~keep).sum())} plateau(s) slower than the slowest resolvable speed {v_res:.3g} {v} "
            f"(velocity resolution {min(q.velocity, q.position / window):.3g} {v} over {window:.3g} s) left out"
        )
    held = pts.held()
    not_held = keep & ~held
    if not_held.any():
        slowest_held = float(np.min(np.abs(pts.target[keep & held]))) if (keep & held).any() else math.nan
        notes.append(
            f"staircase: {int(not_held.sum())} plateau(s) not held by the velocity loop (measured speed or its "
            f"spread off the target by more than half: the axis stuck or slipped in a stick-slip cycle, the loop's "
            f"gain below the Stribeck curve's falling slope there) left out; the slowest held is {slowest_held:.3g} {v}"
        )
    use = keep & held
    if use.sum() < 3:
        raise IdentifyError(
            f"staircase: only {int(use.sum())} plateau(s) resolved and held by the velocity loop; the static map "
            "needs three or more (raise identify.speeds, or plateau_time)"
        )
    v_pl, F_pl, sd_pl = pts.v[use], pts.F[use], pts.sd[use]
    slower_not_held = int(np.sum(not_held & (np.abs(pts.target) < np.min(np.abs(pts.target[use])))))
    line = fit_coulomb_viscous(v_pl, F_pl)
    slowest = int(np.argmin(np.abs(v_pl)))
    rise = abs(F_pl[slowest] - float(line.values[0]) * np.sign(v_pl[slowest]) - float(line.values[1]) * v_pl[slowest])
    # the force resolution at a plateau: the torque quantum, or the spread of the force over its window
    noise = max(q.torque or 0.0, float(np.median(sd_pl)) / math.sqrt(max(1.0, window / data["staircase"].dt)))
    stribeck_gap = (
        stribeck_unresolved(float(abs(v_pl[slowest])), rise, noise, v, f, q, slower_not_held) if quanta else None
    )
    if stribeck_gap is None:
        static = fit_static_map(v_pl, F_pl)
        e_vs = static.estimate("vs")
        stribeck_gap = stribeck_unpinned(e_vs.value, e_vs.ci95, float(abs(v_pl[slowest])), v, q)
    if stribeck_gap is None:
        sv = dict(zip(static.names, (float(x) for x in static.values), strict=True))
    else:
        static = line
        for name in ("Fs", "vs", "delta"):
            unidentified[name] = stribeck_gap
        sv = {"Fc": float(line.values[0]), "sigma2": float(line.values[1])}
        sv.update({k: float((assumed or {}).get(k, math.nan)) for k in ("Fs", "vs", "delta")})
    # inertia at speeds where the Stribeck term has died out
    dead = stribeck_dead_speed(sv)
    min_speed = max(st.step_speed / 4, dead)
    if min_speed > st.step_speed / 2:
        notes.append(
            f"inertia: the relay's speed {st.step_speed:g} is not far above {dead:.3g} {v}, where the fitted "
            f"Stribeck term falls below {STRIBECK_DEAD:g} of Fc; raise identify.step_speed for an inertia free "
            "of Stribeck friction"
        )
        min_speed = st.step_speed / 2
    try:
        inertia = fit_inertia(relay, min_speed=min_speed, window=_inertia_window(relay, min_speed, quanta))
    except ValueError as exc:
        raise IdentifyError(str(exc)) from exc
    mass = float(inertia.values[0])
    # pre-sliding
    pre = fit_presliding(data["presliding"], plan["presliding"].steps, sv, mass, q.position)
    pre_gap = presliding_unresolved(q, pre.extra["span_counts"] * q.position, p) if quanta else None
    if pre_gap is not None:
        unidentified["sigma0"] = unidentified["sigma1"] = pre_gap
    elif not pre.extra["resolved"]:
        notes.append(
            f"pre-sliding: the displacement spans {pre.extra['span_counts']:.1f} counts only; sigma0 is "
            f"a lower bound (the contact is stiffer than the encoder resolves), sigma1 a guess (zeta = 0.5)"
        )
    srcs = {
        "staircase": "velocity staircase, static map least squares",
        "relay": f"torque steps at |v| > {min_speed:.3g} {v}, least squares m a + sigma2 v + Fc sgn v = u",
        "presliding": "pre-sliding response, LuGre output-error fit",
    }
    force_rate = f"{f}/s"
    if stribeck_gap is not None:
        srcs["staircase"] = "velocity staircase above the Stribeck region, least squares Fc sgn v + sigma2 v"
    units_of = {
        "m": units["inertia"],
        "Fc": f,
        "Fs": f,
        "vs": v,
        "delta": "-",
        "sigma2": f"{f} s/{p}",
        "sigma0": f"{f}/{p}",
        "sigma1": f"{f} s/{p}",
    }
    fit_of = {"m": (inertia, "relay"), "sigma0": (pre, "presliding"), "sigma1": (pre, "presliding")}
    params = {}
    for name in PARAMETERS:
        if name in unidentified:
            continue
        fit, src = fit_of.get(name, (static, "staircase"))
        params[name] = fit.estimate(name, units_of[name], srcs[src])
    checks = {
        "sigma2_relay": inertia.estimate("sigma2", f"{f} s/{p}", srcs["relay"]),
        "Fc_relay": inertia.estimate("Fc", f, srcs["relay"]),
    }
    ident = Identified(
        params,
        checks,
        [],
        {"static": static, "inertia": inertia, "presliding": pre},
        notes,
        unidentified,
        {k: float(x) for k, x in (assumed or {}).items()},
    )
    # break-away: measured vs predicted by the fitted model
    model = ident.model()
    measured = measured_breakaway(data["breakaway"], plan["breakaway"].ramps, st.breakaway_velocity)
    dt = data["breakaway"].dt
    substeps = max(1, math.ceil(dt / 2e-4))
    for ramp, fb in zip(plan["breakaway"].ramps, measured, strict=True):
        pred = predicted_breakaway(model, ramp.rate, dt, st.ramp_limit, st.breakaway_velocity, substeps)
        ident.breakaway.append(
            {
                "rate": ramp.rate,
                "measured": fb,
                "predicted": pred,
                "error_pct": 100 * (pred - fb) / fb if math.isfinite(fb) and fb else math.nan,
                "unit": f,
                "rate_unit": force_rate,
            }
        )
    return ident


def truth_of(plant: dict, friction_model) -> dict[str, float] | None:
    """The emulated truth in the identified parameters' names, when the truth is a LuGre model."""
    params = getattr(friction_model, "params", None)
    if getattr(friction_model, "name", "") != "lugre" or params is None:
        return None
    out = {"m": float(plant.get("inertia", 1.0))}
    for name, key in FRICTION_KEYS.items():
        out[name] = float(getattr(params, key))
    return out


def static_rms_error(ident: Identified, friction_model, speeds: np.ndarray) -> float:
    """RMS over ``speeds`` of (fitted map - the truth's steady-state friction), relative to the truth's RMS."""
    p = ident.values()
    fit = stribeck(speeds, p["Fc"], p["Fs"], p["vs"], p["delta"], p["sigma2"])
    true = np.array([friction_model.steady_state_force(float(s)) for s in speeds])
    return float(np.sqrt(np.mean((fit - true) ** 2)) / np.sqrt(np.mean(true**2)))
