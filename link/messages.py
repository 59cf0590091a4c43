"""The bench's MAVLink 2 mapping: one definition per message, encoder and checking decoder.

Built on ``pymavlink.dialects.v20.common`` directly (``mavutil`` would speak MAVLink 1 unless an
environment variable is set before import). Each stream is packed by its own ``MAVLink`` object,
so the 8-bit header ``seq`` numbers that stream's frames only and a gap in it is a lost frame
(:mod:`link.sequence`). One Zenoh sample carries exactly one frame.

Mapping (wire units and quantization; float fields are IEEE float32, i.e. a relative rounding
error of at most 2**-24 of the value):

======================  =========================  ===============================================
sample                  message (id)               fields
======================  =========================  ===============================================
:class:`ImuSample`      HIGHRES_IMU (105)          time_usec = floor(t_ns / 1000); x/y/z acc = f_D
                                                   (m/s^2); x/y/z gyro = omega_D (rad/s); drogue
                                                   body axes (FRD); fields_updated = 0x3F (acc and
                                                   gyro); magnetometer, pressure, temperature 0; id 0
:class:`AttitudeSample` ATTITUDE_QUATERNION (31)   time_boot_ms = floor(t_ns / 1e6); q1..q4 = q_TD
                                                   (w, x, y, z); roll/pitch/yaw speed = omega_D
                                                   (rad/s); repr_offset_q = 0 (unused)
:class:`DgpsSample`     GPS_RTK (127)              time_last_baseline_ms = floor(t_ns / 1e6);
                                                   wn, tow = the same time as bench week / ms of
                                                   week (epoch = run start); baseline_coords_type =
                                                   NED (1); baseline a, b, c = p_TD_T x, y, z as
                                                   round(mm) (int32, +-0.5 mm); accuracy =
                                                   round(accuracy_m in mm); nsats; rtk_rate,
                                                   rtk_health, receiver id 0; iar_num_hypotheses 1
:class:`FinCommand`     HIL_ACTUATOR_CONTROLS (93) time_usec = floor(t_ns / 1000); controls[0] =
                                                   delta_fwd_rad, controls[1] = delta_aft_rad, in
                                                   radians (|delta| <= pi), controls[2:] = 0;
                                                   mode = MAV_MODE_FLAG bits (below); flags bit 0 =
                                                   HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP. Signed.
:class:`Heartbeat`      HEARTBEAT (0)              custom_mode = floor(t_ns / 1e6) (uint32 ms of
                                                   bench time); system_status = state (MAV_STATE);
                                                   base_mode = CUSTOM_MODE_ENABLED | HIL_ENABLED;
                                                   type/autopilot from the component; the component
                                                   is the frame's source address
:class:`TruthSample`    HIL_STATE_QUATERNION (115) time_usec = floor(t_ns / 1000); quaternion =
                                                   q_TD; roll/pitch/yaw speed = omega_D; lat, lon,
                                                   alt re-purposed as int32 mm: lat = x, lon = y,
                                                   alt = -z of p_TD_T (+-0.5 mm); vx, vy, vz =
                                                   v_TD_T in int16 cm/s (+-0.005 m/s, saturating at
                                                   +-327.67 m/s); true/ind airspeed = uint16 cm/s
                                                   (saturating at 655.35 m/s); x/y/z acc = f_D in
                                                   int16 mG, 1 mG = 9.80665e-3 m/s^2 (+-0.5 mG,
                                                   saturating at +-32.767 g)
======================  =========================  ===============================================

Axes: the tanker axes (X forward, Y right, Z down) coincide with NED for a level tanker heading
north; the bench reports every "NED" quantity (GPS_RTK baseline, HIL_STATE_QUATERNION position and
velocity, attitudes) in tanker axes, i.e. as if the tanker's INS had rotated them into its frame.
The GPS_RTK baseline is the vector tanker -> drogue: a = X_T (north), b = Y_T (east), c = Z_T (down).

Time: every message carries its sample time. The microsecond fields lose less than 1 us and the
millisecond fields (ATTITUDE_QUATERNION, GPS_RTK, HEARTBEAT) less than 1 ms, always towards the
past (floor, so a decoded time is never later than the measurement). The sensors sample at
multiples of their periods (5, 10 and 50 ms by default) and records go out at whole 10 ms, so in
practice nothing is lost; no nanosecond side channel is carried. Millisecond fields are uint32: 49.7 days of bench time.

Fin mode in HIL_ACTUATOR_CONTROLS ``mode`` (MAV_MODE_FLAG bits): PASSIVE = HIL_ENABLED (32);
ACTIVE = HIL_ENABLED | SAFETY_ARMED | STABILIZE_ENABLED (176); FAILSAFE = HIL_ENABLED |
SAFETY_ARMED (160). Any other value, unknown ``flags`` bits, a non-finite or out-of-range angle
make the command invalid.

Addresses: plant 1/1, controller 1/191, recorder 1/155 (:mod:`link.samples`). The decoder accepts
each stream only from its sender (sensors and truth from the plant, commands from the controller,
heartbeats from any known component).

Signing: an :class:`Encoder` given the run's key signs every frame it packs, each stream on its own
MAVLink link id (:data:`LINK_IDS`), so that every stream of a sender has its own replay state
(MAVLink keeps it per (link id, system, component)) and its own strictly increasing timestamps.
A :class:`Decoder` given the key admits only frames signed with it; fin commands must be signed.
A signed stream cannot be reordered: a frame older than the last accepted one of its stream is
``replayed`` (a wall-time link that reorders or duplicates frames shows them there).

Receiver clock: a :class:`Decoder` given ``now_ns`` (the receiver's clock on the bench time base)
rejects a frame whose sample time is more than ``max_ahead_ns`` (default :data:`MAX_AHEAD_NS`)
after it as ``implausible_timestamp``, before the frame's stamp is taken into sequence tracking or
the signing replay state: no sensor measures the future, and a frame stamped far ahead that were
adopted would make every genuine frame after it stale (``late``).
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, fields
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mav

from .samples import (
    COMPONENTS, COMPONENTS_BY_ADDRESS, CONTROLLER, PLANT, AttitudeSample, Component, DgpsSample,
    FinCommand, FinMode, Heartbeat, ImuSample, Sample, State, StepMarker, TruthSample, from_normal,
    quat_norm_ok,
)
from .sequence import SequenceStats, SequenceTracker, Verdict
from .signing import SignatureChecker, SigningKey, configure_receiver, configure_sender

__all__ = [
    "Stream", "Encoder", "Decoder", "DecodeStats", "FrameInfo", "quantize", "quantize_reference", "stream_of",
    "ImuSample", "AttitudeSample", "DgpsSample", "FinCommand", "TruthSample", "Heartbeat", "StepMarker",
    "FinMode", "State", "Component", "PLANT", "CONTROLLER", "COMPONENTS",
    "G0_MPS2", "IMU_FIELDS_UPDATED", "FIN_MODE_FLAGS", "LINK_IDS", "MAX_AHEAD_NS",
]

G0_MPS2 = 9.80665  # standard gravity: 1 mG = G0_MPS2 / 1000 m/s^2
IMU_FIELDS_UPDATED = (mav.HIGHRES_IMU_UPDATED_XACC | mav.HIGHRES_IMU_UPDATED_YACC | mav.HIGHRES_IMU_UPDATED_ZACC
                      | mav.HIGHRES_IMU_UPDATED_XGYRO | mav.HIGHRES_IMU_UPDATED_YGYRO
                      | mav.HIGHRES_IMU_UPDATED_ZGYRO)
_HIL = mav.MAV_MODE_FLAG_HIL_ENABLED
FIN_MODE_FLAGS: dict[FinMode, int] = {
    FinMode.PASSIVE: _HIL,
    FinMode.ACTIVE: _HIL | mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED,
    FinMode.FAILSAFE: _HIL | mav.MAV_MODE_FLAG_SAFETY_ARMED,
}
_FIN_MODE_OF_FLAGS = {v: k for k, v in FIN_MODE_FLAGS.items()}
_HEARTBEAT_BASE_MODE = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _HIL
_GPS_WEEK_MS = 7 * 24 * 3600 * 1000
_FLT_MAX = 3.4028234663852886e38
_PI_F32 = struct.unpack("<f", struct.pack("<f", math.pi))[0]  # float32(pi), just above pi

#: How far a frame's sample time may be ahead of the receiver's clock, ns (100 ms): beyond it the
#: stamp is implausible (the one bound of the bench: decoders, the controller's measurement latch,
#: the plant's command acceptance). Genuine frames are never ahead in lockstep (each is stamped at
#: or before the step it travels with) and by well under a tick in realtime (one monotonic clock,
#: one epoch); the margin covers an epoch set a little ahead and a slow receiver.
MAX_AHEAD_NS = 100_000_000


class Stream(enum.Enum):
    """The bench's message streams; the value is the name :meth:`link.keys.Keys.of` maps to a key."""

    IMU = "imu"
    ATTITUDE = "attitude"
    DGPS = "dgps"
    FINS = "fins"
    HEARTBEAT = "heartbeat"
    TRUTH = "truth"
    STEP = "step"


