"""The telemetry recorder: every message of a run into one Rerun recording and one MAVLink ``.tlog``.

:class:`Recorder` knows nothing of Zenoh. A transport callback hands it raw payloads with
:meth:`Recorder.on_payload` (an append under a lock, safe from any thread); :meth:`Recorder.flush`
decodes what is buffered and logs it column-wise with ``send_columns`` (one Rerun chunk per entity
per flush, never one ``rr.log`` per sample), writes the MAVLink frames to the ``.tlog`` (made true
to common.xml and stamped on the run's clock, :class:`telemetry.tlog.RunTlog`: sim time in
lockstep, from the mode and geodetic origin in ``run_info``) and pushes both files to the OS, so a
crash loses at most what arrived since the last flush. :func:`main` is the recorder process
(``drogue-hil record``). Entity paths: :mod:`telemetry.scene`.

What is decoded how:

* MAVLink keys (``sensors/*``, ``truth/state``, ``cmd/fins``, ``heartbeat/<c>``, ``sync/step``;
  a ``sync/lockstep`` payload is taken apart and each frame filed under the key it stands for):
  :class:`link.messages.Decoder`, one per key. A run's recorder holds the run's up key only (a
  verify-only view: it cannot forge a command): the plant's frames are checked against it, the
  meeting heartbeats directly and everything after the meeting under the up key of the session,
  derived from the two nonces the plant's last meeting heartbeats carry (:mod:`link.handshake`);
  the controller's frames (commands, its heartbeats) are recorded with their signatures
  unchecked and counted as ``unverified`` (the plant's own accept/reject counts are the authority
  on commands). Given one key for everything instead (``key``), every frame is checked against
  it. Unsigned, wrong-key and replayed frames are rejected and counted by reason
  (``rejected_security`` in the stats). Nothing is dropped as stale: the recorder
  logs what arrived (counted in the decoder's statistics), except that a signed frame repeated or
  older than its stream's last fails the signature's replay check. Rejected frames are counted
  per reason and reported as one warning per key and flush in ``events``.
* ``telemetry/*``: :func:`link.records.decode`; a record's *kind* decides where it goes. The plant
  records' fin command and angle also go, in degrees and unwrapped, to ``fins/*``
  (:mod:`telemetry.angles`). Holding the up key, the recorder checks the records' tags
  (:class:`link.records.RecordVerifier`) as it checks the frames: the plant's records (run_info,
  whose reference, settling time and capture radius the metrics use, among them) must be tagged
  with the up key of the session (the run's before the meeting) and carry a fresh number; the
  controller's are recorded unchecked and counted as ``unverified``. Refused records are counted
  per key and reason (``malformed_record``, ``unsigned``, ``unexpected_source``, ``bad_signature``,
  ``replayed``; all keys: ``rejected_records``). Given one key for everything (``key``) or none,
  records are decoded unchecked (with ``key``: counted as ``unverified``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # a recorder never needs BLAS threads on a shared machine

import argparse
import contextlib
import dataclasses
import json
import signal
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Self

import numpy as np
import rerun as rr

from link import records
from link.geodetic import GeodeticOrigin
from link.keys import Keys
from link.messages import Decoder, DecodeStats, Stream
from link.handshake import is_confirmation, is_hello, nonce_of
from link.samples import COMPONENTS, PLANT, State
from link.signing import DEFAULT_KEY_ENV, SigningKey, SigningKeyError
from link.transport import by_msg_id, frame_msg_id, split_frames

from . import scene
from .angles import fin_pair_deg
from .blueprint import default_blueprint
from .tlog import RunTlog

APPLICATION_ID = "drogue-hil"
_STREAM_OF_KEY = {"sensors/imu": Stream.IMU, "sensors/attitude": Stream.ATTITUDE, "sensors/dgps": Stream.DGPS,
                  "truth/state": Stream.TRUTH, "cmd/fins": Stream.FINS, "sync/step": Stream.STEP}
# a lockstep step in one payload (link.keys): each frame is filed under the key it stands for
_LOCKSTEP_KEY = Keys("p").lockstep[len("p/"):]
_KEY_OF_MSG = by_msg_id({st: k for k, st in _STREAM_OF_KEY.items()
                         if st in (Stream.IMU, Stream.ATTITUDE, Stream.DGPS, Stream.STEP)})
_TEXT_LEVEL = {"info": "INFO", "warning": "WARN", "error": "ERROR"}
_MAV_V2 = 0xFD


def _frame_complete(buf: bytes) -> bool:
    """A MAVLink 2 frame whose length matches its header (what a .tlog reader can step over)."""
    if len(buf) < 12 or buf[0] != _MAV_V2:
        return False
    return len(buf) == 12 + buf[1] + (13 if buf[2] & 1 else 0)


def _unbundled(batch: list[tuple[str, bytes, int]]) -> list[tuple[str, bytes, int]]:
    """``batch`` with every lockstep payload replaced by its frames, each under the key it stands
    for (a frame of no sensor stream or marker stays on the lockstep key: rejected as unknown)."""
    if not any(key == _LOCKSTEP_KEY for key, _, _ in batch):
        return batch
    out = []
    for key, payload, recv_ns in batch:
        if key != _LOCKSTEP_KEY:
            out.append((key, payload, recv_ns))
            continue
        for frame in split_frames(payload):
            out.append((_KEY_OF_MSG.get(frame_msg_id(frame), key), frame, recv_ns))
    return out


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


@dataclasses.dataclass
class KeyStats:
    """What the recorder saw on one key."""

    frames: int = 0
    bytes: int = 0
    decoded: int = 0
    rejected: int = 0
    undecoded: int = 0
    #: decoded with the signature unchecked (the controller's frames, to a recorder holding the up key)
    unverified: int = 0
    reasons: dict = dataclasses.field(default_factory=lambda: defaultdict(int))
    #: records carrying a header ``seq`` (0, 1, 2, ... per key and ``source``, as several processes
    #: publish events on one key): source -> [records seen, highest seq]
    seq: dict = dataclasses.field(default_factory=dict)

    def count_seq(self, source: str, seq: int) -> None:
        c = self.seq.setdefault(source, [0, -1])
        c[0] += 1
        c[1] = max(c[1], seq)

    @property
    def seq_lost(self) -> int | None:
        """Records missing from the sequences 0..highest (None: the publishers number nothing)."""
        return sum(max(top + 1 - n, 0) for n, top in self.seq.values()) if self.seq else None


class _Columns:
    """Rows of one entity gathered during a flush: times and one float64 vector per row."""

    __slots__ = ("recv_ns", "t_ns", "values")

    def __init__(self):
        self.t_ns: list[int] = []
        self.recv_ns: list[int] = []
        self.values: list = []

    def add(self, t_ns: int, recv_ns: int, value) -> None:
        self.t_ns.append(t_ns)
        self.recv_ns.append(recv_ns)
        self.values.append(value)


class Recorder:
    """Buffer raw payloads of one run and log them into a Rerun recording and a ``.tlog``.

    Parameters
    ----------
    rrd_path : str or path-like
        Rerun recording to create (streamed as it goes; closed by :meth:`close`).
    tlog_path : str or path-like, optional
        MAVLink log to create; None: no ``.tlog``.
    key : SigningKey, optional
        One key for every MAVLink frame: each must carry a valid signature under it (records are
        decoded unchecked and counted as ``unverified``).
    up_key : SigningKey, optional
        Instead of ``key``: the run's up key (:meth:`link.signing.LinkKeys.of_run`), the
        recorder's verify-only view. The plant's frames must be signed with it (meeting
        heartbeats) or with the up key of the session (everything after the meeting), and its
        records tagged likewise (:class:`link.records.RecordVerifier`); the controller's frames and
        records are decoded unchecked and counted as ``unverified``. With neither key the
        fin frames are counted and written to the ``.tlog`` but not decoded (said once in
        ``events``), and the other frames are decoded unchecked.
    recording_id : str, optional
        Rerun recording id (e.g. the run's key prefix); default: a random one.
    wall_offset_ns : int, optional
        Added to every receive stamp (``time.monotonic_ns()``) to put ``receive_time`` and the
        ``.tlog`` stamps on the Unix clock; default ``time.time_ns() - time.monotonic_ns()`` now.
    blueprint : bool
        Send the default blueprint (:func:`telemetry.blueprint.default_blueprint`) into the file.
    """

    def __init__(self, rrd_path, tlog_path=None, *, key: SigningKey | None = None, up_key: SigningKey | None = None,
                 recording_id: str | None = None, wall_offset_ns: int | None = None, blueprint: bool = True):
        if key is not None and up_key is not None:
            raise ValueError("give the recorder one key for every frame (key) or the run's up key (up_key), not both")
        self.rrd_path = Path(rrd_path)
        self.wall_offset_ns = (time.time_ns() - time.monotonic_ns()) if wall_offset_ns is None else int(wall_offset_ns)
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()
        self._buffer: list[tuple[str, bytes, int]] = []
        self._key = key
        self._up = up_key
        self._plant_key = up_key  # the run's up key until the meeting, the session's after it
        self._plant_nonce: int | None = None
        self.session_nonces: tuple[int, int] | None = None
        self._plant_keys: dict[str, Stream] = {}  # keys whose decoder verifies with _plant_key
        # the plant's records verified with _plant_key, the controller's taken unverified
        self._records = records.RecordVerifier({"up": up_key, "down": None}) if up_key is not None else None
        self._decoders: dict[str, Decoder] = {}
        self.keys: dict[str, KeyStats] = defaultdict(KeyStats)
        self.run_info: dict | None = None
        self.last_receive_ns: int | None = None
        self.poweroff_receive_ns: int | None = None
        self._heartbeat_state: dict[str, State] = {}
        self._named: set[str] = set()
        self._said: set[str] = set()
        self._events = _Columns()
        self._fins = _Columns()  # (commanded, achieved) fin angles of the plant records of a flush
        self._fins_last: tuple[np.ndarray, np.ndarray] | None = None  # last drawn, deg (continuity)
        self._max_t_ns = 0
        self.samples_logged = 0
        self.flush_s: list[float] = []
        self._closed = False
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self._rec.save(str(self.rrd_path))
        if blueprint:
            self._rec.send_blueprint(default_blueprint())
        scene.log_static_scene(self._rec)
        # receive_time is monotonic + this offset; a reader needs the raw monotonic stamp to compare
        # it with the plant's epoch_monotonic_ns (one-way latency), so the offset goes into the file
        self._rec.log(scene.RECORDER_INFO, rr.AnyValues(recorder_json=json.dumps(
            {"wall_offset_ns": self.wall_offset_ns, "receive_clock": "CLOCK_MONOTONIC + wall_offset_ns"})),
            static=True)
        self._tlog = RunTlog(tlog_path) if tlog_path is not None else None
        if key is None and up_key is None:
            self._say_once("no-key", "warning", "recorder: no signing key given: fin commands (cmd/fins) are "
                           "counted and written to the .tlog but not decoded")

    # hot path -------------------------------------------------------------------------------------
    def on_payload(self, key_suffix: str, payload: bytes, recv_ns: int) -> None:
        """Buffer one payload received on ``<prefix>/<key_suffix>`` at ``recv_ns`` (monotonic ns)."""
        with self._lock:
            self._buffer.append((key_suffix, payload, recv_ns))
            self.last_receive_ns = recv_ns

    # flushing -------------------------------------------------------------------------------------
    def flush(self) -> int:
        """Decode and log everything buffered; push the files to the OS. Returns the samples logged."""
        with self._flush_lock:
            if self._closed:
                return 0
            t0 = time.perf_counter()
            with self._lock:
                batch, self._buffer = self._buffer, []
            batch = _unbundled(batch)
            rows: dict[str, _Columns] = defaultdict(_Columns)
            strips = _Columns()
            drogue = _Columns()
            receiver = _Columns()
            rejected_before = {k: s.rejected for k, s in self.keys.items()}
            for key, payload, recv_ns in batch:
                st = self.keys[key]
                st.frames += 1
                st.bytes += len(payload)
                try:
                    if key.startswith(scene.TELEMETRY_PREFIX):
                        self._record(key, payload, recv_ns, st, rows, strips, drogue, receiver)
                    else:
                        self._frame(key, payload, recv_ns, st, rows)
                except Exception as e:  # noqa: BLE001 - a sink must survive anything a payload does
                    st.rejected += 1
                    st.reasons[f"internal:{type(e).__name__}"] += 1
            n = self._send(rows, strips, drogue, receiver)
            n += self._send_fins()
            self._report_rejections(rejected_before, batch[-1][2] if batch else time.monotonic_ns())
            n += self._send_events()
            self._rec.flush()
            if self._tlog is not None:
                self._tlog.flush()
            self.samples_logged += n
            self.flush_s.append(time.perf_counter() - t0)
            return n

    def _frame(self, key: str, payload: bytes, recv_ns: int, st: KeyStats, rows) -> None:
        if key.startswith(scene.HEARTBEAT_PREFIX):
            stream, base = Stream.HEARTBEAT, "link/heartbeat/" + key[len(scene.HEARTBEAT_PREFIX):]
        else:
            stream, base = _STREAM_OF_KEY.get(key), scene.MAVLINK_ENTITIES.get(key)
            if stream is None:
                st.rejected += 1
                st.reasons["unknown_key"] += 1
                self._say_once(f"unknown:{key}", "warning", f"recorder: payloads on unknown key {key!r} dropped")
                return
        if stream is Stream.FINS and self._key is None and self._up is None:
            st.undecoded += 1
            if _frame_complete(payload):
                self._write_tlog(payload, recv_ns)
            return
        dec = self._decoders.get(key)
        if dec is None:
            dec = self._decoders[key] = self._decoder(key, stream)
        security_before = dec.stats.rejected_security
        sample = dec.decode(payload)
        if sample is None:
            st.rejected += 1
            if dec.stats.rejected_security != security_before:
                self._write_tlog(payload, recv_ns)  # a genuine frame on the wire, just not admitted
            return
        st.decoded += 1
        if self._up is not None and key not in self._plant_keys:
            st.unverified += 1
        if stream is Stream.HEARTBEAT and sample.state in (State.BOOT, State.STANDBY):
            # a meeting heartbeat: its time field carries a nonce (link.handshake); it is of bench time 0
            if self._up is not None and key in self._plant_keys:
                self._meeting(sample)
            sample = dataclasses.replace(sample, t_ns=0)
        self._write_tlog(payload, recv_ns, sample.t_ns)
        self._max_t_ns = max(self._max_t_ns, sample.t_ns)
        for f in dataclasses.fields(sample):
            if f.name in ("t_ns", "component"):
                continue
            v = getattr(sample, f.name)
            rows[f"{base}/{f.name}"].add(sample.t_ns, recv_ns, v)
        if stream is Stream.HEARTBEAT:
            self._heartbeat(sample, recv_ns)

    def _decoder(self, key: str, stream: Stream) -> Decoder:
        """The decoder of ``key``: one key for everything; or, holding the up key, the plant's
        frames verified with the current plant key and the controller's unverified."""
        if self._up is None:
            return Decoder(stream, key=self._key, drop_stale=False)
        if stream is Stream.FINS or (stream is Stream.HEARTBEAT and key != scene.HEARTBEAT_PREFIX + PLANT.name):
            others = [c.address for c in COMPONENTS.values() if c.address != PLANT.address]
            return Decoder(stream, unverified=True, drop_stale=False,
                           senders=others if stream is Stream.HEARTBEAT else None)
        self._plant_keys[key] = stream
        return self._plant_decoder(stream)

    def _plant_decoder(self, stream: Stream) -> Decoder:
        return Decoder(stream, key=self._plant_key, drop_stale=False,
                       senders=[PLANT.address] if stream is Stream.HEARTBEAT else None)

    def _meeting(self, hb) -> None:
        """A plant meeting heartbeat (verified): its nonce, or the confirmation of the controller's
        that starts the session (:mod:`link.handshake`)."""
        if is_hello(hb):
            self._plant_nonce = nonce_of(hb)
        elif is_confirmation(hb) and self._plant_nonce is not None:
            self.session_nonces = (self._plant_nonce, nonce_of(hb))
            self._plant_key = self._up.for_session(*self.session_nonces)
            self._records.rekey("up", self._plant_key)
            for k, stream in self._plant_keys.items():  # the same counters, now under the session key
                new = self._plant_decoder(stream)
                new.stats = self._decoders[k].stats
                self._decoders[k] = new

    def _heartbeat(self, hb, recv_ns: int) -> None:
        before = self._heartbeat_state.get(hb.component)
        if before is not hb.state:
            self._heartbeat_state[hb.component] = hb.state
            self._event(hb.t_ns, recv_ns, "info",
                        f"{hb.component}: state {before.name if before else '-'} -> {hb.state.name}")
        if hb.component == PLANT.name and hb.state is State.POWEROFF and self.poweroff_receive_ns is None:
            self.poweroff_receive_ns = recv_ns

    def _record(self, key: str, payload: bytes, recv_ns: int, st: KeyStats, rows, strips, drogue, receiver) -> None:
        if self._records is not None:
            r = self._records.check(key, payload)
            if r is None:
                st.rejected += 1
                st.reasons["malformed_record" if self._records.last == "malformed" else self._records.last] += 1
                return
            st.unverified += self._records.last == "unverified"
        else:
            try:
                r = records.decode(payload)
            except records.RecordError:
                st.rejected += 1
                st.reasons["malformed_record"] += 1
                return
            st.unverified += self._key is not None  # one key: MAVLink frames only
        st.decoded += 1
        seq = r.meta.get("seq")
        if isinstance(seq, int) and not isinstance(seq, bool) and seq >= 0:
            st.count_seq(str(r.meta.get("source", "")), seq)
        name = key[len(scene.TELEMETRY_PREFIX):]
        if r.kind == records.EVENT:
            m = r.meta
            self._event(r.t_ns, recv_ns, str(m.get("level", "info")), f"[{m.get('source', '?')}] {m.get('text', '')}")
            return
        if r.kind == "run_info":
            self._run_info(r, recv_ns)
            return
        self._max_t_ns = max(self._max_t_ns, r.t_ns)
        if r.kind == "plant":
            base = "plant"
            nodes = r.fields.get(scene.HOSE_FIELD)
            if nodes is not None and nodes.ndim == 2 and nodes.shape[1] == 3:
                strips.add(r.t_ns, recv_ns, nodes)
            p = r.fields.get(scene.DROGUE_POSITION)
            q = r.fields.get(scene.DROGUE_ATTITUDE)
            if p is not None and p.shape == (3,):
                drogue.add(r.t_ns, recv_ns, (p, q if q is not None and q.shape == (4,) else None))
            pr = r.fields.get(scene.RECEIVER_POSITION)
            if pr is not None and pr.shape == (3,):
                receiver.add(r.t_ns, recv_ns, pr)
            cmd, ach = r.fields.get(scene.FIN_COMMAND), r.fields.get(scene.FIN_ANGLE)
            if cmd is not None and ach is not None and cmd.shape == ach.shape == (2,):
                self._fins.add(r.t_ns, recv_ns, (cmd, ach))
        elif r.kind == "controller":
            base = "controller"
        elif r.kind == "link":
            base = "link/" + (name.removeprefix("link/"))
            streams = r.meta.get("streams")
            if isinstance(streams, list):
                for fname, v in r.fields.items():
                    path = f"{base}/{fname}"
                    if path not in self._named and v.ndim == 1 and len(v) == len(streams):
                        self._name_series(path, fname, len(v), [str(s) for s in streams])
        else:
            base = "telemetry/" + name
        for fname, v in r.fields.items():
            if r.kind == "plant" and fname == scene.HOSE_FIELD:
                continue  # the hose is drawn in world/hose
            rows[f"{base}/{fname}"].add(r.t_ns, recv_ns, v.reshape(-1) if v.ndim > 1 else v)

    def _run_info(self, r: records.Record, recv_ns: int) -> None:
        info = {"t_ns": r.t_ns, "fields": {k: _jsonable(v) for k, v in r.fields.items()}, "meta": _jsonable(r.meta)}
        self.run_info = info
        if self._tlog is not None:
            self._tlog.start(r.meta.get("mode"), self._origin(r.meta), recv_ns + self.wall_offset_ns)
        plain = {k: v for k, v in r.meta.items() if isinstance(v, str | int | float | bool)}
        fields = {k: np.atleast_1d(v) for k, v in r.fields.items()}
        self._rec.log("run_info", rr.AnyValues(run_info_json=json.dumps(info), **plain, **fields), static=True)
        lines = [f"- **{k}**: {v}" for k, v in {**info["meta"], **info["fields"]}.items()]
        self._rec.log("run_info/summary", rr.TextDocument("# Run\n" + "\n".join(lines), media_type="text/markdown"),
                      static=True)

    def _origin(self, meta: dict) -> GeodeticOrigin:
        """The run's geodetic origin (run_info ``geodetic_origin``), else the default (said once)."""
        try:
            return GeodeticOrigin.from_list(meta["geodetic_origin"])
        except (KeyError, TypeError, ValueError):
            origin = GeodeticOrigin()
            self._say_once("no-origin", "info", "recorder: run_info names no valid geodetic_origin: the .tlog "
                           f"places the tanker at the default {origin.as_list()} (lat, lon deg, alt m)")
            return origin

    # logging helpers ------------------------------------------------------------------------------
    def _write_tlog(self, frame: bytes, recv_ns: int, t_ns: int | None = None) -> None:
        if self._tlog is not None:
            self._tlog.write(frame, recv_ns + self.wall_offset_ns, t_ns)

    def _event(self, t_ns: int, recv_ns: int, level: str, text: str) -> None:
        self._events.add(t_ns, recv_ns, (_TEXT_LEVEL.get(level, level.upper()), text))

    def _say_once(self, tag: str, level: str, text: str) -> None:
        if tag not in self._said:
            self._said.add(tag)
            now = time.monotonic_ns()
            self._event(self._max_t_ns, now, level, text)

    def _report_rejections(self, before: dict, recv_ns: int) -> None:
        for key, st in self.keys.items():
            new = st.rejected - before.get(key, 0)
            if new:
                reasons = dict(st.reasons)
                dec = self._decoders.get(key)
                if dec is not None:
                    reasons.update({r: getattr(dec.stats, r) for r in DecodeStats.MALFORMED + DecodeStats.SECURITY
                                    if getattr(dec.stats, r)})
                detail = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
                self._event(self._max_t_ns, recv_ns, "warning",
                            f"recorder: {new} payload(s) rejected on {key} (so far: {detail})")

    def _indexes(self, t_ns, recv_ns) -> list[rr.TimeColumn]:
        t = np.asarray(t_ns, dtype=np.int64)
        w = np.asarray(recv_ns, dtype=np.int64) + self.wall_offset_ns
        return [rr.TimeColumn(scene.SIM_TIME, duration=t.view("timedelta64[ns]")),
                rr.TimeColumn(scene.RECEIVE_TIME, timestamp=w.view("datetime64[ns]"))]

    def _name_series(self, path: str, field: str, n: int, streams: list[str] | None = None) -> None:
        self._named.add(path)
        self._rec.log(path, rr.SeriesLines(names=scene.series_names(field, n, streams)), static=True)

    def _send(self, rows: dict[str, _Columns], strips: _Columns, drogue: _Columns, receiver: _Columns) -> int:
        n = 0
        for path, c in rows.items():
            groups = defaultdict(list)  # a publisher may change a field's length mid-run: one chunk per length
            for i, v in enumerate(c.values):
                groups[np.size(v)].append(i)
            for width, idx in groups.items():
                values = np.asarray([c.values[i] for i in idx], dtype=np.float64).reshape(len(idx), width)
                if path not in self._named:
                    self._name_series(path, path.rsplit("/", 1)[-1], width)
                t = [c.t_ns[i] for i in idx]
                r = [c.recv_ns[i] for i in idx]
                self._rec.send_columns(path, indexes=self._indexes(t, r),
                                       columns=rr.Scalars.columns(scalars=values if width > 1 else values[:, 0]))
                n += len(idx)
        if strips.values:
            self._rec.send_columns("world/hose", indexes=self._indexes(strips.t_ns, strips.recv_ns),
                                   columns=rr.LineStrips3D.columns(strips=strips.values))
            n += len(strips.values)
        if drogue.values:
            p = np.asarray([v[0] for v in drogue.values])
            have_q = [v[1] is not None for v in drogue.values]
            if all(have_q):
                q = np.asarray([v[1] for v in drogue.values])[:, [1, 2, 3, 0]]  # (w,x,y,z) -> rerun's (x,y,z,w)
                cols = rr.Transform3D.columns(translation=p, quaternion=q)
            else:
                cols = rr.Transform3D.columns(translation=p)
            self._rec.send_columns("world/drogue", indexes=self._indexes(drogue.t_ns, drogue.recv_ns), columns=cols)
            n += len(p)
        if receiver.values:
            self._rec.send_columns("world/receiver", indexes=self._indexes(receiver.t_ns, receiver.recv_ns),
                                   columns=rr.Transform3D.columns(translation=np.asarray(receiver.values)))
            n += len(receiver.values)
        if self.keys:
            now = time.monotonic_ns()
            for key, st in self.keys.items():
                path = f"link/recorder/{key}"
                if path not in self._named:
                    self._named.add(path)
                    self._rec.log(path, rr.SeriesLines(names=["frames", "decoded", "rejected", "lost (seq gaps)"]),
                                  static=True)
                dec = self._decoders.get(key)
                lost = dec.stats.lost if dec is not None else (st.seq_lost or 0)
                self._rec.send_columns(path, indexes=self._indexes([self._max_t_ns], [now]),
                                       columns=rr.Scalars.columns(
                                           scalars=np.array([[st.frames, st.decoded, st.rejected, lost]], dtype=float)))
        return n

    def _send_fins(self) -> int:
        """``fins/forward_deg`` and ``fins/aft_deg``: commanded and achieved, unwrapped, in degrees,
        continuous across flushes (:func:`telemetry.angles.fin_pair_deg`)."""
        c, self._fins = self._fins, _Columns()
        if not c.values:
            return 0
        cmd, ach = fin_pair_deg(np.asarray([v[0] for v in c.values]), np.asarray([v[1] for v in c.values]),
                                self._fins_last)
        self._fins_last = (cmd[-1], ach[-1])
        idx = self._indexes(c.t_ns, c.recv_ns)
        for i, (path, names) in enumerate(scene.FIN_ENTITIES.items()):
            if path not in self._named:
                self._named.add(path)
                self._rec.log(path, rr.SeriesLines(names=names), static=True)
            self._rec.send_columns(path, indexes=idx,
                                   columns=rr.Scalars.columns(scalars=np.stack([cmd[:, i], ach[:, i]], axis=1)))
        return 2 * len(c.values)

    def _send_events(self) -> int:
        ev, self._events = self._events, _Columns()
        if not ev.values:
            return 0
        self._rec.send_columns("events", indexes=self._indexes(ev.t_ns, ev.recv_ns),
                               columns=rr.TextLog.columns(text=[v[1] for v in ev.values],
                                                          level=[v[0] for v in ev.values]))
        return len(ev.values)

    # end ------------------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush, then close the ``.rrd`` (writing its footer) and the ``.tlog``. Idempotent."""
        if self._closed:
            return
        self.flush()
        with self._flush_lock:
            self._closed = True
            self._rec.flush()
            self._rec.disconnect()
            if self._tlog is not None:
                self._tlog.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def payloads(self) -> int:
        """Payloads flushed so far (every key)."""
        return sum(s.frames for s in self.keys.values())

    @property
    def bench_time_ns(self) -> int:
        """The newest bench time in what was flushed, ns."""
        return self._max_t_ns

    def stats(self) -> dict:
        """Counters as a JSON-ready dict (what ``recorder.json`` holds)."""
        flush = np.asarray(self.flush_s) if self.flush_s else np.zeros(1)
        busy = float(np.sum(self.flush_s))
        decoders = {k: d.stats.as_dict() for k, d in self._decoders.items()}
        return {
            "rrd": str(self.rrd_path),
            "tlog": str(self._tlog.path) if self._tlog is not None else None,
            "tlog_frames": self._tlog.frames if self._tlog is not None else 0,
            "tlog_info": self._tlog.stats() if self._tlog is not None else None,
            "keys": {k: {"frames": s.frames, "bytes": s.bytes, "decoded": s.decoded, "rejected": s.rejected,
                         "undecoded": s.undecoded, "unverified": s.unverified, "reasons": dict(s.reasons),
                         **({"decoder": decoders[k]} if k in decoders else {}),
                         **({"seq_lost": s.seq_lost} if s.seq_lost is not None else {})}
                     for k, s in sorted(self.keys.items())},
            "frames": sum(s.frames for s in self.keys.values()),
            "decoded": sum(s.decoded for s in self.keys.values()),
            "rejected": sum(s.rejected for s in self.keys.values()),
            # MAVLink frames refused by the signature and source checks, by reason, every key
            "rejected_security": {r: sum(d[r] for d in decoders.values()) for r in DecodeStats.SECURITY},
            # records refused by their tags (up key only), by reason (link.records.REJECTIONS)
            "rejected_records": ({r: getattr(self._records.stats, r) for r in records.REJECTIONS}
                                 if self._records is not None else None),
            # what the signatures were checked with, and the frames decoded without a check
            "verification": ("up key: the plant's frames and records verified, the controller's recorded unverified"
                             if self._up is not None else
                             "one key: every MAVLink frame verified, records unverified" if self._key is not None
                             else "none: no key"),
            "unverified": sum(s.unverified for s in self.keys.values()),
            "session_started": self.session_nonces is not None,
            "samples_logged": self.samples_logged,
            "flushes": len(self.flush_s),
            "flush_ms": {"mean": float(flush.mean() * 1e3), "max": float(flush.max() * 1e3), "total": busy * 1e3},
            "samples_per_s": self.samples_logged / busy if busy > 0 else None,
            "run_info": self.run_info,
            "plant_poweroff_seen": self.poweroff_receive_ns is not None,
        }


# the recorder process -----------------------------------------------------------------------------
FLUSH_PERIOD_S = 0.5
QUIET_AFTER_POWEROFF_S = 1.0
MAX_WAIT_AFTER_POWEROFF_S = 5.0
NICE = 10


@contextlib.contextmanager
def _session_when_up(mode: str, listen: list[str], connect: list[str], timeout_s: float, stop: threading.Event):
    """A Zenoh session, opened as soon as ``connect`` answers (a client fails at once while its
    peer is not listening yet; a peer retries by itself). Yields None if ``stop`` is set first."""
    from link.transport import TransportError, open_session

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            s = open_session(mode, listen=listen, connect=connect)
            break
        except TransportError:
            if mode != "client" or time.monotonic() > deadline:
                raise
            if stop.wait(0.1):
                yield None
                return
    try:
        yield s
    finally:
        s.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drogue-hil record",
                                description="Record every message of a run into Rerun (.rrd) and MAVLink (.tlog).")
    p.add_argument("--prefix", required=True, help="the run's Zenoh key prefix, e.g. drogue/<run_id>")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", required=True,
                   help="Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (default: none; implies --zenoh-mode peer)")
    p.add_argument("--zenoh-mode", choices=("client", "peer"), default=None,
                   help="Zenoh session mode (default: client, or peer with --listen). A client has the "
                        "peer it connects to route every other peer's traffic to it; a peer without gossip "
                        "hears only the peer it connects to (in a run: the plant, not the controller)")
    p.add_argument("--out", required=True, type=Path, help="output folder: run.rrd, run.tlog, recorder.json")
    p.add_argument("--rrd", type=Path, help="Rerun file (default OUT/run.rrd)")
    p.add_argument("--tlog", type=Path, help="MAVLink log (default OUT/run.tlog)")
    p.add_argument("--stats", type=Path, help="statistics JSON (default OUT/recorder.json)")
    p.add_argument("--connect-timeout-s", type=float, default=60.0, metavar="S",
                   help="how long a client keeps trying to reach --connect (default 60)")
    p.add_argument("--key-env", default=DEFAULT_KEY_ENV, metavar="VAR",
                   help=f"environment variable holding the signing secret as hex (default {DEFAULT_KEY_ENV}): "
                        "the recorder derives the run's up key from it and drops it from its environment")
    p.add_argument("--up-key-env", default=None, metavar="VAR",
                   help="environment variable holding the run's up key as hex instead (what `drogue-hil run` "
                        "hands its recorder: it verifies the plant's frames and cannot sign a command)")
    p.add_argument("--flush-s", type=float, default=FLUSH_PERIOD_S, help="flush period, s (default 0.5)")
    p.add_argument("--sched", choices=("idle", "other"), default="other",
                   help="other (default): normal scheduling, niced (--nice); idle: SCHED_IDLE, the recorder "
                        "runs only on CPU time nothing else wants (on a busy machine: none, and it falls behind)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar on stderr (it shows only on a terminal: not in a run's recorder.log)")
    p.add_argument("--nice", type=int, default=NICE, metavar="N",
                   help=f"raise the process's niceness by N (default {NICE}): the recorder is a sink and "
                        "should yield the CPU to the paced plant and controller loops; 0 keeps it")
    return p


