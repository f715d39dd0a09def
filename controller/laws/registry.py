"""``build_law(section, dt)``: the scenario table ``[controller]`` -> a ControlLaw.

A law's keys, defaults, units and bounds are the annotated parameters of its constructor (see
``plant_emulator.params``); a builder passes the keys the table gives and the constructor checks them
once. Its errors (a bad value, a cross-parameter rule) become ConfigErrors naming the dotted key, and
keys nobody read are reported as unknown. Only what a constructor cannot see is read here: matrices and
vectors from TOML lists, and the ways a table may give a gain (directly or by its poles).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from controller.laws import rst_design
from controller.laws.base import ControlLaw
from controller.laws.cascade import Cascade
from controller.laws.composite import CompensatedLaw, Compensator
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import LuGreObserver
from controller.laws.model_following import ModelFollowing
from controller.laws.open_loop import OpenLoop
from controller.laws.params import ConfigError, Section
from controller.laws.pid import PID
from controller.laws.placement import feedback_gain, observer_gain, poly_from_roots
from controller.laws.rst import RST
from controller.laws.state_feedback import StateFeedbackObserver, double_integrator, gains_by_placement
from controller.laws.statespace import StateSpaceController
from controller.reference import build_reference


def pid_from_section(s: Section, dt: float, feedback: str = "position") -> PID:
    """The keys of PID's constructor (K required); ``feedback`` is the default of its feedback key."""
    return s.build(PID, dt, defaults={"feedback": feedback})


def open_loop_from_section(s: Section, dt: float) -> OpenLoop:
    """Keys: command = 'zero' | 'reference' | 'profile'; sub-table profile (reference keys) for 'profile'."""
    command = s.arg(OpenLoop, "command")
    profile = None
    if command == "profile":
        profile = build_reference(s.section("profile", required=True))
    return s.build(OpenLoop, dt, command=command, profile=profile)


def _array(s: Section, name: str, default: object = None, *, matrix: bool = False) -> np.ndarray | None:
    """A vector (list of numbers) or matrix (list of rows; a number is a 1x1 matrix) under ``name``."""
    if default is None and not s.has(name):
        s.raw(name, None)
        return None
    value = s.raw(name, default)
    ok = isinstance(value, int | float | list) and not isinstance(value, bool)
    try:
        out = np.asarray(value, dtype=float) if ok else None
    except (TypeError, ValueError):
        out = None
    ndim = 2 if matrix else 1
    if out is not None and matrix and out.ndim == 0:
        out = out.reshape(1, 1)
    if out is None or out.ndim != ndim or not np.all(np.isfinite(out)):
        kind = "a matrix (list of rows of numbers)" if matrix else "a list of numbers"
        raise ConfigError(f"{s.key(name)}: expected {kind}, got {value!r}")
    return out


def statespace_from_section(s: Section, dt: float) -> StateSpaceController:
    """Keys: F (matrix), G, C (vectors), D = 0, H = 0, E = 0, one of aw_gain / aw_poles / aw_poly
    (none: no anti-windup), source, u_min, u_max, feedback."""
    F = _array(s, "F", matrix=True)
    arrays: dict[str, Any] = dict(
        F=F,
        G=_array(s, "G"),
        C=_array(s, "C"),
        H=_array(s, "H"),
        aw_gain=_array(s, "aw_gain"),
        aw_poles=_array(s, "aw_poles"),
        aw_poly=_array(s, "aw_poly"),
    )
    for name in ("F", "G", "C"):
        s.check(arrays[name] is not None, name, "required key is missing")
    return s.build(StateSpaceController, dt, **arrays)


