"""``build_law(section, dt)``: the scenario table ``[controller]`` -> a ControlLaw.

Every builder reads its keys through hil.config.Section, so range errors and unknown keys name the
dotted key. Errors raised by a law's constructor (cross-parameter rules) are re-raised as ConfigError
prefixed with the table's path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np

from controller.laws import cascade, state_feedback
from controller.laws.base import ControlLaw
from controller.laws.cascade import Cascade
from controller.laws.composite import CompensatedLaw, Compensator
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import SIGN_OF, CoulombFeedforward
from controller.laws.dither import WAVEFORMS, Dither
from controller.laws.knocker import Knocker
from controller.laws.lugre_observer import STANDARD, LuGreObserver
from controller.laws.open_loop import COMMANDS, OpenLoop
from controller.laws.pid import ANTIWINDUP, DERIVATIVE, FEEDBACK, PID, SOURCES, default_Tt
from controller.laws.placement import observer_gain, poly_from_roots
from controller.laws.rst import RST
from controller.laws.state_feedback import StateFeedbackObserver, double_integrator, gains_by_placement
from controller.laws.statespace import StateSpaceController
from controller.reference import build_reference
from hil.config import ConfigError, Section


@contextmanager
def named_errors(section: Section) -> Iterator[None]:
    """Turn a constructor's ValueError ('Ti: must be > 0 ...') into a ConfigError with the dotted key."""
    try:
        yield
    except ConfigError:
        raise
    except ValueError as err:
        prefix = f"{section.path}." if section.path else ""
        raise ConfigError(f"{prefix}{err}") from err


def pid_from_section(s: Section, dt: float, feedback: str = "position") -> PID:
    """Keys: K (required), Ti = inf, Td = 0, N = 10, b = 1, c = 0, antiwindup = 'none', Tt = sqrt(Ti Td)
    (Ti if Td = 0), source = 'applied', u_min = -inf, u_max = inf, deadzone = 0, u_ff = 0,
    feedback = 'position', derivative = 'filter'."""
    Ti = s.number("Ti", math.inf, min=0.0, min_exclusive=True, allow_inf=True)
    Td = s.number("Td", 0.0, min=0.0)
    kwargs = dict(
        K=s.number("K"), Ti=Ti, Td=Td,
        N=s.number("N", 10.0, min=0.0, min_exclusive=True, allow_inf=True),
        b=s.number("b", 1.0), c=s.number("c", 0.0),
        antiwindup=s.choice("antiwindup", ANTIWINDUP, "none"),
        Tt=s.number("Tt", default_Tt(Ti, Td), min=0.0, min_exclusive=True, allow_inf=True),
        source=s.choice("source", SOURCES, "applied"),
        u_min=s.number("u_min", -math.inf, allow_inf=True),
        u_max=s.number("u_max", math.inf, allow_inf=True),
        deadzone=s.number("deadzone", 0.0, min=0.0),
        u_ff=s.number("u_ff", 0.0),
        feedback=s.choice("feedback", FEEDBACK, feedback),
        derivative=s.choice("derivative", DERIVATIVE, "filter"),
    )
    with named_errors(s):
        return PID(dt, **kwargs)


def open_loop_from_section(s: Section, dt: float) -> OpenLoop:
    """Keys: command = 'zero' | 'reference' | 'profile'; sub-table profile (reference keys) for 'profile'."""
    command = s.choice("command", COMMANDS, "zero")
    profile = None
    if command == "profile":
        profile = build_reference(s.section("profile", required=True))
    with named_errors(s):
        return OpenLoop(dt, command, profile)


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


def _limits_and_source(s: Section) -> dict:
    return dict(source=s.choice("source", SOURCES, "applied"),
                u_min=s.number("u_min", -math.inf, allow_inf=True),
                u_max=s.number("u_max", math.inf, allow_inf=True),
                feedback=s.choice("feedback", FEEDBACK, "position"))


def statespace_from_section(s: Section, dt: float) -> StateSpaceController:
    """Keys: F (matrix), G, C (vectors), D = 0, H = 0, E = 0, one of aw_gain / aw_poles / aw_poly
    (none: no anti-windup), source, u_min, u_max, feedback."""
    F = _array(s, "F", matrix=True)
    kwargs = dict(G=_array(s, "G"), C=_array(s, "C"), D=s.number("D", 0.0), H=_array(s, "H"),
                  E=s.number("E", 0.0), aw_gain=_array(s, "aw_gain"), aw_poles=_array(s, "aw_poles"),
                  aw_poly=_array(s, "aw_poly"), **_limits_and_source(s))
    for name, value in (("F", F), ("G", kwargs["G"]), ("C", kwargs["C"])):
        s.check(value is not None, name, "required key is missing")
    with named_errors(s):
        return StateSpaceController(dt, F, **kwargs)