#: MAVLink signing link id of each stream, the one definition. 0 is the controller's command link
#: (as before sensor frames were signed); the plant's streams and both components' heartbeats each
#: have their own, so no two streams of a sender share replay state.
LINK_IDS: dict[Stream, int] = {
    Stream.FINS: 0, Stream.HEARTBEAT: 1, Stream.IMU: 2, Stream.ATTITUDE: 3, Stream.DGPS: 4,
    Stream.STEP: 5, Stream.TRUTH: 6,
}


class _Invalid(Exception):
    """A frame decoded but its values are not a valid sample."""


# --- field helpers --------------------------------------------------------------------------------

def _usec(t_ns: int) -> int:
    return t_ns // 1000


def _ms32(t_ns: int, what: str) -> int:
    ms = t_ns // 1_000_000
    if ms >= 1 << 32:
        raise ValueError(f"{what}: t_ns {t_ns} exceeds the uint32 millisecond field (49.7 days)")
    return ms


def _f32(name: str, values: Iterable[float]) -> list[float]:
    out = list(values)
    for v in out:
        if not (math.isfinite(v) and abs(v) <= _FLT_MAX):
            raise ValueError(f"{name} = {tuple(out)}: components must be finite float32 values")
    return out


def _int(name: str, x: float, scale: float, lo: int, hi: int, saturate: bool) -> int:
    if not math.isfinite(x):
        raise ValueError(f"{name} = {x}: must be finite")
    n = round(x * scale)
    if lo <= n <= hi:
        return n
    if saturate:
        return min(max(n, lo), hi)
    raise ValueError(f"{name} = {x}: out of the representable range [{lo / scale}, {hi / scale}]")


