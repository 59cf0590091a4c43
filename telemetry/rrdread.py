"""Read a recording back: entity columns of an ``.rrd`` as numpy arrays.

rerun-sdk 0.41 has no ``rerun.dataframe``; :class:`rerun.chunk.RrdReader` streams the file's chunks
(each an Arrow record batch with one column per timeline and per component). A chunk is what one
``send_columns`` call wrote, so an entity's samples are spread over several chunks, one per flush:
:func:`read_recording` concatenates them and sorts each entity by ``sim_time`` (stably, so rows
with equal sim time keep their arrival order).

A recording cut short (the recorder killed mid-write, the disk full) is read up to the cut.
:func:`walk_frames` steps over the file's framing, as rerun-sdk 0.41 writes it: a 12-byte file
header (``RRF2``, the writer's version, the encoding options), then messages, each a 16-byte header
(kind, payload length: little-endian u64) and its payload; kind 0 ends the stream, and a 32-byte
locator of the manifest ending in ``RRF2FOOT`` may follow it. The SDK's reader takes a file that
ends between two messages but refuses one that ends inside a message, so :func:`read_recording`
hands it a copy of the whole messages before the cut and says in :attr:`Recording.framing` where
the file ends.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from .scene import RECEIVE_TIME, RECORDER_INFO, SIM_TIME


class RecordingError(ValueError):
    """The file is missing, not a Rerun recording, or lacks what was asked for."""


_FILE_MAGIC = b"RRF2"
_FILE_HEADER = 12  # magic, writer version, encoding options
_MESSAGE_HEADER = struct.Struct("<QQ")  # kind, payload length
_END = 0  # the kind of the message that closes a stream


@dataclass(frozen=True)
class Framing:
    """How far an ``.rrd``'s framing holds.

    Attributes
    ----------
    size : bytes in the file.
    readable : bytes up to the end of the last whole message (the file header included).
    messages : whole messages, the end-of-stream one included.
    closed : the end-of-stream message is there (the writer closed the file).
    cut : None, or where the file ends inside something: ``"message header"`` or ``"message"``.
    cut_message : (kind, declared bytes, written bytes) of the message the file ends in (header
        included), when its header is whole; else None. Kind 0 is the closing message (the manifest).
    """

    size: int
    readable: int
    messages: int
    closed: bool
    cut: str | None = None
    cut_message: tuple[int, int, int] | None = None

    @property
    def data_whole(self) -> bool:
        """Every data message is whole: the file is closed, or cut only inside its closing message."""
        return self.closed or (self.cut_message is not None and self.cut_message[0] == _END)


def walk_frames(path: str | os.PathLike) -> Framing:
    """Step over the messages of an ``.rrd`` (headers only: a seek and a 16-byte read each).

    Raises
    ------
    RecordingError
        Missing file, no ``RRF2`` file header, or a file cut inside its file header.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(_FILE_HEADER)
        if len(head) < _FILE_HEADER and _FILE_MAGIC.startswith(head[:4]):
            what = ("empty (0 bytes)" if not head else
                    f"cut at byte {len(head)}, inside its {_FILE_HEADER}-byte file header")
            raise RecordingError(f"{path}: nothing readable: the file is {what}")
        if head[:4] != _FILE_MAGIC:
            raise RecordingError(f"{path}: not a readable Rerun recording (no RRF2 file header)")
        off, n = _FILE_HEADER, 0
        while off < size:
            f.seek(off)
            h = f.read(_MESSAGE_HEADER.size)
            if len(h) < _MESSAGE_HEADER.size:
                return Framing(size, off, n, False, "message header")
            kind, length = _MESSAGE_HEADER.unpack(h)
            end = off + _MESSAGE_HEADER.size + length
            if end > size:
                return Framing(size, off, n, False, "message", (kind, end - off, size - off))
            off, n = end, n + 1
            if kind == _END:
                return Framing(size, off, n, True)
    return Framing(size, off, n, False)


def _copy_prefix(src: Path, dst: Path, n: int) -> None:
    with src.open("rb") as fi, dst.open("wb") as fo:
        while n > 0:
            block = fi.read(min(n, 1 << 22))
            if not block:
                break
            fo.write(block)
            n -= len(block)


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
    """One recording read back: temporal entities and static components.

    ``framing``: where the file ends (:func:`walk_frames`); ``rows``: temporal rows per entity path,
    every entity of the file (also those not read).
    """

    path: Path
    entities: dict[str, Entity]
    static: dict[str, dict]
    framing: Framing | None = None
    rows: dict[str, int] = field(default_factory=dict)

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