def main(argv: list[str] | None = None) -> int:
    """The recorder process; stops on SIGTERM/SIGINT or after the plant's POWEROFF heartbeat and 1 s of quiet."""
    args = build_parser().parse_args(argv)
    from link.keys import KeyExprError, Keys
    from link.transport import Subscriber, TransportError

    def fail(msg: str) -> int:
        print(f"drogue-hil record: {msg}", file=sys.stderr)
        return 2

    try:
        keys = Keys(args.prefix)
    except KeyExprError as e:
        return fail(str(e))
    if not args.flush_s > 0:
        return fail(f"--flush-s must be > 0, got {args.flush_s}")
    zmode = args.zenoh_mode or ("peer" if args.listen else "client")
    if zmode == "client" and args.listen:
        return fail("--listen needs --zenoh-mode peer (a Zenoh client listens nowhere)")
    if args.nice < 0:
        return fail(f"--nice must be >= 0 (the recorder never takes priority), got {args.nice}")
    if args.nice:
        os.nice(args.nice)
    if args.sched == "idle" and hasattr(os, "SCHED_IDLE"):
        # before the Zenoh session exists, so its threads inherit it
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        except OSError as e:
            print(f"drogue-hil record: SCHED_IDLE refused ({e.strerror}); running niced only", file=sys.stderr)
    try:
        up_key = _up_key(args)
    except SigningKeyError as e:
        return fail(str(e))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return fail(f"output folder {args.out}: {e.strerror or e}")
    rrd = args.rrd or args.out / "run.rrd"
    tlog = args.tlog or args.out / "run.tlog"
    stats_path = args.stats or args.out / "recorder.json"

    stop = threading.Event()
    reason = {"why": "signal"}

    def on_signal(signum, _frame):
        reason["why"] = signal.Signals(signum).name
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        recorder = Recorder(rrd, tlog, up_key=up_key, recording_id=args.prefix)
    except (OSError, RuntimeError, ValueError) as e:
        return fail(f"cannot create the recording files ({rrd}, {tlog}): {e}")
    skip = len(keys.prefix) + 1
    started = time.monotonic()
    from tqdm import tqdm

    # stderr, and only on a terminal (disable=None) unless --quiet
    bar = tqdm(desc="recording", unit=" payloads", file=sys.stderr, disable=True if args.quiet else None, leave=False)
    try:
        with _session_when_up(zmode, args.listen, args.connect, args.connect_timeout_s, stop) as s:
            if s is None:  # stopped while the plant was not up yet
                recorder.close()
                return fail(f"stopped by {reason['why']} before {args.connect} was reachable")
            sub = Subscriber(s, keys.everything,
                             callback=lambda r: recorder.on_payload(r.key[skip:], r.payload, r.receive_ns))
            print(f"drogue-hil record: recording {keys.everything} into {rrd}", file=sys.stderr, flush=True)
            next_flush = time.monotonic() + args.flush_s
            while not stop.wait(0.05):
                now = time.monotonic()
                if now >= next_flush:
                    recorder.flush()
                    next_flush = now + args.flush_s
                    bar.update(recorder.payloads - bar.n)
                    bar.set_postfix_str(f"sim {recorder.bench_time_ns * 1e-9:.1f} s", refresh=False)
                    # what has been recorded so far, for whoever watches the run (stopped_by: null);
                    # the receive thread may add a key meanwhile: then it is written at the next flush
                    with contextlib.suppress(RuntimeError):
                        _write_json(stats_path, recorder.stats() | {"stopped_by": None, "prefix": keys.prefix})
                off = recorder.poweroff_receive_ns
                if off is not None:
                    now_ns, last = time.monotonic_ns(), recorder.last_receive_ns or off
                    if (now_ns - last >= QUIET_AFTER_POWEROFF_S * 1e9
                            or now_ns - off >= MAX_WAIT_AFTER_POWEROFF_S * 1e9):
                        reason["why"] = "plant poweroff"
                        break
            sub.close()
    except TransportError as e:
        recorder.close()
        return fail(str(e))
    finally:
        recorder.close()
        bar.close()
    stats = recorder.stats() | {"stopped_by": reason["why"], "wall_s": time.monotonic() - started,
                                "prefix": keys.prefix}
    _write_json(stats_path, stats)
    print(f"drogue-hil record: {stats['frames']} payloads ({stats['rejected']} rejected), "
          f"{stats['samples_logged']} samples, stopped by {reason['why']}; {rrd}, {tlog}, {stats_path}",
          file=sys.stderr)
    return 0


def _up_key(args) -> SigningKey | None:
    """The run's up key, the only key the recorder keeps: from ``--up-key-env``, or derived from
    the secret in ``--key-env`` (a hand-started recorder); either variable is then removed from
    the environment. None when neither is set."""
    if args.up_key_env is not None:
        up = SigningKey.from_env(args.up_key_env)
        os.environ.pop(args.up_key_env, None)
        return up
    if not os.environ.get(args.key_env):
        return None
    up = SigningKey.from_env(args.key_env).for_run(args.prefix).for_direction("up")  # never the down key
    os.environ.pop(args.key_env, None)  # the secret signs commands: not kept a moment longer
    return up


def _write_json(path: Path, obj: dict) -> None:
    """Write ``obj`` to ``path`` atomically: a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str) + "\n")
    os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main())