def _finite(name: str, values: Iterable[float]) -> tuple[float, ...]:
    out = tuple(values)
    if not all(math.isfinite(v) for v in out):
        raise _Invalid(f"{name} not finite")
    return out


def _quat(name: str, q) -> tuple[float, ...]:
    if not quat_norm_ok(q):
        raise ValueError(f"{name} = {tuple(q)}: must be a finite unit quaternion (|q| = 1 within 1e-3)")
    return tuple(q)


_I16 = (-(1 << 15), (1 << 15) - 1)
_U16 = (0, (1 << 16) - 1)
_I32 = (-(1 << 31), (1 << 31) - 1)
_U32 = (0, (1 << 32) - 1)


# --- one definition per message --------------------------------------------------------------------

def _pack_imu(m: mav.MAVLink, s: ImuSample):
    f = _f32("ImuSample.f_D", s.f_D)
    w = _f32("ImuSample.omega_D", s.omega_D)
    return m.highres_imu_encode(_usec(s.t_ns), *f, *w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                IMU_FIELDS_UPDATED, 0)


def _unpack_imu(msg, _src) -> ImuSample:
    if msg.fields_updated & IMU_FIELDS_UPDATED != IMU_FIELDS_UPDATED:
        raise _Invalid(f"fields_updated 0x{msg.fields_updated:x} lacks acc/gyro")
    return ImuSample(msg.time_usec * 1000,
                     _finite("acc", (msg.xacc, msg.yacc, msg.zacc)),
                     _finite("gyro", (msg.xgyro, msg.ygyro, msg.zgyro)))


def _pack_attitude(m: mav.MAVLink, s: AttitudeSample):
    q = _f32("AttitudeSample.q_TD", _quat("AttitudeSample.q_TD", s.q_TD))
    w = _f32("AttitudeSample.omega_D", s.omega_D)
    return m.attitude_quaternion_encode(_ms32(s.t_ns, "AttitudeSample"), *q, *w, (0.0, 0.0, 0.0, 0.0))


def _unpack_attitude(msg, _src) -> AttitudeSample:
    q = (msg.q1, msg.q2, msg.q3, msg.q4)
    if not quat_norm_ok(q):
        raise _Invalid("attitude quaternion not of unit norm")
    return AttitudeSample(msg.time_boot_ms * 1_000_000, q,
                          _finite("rates", (msg.rollspeed, msg.pitchspeed, msg.yawspeed)))


def _pack_dgps(m: mav.MAVLink, s: DgpsSample):
    t_ms = _ms32(s.t_ns, "DgpsSample")
    a, b, c = (_int(f"DgpsSample.p_TD_T[{i}]", x, 1000.0, *_I32, saturate=False) for i, x in enumerate(s.p_TD_T))
    acc = _int("DgpsSample.accuracy_m", s.accuracy_m, 1000.0, *_U32, saturate=False)
    return m.gps_rtk_encode(t_ms, 0, t_ms // _GPS_WEEK_MS, t_ms % _GPS_WEEK_MS, 0, 0, s.nsats,
                            mav.RTK_BASELINE_COORDINATE_SYSTEM_NED, a, b, c, acc, 1)


def _unpack_dgps(msg, _src) -> DgpsSample:
    if msg.baseline_coords_type != mav.RTK_BASELINE_COORDINATE_SYSTEM_NED:
        raise _Invalid(f"baseline_coords_type {msg.baseline_coords_type} is not NED")
    return DgpsSample(msg.time_last_baseline_ms * 1_000_000,
                      (msg.baseline_a_mm / 1000.0, msg.baseline_b_mm / 1000.0, msg.baseline_c_mm / 1000.0),
                      msg.accuracy / 1000.0, msg.nsats)


def _check_fins(s: FinCommand) -> None:
    for name in ("delta_fwd_rad", "delta_aft_rad"):
        v = getattr(s, name)
        if not (math.isfinite(v) and abs(v) <= math.pi):
            raise ValueError(f"FinCommand.{name} = {v}: must be a finite angle in [-pi, pi] rad")


def _pack_fins(m: mav.MAVLink, s: FinCommand):
    _check_fins(s)
    controls = [s.delta_fwd_rad, s.delta_aft_rad] + [0.0] * 14
    flags = mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if s.lockstep else 0
    return m.hil_actuator_controls_encode(_usec(s.t_ns), controls, FIN_MODE_FLAGS[s.mode], flags)


def _unpack_fins(msg, _src) -> FinCommand:
    fwd, aft = msg.controls[0], msg.controls[1]
    if not all(math.isfinite(v) and abs(v) <= _PI_F32 for v in (fwd, aft)):
        raise _Invalid("fin angle not finite or beyond pi")
    if any(msg.controls[2:]):
        raise _Invalid("unused control channels are not zero")
    if msg.mode not in _FIN_MODE_OF_FLAGS:
        raise _Invalid(f"mode 0x{msg.mode:x} is not a fin mode")
    if msg.flags & ~mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP:
        raise _Invalid(f"unknown flags 0x{msg.flags:x}")
    return FinCommand(msg.time_usec * 1000, fwd, aft, _FIN_MODE_OF_FLAGS[msg.mode],
                      bool(msg.flags & mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP))


