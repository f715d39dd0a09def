"""Shared helpers for the parameter dataclasses: documented fields and validation errors.

Every model's parameters are a frozen dataclass whose fields carry a unit and a one-line meaning in
their metadata; the registry reads scenario tables through the same fields, so the names in TOML files
are exactly the field names.
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from typing import Any


class ParameterError(ValueError):
    """A friction parameter is out of range. ``param`` is the field name (the TOML key)."""

    def __init__(self, owner: str, param: str, value: Any, rule: str) -> None:
        self.owner, self.param, self.value, self.rule = owner, param, value, rule
        super().__init__(f"{owner}.{param}: {rule}, got {value!r}")


def param(default: Any, unit: str, doc: str, choices: tuple[str, ...] | None = None) -> Any:
    """A dataclass field with its unit and meaning recorded (read by the registry and the docs)."""
    return field(default=default, metadata={"unit": unit, "doc": doc, "choices": choices})


def require(obj: object, ok: bool, name: str, rule: str) -> None:
    """Raise ParameterError naming ``name`` and its value on ``obj`` unless ``ok``."""
    if not ok:
        raise ParameterError(type(obj).__name__, name, getattr(obj, name), rule)


def check_fields(obj: object, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = ()) -> None:
    """Common rules: every float field finite, ``positive`` > 0, ``nonnegative`` >= 0, choices valid."""
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, bool):
            continue
        if isinstance(value, float | int):
            require(obj, math.isfinite(value), f.name, "must be a finite number")
        choices = f.metadata.get("choices")
        if choices is not None:
            require(obj, value in choices, f.name, f"must be one of {', '.join(map(repr, choices))}")
    for name in positive:
        require(obj, getattr(obj, name) > 0, name, "must be > 0")
    for name in nonnegative:
        require(obj, getattr(obj, name) >= 0, name, "must be >= 0")


def param_table(cls: type) -> list[tuple[str, Any, str, str]]:
    """(name, default, unit, meaning) of every parameter of a params dataclass, for docs and reports."""
    return [(f.name, f.default, f.metadata.get("unit", ""), f.metadata.get("doc", "")) for f in fields(cls)]


def step_input_error(mass: Any, dt: Any) -> ValueError:
    """The error a model's step raises for a non-positive (or NaN) mass or step (cold path only)."""
    if not dt > 0:
        return ValueError(f"dt: must be > 0, got {dt!r}")
    return ValueError(f"mass: must be > 0 (math.inf prescribes the velocity), got {mass!r}")
