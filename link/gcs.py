"""A live MAVLink 2 stream of the drogue for a ground station (``--gcs udp:HOST:PORT``).

The bench's own link (:mod:`link.messages`) bends MAVLink to carry what plant and controller
exchange; a ground station (MAVProxy, QGroundControl) would misread it. This stream speaks plain
common.xml instead, to one UDP address, the way PX4 and ArduPilot SITL offer MAVLink on
127.0.0.1:14550: watch a run with ``mavproxy.py --master=udpin:127.0.0.1:14550``.

It is an output only: nothing received on its socket is read, so a ground station cannot act on
the bench. The plant's loop hands it the truth samples and plant records it publishes anyway
(:meth:`GcsStream.offer`: a time check and an append to a bounded queue, never a wait); a thread
of its own encodes and sends. When the queue is full the oldest item goes and is counted
(``dropped``), so a slow or absent ground station never delays the loop.

What a ground station sees, from system 1, component 1 (MAV_COMP_ID_AUTOPILOT1):

==========================  ========================  ==============================================
message                     rate                      content
==========================  ========================  ==============================================
HEARTBEAT (0)               1 Hz (wall clock), first  type MAV_TYPE_GENERIC, autopilot
                            at once, last (POWEROFF)  MAV_AUTOPILOT_GENERIC, base_mode HIL_ENABLED
                            at close                  (+ SAFETY_ARMED while running), custom_mode 0,
                                                      system_status BOOT / ACTIVE / CRITICAL (the
                                                      plant holds its fail-safe) / POWEROFF
SYS_STATUS (1)              with each heartbeat       gyro, accel, GPS, rate control, attitude
                                                      stabilization, motor outputs (the fin servos)
                                                      present and enabled; stabilization and motor
                                                      outputs unhealthy in fail-safe;
                                                      drop_rate_comm / errors_comm = this stream's
                                                      queue drops (c% of items, count)
ATTITUDE (30)               ``rate_hz`` (20) of       roll, pitch, yaw of q_TD (tanker axes as NED),
                            bench time                body rates
GLOBAL_POSITION_INT (33)    same                      p_TD_T through the geodetic origin
                                                      (:mod:`link.geodetic`): lat/lon degE7, alt mm
                                                      AMSL, relative_alt = -z mm (above the tanker
                                                      CG); v_TD_T cm/s; hdg = yaw cdeg
HIGHRES_IMU (105)           same                      true specific force (m/s^2) and rates (rad/s),
                                                      drogue body axes; fields_updated acc + gyro
NAMED_VALUE_FLOAT (251)     same, 7 per instant       dev_y, dev_z, dev_radial (m, deviation from
                                                      the reference; y right, z down); fin_fwd,
                                                      fin_aft (achieved) and cmd_fwd, cmd_aft (the
                                                      command the servos apply), deg, continuous
                                                      (unwrapped: no 360 deg jumps)
==========================  ========================  ==============================================

``time_boot_ms`` / ``time_usec`` carry bench time (sim time in lockstep). In lockstep the bench runs
faster than real time, so the stream does too (``rate_hz`` counts bench time).

Threading: the sender thread inherits its creator's scheduling. The plant starts it after
:func:`link.clock.transport_scheduling`, so in realtime it runs with the Zenoh threads, above the
loop: a Python thread at SCHED_OTHER could be preempted by any process while it holds the GIL and
stall the loop behind it; its work (about ten frames every 50 ms) is short.
"""

from __future__ import annotations

import collections
import math
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mav

from . import records
from .geodetic import GeodeticOrigin
from .samples import TruthSample

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 14550
#: ``--gcs`` given without a value.
DEFAULT_ENDPOINT = f"udp:{DEFAULT_HOST}:{DEFAULT_PORT}"
SYSTEM_ID = 1
COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_GPS
            | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_FAILSAFE_UNHEALTHY = mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
_IMU_UPDATED = (mav.HIGHRES_IMU_UPDATED_XACC | mav.HIGHRES_IMU_UPDATED_YACC | mav.HIGHRES_IMU_UPDATED_ZACC
                | mav.HIGHRES_IMU_UPDATED_XGYRO | mav.HIGHRES_IMU_UPDATED_YGYRO | mav.HIGHRES_IMU_UPDATED_ZGYRO)
_I16 = 32767
#: NAMED_VALUE_FLOAT names, in the order sent.
NAMED_VALUES = ("dev_y", "dev_z", "dev_radial", "fin_fwd", "fin_aft", "cmd_fwd", "cmd_aft")


def parse_endpoint(text: str) -> tuple[str, int]:
    """``"udp:HOST:PORT"`` -> ``(host, port)``; raises ValueError naming the text."""
    scheme, _, rest = str(text).partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--gcs {text!r}: expected udp:HOST:PORT, e.g. {DEFAULT_ENDPOINT}")
    return host, int(port)


