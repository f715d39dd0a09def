"""Validated reading of nested configuration tables (scenario files, model parameters).

The machinery lives in the pure layer (:mod:`plant_emulator.params`), next to the parameter schemas
it reads, so friction models and control laws can use it without importing ``hil``; this module is
the name the rig's own code (scenario loader, runner, CLI) reads it under. Every error names the full
dotted key and the bad value, so a user can find the line in the TOML file.
"""

from __future__ import annotations

from plant_emulator.params import ConfigError, Section

__all__ = ["ConfigError", "Section"]
