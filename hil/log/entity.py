"""Rerun entity paths: canonical, escaped forms shared by the recorder and the readers."""

from __future__ import annotations

import rerun as rr

from hil.log.layout import SHARED_GROUPS

# "<group leaf>: <label>": a series of an entity shared by several groups (hil.log.layout)
SHARED_SEP = ": "


def _split_unescaped(path: str) -> list[str]:
    """Split on '/' that is not preceded by an escaping backslash."""
    parts, cur, i = [], [], 0
    while i < len(path):
        ch = path[i]
        if ch == "\\" and i + 1 < len(path):
            cur.append(path[i : i + 2])
            i += 2
            continue
        if ch == "/":
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
        i += 1
    parts.append("".join(cur))
    return [p for p in parts if p]


def entity_path(*parts: str) -> str:
    """Canonical entity path from literal components: each part is ONE component and is escaped
    (``entity_path("windup", "Tt=1", "plant")`` -> ``/windup/Tt\\=1/plant``; a '/' inside a part
    is escaped too, it does not start a new level)."""
    return "/" + "/".join(rr.escape_entity_path_part(str(p)) for p in parts if str(p) != "")


def normalize_entity(path: str) -> str:
    """Canonical form of a user-written path with '/' separators (``"windup/Tt=1/plant/state"``).

    Components without a backslash are escaped (Rerun would escape ``=`` silently and warn about
    spaces); components that already contain a backslash are taken as escaped.  Idempotent, so
    logging and reading back agree whatever form the caller used."""
    comps = []
    for part in _split_unescaped(path):
        comps.append(part if "\\" in part else rr.escape_entity_path_part(part))
    return "/" + "/".join(comps)


def join_entity(*paths: str) -> str:
    """Join user-written paths (each may contain '/') into one canonical path."""
    return normalize_entity("/".join(normalize_entity(p) for p in paths))


def shared_entity(group: str) -> tuple[str, str] | None:
    """``(entity, leaf)`` if ``group`` (any spelling, variant prefix included) is one of the
    layout's shared groups (``"Tt=1/plant/position"`` -> ``("/Tt\\=1/plant", "position")``), else None."""
    parts = _split_unescaped(normalize_entity(group))
    if len(parts) >= 2 and f"{parts[-2]}/{parts[-1]}" in SHARED_GROUPS:
        return "/" + "/".join(parts[:-1]), parts[-1]
    return None


def shared_name(leaf: str, label: str) -> str:
    return f"{leaf}{SHARED_SEP}{label}"
