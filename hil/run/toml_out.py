"""Write a scenario back as TOML (the standard library reads TOML but does not write it).

Covers what scenario files hold: tables, arrays of tables ([[variant]]), strings, booleans, numbers
(inf and nan too), lists and inline tables inside lists. ``tomllib.loads(dumps(d)) == d`` for such d.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(path: list[str], table: dict[str, Any], out: list[str], header: str | None) -> None:
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, dict) and not _is_table_array(v)]
    subtables = [(k, v) for k, v in table.items() if isinstance(v, dict)]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    if header is not None and (scalars or not subtables or header.startswith("[[")):
        out.append("")
        out.append(header)
    out += [f"{_key(k)} = {_value(v)}" for k, v in scalars]
    for k, v in subtables:
        sub = [*path, k]
        _emit(sub, v, out, "[" + ".".join(_key(p) for p in sub) + "]")
    for k, items in arrays:
        sub = [*path, k]
        for item in items:
            _emit(sub, item, out, "[[" + ".".join(_key(p) for p in sub) + "]]")


def dumps(data: dict[str, Any], comment: str = "") -> str:
    out = [f"# {line}" if line else "#" for line in comment.splitlines()]
    _emit([], data, out, None)
    return "\n".join(out).lstrip("\n") + "\n"
