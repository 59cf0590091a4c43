"""Plain sample types exchanged between the bench's processes.

These are the SI-unit values that :mod:`link.messages` maps onto MAVLink 2 frames. They are frozen
and hashable (vectors are stored as tuples of floats), so two samples compare equal exactly when
their values are equal, which is what the lockstep-equals-in-process check relies on.

Frames and conventions (docs/design.md, "Frames and naming"):

* ``T``: tanker axes, origin at the tanker CG, X forward, Y right, Z down.
* ``D``: drogue body axes, X forward along its axis, Y starboard, Z down.
* ``q_TD``: unit quaternion ``(w, x, y, z)``, Hamilton convention, scalar first, rotating drogue body
  vectors into tanker axes (``v_T = q_TD * v_D * conj(q_TD)``). This is MAVLink's own attitude
  convention (body to NED) with the tanker axes standing in for NED.
* ``t_ns``: the sample's measurement time in integer nanoseconds on the bench clock (sim time in
  lockstep and batch modes, monotonic time since the run epoch in realtime mode), never negative.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _vec(name: str, value, n: int) -> tuple[float, ...]:
    try:
        # tolist() turns an array into Python floats in one call; map(float) is the cheapest way
        # to make every element a float (this runs for every vector of every sample)
        out = tuple(map(float, value.tolist() if hasattr(value, "tolist") else value))
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a sequence of {n} floats, got {value!r}") from None
    if len(out) != n:
        raise ValueError(f"{name} must have {n} components, got {len(out)}")
    return out


def _time(name: str, value) -> int:
    if type(value) is int and value >= 0:  # the common case, first (every sample passes here)
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            value = value.__index__()  # numpy integers
        except AttributeError:
            raise TypeError(f"{name} must be an integer number of nanoseconds, got {value!r}") from None
    if value < 0:
        raise ValueError(f"{name} must be >= 0 ns, got {value}")
    return int(value)


def from_normal(cls, **fields):
    """A sample of ``cls`` from field values already in the normal form its ``__post_init__``
    produces (int ``t_ns`` >= 0, tuples of Python floats of the right lengths, float scalars,
    enum members, bools), which it would leave unchanged; built without running it.

    Only for producers whose values are normal by construction: the sensor channels
    (:mod:`plant.sensors.channels`: schedule instants and ``tolist()`` of their float64 outputs),
    :func:`link.messages.quantize` (values fresh from ``struct.unpack``) and the controller side's
    fin commands (:class:`flight_controller.runner.ControllerSide`: a checked int stamp, floats,
    an enum member). Anything else, above all whatever arrives from a config or the wire, goes
    through the class's constructor, which checks and converts. Skipping ``__post_init__`` saves
    ~1.3 us of a ~1.7 us construction, for every sample of every step.
    """
    sample = object.__new__(cls)
    sample.__dict__.update(fields)
    return sample


def _fix(obj, vectors: tuple[tuple[str, int], ...] = ()) -> None:
    """Normalise fields of a frozen dataclass in place: t_ns to int, vectors (name, length) to float
    tuples. Writes the instance dict directly: what ``object.__setattr__`` does for these classes."""
    d = obj.__dict__
    d["t_ns"] = _time("t_ns", d["t_ns"])
    for name, n in vectors:
        d[name] = _vec(name, d[name], n)


@dataclass(frozen=True)
class Component:
    """A bench process as MAVLink sees it.

    Attributes
    ----------
    name : str
        Short name, also the last chunk of its heartbeat key (``<prefix>/heartbeat/<name>``).
    system_id, component_id : int
        MAVLink source address of every frame the process sends.
    mav_type, autopilot : int
        HEARTBEAT ``type`` and ``autopilot`` fields (MAV_TYPE, MAV_AUTOPILOT).
    """

    name: str
    system_id: int
    component_id: int
    mav_type: int
    autopilot: int

    @property
    def address(self) -> tuple[int, int]:
        """``(system_id, component_id)``."""
        return (self.system_id, self.component_id)


#: The plant (physics and emulated sensors): system 1, component 1 (MAV_COMP_ID_AUTOPILOT1),
#: since from the controller's side it is the vehicle that owns the sensors.
PLANT = Component("plant", 1, mav.MAV_COMP_ID_AUTOPILOT1, mav.MAV_TYPE_GENERIC, mav.MAV_AUTOPILOT_INVALID)
#: The flight controller: system 1, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER).
CONTROLLER = Component("controller", 1, mav.MAV_COMP_ID_ONBOARD_COMPUTER, mav.MAV_TYPE_GENERIC,
                       mav.MAV_AUTOPILOT_GENERIC)
#: The telemetry recorder: system 1, component 155 (MAV_COMP_ID_LOG).
RECORDER = Component("recorder", 1, mav.MAV_COMP_ID_LOG, mav.MAV_TYPE_LOG, mav.MAV_AUTOPILOT_INVALID)

COMPONENTS: dict[str, Component] = {c.name: c for c in (PLANT, CONTROLLER, RECORDER)}
COMPONENTS_BY_ADDRESS: dict[tuple[int, int], Component] = {c.address: c for c in COMPONENTS.values()}


class FinMode(enum.IntEnum):
    """What the controller is doing with the fins (HIL_ACTUATOR_CONTROLS ``mode``)."""

    PASSIVE = 0   #: no control (``--no-control``); angles are the fixed trim the controller holds
    ACTIVE = 1    #: closed-loop LQR
    FAILSAFE = 2  #: watchdog tripped on stale or invalid input; angles are the failsafe setting


class State(enum.IntEnum):
    """Process state carried in HEARTBEAT ``system_status`` (a subset of MAV_STATE)."""

    BOOT = mav.MAV_STATE_BOOT
    STANDBY = mav.MAV_STATE_STANDBY
    ACTIVE = mav.MAV_STATE_ACTIVE
    CRITICAL = mav.MAV_STATE_CRITICAL  #: running in failsafe
    POWEROFF = mav.MAV_STATE_POWEROFF  #: shutting down


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading (HIGHRES_IMU).

    Attributes
    ----------
    t_ns : int
        Measurement time, ns.
    f_D : tuple of 3 float
        Specific force (acceleration minus gravity) in drogue body axes, m/s^2.
    omega_D : tuple of 3 float
        Angular rate of the drogue relative to inertial space, drogue body axes, rad/s.
    """

    t_ns: int
    f_D: Vec3
    omega_D: Vec3

    def __post_init__(self):
        _fix(self, (("f_D", 3), ("omega_D", 3)))


