"""Read a recording back: entity columns of an ``.rrd`` as numpy arrays.

rerun-sdk 0.41 has no ``rerun.dataframe``; :class:`rerun.chunk.RrdReader` streams the file's chunks
(each an Arrow record batch with one column per timeline and per component). A chunk is what one
``send_columns`` call wrote, so an entity's samples are spread over several chunks, one per flush:
:func:`read_recording` concatenates them and sorts each entity by ``sim_time`` (stably, so rows
with equal sim time keep their arrival order).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from .scene import RECEIVE_TIME, RECORDER_INFO, SIM_TIME


class RecordingError(ValueError):
    """The file is missing, not a Rerun recording, or lacks what was asked for."""


@dataclass
class Entity:
    """The temporal rows of one entity.

    Attributes
    ----------
    t_ns : (N,) int64 sim time, ns. recv_ns : (N,) int64 receive time, Unix ns (-1 where absent).
    components : dict of component name (e.g. ``"Scalars:scalars"``) to list of N row values
        (each a numpy array: the row's flattened values; strings for text components).
    """

    t_ns: np.ndarray
    recv_ns: np.ndarray
    components: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_ns)

    def scalars(self) -> np.ndarray:
        """``Scalars:scalars`` as an (N, k) float64 array (k the row width; all rows must agree)."""
        rows = self.components.get("Scalars:scalars")
        if rows is None:
            raise RecordingError("entity has no Scalars")
        widths = {len(r) for r in rows}
        if len(widths) > 1:
            raise RecordingError(f"entity's scalar rows differ in width: {sorted(widths)}")
        return np.asarray(rows, dtype=np.float64).reshape(len(rows), widths.pop() if rows else 0)


@dataclass
class Recording:
    """One recording read back: temporal entities and static components."""

    path: Path
    entities: dict[str, Entity]
    static: dict[str, dict]

    def run_info(self) -> dict | None:
        """The run_info record as the recorder stored it (``{"t_ns", "fields", "meta"}``), or None."""
        text = self.static.get("/run_info", {}).get("run_info_json")
        return json.loads(text[0]) if text else None

    def wall_offset_ns(self) -> int | None:
        """What the recorder added to its monotonic receive stamps (``receive_time`` minus
        ``CLOCK_MONOTONIC``), ns; None for a recording made before it was stored."""
        text = self.static.get("/" + RECORDER_INFO, {}).get("recorder_json")
        return int(json.loads(text[0])["wall_offset_ns"]) if text else None


def _index(rb: pa.RecordBatch, name: str) -> np.ndarray:
    if name not in rb.schema.names:
        return np.full(rb.num_rows, -1, dtype=np.int64)
    return rb.column(name).cast(pa.int64()).to_numpy(zero_copy_only=False)


def _rows(col: pa.Array) -> list:
    """A list-typed component column as one numpy array (or list of str) per row."""
    if pa.types.is_list(col.type) and pa.types.is_floating(col.type.value_type) and col.null_count == 0:
        # the common case (Scalars): one flat buffer split at the row offsets, no per-value Python
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        offsets = col.offsets.to_numpy()
        return np.split(flat, offsets[1:-1] - offsets[0])
    out = []
    for row in col.to_pylist():
        if row is None:
            out.append(None)
        elif row and isinstance(row[0], str):
            out.append(row)
        else:
            out.append(np.asarray(row, dtype=np.float64).reshape(-1))
    return out


def read_recording(path: str | os.PathLike, entities: list[str] | None = None) -> Recording:
    """Read an ``.rrd`` (all entities, or only the paths in ``entities``, e.g. ``["/plant/p_TD_T"]``).

    Raises
    ------
    RecordingError
        Missing file, unreadable file, or no recording in it.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": a recording cut short by a crash is still readable
            reader = RrdReader(path)
            if not reader.recordings():
                raise RecordingError(f"{path}: no Rerun recording in the file")
            stream = reader.stream()
            if entities is not None:
                stream = stream.filter(content=list(entities) + ["/run_info", "/" + RECORDER_INFO])
            chunks = stream.to_chunks()
    except RecordingError:
        raise
    except (RuntimeError, ValueError, OSError) as e:
        raise RecordingError(f"{path}: not a readable Rerun recording ({e})") from None
    parts: dict[str, list] = {}
    static: dict[str, dict] = {}
    for ch in chunks:
        rb = ch.to_record_batch()
        comps = [n for n in rb.schema.names
                 if (rb.schema.field(n).metadata or {}).get(b"rerun:kind") == b"data"]
        if ch.is_static:
            d = static.setdefault(ch.entity_path, {})
            for n in comps:
                d[n] = rb.column(n).to_pylist()[-1]
            continue
        if SIM_TIME not in rb.schema.names or not comps:
            continue
        parts.setdefault(ch.entity_path, []).append(
            (_index(rb, SIM_TIME), _index(rb, RECEIVE_TIME), {n: _rows(rb.column(n)) for n in comps}))
    out = {}
    for ent, ps in parts.items():
        t = np.concatenate([p[0] for p in ps])
        r = np.concatenate([p[1] for p in ps])
        names = sorted({n for p in ps for n in p[2]})
        comps = {n: [v for p in ps for v in p[2].get(n, [None] * len(p[0]))] for n in names}
        order = np.argsort(t, kind="stable")
        out[ent] = Entity(t[order], r[order], {n: [c[i] for i in order] for n, c in comps.items()})
    return Recording(path, out, static)
