"""MAVLink telemetry log (``.tlog``): the format pymavlink and QGroundControl read and write.

A ``.tlog`` is a plain concatenation of records, each::

    u64 big endian   time stamp, microseconds since the Unix epoch
    N bytes          one MAVLink frame

There is no file header, so a log cut short by a crash is still readable up to its last complete
record. ``pymavlink.mavutil.mavlink_connection(path)`` recognises the ``.tlog`` suffix and yields
each message with ``msg._timestamp`` set from the prefix (in seconds); it parses MAVLink 2 only when
the environment variable ``MAVLINK20=1`` is set before ``mavutil`` is first imported
(:func:`read_tlog` does that).

A run's log (:class:`RunTlog`) holds every frame of the bench's wire, made true to common.xml
where the wire bends it (:class:`SpecTrue`), so that standard tools (``mavlogdump.py``,
``mavsummarize.py``, a ground station replaying it) read it as meant; the raw wire values stay in
the Rerun recording:

=============================  ===================================================================
wire frame                     in the .tlog
=============================  ===================================================================
HEARTBEAT (0)                  autopilot MAV_AUTOPILOT_GENERIC where the autopilot component (the
                               plant, 1/1: the vehicle) says INVALID; base_mode HIL_ENABLED, plus
                               SAFETY_ARMED while ACTIVE or CRITICAL; custom_mode 0 (the wire
                               carries bench time there)
HIL_ACTUATOR_CONTROLS (93)     controls[0:2] normalised: fin angle / pi, so +-pi rad -> +-1 (the
                               spec's range); mode, flags, time as sent. Unsigned: the signature
                               covered the radians
HIL_STATE_QUATERNION (115)     lat, lon (degE7) and alt (mm AMSL) of the drogue through the run's
                               geodetic origin (:mod:`link.geodetic`; the wire has tanker-axes mm)
  + GLOBAL_POSITION_INT (33)   the same position, relative_alt = -z mm, vx/vy/vz as sent, hdg = yaw
GPS_RTK (127)                  as sent (NED baseline, mm: the spec's own units)
  + GPS_RAW_INT (24)           the DGPS fix as a position: fix_type RTK_FIXED, lat/lon/alt through
                               the origin, h_acc = v_acc = the fix's accuracy, satellites = nsats
anything else                  the wire frame, byte for byte
=============================  ===================================================================

Each frame keeps its source address and sequence number (a derived frame takes its parent's).

Stamps: in realtime, the recorder's receive time on the Unix clock. In lockstep the run's clock is
sim time: a frame is stamped ``t0 + the newest bench time seen so far`` (never decreasing; ``t0``
the Unix time at which the run began, i.e. when its ``run_info`` arrived), so the log spans the
simulated duration whatever the wall time was. Until ``run_info`` names the mode and the origin,
frames wait (a few heartbeats of the meeting).
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter
from pathlib import Path
from typing import Self

from pymavlink.dialects.v20 import common as mav

from link.gcs import heading_cdeg
from link.geodetic import GeodeticOrigin

_STAMP = struct.Struct(">Q")
_MAV_V2 = 0xFD


class TlogWriter:
    """Append MAVLink frames with their receive time to a ``.tlog`` file.

    Parameters
    ----------
    path : str or path-like
        File to create (truncated if it exists).

    Notes
    -----
    Not thread-safe: one writer, one thread (the recorder writes from its flush).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._f = open(self.path, "wb")  # noqa: SIM115 - held open across flushes, closed by close()
        self.frames = 0
        self.bytes = 0

    def write(self, frame: bytes | bytearray | memoryview, t_unix_us: int) -> None:
        """Append one frame received at ``t_unix_us`` (integer microseconds since the Unix epoch)."""
        if t_unix_us < 0:
            raise ValueError(f"tlog timestamp must be >= 0 us, got {t_unix_us}")
        self._f.write(_STAMP.pack(t_unix_us))
        self._f.write(frame)
        self.frames += 1
        self.bytes += _STAMP.size + len(frame)

    def flush(self) -> None:
        """Push what is buffered to the operating system (survives a crash of this process)."""
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SpecTrue:
    """Bench wire frames -> frames true to common.xml (the table in the module docstring).

    Parameters
    ----------
    origin : GeodeticOrigin
        Where the tanker CG sits.

    Notes
    -----
    Frames of other messages, and frames that do not parse, pass through unchanged.
    """

    def __init__(self, origin: GeodeticOrigin):
        self.origin = origin
        self._parser = mav.MAVLink(None)
        self._packer = mav.MAVLink(None)
        self.converted: Counter = Counter()
        self._handlers = {mav.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
                          mav.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS: self._fins,
                          mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: self._truth,
                          mav.MAVLINK_MSG_ID_GPS_RTK: self._dgps}

    def frames(self, frame: bytes) -> list[bytes]:
        """What the .tlog stores for one wire frame: one or two frames."""
        if len(frame) < 12 or frame[0] != _MAV_V2:
            return [frame]
        handler = self._handlers.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
        if handler is None:
            return [frame]
        try:
            msg = self._parser.decode(bytearray(frame))
        except (mav.MAVError, struct.error, ValueError, TypeError, IndexError):
            return [frame]
        out = handler(msg)
        self.converted[msg.get_type()] += 1
        return out

    def _pack(self, parent, msg) -> bytes:
        p = self._packer
        p.srcSystem, p.srcComponent, p.seq = parent.get_srcSystem(), parent.get_srcComponent(), parent.get_seq()
        return bytes(msg.pack(p))

    def _heartbeat(self, msg) -> list[bytes]:
        # the autopilot component (the plant, 1/1) is the vehicle; a component that is no flight
        # controller (a logger, say) rightly says INVALID and keeps it
        vehicle = msg.get_srcComponent() == mav.MAV_COMP_ID_AUTOPILOT1
        autopilot = mav.MAV_AUTOPILOT_GENERIC if vehicle and msg.autopilot == mav.MAV_AUTOPILOT_INVALID \
            else msg.autopilot
        running = msg.system_status in (mav.MAV_STATE_ACTIVE, mav.MAV_STATE_CRITICAL)
        base = mav.MAV_MODE_FLAG_HIL_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if running else 0)
        return [self._pack(msg, mav.MAVLink_heartbeat_message(msg.type, autopilot, base, 0, msg.system_status,
                                                               msg.mavlink_version))]

    def _fins(self, msg) -> list[bytes]:
        controls = [min(1.0, max(-1.0, c / math.pi)) for c in msg.controls[:2]] + list(msg.controls[2:])
        return [self._pack(msg, mav.MAVLink_hil_actuator_controls_message(msg.time_usec, controls, msg.mode,
                                                                           msg.flags))]

    def _truth(self, msg) -> list[bytes]:
        lat, lon, alt = self.origin.to_mavlink((msg.lat / 1000.0, msg.lon / 1000.0, -msg.alt / 1000.0))
        q = list(msg.attitude_quaternion)
        truth = mav.MAVLink_hil_state_quaternion_message(
            msg.time_usec, q, msg.rollspeed, msg.pitchspeed, msg.yawspeed, lat, lon, alt, msg.vx, msg.vy, msg.vz,
            msg.ind_airspeed, msg.true_airspeed, msg.xacc, msg.yacc, msg.zacc)
        position = mav.MAVLink_global_position_int_message(
            (msg.time_usec // 1000) % (1 << 32), lat, lon, alt, msg.alt, msg.vx, msg.vy, msg.vz,
            heading_cdeg(q))
        return [self._pack(msg, truth), self._pack(msg, position)]

    def _dgps(self, msg) -> list[bytes]:
        p = (msg.baseline_a_mm / 1000.0, msg.baseline_b_mm / 1000.0, msg.baseline_c_mm / 1000.0)
        if msg.baseline_coords_type != mav.RTK_BASELINE_COORDINATE_SYSTEM_NED:
            return [bytes(msg.get_msgbuf())]
        lat, lon, alt = self.origin.to_mavlink(p)
        fix = mav.MAVLink_gps_raw_int_message(
            msg.time_last_baseline_ms * 1000, mav.GPS_FIX_TYPE_RTK_FIXED, lat, lon, alt, 65535, 65535, 65535, 65535,
            msg.nsats, alt, msg.accuracy, msg.accuracy, 0, 0, 0)
        return [bytes(msg.get_msgbuf()), self._pack(msg, fix)]


class RunTlog:
    """The ``.tlog`` of one run: spec-true frames (:class:`SpecTrue`) on the run's clock.

    Parameters
    ----------
    path : str or path-like
        File to create.
    max_pending : int
        Frames held while the run's mode and origin are unknown; beyond that (a stream without
        ``run_info``) they are written on the receive clock with the default origin.

    Notes
    -----
    Not thread-safe (the recorder writes from its flush).
    """

    def __init__(self, path: str | os.PathLike, max_pending: int = 20_000):
        self.writer = TlogWriter(path)
        self.path = self.writer.path
        self.spec: SpecTrue | None = None
        self.clock: str | None = None  # "sim" or "receive"
        self.t0_unix_ns: int | None = None
        self._max_pending = max_pending
        self._pending: list[tuple[bytes, int, int | None]] = []
        self._bench_ns = 0

    @property
    def frames(self) -> int:
        """Frames written."""
        return self.writer.frames

    def start(self, mode: str | None, origin: GeodeticOrigin, t0_unix_ns: int) -> None:
        """The run's clock is known: sim time from ``t0_unix_ns`` in lockstep, receive time else."""
        if self.clock is not None:
            return
        self.clock = "sim" if mode == "lockstep" else "receive"
        self.t0_unix_ns = int(t0_unix_ns)
        self.spec = SpecTrue(origin)
        pending, self._pending = self._pending, []
        for p in pending:
            self._write(*p)

    def write(self, frame: bytes, recv_unix_ns: int, t_ns: int | None = None) -> None:
        """One wire frame received at ``recv_unix_ns`` carrying bench time ``t_ns`` (None: a frame
        whose time is not to be trusted, e.g. one that failed authentication)."""
        if self.clock is None:
            self._pending.append((frame, recv_unix_ns, t_ns))
            if len(self._pending) > self._max_pending:
                self.start(None, GeodeticOrigin(), 0)
            return
        self._write(frame, recv_unix_ns, t_ns)

    def _write(self, frame: bytes, recv_unix_ns: int, t_ns: int | None) -> None:
        if self.clock == "sim":
            if t_ns is not None:
                self._bench_ns = max(self._bench_ns, t_ns)
            stamp_ns = self.t0_unix_ns + self._bench_ns
        else:
            stamp_ns = recv_unix_ns
        for f in self.spec.frames(frame):
            self.writer.write(f, max(0, stamp_ns // 1000))

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        """Write what still waits (receive clock, default origin: the run never said), then close."""
        if self.clock is None:
            self.start(None, GeodeticOrigin(), 0)
        self.writer.close()

    def stats(self) -> dict:
        return {"clock": self.clock, "t0_unix_ns": self.t0_unix_ns,
                "origin": None if self.spec is None else self.spec.origin.as_list(),
                "converted": dict(self.spec.converted) if self.spec is not None else {}}


def read_tlog(path: str | os.PathLike) -> list:
    """Every message of a ``.tlog`` as pymavlink parses it (``msg._timestamp`` in seconds).

    Raises
    ------
    FileNotFoundError
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tlog {path}: no such file")
    os.environ["MAVLINK20"] = "1"  # before mavutil's first import, or it speaks MAVLink 1 only
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        out = []
        while (msg := conn.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
        return out
    finally:
        conn.close()


def count_by_type(path: str | os.PathLike) -> Counter:
    """Message counts of a ``.tlog`` by MAVLink message name (e.g. ``"HIGHRES_IMU"``)."""
    return Counter(m.get_type() for m in read_tlog(path))