@dataclass(frozen=True)
class AttitudeSample:
    """One AHRS output (ATTITUDE_QUATERNION).

    Attributes
    ----------
    t_ns : int
        Measurement time, ns.
    q_TD : tuple of 4 float
        Attitude, drogue body to tanker axes, ``(w, x, y, z)``, unit norm.
    omega_D : tuple of 3 float
        Body rates (roll, pitch, yaw speed) in drogue body axes, rad/s.
    """

    t_ns: int
    q_TD: Quat
    omega_D: Vec3

    def __post_init__(self):
        _fix(self, (("q_TD", 4), ("omega_D", 3)))


@dataclass(frozen=True)
class DgpsSample:
    """One differential-GPS baseline from the tanker antenna to the drogue (GPS_RTK).

    Attributes
    ----------
    t_ns : int
        Measurement time of the baseline (not its publication time), ns.
    p_TD_T : tuple of 3 float
        Drogue position relative to the tanker reference, tanker axes, m.
    accuracy_m : float
        1-sigma accuracy estimate per axis, m (0 when unknown).
    nsats : int
        Satellites used in the solution, 0..255.
    """

    t_ns: int
    p_TD_T: Vec3
    accuracy_m: float = 0.0
    nsats: int = 0

    def __post_init__(self):
        _fix(self, (("p_TD_T", 3),))
        d = self.__dict__  # frozen: write where object.__setattr__ would (as _fix does)
        d["accuracy_m"] = float(d["accuracy_m"])
        if not 0 <= int(d["nsats"]) <= 255:
            raise ValueError(f"nsats must be in 0..255, got {d['nsats']}")
        d["nsats"] = int(d["nsats"])