def _pack_heartbeat(m: mav.MAVLink, s: Heartbeat):
    comp = COMPONENTS_BY_ADDRESS.get((m.srcSystem, m.srcComponent))
    if comp is None or comp.name != s.component:
        raise ValueError(f"Heartbeat.component {s.component!r} does not match the encoder's address "
                         f"{m.srcSystem}/{m.srcComponent}")
    return m.heartbeat_encode(comp.mav_type, comp.autopilot, _HEARTBEAT_BASE_MODE,
                              _ms32(s.t_ns, "Heartbeat"), int(s.state))


def _unpack_heartbeat(msg, src: tuple[int, int]) -> Heartbeat:
    try:
        state = State(msg.system_status)
    except ValueError:
        raise _Invalid(f"system_status {msg.system_status} is not a bench state") from None
    return Heartbeat(msg.custom_mode * 1_000_000, COMPONENTS_BY_ADDRESS[src].name, state)


def _truth_fields(s: TruthSample) -> tuple:
    """Checked wire values of a truth sample: (time_usec, q, omega, x, y, z, v, f, tas, ias)."""
    q = _f32("TruthSample.q_TD", _quat("TruthSample.q_TD", s.q_TD))
    w = _f32("TruthSample.omega_D", s.omega_D)
    x, y, z = (_int(f"TruthSample.p_TD_T[{i}]", p, 1000.0, *_I32, saturate=False) for i, p in enumerate(s.p_TD_T))
    v = [_int("TruthSample.v_TD_T", c, 100.0, *_I16, saturate=True) for c in s.v_TD_T]
    f = [_int("TruthSample.f_D", c, 1000.0 / G0_MPS2, *_I16, saturate=True) for c in s.f_D]
    tas = _int("TruthSample.tas_mps", s.tas_mps, 100.0, *_U16, saturate=True)
    ias = _int("TruthSample.ias_mps", s.ias_mps, 100.0, *_U16, saturate=True)
    return _usec(s.t_ns), q, w, x, y, z, v, f, tas, ias


def _pack_truth(m: mav.MAVLink, s: TruthSample):
    t, q, w, x, y, z, v, f, tas, ias = _truth_fields(s)
    return m.hil_state_quaternion_encode(t, q, *w, x, y, -z, *v, ias, tas, *f)