def euler_rad(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad; ZYX, the aerospace sequence) of a unit quaternion ``(w, x, y, z)``
    rotating body to NED: what ``pymavlink.quaternion.QuaternionBase(q).euler`` gives (the tests
    hold them equal), without its numpy checks and copies (this runs for every truth frame of the
    ``.tlog`` and every instant of the stream)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def heading_cdeg(q) -> int:
    """GLOBAL_POSITION_INT ``hdg``: the yaw of ``q`` in centidegrees, 0..35999."""
    return round(math.degrees(euler_rad(q)[2]) * 100.0) % 36000


def _nearest_turn(deg: float, ref_deg: float) -> float:
    """``deg`` plus the whole turns that bring it nearest ``ref_deg``."""
    return deg + 360.0 * round((ref_deg - deg) / 360.0)


def _wrap180(deg: float) -> float:
    """``deg`` in (-180, 180]."""
    x = math.remainder(deg, 360.0)
    return 180.0 if x == -180.0 else x


class GcsFrames:
    """MAVLink 2 frames of the stream (the table in the module docstring), one builder per stream.

    Keeps the frame sequence number and the last fin angles, to send them continuous.
    """

    def __init__(self, origin: GeodeticOrigin, system_id: int = SYSTEM_ID, component_id: int = COMPONENT_ID):
        self.origin = origin
        self._mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._fins: list[float] | None = None  # last sent (fin_fwd, fin_aft, cmd_fwd, cmd_aft), deg

    def _pack(self, msg) -> bytes:
        m = self._mav
        frame = bytes(msg.pack(m))
        m.seq = (m.seq + 1) % 256  # what MAVLink.send does after packing
        return frame

    def heartbeat(self, state: int) -> bytes:
        """HEARTBEAT in MAV_STATE ``state``."""
        running = state in (mav.MAV_STATE_ACTIVE, mav.MAV_STATE_CRITICAL)
        base = mav.MAV_MODE_FLAG_HIL_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if running else 0)
        return self._pack(self._mav.heartbeat_encode(mav.MAV_TYPE_GENERIC, mav.MAV_AUTOPILOT_GENERIC, base, 0, state))

    def sys_status(self, failsafe: bool, dropped: int, offered: int) -> bytes:
        health = _SENSORS & ~_FAILSAFE_UNHEALTHY if failsafe else _SENSORS
        rate = min(10_000, round(10_000 * dropped / offered)) if offered else 0
        return self._pack(self._mav.sys_status_encode(_SENSORS, _SENSORS, health, 0, 65535, -1, -1, rate,
                                                      min(dropped, 65535), 0, 0, 0, 0))

    def sample(self, truth: TruthSample, record: records.Record | None) -> list[bytes]:
        """ATTITUDE, GLOBAL_POSITION_INT, HIGHRES_IMU and (with the plant record of the same
        instant) the NAMED_VALUE_FLOATs of one instant."""
        m = self._mav
        t_ms = (truth.t_ns // 1_000_000) % (1 << 32)
        roll, pitch, yaw = euler_rad(truth.q_TD)
        lat, lon, alt = self.origin.to_mavlink(truth.p_TD_T)
        v = [max(-_I16, min(_I16, round(c * 100.0))) for c in truth.v_TD_T]
        hdg = heading_cdeg(truth.q_TD)
        frames = [
            self._pack(m.attitude_encode(t_ms, roll, pitch, yaw, *truth.omega_D)),
            self._pack(m.global_position_int_encode(t_ms, lat, lon, alt, round(-truth.p_TD_T[2] * 1e3), *v, hdg)),
            self._pack(m.highres_imu_encode(truth.t_ns // 1000, *truth.f_D, *truth.omega_D, 0.0, 0.0, 0.0,
                                            0.0, 0.0, 0.0, 0.0, _IMU_UPDATED, 0)),
        ]
        if record is not None and record.t_ns == truth.t_ns:
            frames += [self._pack(m.named_value_float_encode(t_ms, name.encode(), value))
                       for name, value in zip(NAMED_VALUES, self.named_values(record))]
        return frames

    def named_values(self, record: records.Record) -> list[float]:
        """Values of :data:`NAMED_VALUES` from a plant record (NaN where the record lacks a field)."""
        nan = float("nan")
        d = record.fields.get("deviation_T")
        dev = [nan] * 3 if d is None or d.shape != (3,) else [float(d[1]), float(d[2]), math.hypot(d[1], d[2])]
        fin, cmd = record.fields.get("fin_rad"), record.fields.get("fin_cmd_rad")
        if fin is None or cmd is None or fin.shape != (2,) or cmd.shape != (2,):
            return dev + [nan] * 4
        now = [math.degrees(a) for a in (*fin.tolist(), *cmd.tolist())]
        if self._fins is None:  # commands in (-180, 180], each achieved angle on its command's turn
            c = [_wrap180(x) for x in now[2:]]
            now = [_nearest_turn(now[0], c[0]), _nearest_turn(now[1], c[1]), *c]
        else:  # each series continuous: the turn nearest its last value
            now = [_nearest_turn(x, last) for x, last in zip(now, self._fins)]
        self._fins = now
        return dev + now


class GcsStream:
    """The sender: a bounded drop-oldest queue fed by the plant's loop, a thread, a UDP socket.

    Parameters
    ----------
    endpoint : str
        ``udp:HOST:PORT`` (:func:`parse_endpoint`).
    origin : GeodeticOrigin
        Where the tanker CG sits.
    rate_hz : float
        Instants per second of bench time passed on (ATTITUDE, GLOBAL_POSITION_INT, ...).
    capacity : int
        Queue length; when full, the oldest instant is dropped and counted.
    heartbeat_s : float
        Wall-clock period of HEARTBEAT and SYS_STATUS.
    """

    def __init__(self, endpoint: str, origin: GeodeticOrigin, *, rate_hz: float = 20.0, capacity: int = 64,
                 heartbeat_s: float = 1.0):
        if not (rate_hz > 0 and capacity >= 1 and heartbeat_s > 0):
            raise ValueError(f"GcsStream: rate_hz {rate_hz}, capacity {capacity}, heartbeat_s {heartbeat_s} "
                             "must be positive")
        self.endpoint = endpoint
        host, port = parse_endpoint(endpoint)
        try:
            self.address = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as e:
            raise ValueError(f"--gcs {endpoint!r}: cannot resolve {host!r} ({e.strerror})") from None
        self.frames = GcsFrames(origin)
        self.period_ns = max(1, round(1e9 / rate_hz))
        self.heartbeat_s = heartbeat_s
        self._queue: collections.deque = collections.deque(maxlen=capacity)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = False
        self._next_ns = 0
        self._failsafe = False
        self._started = False
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._thread = threading.Thread(target=self._run, name="gcs-stream", daemon=True)
        self.offered = 0
        self.dropped = 0
        self.sent_instants = 0
        self.frames_sent = 0
        self.send_errors = 0

    # the loop's side -------------------------------------------------------------------------
    def offer(self, truths: list[TruthSample], recs: list[bytes]) -> None:
        """Queue the newest instant of ``truths`` (with the plant record of the same instant, the
        last of ``recs``) if a period of bench time has passed since the last one; never waits."""
        if not truths:
            return
        truth = truths[-1]
        if truth.t_ns < self._next_ns:
            return
        self._next_ns = (truth.t_ns // self.period_ns + 1) * self.period_ns
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append((truth, recs[-1] if recs else None))
            self.offered += 1
        self._wake.set()

    # the sender's side -----------------------------------------------------------------------
    def start(self) -> GcsStream:
        if not self._started:
            self._started = True
            self._thread.start()
        return self

    def _pop(self):
        with self._lock:
            return self._queue.popleft() if self._queue else None

    def _send(self, frames: list[bytes]) -> None:
        for f in frames:
            try:
                self._sock.sendto(f, self.address)
                self.frames_sent += 1
            except OSError:  # full socket buffer, unreachable: the stream is best effort
                self.send_errors += 1

    def _state(self) -> int:
        if not self.sent_instants:
            return mav.MAV_STATE_BOOT
        return mav.MAV_STATE_CRITICAL if self._failsafe else mav.MAV_STATE_ACTIVE

    def _beat(self) -> None:
        self._send([self.frames.heartbeat(self._state()),
                    self.frames.sys_status(self._failsafe, self.dropped, self.offered)])

    def _instant(self, item) -> None:
        truth, payload = item
        rec = None
        if payload is not None:
            try:
                rec = records.decode(payload)
            except records.RecordError:
                rec = None
        if rec is not None and "failsafe" in rec.fields:
            self._failsafe = bool(rec.fields["failsafe"].reshape(-1)[0] > 0.5)
        self._send(self.frames.sample(truth, rec))
        self.sent_instants += 1

    def _run(self) -> None:
        next_beat = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= next_beat:
                self._beat()
                next_beat = now + self.heartbeat_s
            self._wake.clear()
            item = self._pop()
            if item is not None:
                self._instant(item)
                continue
            if self._closing:
                break
            self._wake.wait(max(next_beat - time.monotonic(), 0.0))
        self._send([self.frames.heartbeat(mav.MAV_STATE_POWEROFF)])

    def close(self, timeout_s: float = 2.0) -> None:
        """Send what is queued and a POWEROFF heartbeat, stop the thread, close the socket."""
        self._closing = True
        self._wake.set()
        if self._started:
            self._thread.join(timeout_s)
        self._sock.close()

    def stats(self) -> dict:
        """Counters for the plant's report."""
        return {"endpoint": self.endpoint, "rate_hz": 1e9 / self.period_ns, "capacity": self._queue.maxlen,
                "offered": self.offered, "dropped": self.dropped, "sent_instants": self.sent_instants,
                "frames_sent": self.frames_sent, "send_errors": self.send_errors}
