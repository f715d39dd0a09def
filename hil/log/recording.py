"""Reading .rrd recordings back (for tests and ``hil`` tools), with pyarrow only.

``rerun.dataframe`` is gone in rerun-sdk 0.41 and ``ChunkStore.reader`` needs datafusion, so this
walks the chunks of ``rerun.chunk.RrdReader(path).stream()`` and converts each with
``to_record_batch()``.  Works on files with a footer, without one (a killed process, or
``rerun --save``), and with a torn last message (killed mid-write), which the Rerun reader
rejects outright: such files are read through a temporary copy cut at the last whole message.
"""

from __future__ import annotations

import contextlib
import re
import struct
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from hil.log.entity import SHARED_SEP, join_entity, normalize_entity, shared_entity

_SCALARS = "Scalars:scalars"
_NAMES = "SeriesLines:names"
_MAGIC = b"RRF2"
_FILE_HEADER = 12  # magic, version, options
_MSG_HEADER = struct.Struct("<QQ")  # kind, payload length; kind 0 = end of stream (footer follows)


def complete_length(path: Path) -> int | None:
    """Byte length of the whole-message prefix of an .rrd, or None if the file is complete
    (ends cleanly or has an end marker) or is not a format we know (let the reader decide)."""
    with open(path, "rb") as f:
        head = f.read(_FILE_HEADER)
        if len(head) < _FILE_HEADER or head[:4] != _MAGIC:
            return None
        size = f.seek(0, 2)
        off = _FILE_HEADER
        while off + _MSG_HEADER.size <= size:
            f.seek(off)
            kind, length = _MSG_HEADER.unpack(f.read(_MSG_HEADER.size))
            if kind == 0:
                return None
            if off + _MSG_HEADER.size + length > size:
                return off
            off += _MSG_HEADER.size + length
        return None if off == size else off


@contextlib.contextmanager
def readable_rrd(*paths: Path | str) -> Iterator[list[Path]]:
    """Yield paths the Rerun reader accepts: the originals, or temporary truncated copies of
    files whose last message is torn."""
    with tempfile.TemporaryDirectory(prefix="canhil-rrd-") as tmp:
        out = []
        for i, p in enumerate(map(Path, paths)):
            if not p.exists():
                raise FileNotFoundError(p)
            cut = complete_length(p)
            if cut is None:
                out.append(p)
                continue
            fixed = Path(tmp) / f"{i}-{p.name}"
            with open(p, "rb") as src, open(fixed, "wb") as dst:
                dst.write(src.read(cut))
            out.append(fixed)
        yield out


@contextlib.contextmanager
def _chunks(path: Path | str) -> Iterator[Iterator]:
    from rerun.chunk import RrdReader

    with readable_rrd(path) as (p,), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no footer.*")
        yield iter(RrdReader(p).stream())


def recording_ids(path: Path | str) -> list[str]:
    """Recording ids (not blueprints) in the file, in file order."""
    from rerun.chunk import RrdReader

    with readable_rrd(path) as (p,), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no footer.*")
        ids = [s.recording_id for s in RrdReader(p).recordings()]
    return list(dict.fromkeys(ids))


def chunk_count(path: Path | str) -> int:
    """Number of chunks of the recording (static and internal ones included)."""
    with _chunks(path) as chunks:
        return sum(1 for _ in chunks)


def list_entities(path: Path | str) -> list[str]:
    """Sorted entity paths of the recording, without Rerun's internal ``/__...`` ones."""
    with _chunks(path) as chunks:
        ents = {ch.entity_path for ch in chunks}
    return sorted(e for e in ents if not e.startswith("/__"))


def _int_times(col: pa.Array) -> np.ndarray:
    # sequence -> int64; duration/timestamp -> int64 nanoseconds
    if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
        col = col.cast(pa.int64())
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.int64)


