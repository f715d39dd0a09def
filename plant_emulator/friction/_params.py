"""The parameter dataclasses' helpers, from the shared schema (:mod:`plant_emulator.params`).

Every model's parameters are a frozen dataclass whose fields carry default, unit, meaning and bounds
(``param(1.0, "N", "Coulomb level", ge=0)``); ``check_fields`` in ``__post_init__`` enforces them and
the registry reads scenario tables through the same fields, so the names in TOML files are exactly the
field names and a bound is written once.
"""

from __future__ import annotations

from typing import Any

from plant_emulator.params import ParameterError, check_fields, param, require

__all__ = ["ParameterError", "check_fields", "param", "require", "step_input_error"]


def step_input_error(mass: Any, dt: Any) -> ValueError:
    """The error a model's step raises for a non-positive (or NaN) mass or step (cold path only)."""
    if not dt > 0:
        return ValueError(f"dt: must be > 0, got {dt!r}")
    return ValueError(f"mass: must be > 0 (math.inf prescribes the velocity), got {mass!r}")