def state_feedback_from_section(s: Section, dt: float) -> StateFeedbackObserver:
    """Keys: model = 'double_integrator' (mass = 1) | 'matrices' (Phi, Gamma); C = [1, 0, ...];
    feedback gain L (with Li) or closed-loop poles (n + 1 of them when integral = true);
    observer gain K or observer_poles; integral = false; Nx = [1, 0, ...]; antiwindup = 'tracking';
    Tt (required with integral action and tracking); source, u_min, u_max, feedback."""
    model = s.choice("model", ("double_integrator", "matrices"), "double_integrator")
    with named_errors(s):
        if model == "double_integrator":
            Phi, Gamma = double_integrator(dt, s.number("mass", 1.0, min=0.0, min_exclusive=True))
        else:
            Phi, Gamma = _array(s, "Phi", matrix=True), _array(s, "Gamma")
            s.check(Phi is not None and Gamma is not None, "Phi", "model = 'matrices' needs Phi and Gamma")
        n = Phi.shape[0]
        C = _array(s, "C", np.eye(n)[0].tolist())
        integral = s.boolean("integral", False)
        L, Li = _array(s, "L"), s.number("Li", 0.0)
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
            s.check(len(obs_poles) == n, "observer_poles",
                    f"expected {n} eigenvalues, got {obs_poles.tolist()!r}")
            K = observer_gain(Phi, np.asarray(C), poly_from_roots(list(obs_poles)))
        antiwindup = s.choice("antiwindup", state_feedback.ANTIWINDUP, "tracking")
        if integral and antiwindup == "tracking":
            Tt = s.number("Tt", min=0.0, min_exclusive=True, allow_inf=True)  # required
        else:
            Tt = s.number("Tt", math.inf, min=0.0, min_exclusive=True, allow_inf=True)
        return StateFeedbackObserver(dt, Phi, Gamma, L, K, C, Li=Li, Nx=_array(s, "Nx"),
                                     antiwindup=antiwindup, Tt=Tt, **_limits_and_source(s))


def rst_from_section(s: Section, dt: float) -> RST:
    """Keys: R, S, T (coefficients in q^-1, R monic after normalisation), Aaw = R (no anti-windup),
    source, u_min, u_max, feedback."""
    R, S, T = _array(s, "R"), _array(s, "S"), _array(s, "T")
    for name, value in (("R", R), ("S", S), ("T", T)):
        s.check(value is not None, name, "required key is missing")
    Aaw = _array(s, "Aaw")
    with named_errors(s):
        return RST(dt, R, S, T, Aaw, **_limits_and_source(s))


def cascade_from_section(s: Section, dt: float) -> Cascade:
    """Keys: antiwindup = 'conditional' | 'tracking' | 'none'; tables outer (PID keys, feedback =
    'position') and inner (PID keys, feedback = 'velocity')."""
    antiwindup = s.choice("antiwindup", cascade.ANTIWINDUP, "conditional")
    outer_s, inner_s = s.section("outer", required=True), s.section("inner", required=True)
    outer = pid_from_section(outer_s, dt, "position")
    inner = pid_from_section(inner_s, dt, "velocity")
    outer_s.done()
    inner_s.done()
    with named_errors(s):
        return Cascade(outer, inner, antiwindup)


#: law name -> builder reading that law's keys from the [controller] table
LAWS: dict[str, Callable[[Section, float], ControlLaw]] = {
    "pid": pid_from_section,
    "statespace": statespace_from_section,
    "state_feedback": state_feedback_from_section,
    "rst": rst_from_section,
    "cascade": cascade_from_section,
    "open_loop": open_loop_from_section,
}


def dither_from_section(s: Section, dt: float) -> Dither:
    """Keys: amplitude, frequency [Hz] (both required), waveform = 'sine' | 'square', phase = 0."""
    kwargs = dict(amplitude=s.number("amplitude", min=0.0),
                  frequency=s.number("frequency", min=0.0, min_exclusive=True),
                  waveform=s.choice("waveform", WAVEFORMS, "sine"), phase=s.number("phase", 0.0))
    with named_errors(s):
        return Dither(dt, **kwargs)


def coulomb_from_section(s: Section, dt: float) -> CoulombFeedforward:
    """Keys: Fc (required), sign_of = 'velocity' | 'reference_velocity' | 'reference', deadband = 0."""
    kwargs = dict(Fc=s.number("Fc", min=0.0), sign_of=s.choice("sign_of", SIGN_OF, "velocity"),
                  deadband=s.number("deadband", 0.0, min=0.0))
    with named_errors(s):
        return CoulombFeedforward(dt, **kwargs)


def adaptive_coulomb_from_section(s: Section, dt: float) -> AdaptiveCoulomb:
    """Keys: k, mass (required), v_eps = 0, a0 = 0."""
    kwargs = dict(k=s.number("k", min=0.0, min_exclusive=True),
                  mass=s.number("mass", min=0.0, min_exclusive=True),
                  v_eps=s.number("v_eps", 0.0, min=0.0), a0=s.number("a0", 0.0))
    with named_errors(s):
        return AdaptiveCoulomb(dt, **kwargs)


def knocker_from_section(s: Section, dt: float) -> Knocker:
    """Keys: a, tau, hk (required, seconds), deadband = 0."""
    kwargs = dict(a=s.number("a", min=0.0), tau=s.number("tau", min=0.0, min_exclusive=True),
                  hk=s.number("hk", min=0.0, min_exclusive=True), deadband=s.number("deadband", 0.0, min=0.0))
    with named_errors(s):
        return Knocker(dt, **kwargs)


def lugre_observer_from_section(s: Section, dt: float) -> LuGreObserver:
    """Keys: sigma0, sigma1, sigma2, Fc, Fs, vs (default: Table I of the 1995 paper), k = 0."""
    kwargs = {name: s.number(name, default) for name, default in STANDARD.items()}
    kwargs["k"] = s.number("k", 0.0, min=0.0)
    with named_errors(s):
        return LuGreObserver(dt, **kwargs)


#: compensator kind -> builder reading its keys from its own table
COMPENSATORS: dict[str, Callable[[Section, float], Compensator]] = {
    "dither": dither_from_section,
    "coulomb": coulomb_from_section,
    "adaptive_coulomb": adaptive_coulomb_from_section,
    "knocker": knocker_from_section,
    "lugre_observer": lugre_observer_from_section,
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
            table.check(name in COMPENSATORS, name, f"unknown compensator, expected one of "
                        f"{', '.join(sorted(COMPENSATORS))}")
            items.append((name, table.section(name)))
    out = []
    for name, sub in items:
        kind = sub.choice("kind", sorted(COMPENSATORS)) if name is None else name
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
