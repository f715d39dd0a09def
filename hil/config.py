"""Validated reading of nested configuration tables (scenario files, model parameters).

Every error names the full dotted key and the bad value, so a user can find the line in the TOML file.
Pure: no bus, no clock, no Rerun.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range. The message names the dotted key."""


_MISSING = object()


class Section:
    """A view of one table of the configuration that records which keys were read.

    Call :meth:`done` after reading: any key that nobody asked for is reported as unknown (typos in
    scenario files must not be silently ignored).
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
        if default is _MISSING:
            raise ConfigError(f"{self.key(name)}: required key is missing")
        return default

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
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{self.key(name)}: expected a number, got {value!r}")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise ConfigError(f"{self.key(name)}: expected a finite number, got {value!r}")
        if min is not None and (value < min or (min_exclusive and value == min)):
            op = ">" if min_exclusive else ">="
            raise ConfigError(f"{self.key(name)}: must be {op} {min:g}, got {value!r}")
        if max is not None and value > max:
            raise ConfigError(f"{self.key(name)}: must be <= {max:g}, got {value!r}")
        return value

    def integer(self, name: str, default: Any = _MISSING, *, min: int | None = None,
                max: int | None = None) -> int:
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{self.key(name)}: expected an integer, got {value!r}")
        if min is not None and value < min:
            raise ConfigError(f"{self.key(name)}: must be >= {min}, got {value!r}")
        if max is not None and value > max:
            raise ConfigError(f"{self.key(name)}: must be <= {max}, got {value!r}")
        return value

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise ConfigError(f"{self.key(name)}: expected true or false, got {value!r}")
        return value

    def string(self, name: str, default: Any = _MISSING) -> str:
        value = self._get(name, default)
        if not isinstance(value, str):
            raise ConfigError(f"{self.key(name)}: expected a string, got {value!r}")
        return value

    def choice(self, name: str, choices: Iterable[str], default: Any = _MISSING) -> str:
        choices = list(choices)
        value = self._get(name, default)
        if value not in choices:
            raise ConfigError(
                f"{self.key(name)}: expected one of {', '.join(map(repr, choices))}, got {value!r}"
            )
        return value

    def numbers(self, name: str, default: Any = _MISSING, *, length: int | None = None,
                min_length: int = 0) -> list[float]:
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

    def check(self, ok: bool, name: str, message: str) -> None:
        """Raise a ConfigError for a cross-field rule (e.g. Fs >= Fc)."""
        if not ok:
            raise ConfigError(f"{self.key(name)}: {message}")

    def done(self, ignore: Iterable[str] = ()) -> None:
        unknown = sorted(set(self.data) - self._used - set(ignore))
        if unknown:
            keys = ", ".join(self.key(k) for k in unknown)
            raise ConfigError(f"unknown key(s): {keys}")


def build_from(section: Section, factory: Callable[[Section], Any]) -> Any:
    """Run a builder on a section and insist that it consumed every key."""
    obj = factory(section)
    section.done()
    return obj