def state_feedback_from_section(s: Section, dt: float) -> StateFeedbackObserver:
    """Keys: model = 'double_integrator' (mass = 1) | 'matrices' (Phi, Gamma); C = [1, 0, ...];
    feedback gain L (with Li) or closed-loop poles (n + 1 of them when integral = true);
    observer gain K or observer_poles; integral = false; Nx = [1, 0, ...]; antiwindup = 'tracking';
    Tt (required with integral action and tracking); source, u_min, u_max, feedback."""
    model = s.choice("model", ("double_integrator", "matrices"), "double_integrator")
    with s.errors():
        if model == "double_integrator":
            Phi, Gamma = double_integrator(dt, s.arg(double_integrator, "mass"))
        else:
            Phi_given, Gamma_given = _array(s, "Phi", matrix=True), _array(s, "Gamma")
            if Phi_given is None or Gamma_given is None:
                raise ConfigError(f"{s.key('Phi')}: model = 'matrices' needs Phi and Gamma")
            Phi, Gamma = Phi_given, Gamma_given
        n = Phi.shape[0]
        C = _array(s, "C", np.eye(n)[0].tolist())
        integral = s.boolean("integral", False)
        L, Li = _array(s, "L"), s.arg(StateFeedbackObserver, "Li")
        poles = _array(s, "poles")
        s.check((L is None) != (poles is None), "L", "give either L (and Li) or poles")
        if poles is not None:
            s.check(not s.has("Li"), "Li", "Li comes from the poles; give it only together with L")
            L, Li = gains_by_placement(Phi, Gamma, np.asarray(C), dt, list(poles), integral)
        else:
            s.check(integral == (Li != 0.0), "integral", "integral = true needs a nonzero Li and vice versa")
        K, obs_poles = _array(s, "K"), _array(s, "observer_poles")
        s.check((K is None) != (obs_poles is None), "K", "give either the observer gain K or observer_poles")
        if obs_poles is not None:
            s.check(len(obs_poles) == n, "observer_poles", f"expected {n} eigenvalues, got {obs_poles.tolist()!r}")
            K = observer_gain(Phi, np.asarray(C), poly_from_roots(list(obs_poles)))
        antiwindup = s.arg(StateFeedbackObserver, "antiwindup")
        if integral and antiwindup == "tracking":
            s.check(s.has("Tt"), "Tt", "required key is missing (integral action with tracking)")
        return s.build(
            StateFeedbackObserver,
            dt,
            Phi=Phi,
            Gamma=Gamma,
            L=L,
            K=K,
            C=C,
            Li=Li,
            Nx=_array(s, "Nx"),
            antiwindup=antiwindup,
        )


def model_following_from_section(s: Section, dt: float) -> ModelFollowing:
    """Keys: model = 'double_integrator' (mass = 1); poles (n, or n + 1 with integral = true) of the
    feedback; observer_poles (n); model_poles (n) of the reference model; integral = false; then the
    constructor's own keys: feedforward, model_limit, antiwindup, Tt (required with integral action and
    tracking), source, u_min, u_max, feedback."""
    s.choice("model", ("double_integrator",), "double_integrator")
    with s.errors():
        Phi, Gamma = double_integrator(dt, s.arg(double_integrator, "mass"))
        n = Phi.shape[0]
        C = np.eye(n)[0]
        integral = s.boolean("integral", False)
        poles = _array(s, "poles")
        s.check(poles is not None, "poles", "required key is missing")
        assert poles is not None
        L, Li = gains_by_placement(Phi, Gamma, C, dt, list(poles), integral)
        obs_poles, model_poles = _array(s, "observer_poles"), _array(s, "model_poles")
        for name, value in (("observer_poles", obs_poles), ("model_poles", model_poles)):
            s.check(
                value is not None and len(value) == n,
                name,
                f"expected {n} eigenvalues, got {None if value is None else value.tolist()!r}",
            )
        assert obs_poles is not None and model_poles is not None
        K = observer_gain(Phi, C, poly_from_roots(list(obs_poles)))
        Lm = feedback_gain(Phi, Gamma, poly_from_roots(list(model_poles)))
        antiwindup = s.arg(ModelFollowing, "antiwindup")
        if integral and antiwindup == "tracking":
            s.check(s.has("Tt"), "Tt", "required key is missing (integral action with tracking)")
        return s.build(ModelFollowing, dt, Phi=Phi, Gamma=Gamma, L=L, K=K, Lm=Lm, C=C, Li=Li, antiwindup=antiwindup)


def rst_from_section(s: Section, dt: float) -> RST:
    """Keys: R, S, T (coefficients in q^-1, R monic after normalisation), Aaw = R (no anti-windup),
    source, u_min, u_max, feedback."""
    R, S, T = _array(s, "R"), _array(s, "S"), _array(s, "T")
    for name, value in (("R", R), ("S", S), ("T", T)):
        s.check(value is not None, name, "required key is missing")
    return s.build(RST, dt, R=R, S=S, T=T, Aaw=_array(s, "Aaw"))


def _design_poles(s: Section, prefix: str, dt: float) -> np.ndarray:
    """A monic polynomial from ``<prefix>_poles`` (discrete roots) or ``<prefix>_omega`` and
    ``<prefix>_zeta`` (s^2 + 2 zeta omega s + omega^2, sampled: roots exp(s h))."""
    poles = _array(s, f"{prefix}_poles")
    if poles is not None:
        s.check(not s.has(f"{prefix}_omega"), f"{prefix}_omega", f"give {prefix}_poles or {prefix}_omega, not both")
        s.check(
            bool(np.all(np.abs(poles) < 1.0)),
            f"{prefix}_poles",
            f"must lie inside the unit circle, got {poles.tolist()!r}",
        )
        return rst_design.poly_from_roots(list(poles))
    omega = s.number(f"{prefix}_omega", min=0.0, min_exclusive=True)
    zeta = s.number(f"{prefix}_zeta", 1.0, min=0.0, min_exclusive=True)
    return rst_design.poly_from_roots(rst_design.continuous_poles(omega, zeta, dt))


