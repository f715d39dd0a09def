"""Parameter schemas: each parameter's default, unit, meaning and bounds stated once, and checked once.

A block's parameters are declared in one place, either as the fields of a frozen dataclass
(``x: float = param(1.0, "N", "Coulomb level", ge=0)``, used by the friction models, the drive and
the mechanics) or as the annotated parameters of a constructor (``Ti: Annotated[float, number("s",
"integral time", gt=0, allow_inf=True)] = math.inf``, used by the control laws, whose signatures tests
and code call directly). :func:`schema` reads either form into one ordered table of (name, default,
:class:`Spec`); :func:`validated` checks a set of values against it; :class:`Section` reads a
scenario table through the same specs, so a default or a bound written in the declaration is the one a
scenario file gets, and its error names the dotted key.

Why here: this module is standard library only and knows nothing of buses, clocks or ``hil``, so both
pure packages (``plant_emulator.friction`` and ``controller.laws``) and ``hil.config`` can build on it
without the pure math importing the rig. It sits in ``plant_emulator`` because the top-level layout is
fixed and the plant's parameter dataclasses are where the convention started; importing it loads
nothing else of ``plant_emulator``.
"""

from __future__ import annotations

import functools
import inspect
import math
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from typing import Any

KINDS = ("number", "integer", "boolean", "string", "choice", "any")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range. The message names the dotted key."""


class ParameterError(ValueError):
    """A parameter breaks its rule. ``param`` is the parameter's name (the TOML key), ``rule`` the rule
    ("must be > 0"), ``owner`` who declared it ("LuGreParams", "drive"; empty for a law's argument)."""

    def __init__(self, owner: str, param: str, value: Any, rule: str) -> None:
        self.owner, self.param, self.value, self.rule = owner, param, value, rule
        prefix = f"{owner}.{param}" if owner else param
        super().__init__(f"{prefix}: {rule}, got {value!r}")


@dataclass(frozen=True, slots=True)
class Spec:
    """What a value of one parameter may be. Bounds: ``ge`` (>=), ``gt`` (>), ``le`` (<=)."""

    kind: str = "number"
    unit: str = "-"
    doc: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    allow_inf: bool = False
    choices: tuple[str, ...] | None = None
    optional: bool = False  #: None is accepted (the owner computes a default from other parameters)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Spec.kind: expected one of {', '.join(map(repr, KINDS))}, got {self.kind!r}")
        if (self.kind == "choice") != (self.choices is not None):
            raise ValueError(f"Spec.choices: needed exactly for kind 'choice', got kind {self.kind!r}")

    def problem(self, value: Any) -> tuple[Any, str | None]:
        """(the value as stored, None) if it satisfies the spec, else (value, the broken rule)."""
        if value is None and self.optional:
            return None, None
        if self.kind == "number":
            if isinstance(value, bool) or not isinstance(value, int | float):
                return value, "expected a number"
            value = float(value)
            if math.isnan(value) or (math.isinf(value) and not self.allow_inf):
                return value, "expected a finite number"
        elif self.kind == "integer":
            if isinstance(value, bool) or not isinstance(value, int):
                return value, "expected an integer"
        elif self.kind == "boolean":
            if not isinstance(value, bool):
                return value, "expected true or false"
        elif self.kind == "string":
            if not isinstance(value, str):
                return value, "expected a string"
        elif self.kind == "choice" and value not in (self.choices or ()):
            return value, f"expected one of {', '.join(map(repr, self.choices or ()))}"
        if self.kind in ("number", "integer"):
            if self.gt is not None and not value > self.gt:
                return value, f"must be > {self.gt:g}"
            if self.ge is not None and not value >= self.ge:
                return value, f"must be >= {self.ge:g}"
            if self.le is not None and not value <= self.le:
                return value, f"must be <= {self.le:g}"
        return value, None

    def check(self, name: str, value: Any, owner: str = "") -> Any:
        """``value`` as stored (ints of a number become floats); ParameterError naming ``name`` if bad."""
        value, rule = self.problem(value)
        if rule is not None:
            raise ParameterError(owner, name, value, rule)
        return value


def number(unit: str = "-", doc: str = "", **bounds: Any) -> Spec:
    """A float parameter; ``bounds``: ge, gt, le, allow_inf, optional."""
    return Spec("number", unit, doc, **bounds)


def choice(options: Iterable[str], doc: str = "") -> Spec:
    return Spec("choice", "-", doc, choices=tuple(options))


def anything(unit: str = "-", doc: str = "") -> Spec:
    """A value whose shape only its owner can check (a vector of n numbers, a matrix, a sub-table)."""
    return Spec("any", unit, doc, optional=True)


def param(default: Any, unit: str, doc: str, choices: tuple[str, ...] | None = None, **bounds: Any) -> Any:
    """A dataclass field with its default, unit, meaning and bounds (read by :func:`schema`)."""
    if choices is not None:
        kind = "choice"
    elif isinstance(default, bool):
        kind = "boolean"
    elif isinstance(default, int):
        kind = "integer"
    elif isinstance(default, str):
        kind = "string"
    else:
        kind = "number"
    spec = Spec(kind, unit, doc, choices=choices, **bounds)
    return field(default=default, metadata={"unit": unit, "doc": doc, "choices": choices, "spec": spec})


REQUIRED: Any = MISSING  #: the default of a parameter that has none


@dataclass(frozen=True, slots=True)
class Entry:
    """One parameter of a schema: its name, its default (REQUIRED if none) and its spec."""

    name: str
    default: Any
    spec: Spec

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@functools.cache
def schema(target: Any) -> tuple[Entry, ...]:
    """The parameters of a params dataclass (fields with a spec) or of a callable (parameters annotated
    ``Annotated[T, Spec]``), in declaration order."""
    if is_dataclass(target):
        return tuple(Entry(f.name, f.default, f.metadata["spec"]) for f in fields(target) if "spec" in f.metadata)
    func = typing.cast(Any, target).__init__ if isinstance(target, type) else target
    hints = typing.get_type_hints(func, include_extras=True)
    out = []
    for name, p in inspect.signature(func).parameters.items():
        spec = next((m for m in getattr(hints.get(name), "__metadata__", ()) if isinstance(m, Spec)), None)
        if spec is not None:
            out.append(Entry(name, REQUIRED if p.default is inspect.Parameter.empty else p.default, spec))
    return tuple(out)


def entry(target: Any, name: str) -> Entry:
    """The schema entry ``name`` of ``target``."""
    for e in schema(target):
        if e.name == name:
            return e
    raise KeyError(f"{getattr(target, '__qualname__', target)!r} declares no parameter {name!r}")


def checked(target: Any, name: str, value: Any) -> Any:
    """``value`` checked against the spec of ``target``'s parameter ``name`` (for run-time setters)."""
    return entry(target, name).spec.check(name, value)


def check_fields(obj: Any, owner: str | None = None) -> None:
    """Check every field of a params dataclass against its spec (call from ``__post_init__``); ints given
    for float fields are stored as floats. ``owner`` names the dataclass in errors (default: its class)."""
    who = type(obj).__name__ if owner is None else owner
    for e in schema(typing.cast(Any, type(obj))):
        value = e.spec.check(e.name, getattr(obj, e.name), who)
        if value is not getattr(obj, e.name):
            object.__setattr__(obj, e.name, value)


def validated(target: Callable[..., Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments of ``target`` that carry a spec, taken from ``values`` (e.g. ``locals()`` of the
    constructor) and checked; ParameterError (a ValueError) names the first bad one."""
    return {e.name: e.spec.check(e.name, values[e.name]) for e in schema(target)}


def checks_arguments(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: ``func``'s annotated arguments are checked against their specs (ints of a number become
    floats) before it runs; a bad one raises a ParameterError naming it."""
    signature = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        bound.arguments.update(validated(func, bound.arguments))
        return func(*bound.args, **bound.kwargs)

    return wrapper


def require(obj: object, ok: bool, name: str, rule: str, owner: str | None = None) -> None:
    """A rule across parameters (e.g. Fs >= Fc): ParameterError naming ``name`` and its value unless ``ok``."""
    if not ok:
        raise ParameterError(type(obj).__name__ if owner is None else owner, name, getattr(obj, name), rule)


_MISSING = object()


class Section:
    """A view of one table of the configuration that records which keys were read.

    Every error names the full dotted key and the bad value, so a user can find the line in the TOML
    file. Call :meth:`done` after reading: any key that nobody asked for is reported as unknown (typos
    in scenario files must not be silently ignored).
    """

    def __init__(self, data: Mapping[str, Any] | None, path: str = "") -> None:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(f"{path or '<root>'}: expected a table, got {data!r}")
        self.data = dict(data)
        self.path = path
        self._used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default: Any) -> Any:
        self._used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING or default is REQUIRED:
            raise ConfigError(f"{self.key(name)}: required key is missing")
        return default

    def value(self, name: str, spec: Spec, default: Any = _MISSING) -> Any:
        """The value under ``name`` (or ``default``) checked against ``spec``."""
        value, rule = spec.problem(self._get(name, default))
        if rule is not None:
            raise ConfigError(f"{self.key(name)}: {rule}, got {value!r}")
        return value

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        max: float | None = None,
        min_exclusive: bool = False,
        allow_inf: bool = False,
    ) -> float:
        """A finite float (ints accepted) within [min, max] (or (min, max] with min_exclusive)."""
        spec = Spec(
            "number", gt=min if min_exclusive else None, ge=None if min_exclusive else min, le=max, allow_inf=allow_inf
        )
        return self.value(name, spec, default)

    def integer(self, name: str, default: Any = _MISSING, *, min: int | None = None, max: int | None = None) -> int:
        return self.value(name, Spec("integer", ge=min, le=max), default)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        return self.value(name, Spec("boolean"), default)

    def string(self, name: str, default: Any = _MISSING) -> str:
        return self.value(name, Spec("string"), default)

    def choice(self, name: str, choices: Iterable[str], default: Any = _MISSING) -> str:
        return self.value(name, Spec("choice", choices=tuple(choices)), default)

    def numbers(
        self, name: str, default: Any = _MISSING, *, length: int | None = None, min_length: int = 0
    ) -> list[float]:
        """A list of finite numbers (e.g. polynomial coefficients, eigenvalues' real parts)."""
        value = self._get(name, default)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{self.key(name)}: expected a list of numbers, got {value!r}")
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
                raise ConfigError(f"{self.key(name)}[{i}]: expected a finite number, got {item!r}")
            out.append(float(item))
        if length is not None and len(out) != length:
            raise ConfigError(f"{self.key(name)}: expected {length} numbers, got {len(out)}")
        if len(out) < min_length:
            raise ConfigError(f"{self.key(name)}: expected at least {min_length} numbers, got {len(out)}")
        return out

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        return self._get(name, default)

    def section(self, name: str, required: bool = False) -> Section:
        value = self._get(name, _MISSING if required else None)
        return Section(value, self.key(name))

    def arg(self, target: Any, name: str, default: Any = _MISSING, *, key: str | None = None) -> Any:
        """The value of ``target``'s parameter ``name`` (under ``key`` in this table, default ``name``),
        checked against its spec, with its default (or ``default``, where the context changes it)."""
        e = entry(target, name)
        return self.value(key or name, e.spec, e.default if default is _MISSING else default)

    def given(self, target: Any, *, skip: Iterable[str] = ()) -> dict[str, Any]:
        """The keys of ``target``'s schema present in this table, as given: the owner's constructor
        checks them (once) and supplies the defaults of the others. Keys in ``skip`` are left alone; a
        required key that is missing is a ConfigError."""
        skipped = set(skip)
        out = {}
        for e in schema(target):
            if e.name in skipped:
                continue
            if self.has(e.name):
                out[e.name] = self.raw(e.name)
            elif e.required:
                self.raw(e.name)  # raises "required key is missing"
        return out

    def build(
        self,
        target: Callable[..., Any],
        *args: Any,
        skip: Iterable[str] = (),
        defaults: Mapping[str, Any] | None = None,
        **fixed: Any,
    ) -> Any:  # fixed: any value
        """``target(*args, **keys given here, **fixed)``: ``target`` checks the values and supplies the
        defaults (``defaults`` replaces some where the context differs). A ParameterError (or another
        ValueError naming a parameter) becomes a ConfigError naming the dotted key."""
        kwargs = dict(defaults or {}) | self.given(target, skip=[*skip, *fixed]) | fixed
        with self.errors():
            return target(*args, **kwargs)

    def errors(self) -> _NamedErrors:
        """Context manager: a ValueError ('Ti: must be > 0, got -1') becomes a ConfigError with the
        dotted key ('controller.Ti: ...')."""
        return _NamedErrors(self)

    def check(self, ok: bool, name: str, message: str) -> None:
        """Raise a ConfigError for a cross-field rule (e.g. Fs >= Fc)."""
        if not ok:
            raise ConfigError(f"{self.key(name)}: {message}")

    def done(self, ignore: Iterable[str] = ()) -> None:
        unknown = sorted(set(self.data) - self._used - set(ignore))
        if unknown:
            keys = ", ".join(self.key(k) for k in unknown)
            raise ConfigError(f"unknown key(s): {keys}")


class _NamedErrors:
    def __init__(self, section: Section) -> None:
        self.section = section

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: Any, err: BaseException | None, tb: Any) -> None:
        if err is None or isinstance(err, ConfigError) or not isinstance(err, ValueError):
            return  # not ours to translate: let it propagate unchanged
        if isinstance(err, ParameterError):
            raise ConfigError(f"{self.section.key(err.param)}: {err.rule}, got {err.value!r}") from err
        prefix = f"{self.section.path}." if self.section.path else ""
        raise ConfigError(f"{prefix}{err}") from err