@dataclass(frozen=True)
class FinCommand:
    """A fin servo command (HIL_ACTUATOR_CONTROLS), always sent MAVLink-2-signed.

    Attributes
    ----------
    t_ns : int
        Controller time of the sensor data the command was computed from (in lockstep: the step
        the command is for), ns.
    delta_fwd_rad, delta_aft_rad : float
        Commanded shaft angle of the forward and aft strake fins, rad, in [-pi, pi].
    mode : FinMode
        Controller mode.
    lockstep : bool
        The sender runs in lockstep (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP).
    """

    t_ns: int
    delta_fwd_rad: float
    delta_aft_rad: float
    mode: FinMode = FinMode.ACTIVE
    lockstep: bool = False

    def __post_init__(self):
        _fix(self)
        # frozen: write where object.__setattr__ would (as _fix does; one command every tick)
        d = self.__dict__
        d["delta_fwd_rad"] = float(d["delta_fwd_rad"])
        d["delta_aft_rad"] = float(d["delta_aft_rad"])
        d["mode"] = FinMode(d["mode"])
        d["lockstep"] = bool(d["lockstep"])


@dataclass(frozen=True)
class TruthSample:
    """The drogue's true state, for telemetry (HIL_STATE_QUATERNION).

    Attributes
    ----------
    t_ns : int
        Sim time, ns.
    q_TD : tuple of 4 float
        Attitude, drogue body to tanker axes, ``(w, x, y, z)``.
    omega_D : tuple of 3 float
        Body rates, drogue body axes, rad/s.
    p_TD_T : tuple of 3 float
        Drogue CG relative to the tanker CG, tanker axes, m.
    v_TD_T : tuple of 3 float
        Time derivative of ``p_TD_T``, tanker axes, m/s.
    f_D : tuple of 3 float
        Specific force at the CG, drogue body axes, m/s^2.
    tas_mps, ias_mps : float
        True and indicated airspeed of the drogue, m/s (``ias_mps`` 0 when not computed).
    """

    t_ns: int
    q_TD: Quat
    omega_D: Vec3
    p_TD_T: Vec3
    v_TD_T: Vec3
    f_D: Vec3
    tas_mps: float = 0.0
    ias_mps: float = 0.0

    def __post_init__(self):
        _fix(self, (("q_TD", 4), ("omega_D", 3), ("p_TD_T", 3), ("v_TD_T", 3), ("f_D", 3)))
        object.__setattr__(self, "tas_mps", float(self.tas_mps))
        object.__setattr__(self, "ias_mps", float(self.ias_mps))


@dataclass(frozen=True)
class Heartbeat:
    """Liveness of one process (HEARTBEAT).

    Attributes
    ----------
    t_ns : int
        Sender's bench time at sending, ns (carried with 1 ms resolution, so that liveness can be
        judged in sim time under lockstep).
    component : str
        Sender's :class:`Component` name (taken from the frame's source address on decode).
    state : State
        Process state.
    """

    t_ns: int
    component: str
    state: State = State.ACTIVE

    def __post_init__(self):
        _fix(self)
        if self.component not in COMPONENTS:
            raise ValueError(f"unknown component {self.component!r}; known: {sorted(COMPONENTS)}")
        object.__setattr__(self, "state", State(self.state))


@dataclass(frozen=True)
class StepMarker:
    """End of one lockstep step on the plant's side (TIMESYNC, plant -> controller).

    Attributes
    ----------
    t_ns : int
        Sim time the plant has reached, ns; the controller's command for this instant is what the
        plant waits for next.
    frames_sent : int
        Sensor frames the plant has published since the run began (all sensor streams together):
        the controller ticks once it has received that many, so it never ticks on a partial step.
    final : bool
        The run ends at ``t_ns``: no command is awaited.
    """

    t_ns: int
    frames_sent: int
    final: bool = False

    def __post_init__(self):
        _fix(self)
        if isinstance(self.frames_sent, bool) or int(self.frames_sent) < 0:
            raise ValueError(f"frames_sent must be a count >= 0, got {self.frames_sent!r}")
        object.__setattr__(self, "frames_sent", int(self.frames_sent))
        object.__setattr__(self, "final", bool(self.final))


Sample = ImuSample | AttitudeSample | DgpsSample | FinCommand | TruthSample | Heartbeat | StepMarker


def quat_norm_ok(q: Quat, tol: float = 1e-3) -> bool:
    """True when ``q`` is finite and of unit norm within ``tol``."""
    n = math.sqrt(sum([c * c for c in q]))  # a list: faster than a generator, same sum
    return math.isfinite(n) and abs(n - 1.0) <= tol