def rst_design_from_section(s: Section, dt: float) -> RST:
    """RST designed from specifications (controller.laws.rst_design). Keys: process =
    'double_integrator' (mass = 1) | 'transfer_function' (process_num, process_den in s); am_omega,
    am_zeta = 1 or am_poles (closed loop); ao_omega, ao_zeta = 1 or ao_poles (observer); integral = true;
    aw = 'R' | 'Ao' | 'blend' (aw_blend in [0, 1]) | 'poles' (aw_poles); source, u_min, u_max, feedback."""
    process = s.choice("process", ("double_integrator", "transfer_function"), "double_integrator")
    if process == "double_integrator":
        num, den = [1.0], [s.arg(double_integrator, "mass"), 0.0, 0.0]
    else:
        num, den = s.numbers("process_num", min_length=1), s.numbers("process_den", min_length=2)
    with s.errors():
        B, A = rst_design.zoh(num, den, dt)
        Am, Ao = _design_poles(s, "am", dt), _design_poles(s, "ao", dt)
        d = rst_design.design(B, A, Am, Ao, integral=s.boolean("integral", True))
        aw = s.choice("aw", ("R", "Ao", "blend", "poles"), "Ao")
        blend = s.number("aw_blend", 1.0, min=0.0, max=1.0)
        aw_poles = _array(s, "aw_poles")
        Aaw = rst_design.antiwindup_polynomial(d, aw, blend, None if aw_poles is None else list(aw_poles))
        return s.build(RST, dt, R=d.R, S=d.S, T=d.T, Aaw=Aaw)


def cascade_from_section(s: Section, dt: float) -> Cascade:
    """Keys: antiwindup = 'conditional' | 'tracking' | 'none'; tables outer (PID keys, feedback =
    'position') and inner (PID keys, feedback = 'velocity')."""
    antiwindup = s.arg(Cascade, "antiwindup")
    outer_s, inner_s = s.section("outer", required=True), s.section("inner", required=True)
    outer = pid_from_section(outer_s, dt, "position")
    inner = pid_from_section(inner_s, dt, "velocity")
    outer_s.done()
    inner_s.done()
    return s.build(Cascade, outer=outer, inner=inner, antiwindup=antiwindup)


#: law name -> builder reading that law's keys from the [controller] table
LAWS: dict[str, Callable[[Section, float], ControlLaw]] = {
    "pid": pid_from_section,
    "statespace": statespace_from_section,
    "state_feedback": state_feedback_from_section,
    "rst": rst_from_section,
    "rst_design": rst_design_from_section,
    "model_following": model_following_from_section,
    "cascade": cascade_from_section,
    "open_loop": open_loop_from_section,
}


def _compensator(cls: type[Compensator]) -> Callable[[Section, float], Compensator]:
    """The builder of a compensator whose keys are its constructor's parameters."""

    def build(s: Section, dt: float) -> Compensator:
        return s.build(cls, dt)

    build.__doc__ = f"Keys: the parameters of {cls.__name__}."
    return build


#: compensator kind -> builder reading its keys from its own table
COMPENSATORS: dict[str, Callable[[Section, float], Compensator]] = {
    cls.name: _compensator(cls) for cls in (Dither, CoulombFeedforward, AdaptiveCoulomb, Knocker, LuGreObserver)
}


def compensators_from_section(s: Section, dt: float) -> list[Compensator]:
    """``compensation`` is a list of tables with a ``kind`` key ([[controller.compensation]]) or a table of
    tables keyed by kind ([controller.compensation.dither])."""
    if not s.has("compensation"):
        return []
    raw = s.raw("compensation")
    items: list[tuple[str | None, Section]] = []
    if isinstance(raw, list):
        for i, item in enumerate(raw):
            items.append((None, Section(item, f"{s.key('compensation')}[{i}]")))
    else:
        table = s.section("compensation")
        for name in table.data:
            table.check(
                name in COMPENSATORS, name, f"unknown compensator, expected one of {', '.join(sorted(COMPENSATORS))}"
            )
            items.append((name, table.section(name)))
    out = []
    for table_kind, sub in items:
        kind = table_kind if table_kind is not None else sub.choice("kind", sorted(COMPENSATORS))
        comp = COMPENSATORS[kind](sub, dt)
        sub.done()
        out.append(comp)
    return out


def build_law(section: Section, dt: float) -> ControlLaw:
    """The law of ``[controller]``: ``law`` selects the builder, ``compensation`` adds compensators."""
    if not dt > 0:
        raise ConfigError(f"dt: must be > 0, got {dt!r}")
    # the programme laws of `hil identify` are imported here: they build on this package (no cycle)
    from controller.identification.laws import PROGRAMME_LAWS

    laws = {**LAWS, **PROGRAMME_LAWS}
    name = section.choice("law", sorted(laws))
    law = laws[name](section, dt)
    compensators = compensators_from_section(section, dt)
    section.done()
    return CompensatedLaw(law, compensators) if compensators else law