def _scalar_rows(rb: pa.RecordBatch, timeline: str) -> tuple[np.ndarray, np.ndarray] | None:
    names = rb.schema.names
    if timeline not in names or _SCALARS not in names:
        return None
    sc = rb.column(_SCALARS)
    keep = pc.invert(pc.is_null(sc))
    sc = sc.filter(keep)
    t = _int_times(rb.column(timeline).filter(keep))
    lengths = pc.list_value_length(sc).to_numpy(zero_copy_only=False)
    if len(lengths) == 0:
        return None
    k = int(lengths[0])
    if (lengths != k).any():
        raise ValueError("read_scalars: rows of different widths in one chunk")
    flat = np.asarray(sc.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    return t, flat.reshape(len(t), k)


def _sorted_concat(parts: list[tuple[np.ndarray, np.ndarray]], entity: str) -> tuple[np.ndarray, np.ndarray]:
    if len({v.shape[1] for _, v in parts}) > 1:
        raise ValueError(f"read_scalars: {entity} has rows of different widths")
    t = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _static_names(rb: pa.RecordBatch) -> list[str] | None:
    if _NAMES not in rb.schema.names:
        return None
    rows = [r for r in rb.column(_NAMES).to_pylist() if r is not None]
    return [str(n) for n in rows[-1]] if rows else None


def _groups_of(entity: str, names: list[str] | None) -> dict[str, list[int]]:
    """A shared entity's groups (hil.log.layout.SHARED_GROUPS): group path -> its columns, from the
    series names ``"<leaf>: <label>"``; {} for any other entity."""
    out: dict[str, list[int]] = {}
    for i, name in enumerate(names or ()):
        leaf, sep, _ = name.partition(SHARED_SEP)
        group = join_entity(entity, leaf) if sep and leaf else None
        if group is None or shared_entity(group) != (entity, normalize_entity(leaf)[1:]):
            return {}
        out.setdefault(group, []).append(i)
    return out


def _scan(path: Path | str, timeline: str, want: set[str] | None) -> tuple[dict, dict, set[str]]:
    """Scalars rows and static series names of the entities in ``want`` (all if None)."""
    found: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    names: dict[str, list[str] | None] = {}
    seen: set[str] = set()
    with _chunks(path) as chunks:
        for ch in chunks:
            seen.add(ch.entity_path)
            if want is not None and ch.entity_path not in want:
                continue
            rb = ch.to_record_batch()
            if ch.is_static:
                names[ch.entity_path] = _static_names(rb) or names.get(ch.entity_path)
                continue
            rows = _scalar_rows(rb, timeline)
            if rows is not None:
                found.setdefault(ch.entity_path, []).append(rows)
    return found, names, seen


def read_all_scalars(path: Path | str, timeline: str = "cycle") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`read_scalars` for every entity with Scalars on ``timeline``, in one pass over the
    file (keys are canonical entity paths; a shared entity's groups come as the groups' paths)."""
    found, names, _ = _scan(path, timeline, None)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for e, parts in sorted(found.items()):
        t, v = _sorted_concat(parts, e)
        groups = _groups_of(e, names.get(e))
        if groups and len(names.get(e) or ()) == v.shape[1]:
            out.update({g: (t, v[:, cols]) for g, cols in groups.items()})
        else:
            out[e] = (t, v)
    return dict(sorted(out.items()))


def read_scalars(path: Path | str, entity: str, timeline: str = "cycle") -> tuple[np.ndarray, np.ndarray]:
    """All Scalars rows of ``entity`` on ``timeline``, sorted by time (stable).

    ``entity`` may be a shared group (``"Tt=1/plant/position"``, hil.log.layout.SHARED_GROUPS):
    its columns of the side's entity.  Returns ``(t, values)``: ``t`` int64 (cycle number;
    nanoseconds for ``sim_time``/``log_time``), ``values`` float64 of shape (n, k).  Raises
    KeyError if the entity has no such rows."""
    want = normalize_entity(entity)
    shared = shared_entity(want)
    found, names, seen = _scan(path, timeline, {want} | ({shared[0]} if shared else set()))
    if want in found:
        return _sorted_concat(found[want], want)
    if shared and shared[0] in found:
        cols = _groups_of(shared[0], names.get(shared[0])).get(want)
        if cols:
            t, v = _sorted_concat(found[shared[0]], shared[0])
            return t, v[:, cols]
    known = sorted(e for e in seen if not e.startswith("/__"))
    raise KeyError(f"read_scalars: no Scalars for {want!r} on timeline {timeline!r} in {path}; entities: {known}")


def _glob_regex(glob: str) -> re.Pattern[str]:
    """Entity glob: ``**`` any number of levels (a trailing ``/**`` also matches the parent),
    ``*`` within one level.  Literal parts are normalised like entity paths."""
    comps = [c for c in glob.strip().split("/") if c]
    rx = ""
    for i, c in enumerate(comps):
        if c == "**":
            rx += "(/.*)?" if i == len(comps) - 1 else "(/[^/]+)*"
            continue
        pieces = [re.escape(normalize_entity(p)[1:]) if p else "" for p in c.split("*")]
        rx += "/" + "[^/]*".join(pieces)
    return re.compile(rx or "/", re.DOTALL)


def read_text_logs(path: Path | str, entity_glob: str = "/**") -> list[tuple[str, str]]:
    """``(text, level)`` of every TextLog under ``entity_glob`` (e.g. ``"/log/**"``,
    ``"/windup/*/log/**"``), ordered by cycle (events without one first), then by log time."""
    rx = _glob_regex(entity_glob)
    rows: list[tuple[float, int, int, str, str]] = []
    with _chunks(path) as chunks:
        for ch in chunks:
            if not rx.fullmatch(ch.entity_path):
                continue
            rb = ch.to_record_batch()
            if "TextLog:text" not in rb.schema.names:
                continue
            n = rb.num_rows
            texts = rb.column("TextLog:text").to_pylist()
            levels = rb.column("TextLog:level").to_pylist() if "TextLog:level" in rb.schema.names else [None] * n
            cyc = rb.column("cycle").to_pylist() if "cycle" in rb.schema.names else [None] * n
            lt = _int_times(rb.column("log_time")) if "log_time" in rb.schema.names else np.zeros(n)
            for i in range(n):
                if texts[i] is None:
                    continue
                cycle, level = cyc[i], levels[i]
                c = -np.inf if cycle is None else float(cycle)
                lvl = level[0] if level else ""
                rows.append((c, int(lt[i]), len(rows), texts[i][0], lvl or ""))
    rows.sort()
    return [(r[3], r[4]) for r in rows]


__all__ = [
    "chunk_count",
    "complete_length",
    "list_entities",
    "read_all_scalars",
    "read_scalars",
    "read_text_logs",
    "readable_rrd",
    "recording_ids",
]