def _wanted(path: str, patterns: list[str] | None) -> bool:
    """``path`` matches one of ``patterns`` (entity paths; ``/a/**``: ``/a`` and everything below)."""
    if patterns is None:
        return True
    for p in patterns:
        if p.endswith("/**"):
            if path == p[:-3] or path.startswith(p[:-2]):
                return True
        elif path == p:
            return True
    return False


def _nothing_readable(path: Path, fr: Framing) -> str:
    if fr.messages == 0:
        at = (f"is cut at byte {fr.size:,}, inside its first message" if fr.cut else
              f"holds only its {_FILE_HEADER}-byte file header")
        return f"{path}: nothing readable: the file {at}"
    return (f"{path}: nothing readable: the file ends at byte {fr.size:,} after {fr.messages} whole messages, "
            "none of them a recording's")


def read_recording(path: str | os.PathLike, entities: list[str] | None = None) -> Recording:
    """Read an ``.rrd`` (all entities, or only the paths in ``entities``, e.g. ``["/plant/p_TD_T"]``
    or ``"/link/**"``), up to where it is cut if it is cut (:attr:`Recording.framing` says where).

    Raises
    ------
    RecordingError
        Missing file, unreadable file, nothing readable before a cut, or no recording in it.
    """
    path = Path(path)
    fr = walk_frames(path)
    if fr.messages == 0:
        raise RecordingError(_nothing_readable(path, fr))
    with tempfile.TemporaryDirectory(prefix="rrd-salvage-") as tmp:
        src = path
        if fr.cut is not None:  # the SDK refuses a partial message: read a copy of the whole ones
            src = Path(tmp) / path.name
            try:
                _copy_prefix(path, src, fr.readable)
            except OSError as e:
                raise RecordingError(f"{path}: cut at byte {fr.size:,}; copying its first {fr.readable:,} readable "
                                     f"bytes to {tmp} failed ({e.strerror or e})") from None
        batches, rows = _read_chunks(path, src, fr, entities)
    return _assemble(path, batches, rows, fr)


def _read_chunks(path: Path, src: Path, fr: Framing, entities: list[str] | None):
    """(entity path, is static, record batch) of the wanted chunks, and temporal rows per entity."""
    from rerun.chunk import RrdReader

    wanted = None if entities is None else list(entities) + ["/run_info", "/" + RECORDER_INFO]
    cut = f" (read up to the cut: the first {fr.readable:,} of {fr.size:,} bytes)" if fr.cut else ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": a recording cut short by a crash is still readable
            reader = RrdReader(src)
            if not reader.recordings():
                if not fr.closed:
                    raise RecordingError(_nothing_readable(path, fr))
                raise RecordingError(f"{path}: no Rerun recording in the file")
            batches, rows = [], {}
            for ch in reader.stream():
                if not ch.is_static:
                    rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.num_rows
                if _wanted(ch.entity_path, wanted):
                    batches.append((ch.entity_path, ch.is_static, ch.to_record_batch()))
    except RecordingError:
        raise
    except (RuntimeError, ValueError, OSError) as e:
        raise RecordingError(f"{path}: not a readable Rerun recording{cut} ({e})") from None
    return batches, rows


def _assemble(path: Path, batches: list, rows: dict[str, int], fr: Framing) -> Recording:
    parts: dict[str, list] = {}
    static: dict[str, dict] = {}
    for entity_path, is_static, rb in batches:
        comps = [n for n in rb.schema.names
                 if (rb.schema.field(n).metadata or {}).get(b"rerun:kind") == b"data"]
        if is_static:
            d = static.setdefault(entity_path, {})
            for n in comps:
                d[n] = rb.column(n).to_pylist()[-1]
            continue
        if SIM_TIME not in rb.schema.names or not comps:
            continue
        parts.setdefault(entity_path, []).append(
            (_index(rb, SIM_TIME), _index(rb, RECEIVE_TIME), {n: _rows(rb.column(n)) for n in comps}))
    out = {}
    for ent, ps in parts.items():
        t = np.concatenate([p[0] for p in ps])
        r = np.concatenate([p[1] for p in ps])
        names = sorted({n for p in ps for n in p[2]})
        comps = {n: [v for p in ps for v in p[2].get(n, [None] * len(p[0]))] for n in names}
        order = np.argsort(t, kind="stable")
        out[ent] = Entity(t[order], r[order], {n: [c[i] for i in order] for n, c in comps.items()})
    return Recording(path, out, static, fr, rows)
