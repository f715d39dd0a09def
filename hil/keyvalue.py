"""Reading ``key=value`` option text (``--faults``, ``--rerun``): the split, and a number within bounds.

It imports nothing of the rig, so every layer may use it. The callers keep their own error class and
wording: a bad value raises ``error(message)`` with the one-line message the caller gave, which names
the option, the field and the bad value.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

N = TypeVar("N", int, float)


def key_value(item: str) -> tuple[str, str | None]:
    """``key=value`` -> (key, value); ``key`` alone -> (key, None), ``key=`` -> (key, ""). Nothing is stripped."""
    key, sep, value = item.partition("=")
    return key, value if sep else None


def number(
    text: str,
    kind: Callable[[str], N],
    error: Callable[[str], Exception],
    message: str,
    *,
    low: N | None = None,
    high: N | None = None,
    out_of_range: str | None = None,
) -> N:
    """``kind(text)`` (``int``, ``float``...) within [low, high]; else ``error(message)`` is raised
    (``error(out_of_range)`` for a number outside the bounds, where given). NaN is outside any bound."""
    try:
        value = kind(text)
    except ValueError:
        raise error(message) from None
    if not ((low is None or low <= value) and (high is None or value <= high)):
        raise error(out_of_range if out_of_range is not None else message)
    return value
