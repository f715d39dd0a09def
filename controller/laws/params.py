"""The parameter schema the control laws declare their parameters with (see docs/parameters.md).

The machinery is :mod:`plant_emulator.params` (standard library only, shared with the friction models
and read by the scenario loader); the laws import it through this module alone, so it has one place
to change if it ever moves.
"""

from __future__ import annotations

from plant_emulator.params import (
    ConfigError,
    ParameterError,
    Section,
    Spec,
    anything,
    checked,
    choice,
    number,
    schema,
    validated,
)

__all__ = [
    "ConfigError",
    "ParameterError",
    "Section",
    "Spec",
    "anything",
    "checked",
    "choice",
    "number",
    "schema",
    "validated",
]
