"""Telemetry records: named float arrays a process publishes for the recorder only.

The MAVLink streams (:mod:`link.messages`) carry what the plant and the controller exchange. Much
more is worth reviewing after a flight (hose nodes, aero loads, the estimator state, loop timing),
and none of it belongs on the control link. Those signals travel as *records* on
``<prefix>/telemetry/<kind>`` (:meth:`link.keys.Keys.telemetry`), one record per sample instant.

Wire format of one record (little endian)::

    b"DHR1"  magic
    u32      header length H
    H bytes  UTF-8 JSON: {"kind": str, "t_ns": int, "fields": [[name, [shape...]], ...]}
    float64  the fields' values, C order, concatenated in header order

An *event* (fail-safe entered, command rejected, process warning) is a record of kind ``"event"``
whose header also carries ``"level"``, ``"source"`` and ``"text"`` and has no fields.

Publishers number each key's records in the header's ``seq`` (0, 1, ...) so the recorder can
count the ones Zenoh dropped under congestion in realtime mode.

Authentication
--------------
A bench process appends a *tag* to every record it publishes (:class:`RecordSigner`)::

    b"DHA1"  magic
    u8       sender: 0 the plant (direction "up"), 1 the controller ("down")
    u64      number of the record on its key, 0, 1, 2, ... per sender and key
    32 bytes HMAC-SHA256 over (u16 length, the key relative to the prefix, e.g.
             b"telemetry/run_info") | the record | the magic, sender and number above

keyed with :func:`record_key` of the sender's session key of its direction
(:meth:`link.signing.SigningKey.for_session`; the run's direction key before the meeting, as for
the meeting heartbeats): HKDF-SHA256 with info ``b"records"``, so a record tag is never a MAVLink
signature of the same key. The key name inside the MAC refuses a genuine record moved to another
key; the number refuses a replayed one (:class:`RecordVerifier` keeps the newest per sender and
key: Zenoh keeps one publisher's order on a key, not across keys). :func:`decode` reads a tagged
record as well, without checking it.

Record kinds and their fields are defined here, once (:data:`PLANT_FIELDS`, :data:`CONTROLLER_FIELDS`,
:data:`LINK_FIELDS`); a publisher may add fields, the recorder logs whatever a record carries.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .signing import DIRECTIONS, KEY_LEN, RUN_KEY_SALT, SigningKey, hkdf_sha256

MAGIC = b"DHR1"
_HEAD = struct.Struct("<4sI")
_MAX_HEADER = 1 << 16
_MAX_VALUES = 1 << 20
EVENT = "event"
LEVELS = ("info", "warning", "error")

#: Plant record, published at the scenario's record rate. Units in the names' comments; frames in
#: the names (``_T`` tanker axes, ``_D`` drogue body axes).
PLANT_FIELDS: dict[str, str] = {
    "nodes_T": "(n+1, 3) hose node positions incl. the tow point, m",
    "p_TD_T": "(3,) drogue CG position, m",
    "v_TD_T": "(3,) drogue CG velocity, m/s",
    "q_TD": "(4,) drogue attitude, body to tanker axes, (w, x, y, z)",
    "omega_D": "(3,) body rates, rad/s",
    "alpha_beta_rad": "(2,) angle of attack and sideslip, rad",
    "deviation_T": "(3,) drogue position minus the reference equilibrium, m",
    "fin_cmd_rad": "(2,) fin shaft command applied by the servos (forward, aft), rad",
    "fin_rad": "(2,) fin shaft angles (forward, aft), rad",
    "F_aero_T": "(3,) drogue aerodynamic force, N",
    "M_aero_D": "(3,) drogue aerodynamic moment about the CG, N m",
    "tension_N": "(n,) link tensions, N",
    "w_air_T": "(3,) total air velocity at the drogue (freestream + wake + bow wave + gust), m/s",
    "w_steady_T": "(3,) steady perturbation at the drogue (tanker wake + bow wave), m/s",
    "w_gust_T": "(3,) Dryden gust at the drogue, m/s",
    "p_receiver_T": "(3,) receiver bow-wave field origin, m",
    "failsafe": "() 1 while the plant holds its fail-safe fin command, else 0",
}

#: Controller record, published every tick.
CONTROLLER_FIELDS: dict[str, str] = {
    "x_hat": "(n_x,) observer state estimate (deviation from trim, gains-file state units)",
    "u_cmd_rad": "(2,) fin command sent (forward, aft), rad",
    "fin_mode": "() mode sent with the command: 0 passive, 1 active, 2 fail-safe (link.samples.FinMode)",
    "watchdog_mode": "() the law's input health: 0 normal, 1 degraded, 2 fail-safe (NaN uncontrolled)",
    "groups_used": "(n_groups,) 1 where the measurement group was fused this tick",
    "tick_lateness_ms": "() how late the tick started against its deadline, ms",
    "period_ms": "() time since the previous tick started, ms",
    "compute_us": "() time spent in the control law, us",
}

#: Link statistics record, published by each process about once a second.
LINK_FIELDS: dict[str, str] = {
    "sent": "(n_streams,) frames sent per stream, in the order of the header's 'streams'",
    "received": "(n_received,) frames accepted per stream, in the order of the header's 'received_streams'",
    "rejected": "() frames rejected (malformed or failed authentication)",
    "latency_ms": "() median one-way latency of the frames received in the last window, ms "
                  "(header 'latency_clock': wall, or sim for the plant's injected sim-time delays)",
}


class RecordError(ValueError):
    """A payload is not a valid record; the message says which part is wrong."""


@dataclass(frozen=True)
class Record:
    """One decoded record.

    Attributes
    ----------
    kind : str
        Record kind (``"plant"``, ``"controller"``, ``"link"``, ``"event"``, ...).
    t_ns : int
        Sample time on the bench clock, ns.
    fields : dict of str to ndarray (float64)
    meta : dict
        The rest of the header (for events: ``level``, ``source``, ``text``).
    """

    kind: str
    t_ns: int
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    #: the record's tag (sender and number), unchecked by :func:`decode`; None: untagged
    tag: Tag | None = None


class Tag(NamedTuple):
    """What a record's tag says: ``sender`` (``"up"`` the plant, ``"down"`` the controller) and
    ``number`` (its place on its key, 0, 1, ...)."""

    sender: str
    number: int


def encode(kind: str, t_ns: int, fields: Mapping[str, object], **meta) -> bytes:
    """Pack a record; ``fields`` maps names to array-likes of floats (any shape)."""
    if not kind or not isinstance(kind, str):
        raise RecordError(f"record kind must be a non-empty string, got {kind!r}")
    arrays = [(name, np.ascontiguousarray(v, dtype=np.float64)) for name, v in fields.items()]
    header = {"kind": kind, "t_ns": int(t_ns), "fields": [[n, list(a.shape)] for n, a in arrays], **meta}
    head = json.dumps(header, separators=(",", ":")).encode()
    return b"".join([_HEAD.pack(MAGIC, len(head)), head, *(a.tobytes() for _, a in arrays)])


def encode_event(t_ns: int, source: str, text: str, level: str = "info", **meta) -> bytes:
    """Pack an event record (a line of the run's text log)."""
    if level not in LEVELS:
        raise RecordError(f"event level {level!r} is not one of {LEVELS}")
    return encode(EVENT, t_ns, {}, source=source, text=text, level=level, **meta)


def decode(payload: bytes | bytearray | memoryview) -> Record:
    """Unpack a record, tagged or not (the tag is read, not checked: :class:`RecordVerifier`);
    raises :class:`RecordError` on anything malformed."""
    buf = bytes(payload)
    record, end = _parse(buf)
    if end == len(buf):
        return record
    tag = _trailer(buf, end)
    return Record(record.kind, record.t_ns, record.fields, record.meta, Tag(DIRECTIONS[tag[1]], tag[2]))


def _trailer(buf: bytes, end: int) -> tuple:
    """The tag block after a record's last field at ``end``: (magic, sender index, number, mac)."""
    if len(buf) - end != TRAILER_LEN:
        raise RecordError(f"{len(buf) - end} bytes after the last field (a tag is {TRAILER_LEN})")
    magic, sender, number = _TRAILER.unpack_from(buf, end)
    if magic != TAG_MAGIC or sender >= len(DIRECTIONS):
        raise RecordError(f"bad tag block after the last field (magic {magic!r}, sender {sender})")
    return magic, sender, number, buf[end + _TRAILER.size:]


def _parse(buf: bytes) -> tuple[Record, int]:
    """The record at the start of ``buf`` and where its last field ends."""
    if len(buf) < _HEAD.size:
        raise RecordError(f"record truncated: {len(buf)} bytes")
    magic, hlen = _HEAD.unpack_from(buf)
    if magic != MAGIC:
        raise RecordError(f"bad magic {magic!r}")
    if hlen > _MAX_HEADER or _HEAD.size + hlen > len(buf):
        raise RecordError(f"header length {hlen} beyond the payload ({len(buf)} bytes)")
    try:
        header = json.loads(buf[_HEAD.size:_HEAD.size + hlen])
        kind, t_ns, spec = header.pop("kind"), header.pop("t_ns"), header.pop("fields")
    except (ValueError, KeyError, TypeError) as e:
        raise RecordError(f"bad header: {e}") from None
    if not isinstance(kind, str) or not isinstance(t_ns, int) or t_ns < 0 or not isinstance(spec, list):
        raise RecordError("bad header: kind, t_ns or fields of the wrong type")
    offset = _HEAD.size + hlen
    out: dict[str, np.ndarray] = {}
    for item in spec:
        try:
            name, shape = item
            shape = tuple(int(s) for s in shape)
        except (ValueError, TypeError):
            raise RecordError(f"bad field entry {item!r}") from None
        if not isinstance(name, str) or any(s < 0 for s in shape):
            raise RecordError(f"bad field entry {item!r}")
        n = math.prod(shape)
        if n > _MAX_VALUES or offset + 8 * n > len(buf):
            raise RecordError(f"field {name!r} of shape {shape} runs past the payload")
        out[name] = np.frombuffer(buf, np.float64, n, offset).reshape(shape).copy()
        offset += 8 * n
    return Record(kind, t_ns, out, header), offset



# authentication ---------------------------------------------------------------------------------
TAG_MAGIC = b"DHA1"
_TRAILER = struct.Struct("<4sBQ")  # magic, sender (index into DIRECTIONS), number
TAG_LEN = 32
#: Bytes a tag adds to a record.
TRAILER_LEN = _TRAILER.size + TAG_LEN
#: HKDF info of the record key (:func:`record_key`).
RECORD_KEY_INFO = b"records"
#: Who publishes the records of a key (relative to the prefix): ``"up"`` the plant, ``"down"`` the
#: controller. A record tagged by the other sender is refused (``unexpected_source``); keys not
#: listed (``telemetry/events``, which both publish) take either.
SENDER_OF: dict[str, str] = {
    "telemetry/run_info": "up", "telemetry/plant": "up", "telemetry/link/plant": "up",
    "telemetry/controller": "down", "telemetry/link/controller": "down",
}
#: Why :meth:`RecordVerifier.check` refuses a record, in the order it checks.
REJECTIONS = ("malformed", "unsigned", "unexpected_source", "bad_signature", "replayed")


def record_key(key: SigningKey) -> bytes:
    """The HMAC key of the records signed with ``key`` (a sender's session key of its direction):
    HKDF-SHA256 of it, salt :data:`link.signing.RUN_KEY_SALT`, info :data:`RECORD_KEY_INFO`."""
    return hkdf_sha256(key.secret, RUN_KEY_SALT, RECORD_KEY_INFO, KEY_LEN)


def _mac(rkey: bytes, name: str, signed: bytes) -> bytes:
    n = name.encode()
    return hmac.new(rkey, struct.pack("<H", len(n)) + n + signed, hashlib.sha256).digest()


class RecordSigner:
    """Tags the records one process publishes (module docstring, *Authentication*).

    Parameters
    ----------
    key : SigningKey
        The sender's key of its direction: the run's until the meeting, then the session's
        (:meth:`rekey`). The numbering goes on across a change of key.
    sender : str
        ``"up"`` (the plant) or ``"down"`` (the controller).
    """

    def __init__(self, key: SigningKey, sender: str):
        if sender not in DIRECTIONS:
            raise ValueError(f"a record sender is one of {DIRECTIONS}, got {sender!r}")
        self.sender = sender
        self._sender = DIRECTIONS.index(sender)
        self._next: dict[str, int] = {}
        self.rekey(key)

    def rekey(self, key: SigningKey) -> None:
        """Tag with ``key`` from now on (at the switch to the session keys)."""
        self._key = record_key(key)

    def tag(self, name: str, payload: bytes | bytearray | memoryview) -> bytes:
        """``payload`` (an untagged record, as :func:`encode` packs it) with its tag for key ``name``
        (relative to the prefix, e.g. ``"telemetry/run_info"``) appended."""
        n = self._next.get(name, 0)
        self._next[name] = n + 1
        signed = bytes(payload) + _TRAILER.pack(TAG_MAGIC, self._sender, n)
        return signed + _mac(self._key, name, signed)

    def publisher(self, publisher, keys) -> SignedPublisher:
        """``publisher`` (a :class:`link.transport.Publisher` on a key of ``keys``, a
        :class:`link.keys.Keys`) tagging every put."""
        return SignedPublisher(publisher, self, publisher.key[len(keys.prefix) + 1:])


class SignedPublisher:
    """A publisher whose every put is tagged by a :class:`RecordSigner`; everything else
    (``sent``, ``matching``, ``close``, ...) is the wrapped publisher's."""

    def __init__(self, publisher, signer: RecordSigner, name: str):
        self.publisher = publisher
        self.signer = signer
        self.name = name

    def put(self, payload: bytes | bytearray | memoryview) -> None:
        self.publisher.put(self.signer.tag(self.name, payload))

    def __getattr__(self, attr):
        return getattr(self.publisher, attr)


@dataclass
class RecordStats:
    """Counters of a :class:`RecordVerifier`: records accepted (verified), accepted unverified, and
    refused by reason (:data:`REJECTIONS`)."""

    accepted: int = 0
    unverified: int = 0
    malformed: int = 0
    unsigned: int = 0
    unexpected_source: int = 0
    bad_signature: int = 0
    replayed: int = 0

    @property
    def rejected(self) -> int:
        return sum(getattr(self, r) for r in REJECTIONS)

    def as_dict(self) -> dict[str, int]:
        return {"accepted": self.accepted, "unverified": self.unverified,
                **{r: getattr(self, r) for r in REJECTIONS}}


class RecordVerifier:
    """Checks the tags of received records and refuses what fails, counted by reason.

    Parameters
    ----------
    keys : mapping of sender to SigningKey or None
        The key each sender's records are verified with (``"up"``: the plant's session up key);
        a sender mapped to None is taken unverified (a recorder, holding the up key only, and the
        controller's records); a sender not in ``keys`` is refused (``unexpected_source``).
    senders_of : mapping of key name to sender
        Who may publish on a key (default :data:`SENDER_OF`); keys not in it take any sender.

    A record is refused when it is malformed (:func:`decode` fails), untagged (``unsigned``), tagged
    by a sender not allowed on its key or not in ``keys`` (``unexpected_source``), its MAC fails
    (``bad_signature``: forged, another key's record, or another session's), or its number is not
    above the newest verified one of its sender on that key (``replayed``). Only a verified record
    moves the newest number on.
    """

    def __init__(self, keys: Mapping[str, SigningKey | None], senders_of: Mapping[str, str] = SENDER_OF):
        for s in keys:
            if s not in DIRECTIONS:
                raise ValueError(f"a record sender is one of {DIRECTIONS}, got {s!r}")
        self._keys = {s: None if k is None else record_key(k) for s, k in keys.items()}
        self._senders_of = dict(senders_of)
        self._newest: dict[tuple[str, str], int] = {}
        self.stats = RecordStats()
        #: the outcome of the last :meth:`check`: "accepted", "unverified" or one of REJECTIONS
        self.last: str | None = None

    def rekey(self, sender: str, key: SigningKey | None) -> None:
        """Verify ``sender``'s records with ``key`` from now on (at the switch to the session
        keys); the replay state is kept: the senders' numbering goes on."""
        if sender not in DIRECTIONS:
            raise ValueError(f"a record sender is one of {DIRECTIONS}, got {sender!r}")
        self._keys[sender] = None if key is None else record_key(key)

    def check(self, name: str, payload: bytes | bytearray | memoryview) -> Record | None:
        """The record received on key ``name`` (relative to the prefix), or None when refused."""
        buf = bytes(payload)
        try:
            record, end = _parse(buf)
            tag = None if end == len(buf) else _trailer(buf, end)
        except RecordError:
            return self._refuse("malformed")
        if tag is None:
            return self._refuse("unsigned")
        _, index, number, mac = tag
        sender = DIRECTIONS[index]
        allowed = self._senders_of.get(name)
        if sender not in self._keys or (allowed is not None and sender != allowed):
            return self._refuse("unexpected_source")
        record = Record(record.kind, record.t_ns, record.fields, record.meta, Tag(sender, number))
        rkey = self._keys[sender]
        if rkey is None:
            self.stats.unverified += 1
            self.last = "unverified"
            return record
        if not hmac.compare_digest(mac, _mac(rkey, name, buf[:end + _TRAILER.size])):
            return self._refuse("bad_signature")
        if number <= self._newest.get((sender, name), -1):
            return self._refuse("replayed")
        self._newest[(sender, name)] = number
        self.stats.accepted += 1
        self.last = "accepted"
        return record

    def _refuse(self, reason: str) -> None:
        setattr(self.stats, reason, getattr(self.stats, reason) + 1)
        self.last = reason
        return None