def _unpack_truth(msg, _src) -> TruthSample:
    q = tuple(msg.attitude_quaternion)
    if not quat_norm_ok(q):
        raise _Invalid("truth quaternion not of unit norm")
    mg = G0_MPS2 / 1000.0
    return TruthSample(
        msg.time_usec * 1000, q, _finite("rates", (msg.rollspeed, msg.pitchspeed, msg.yawspeed)),
        (msg.lat / 1000.0, msg.lon / 1000.0, -msg.alt / 1000.0),
        (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
        (msg.xacc * mg, msg.yacc * mg, msg.zacc * mg),
        msg.true_airspeed / 100.0, msg.ind_airspeed / 100.0)


# TIMESYNC carries the lockstep marker: ts1 the plant's sim time (ns), tc1 the sensor frames sent
# so far, negated on the final step (a count is never negative, so the sign is free to use).
def _pack_step(m: mav.MAVLink, s: StepMarker):
    return m.timesync_encode(-s.frames_sent - 1 if s.final else s.frames_sent, s.t_ns)


def _unpack_step(msg, _src) -> StepMarker:
    if msg.ts1 < 0:
        raise _Invalid(f"step time {msg.ts1} < 0")
    final = msg.tc1 < 0
    return StepMarker(msg.ts1, -msg.tc1 - 1 if final else msg.tc1, final)


@dataclass(frozen=True)
class _Codec:
    stream: Stream
    msg_id: int
    msg_cls: type
    sample_type: type
    senders: frozenset[tuple[int, int]]
    signed: bool
    pack: Callable
    unpack: Callable


_CODECS: dict[Stream, _Codec] = {c.stream: c for c in (
    _Codec(Stream.IMU, mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLink_highres_imu_message, ImuSample,
           frozenset({PLANT.address}), False, _pack_imu, _unpack_imu),
    _Codec(Stream.ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mav.MAVLink_attitude_quaternion_message,
           AttitudeSample, frozenset({PLANT.address}), False, _pack_attitude, _unpack_attitude),
    _Codec(Stream.DGPS, mav.MAVLINK_MSG_ID_GPS_RTK, mav.MAVLink_gps_rtk_message, DgpsSample,
           frozenset({PLANT.address}), False, _pack_dgps, _unpack_dgps),
    _Codec(Stream.FINS, mav.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, mav.MAVLink_hil_actuator_controls_message,
           FinCommand, frozenset({CONTROLLER.address}), True, _pack_fins, _unpack_fins),
    _Codec(Stream.HEARTBEAT, mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLink_heartbeat_message, Heartbeat,
           frozenset(c.address for c in COMPONENTS.values()), False, _pack_heartbeat, _unpack_heartbeat),
    _Codec(Stream.TRUTH, mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mav.MAVLink_hil_state_quaternion_message,
           TruthSample, frozenset({PLANT.address}), False, _pack_truth, _unpack_truth),
    _Codec(Stream.STEP, mav.MAVLINK_MSG_ID_TIMESYNC, mav.MAVLink_timesync_message, StepMarker,
           frozenset({PLANT.address}), False, _pack_step, _unpack_step),
)}
_CODEC_OF_TYPE: dict[type, _Codec] = {c.sample_type: c for c in _CODECS.values()}


def stream_of(sample: Sample) -> Stream:
    """The stream a sample travels on."""
    try:
        return _CODEC_OF_TYPE[type(sample)].stream
    except KeyError:
        raise TypeError(f"not a bench sample: {type(sample).__name__}") from None


# --- encoder ----------------------------------------------------------------------------------------

class Encoder:
    """Pack samples into MAVLink 2 frames on behalf of one component.

    Parameters
    ----------
    component : Component
        The sender; its address goes into every frame.
    key : SigningKey, optional
        When given, every frame is signed with it. Required to encode :class:`FinCommand` (the
        stream that must be signed).
    link_id : int, optional
        MAVLink signing link id (0..255) for every stream of this encoder; default: the stream's
        own, :data:`LINK_IDS`.
    signing_timestamp : int, optional
        First signing timestamp of each stream (10 us units since 2015-01-01); default: the wall
        clock when the stream's first frame is packed.
    """

    def __init__(self, component: Component, *, key: SigningKey | None = None, link_id: int | None = None,
                 signing_timestamp: int | None = None):
        self.component = component
        self._key = key
        self._link_id = link_id
        self._signing_timestamp = signing_timestamp
        self._mavs: dict[Stream, mav.MAVLink] = {}

    def _mav(self, codec: _Codec) -> mav.MAVLink:
        m = self._mavs.get(codec.stream)
        if m is None:
            if codec.signed and self._key is None:
                raise ValueError(f"{codec.stream.name} frames are signed: give the Encoder a SigningKey")
            m = mav.MAVLink(None, srcSystem=self.component.system_id, srcComponent=self.component.component_id)
            if self._key is not None:
                link_id = LINK_IDS[codec.stream] if self._link_id is None else self._link_id
                configure_sender(m, self._key, link_id=link_id, timestamp=self._signing_timestamp)
            self._mavs[codec.stream] = m
        return m

    def next_seq(self, stream: Stream) -> int:
        """The header seq the next frame of ``stream`` will carry (0..255)."""
        m = self._mavs.get(stream)
        return 0 if m is None else m.seq

    def encode(self, sample: Sample) -> bytes:
        """One complete MAVLink 2 frame for ``sample``.

        Raises
        ------
        TypeError
            ``sample`` is not a bench sample.
        ValueError
            A value cannot be represented (non-finite, out of range, not a unit quaternion).
        """
        codec = _CODEC_OF_TYPE.get(type(sample))
        if codec is None:
            raise TypeError(f"not a bench sample: {type(sample).__name__}")
        m = self._mav(codec)
        frame = codec.pack(m, sample).pack(m)
        m.seq = (m.seq + 1) % 256  # what MAVLink.send does after packing
        return frame


def msg_id_of(stream: Stream) -> int:
    """The MAVLink message id ``stream`` travels as (the mapping's one definition)."""
    return _CODECS[stream].msg_id


def quantize(sample: Sample) -> Sample:
    """The sample as the receiver will see it: ``decode(encode(sample))`` without transport.

    The in-process batch mode applies this to what it hands from plant to controller, so that a
    lockstep run over the wire and an in-process run see bit-identical values. Sensor samples, fin
    commands and truth take a direct path (:func:`_quantize_imu` and siblings) that computes the
    same result with the same errors ~20 times faster; the rest goes through
    :func:`quantize_reference`. ``tests/test_quantize_fast.py`` holds the two equal.
    """
    fast = _QUANTIZE_FAST.get(type(sample))
    return quantize_reference(sample) if fast is None else fast(sample)


def quantize_reference(sample: Sample) -> Sample:
    """``decode(encode(sample))`` through a complete pymavlink frame: the definition of :func:`quantize`."""
    codec = _CODEC_OF_TYPE.get(type(sample))
    if codec is None:
        raise TypeError(f"not a bench sample: {type(sample).__name__}")
    src = COMPONENTS[sample.component].address if isinstance(sample, Heartbeat) else (0, 0)
    m = _QUANTIZE_CODECS.get(src)
    if m is None:  # one MAVLink object per source: building one costs more than the round trip
        m = _QUANTIZE_CODECS[src] = mav.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return codec.unpack(m.decode(bytearray(codec.pack(m, sample).pack(m))), src)


_QUANTIZE_CODECS: dict[tuple[int, int], mav.MAVLink] = {}

# The direct path. A frame changes nothing but the packed fields: the header, the CRC and the
# trailing-zero truncation are undone by the decoder. So each function below runs the pack-side
# checks of its ``_pack_*``, packs the payload with the message's own struct (same field order, so
# the float32 rounding and any struct.error are those of the wire) and unpacks it again, then
# applies the checks of its ``_unpack_*`` that can fail on a payload this encoder produced (the
# quaternion norm of the float32 values; finiteness cannot fail: |v| <= FLT_MAX stays finite).
_IMU_STRUCT = mav.MAVLink_highres_imu_message.unpacker
_ATTITUDE_STRUCT = mav.MAVLink_attitude_quaternion_message.unpacker
_FINS_STRUCT = mav.MAVLink_hil_actuator_controls_message.unpacker
_TRUTH_STRUCT = mav.MAVLink_hil_state_quaternion_message.unpacker
_ZEROS_F32 = (0.0,) * 14
_F32_PAIR = struct.Struct("<2f")
_U64_END = 1 << 64


#: A sample from field values already in its normal form (int ``t_ns``, tuples of Python floats,
#: float scalars, enum members): what its ``__post_init__`` would leave unchanged.
_normal = from_normal


def _quantize_imu(s: ImuSample) -> ImuSample:
    f = _f32("ImuSample.f_D", s.f_D)
    w = _f32("ImuSample.omega_D", s.omega_D)
    v = _IMU_STRUCT.unpack(_IMU_STRUCT.pack(_usec(s.t_ns), *f, *w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                            IMU_FIELDS_UPDATED, 0))
    return _normal(ImuSample, t_ns=v[0] * 1000, f_D=v[1:4], omega_D=v[4:7])


def _quantize_attitude(s: AttitudeSample) -> AttitudeSample:
    q = _f32("AttitudeSample.q_TD", _quat("AttitudeSample.q_TD", s.q_TD))
    w = _f32("AttitudeSample.omega_D", s.omega_D)
    v = _ATTITUDE_STRUCT.unpack(_ATTITUDE_STRUCT.pack(_ms32(s.t_ns, "AttitudeSample"), *q, *w, 0.0, 0.0, 0.0, 0.0))
    q = v[1:5]
    if not quat_norm_ok(q):
        raise _Invalid("attitude quaternion not of unit norm")
    return _normal(AttitudeSample, t_ns=v[0] * 1_000_000, q_TD=q, omega_D=v[5:8])


def _quantize_dgps(s: DgpsSample) -> DgpsSample:
    # integers only: the checks of _pack_dgps are exactly the wire ranges (int32, uint32; wn and
    # tow of a uint32 ms time always fit), so packing them could neither fail nor change them
    t_ms = _ms32(s.t_ns, "DgpsSample")
    a, b, c = (_int(f"DgpsSample.p_TD_T[{i}]", x, 1000.0, *_I32, saturate=False) for i, x in enumerate(s.p_TD_T))
    acc = _int("DgpsSample.accuracy_m", s.accuracy_m, 1000.0, *_U32, saturate=False)
    return _normal(DgpsSample, t_ns=t_ms * 1_000_000, p_TD_T=(a / 1000.0, b / 1000.0, c / 1000.0),
                   accuracy_m=acc / 1000.0, nsats=s.nsats)


def _quantize_fins(s: FinCommand) -> FinCommand:
    fwd, aft, usec = s.delta_fwd_rad, s.delta_aft_rad, s.t_ns // 1000
    if not (abs(fwd) <= math.pi and abs(aft) <= math.pi and 0 <= usec < _U64_END
            and (type(s.mode) is FinMode or s.mode in FIN_MODE_FLAGS)):
        return _quantize_fins_checked(s)  # raises what the wire raises, or packs it all
    # the two angles through the message's float32 fields: the same rounding as its whole struct;
    # |float32(delta)| <= float32(pi) follows from |delta| <= pi (rounding is monotonic); the time,
    # mode and flags fit their fields and come back as sent
    fwd, aft = _F32_PAIR.unpack(_F32_PAIR.pack(fwd, aft))
    return _normal(FinCommand, t_ns=usec * 1000, delta_fwd_rad=fwd, delta_aft_rad=aft, mode=s.mode,
                   lockstep=s.lockstep)


def _quantize_fins_checked(s: FinCommand) -> FinCommand:
    _check_fins(s)
    flags = mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if s.lockstep else 0
    v = _FINS_STRUCT.unpack(_FINS_STRUCT.pack(_usec(s.t_ns), flags, s.delta_fwd_rad, s.delta_aft_rad,
                                              *_ZEROS_F32, FIN_MODE_FLAGS[s.mode]))
    return _normal(FinCommand, t_ns=v[0] * 1000, delta_fwd_rad=v[2], delta_aft_rad=v[3], mode=s.mode,
                   lockstep=s.lockstep)


def _quantize_truth(s: TruthSample) -> TruthSample:
    t, q, w, x, y, z, v, f, tas, ias = _truth_fields(s)
    u = _TRUTH_STRUCT.unpack(_TRUTH_STRUCT.pack(t, *q, *w, x, y, -z, *v, ias, tas, *f))
    q = u[1:5]
    if not quat_norm_ok(q):
        raise _Invalid("truth quaternion not of unit norm")
    mg = G0_MPS2 / 1000.0
    return TruthSample(u[0] * 1000, q, u[5:8], (u[8] / 1000.0, u[9] / 1000.0, -u[10] / 1000.0),
                       (u[11] / 100.0, u[12] / 100.0, u[13] / 100.0), (u[16] * mg, u[17] * mg, u[18] * mg),
                       u[15] / 100.0, u[14] / 100.0)


_QUANTIZE_FAST: dict[type, Callable] = {
    ImuSample: _quantize_imu, AttitudeSample: _quantize_attitude, DgpsSample: _quantize_dgps,
    FinCommand: _quantize_fins, TruthSample: _quantize_truth,
}


# --- decoder ----------------------------------------------------------------------------------------

@dataclass
class DecodeStats(SequenceStats):
    """Counters of a :class:`Decoder`.

    Rejections (each frame counts once, at the first check it fails, in this order):
    ``not_mavlink2`` (empty, or first byte not 0xFD; MAVLink 1 included), ``truncated`` (shorter than
    its header says), ``bad_length`` (longer than its header says, e.g. two frames concatenated;
    or a payload length of 0 or beyond the message's size), ``bad_flags`` (unknown incompat
    flags), ``unexpected_msgid`` (not a message of this stream), ``bad_crc``, ``unexpected_source``
    (sender address not allowed on this stream), ``unsigned`` (no signature where one is required),
    ``replayed`` (genuine signature, timestamp not newer than the stream's last, or a new stream
    more than 60 s old), ``bad_signature`` (wrong key or altered signed frame), ``unpack_error``,
    ``invalid_value`` (decoded values not a valid sample), ``implausible_timestamp`` (sample time
    more than ``max_ahead_ns`` after the receiver's clock; only a decoder given a clock checks it).
    Then, from sequence tracking of accepted frames: ``duplicate`` and ``late`` (dropped when the
    decoder drops stale frames), ``lost`` (gaps, not a rejection), ``restarts``, ``in_order``.
    ``accepted`` counts samples returned.
    """

    accepted: int = 0
    not_mavlink2: int = 0
    truncated: int = 0
    bad_length: int = 0
    bad_flags: int = 0
    unexpected_msgid: int = 0
    bad_crc: int = 0
    unexpected_source: int = 0
    unsigned: int = 0
    replayed: int = 0
    bad_signature: int = 0
    unpack_error: int = 0
    invalid_value: int = 0
    implausible_timestamp: int = 0

    MALFORMED = ("not_mavlink2", "truncated", "bad_length", "bad_flags", "unexpected_msgid", "bad_crc",
                 "unpack_error", "invalid_value")
    SECURITY = ("unexpected_source", "unsigned", "replayed", "bad_signature")

    @property
    def malformed(self) -> int:
        """Frames dropped as corrupt or not of this stream."""
        return sum(getattr(self, k) for k in self.MALFORMED)

    @property
    def rejected_security(self) -> int:
        """Frames dropped for failing source or signature checks (``rejected_commands``)."""
        return sum(getattr(self, k) for k in self.SECURITY)

    @property
    def untrusted(self) -> int:
        """Frames dropped though well formed: :attr:`rejected_security` plus ``implausible_timestamp``
        (authentic perhaps, but not to be acted on)."""
        return self.rejected_security + self.implausible_timestamp

    @property
    def rejected(self) -> int:
        """Every frame rejected, whatever the reason (stale frames dropped by tracking not included)."""
        return self.malformed + self.untrusted

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class FrameInfo:
    """Header facts of the last accepted frame."""

    msg_id: int
    seq: int
    system_id: int
    component_id: int
    signed: bool
    link_id: int | None


class Decoder:
    """Check and decode frames of one or more streams; nothing malformed or unauthenticated passes.

    Parameters
    ----------
    streams : Stream or iterable of Stream
        Streams this decoder accepts; any other message id is ``unexpected_msgid``.
    key : SigningKey, optional
        When given, every frame must carry a valid signature under it. Mandatory when
        :attr:`Stream.FINS` is among ``streams``.
    period_ns : int, optional
        Nominal period of the stream(s), for exact loss counting (:mod:`link.sequence`).
    senders : iterable of (system_id, component_id), optional
        Allowed source addresses; default: the streams' own senders.
    drop_stale : bool
        Drop (return None for) duplicates and frames older than the last accepted one of their
        sender. With signing, the signature's replay check already rejects both.
    signing_timestamp : int, optional
        Receiver clock for the new-stream rule (default: wall clock now).
    now_ns : callable () -> int or None, optional
        The receiver's clock, ns of bench time (the sample times' base), read once per decoded
        frame. A frame stamped more than ``max_ahead_ns`` after it is ``implausible_timestamp``;
        None (no clock, or the callable returning None: the receiver's clock is not known yet)
        checks nothing.
    max_ahead_ns : int
        The bound, ns (>= 0; default :data:`MAX_AHEAD_NS`).
    unverified : bool
        Without ``key``, decode signed streams (fin commands) too, their signatures unchecked: for
        a recorder that does not hold the sender's key and says so (``telemetry.recorder``).

    Notes
    -----
    Each Zenoh payload must hold exactly one frame. ``decode`` never raises on bad input bytes.
    A decoder keeps per-sender state and is not thread-safe: use one per subscriber.
    A forged frame cannot spoil the replay state: pymavlink records a stream's timestamp before it
    checks the hash, so the decoder puts the previous value back when a signature fails (otherwise
    one forged frame with a huge timestamp would lock the genuine sender out). For the same reason
    a frame rejected as ``implausible_timestamp`` leaves the replay state and the receiver's
    signing timestamp as they were.
    """

    def __init__(self, streams: Stream | Iterable[Stream], *, key: SigningKey | None = None,
                 period_ns: int | None = None, senders: Iterable[tuple[int, int]] | None = None,
                 drop_stale: bool = True, signing_timestamp: int | None = None,
                 now_ns: Callable[[], int | None] | None = None, max_ahead_ns: int = MAX_AHEAD_NS,
                 unverified: bool = False):
        streams = (streams,) if isinstance(streams, Stream) else tuple(streams)
        if not streams:
            raise ValueError("a Decoder needs at least one stream")
        self._codecs = {_CODECS[s].msg_id: _CODECS[s] for s in streams}
        if key is None and not unverified and any(c.signed for c in self._codecs.values()):
            raise ValueError("decoding signed commands requires the SigningKey: without one pymavlink "
                             "would accept signed frames unchecked")
        self._senders = None if senders is None else frozenset(tuple(a) for a in senders)
        self._mav = mav.MAVLink(None)
        self._key = key
        self._checker = None
        if key is not None:
            configure_receiver(self._mav, key, timestamp=signing_timestamp)
            self._checker = SignatureChecker(key)
        if type(max_ahead_ns) is not int or max_ahead_ns < 0:
            raise ValueError(f"max_ahead_ns must be an int >= 0 (ns), got {max_ahead_ns!r}")
        self._now_ns = now_ns
        self._max_ahead_ns = max_ahead_ns
        self._period_ns = period_ns
        self._drop_stale = drop_stale
        self._trackers: dict[tuple[int, int], SequenceTracker] = {}
        self.stats = DecodeStats()
        self.last_frame: FrameInfo | None = None

    @property
    def max_ahead_ns(self) -> int:
        """How far ahead of the receiver's clock a frame may be stamped, ns."""
        return self._max_ahead_ns

    def decode(self, buf: bytes | bytearray | memoryview) -> Sample | None:
        """The sample in ``buf``, or None when the frame is rejected (and counted in :attr:`stats`)."""
        buf = bytes(buf)
        reason, result = self._check(buf)
        if reason is not None:
            setattr(self.stats, reason, getattr(self.stats, reason) + 1)
            return None
        return result

    def _check(self, buf: bytes):
        n = len(buf)
        if n == 0 or buf[0] != mav.PROTOCOL_MARKER_V2:
            return "not_mavlink2", None
        if n < mav.HEADER_LEN_V2 + 2:
            return "truncated", None
        mlen, incompat = buf[1], buf[2]
        if incompat & ~mav.MAVLINK_IFLAG_SIGNED:
            return "bad_flags", None
        signed = bool(incompat & mav.MAVLINK_IFLAG_SIGNED)
        expected = mav.HEADER_LEN_V2 + mlen + 2 + (mav.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
        if n < expected:
            return "truncated", None
        if n > expected:
            return "bad_length", None
        msg_id = buf[7] | (buf[8] << 8) | (buf[9] << 16)
        codec = self._codecs.get(msg_id)
        if codec is None:
            return "unexpected_msgid", None
        if mlen == 0 or mlen > codec.msg_cls.unpacker.size:
            return "bad_length", None
        end = mav.HEADER_LEN_V2 + mlen
        crc = mav.x25crc(buf[1:end])
        crc.accumulate(bytes((codec.msg_cls.crc_extra,)))
        if crc.crc != buf[end] | (buf[end + 1] << 8):
            return "bad_crc", None
        src = (buf[5], buf[6])
        if src not in (self._senders if self._senders is not None else codec.senders):
            return "unexpected_source", None
        if self._key is not None and not signed:
            return "unsigned", None
        replay_state = self._replay_state(buf, src) if self._key is not None else None
        msg, reason = self._unpack_signed(buf, src, replay_state) if self._key is not None else self._unpack(buf)
        if reason is not None:
            return reason, None
        try:
            sample = codec.unpack(msg, src)
        except (_Invalid, ValueError, TypeError):
            return "invalid_value", None
        if self._now_ns is not None:
            now = self._now_ns()
            if now is not None and sample.t_ns > now + self._max_ahead_ns:
                if replay_state is not None:  # nothing of the frame is adopted (class notes)
                    self._restore(replay_state)
                return "implausible_timestamp", None
        tracker = self._trackers.get(src)
        if tracker is None:
            tracker = self._trackers[src] = SequenceTracker(self._period_ns, stats=self.stats)
        verdict = tracker.observe(buf[4], sample.t_ns)
        if verdict is not Verdict.NEW and self._drop_stale:
            return None, None
        self.stats.accepted += 1
        self.last_frame = FrameInfo(msg_id, buf[4], src[0], src[1], msg.get_signed(), msg.get_link_id())
        return None, sample

    def _unpack(self, buf: bytes):
        try:
            return self._mav.decode(bytearray(buf)), None
        except (mav.MAVError, struct.error, ValueError, TypeError, IndexError):
            return None, "unpack_error"

    def _replay_state(self, buf: bytes, src: tuple[int, int]) -> tuple:
        """What checking ``buf``'s signature may change: (stream key, its timestamp or None, the
        receiver's signing timestamp)."""
        signing = self._mav.signing
        stream_key = (buf[-13], src[0], src[1])
        return stream_key, signing.stream_timestamps.get(stream_key), signing.timestamp

    def _restore(self, state: tuple) -> None:
        signing = self._mav.signing
        stream_key, previous, timestamp = state
        if previous is None:
            signing.stream_timestamps.pop(stream_key, None)
        else:
            signing.stream_timestamps[stream_key] = previous
        signing.timestamp = timestamp

    def _unpack_signed(self, buf: bytes, src: tuple[int, int], state: tuple):
        signing = self._mav.signing
        bad_before = signing.badsig_count
        msg, reason = self._unpack(buf)
        if reason is None:
            return msg, None
        if signing.badsig_count == bad_before:
            return None, reason
        # restore the replay state a forged frame may have advanced (see class notes)
        self._restore(state)
        return None, ("replayed" if self._checker.authentic(buf, *src) else "bad_signature")
