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

Record kinds and their fields are defined here, once (:data:`PLANT_FIELDS`, :data:`CONTROLLER_FIELDS`,
:data:`LINK_FIELDS`); a publisher may add fields, the recorder logs whatever a record carries.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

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
    """Unpack a record; raises :class:`RecordError` on anything malformed."""
    buf = bytes(payload)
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
    if offset != len(buf):
        raise RecordError(f"{len(buf) - offset} bytes after the last field")
    return Record(kind, t_ns, out, header)
