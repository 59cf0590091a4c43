"""The drogue's sensor suite: called every plant step, hands out the samples that are due."""

from __future__ import annotations

import heapq
import math
import operator
from dataclasses import dataclass

import numpy as np

from link.samples import AttitudeSample, DgpsSample, ImuSample

from ..faults import ImuFault
from . import kernels
from .channels import AhrsChannel, Channel, DgpsChannel, ImuChannel
from .params import G0_MPS2, SensorParams

_NEVER = 2**63 - 1
_QUAT_NORM_TOL = 1e-6


def _vector(name: str, value, n: int) -> np.ndarray:
    try:
        out = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"SensorTruth.{name} must be {n} numbers, got {value!r}") from None
    if out.shape != (n,):
        raise ValueError(f"SensorTruth.{name} must have shape ({n},), got {out.shape}")
    if not math.isfinite(sum(out.tolist())):  # NaN and inf propagate; faster than np.isfinite here
        raise ValueError(f"SensorTruth.{name} must be finite, got {out.tolist()}")
    return out


@dataclass(frozen=True, eq=False)
class SensorTruth:
    """What the sensors measure, at one instant (tanker axes = inertial; frames in docs/design.md).

    Attributes
    ----------
    p_TD_T : ndarray (3,)
        Drogue CG relative to the tanker CG, tanker axes, m.
    a_TD_T : ndarray (3,)
        Inertial acceleration of the drogue CG, tanker axes, m/s^2 (the tanker flies straight and
        level at constant speed, so its axes are inertial).
    q_TD : ndarray (4,)
        Attitude, drogue body to tanker axes, (w, x, y, z), unit norm.
    omega_D : ndarray (3,)
        Body rates relative to inertial space, body axes, rad/s.
    g_mps2 : float
        Gravity along +Z (down), m/s^2.

    The arrays are copies, so the plant may go on mutating its state (except in a truth from
    :meth:`borrowed`).
    """

    p_TD_T: np.ndarray
    a_TD_T: np.ndarray
    q_TD: np.ndarray
    omega_D: np.ndarray
    g_mps2: float = G0_MPS2

    def __post_init__(self):
        d = self.__dict__  # frozen: write the fields where object.__setattr__ would (built twice a tick)
        for name, n in _TRUTH_VECTORS:
            d[name] = _vector(name, d[name], n)
        norm = math.sqrt(sum([c * c for c in d["q_TD"].tolist()]))
        if abs(norm - 1.0) > _QUAT_NORM_TOL:
            raise ValueError(f"SensorTruth.q_TD must be a unit quaternion, got norm {norm!r}")
        g = d["g_mps2"]
        if isinstance(g, bool) or not isinstance(g, (int, float, np.floating)) or not math.isfinite(g):
            raise ValueError(f"SensorTruth.g_mps2 must be a finite number, got {g!r}")
        d["g_mps2"] = float(g)

    @classmethod
    def borrowed(cls, p_TD_T: np.ndarray, a_TD_T: np.ndarray, q_TD: np.ndarray, omega_D: np.ndarray,
                 g_mps2: float) -> SensorTruth:
        """A truth over the caller's own arrays, for a caller that hands it to
        :meth:`SensorSuite.step` at once and keeps nothing of it (the plant side, every step).

        No copies (the arrays are read before the plant moves on: the channels measure within
        :meth:`SensorSuite.step` and keep only their outputs) and one compiled call
        (:func:`.kernels.truth_ok`) for the constructor's value checks: ~1.5 us instead of ~5 us,
        twice a controller tick. A truth that fails them goes through the constructor, for its
        error message.

        Parameters
        ----------
        p_TD_T, a_TD_T, omega_D : ndarray of float64, shape (3,)
        q_TD : ndarray of float64, shape (4,)
            As the attributes: views into the plant's state (:meth:`plant.plant.Plant.drogue_motion`).
        g_mps2 : float

        Arguments of any other type, dtype or shape take the constructor (copied and checked), so
        the result is always a valid truth or the constructor's error.
        """
        try:  # the kernel takes only C-contiguous float64 arrays (TypeError otherwise)
            ok = type(g_mps2) is float and kernels.truth_ok(p_TD_T, a_TD_T, q_TD, omega_D, g_mps2, _QUAT_NORM_TOL)
        except (TypeError, AttributeError):  # AttributeError: a plain function under NUMBA_DISABLE_JIT
            ok = False
        if ok:
            truth = object.__new__(cls)  # frozen: fill the instance dict as __post_init__ does
            truth.__dict__.update(p_TD_T=p_TD_T, a_TD_T=a_TD_T, q_TD=q_TD, omega_D=omega_D, g_mps2=g_mps2)
            return truth
        return cls(p_TD_T, a_TD_T, q_TD, omega_D, g_mps2)  # anything else: copied, checked, or a clear error


_TRUTH_VECTORS = (("p_TD_T", 3), ("a_TD_T", 3), ("q_TD", 4), ("omega_D", 3))


def specific_force(q_TD, a_T, g_mps2: float = G0_MPS2) -> np.ndarray:
    """True specific force in body axes, f_B = C_BT (a_T - (0, 0, g)), m/s^2, shape (3,).

    A drogue at rest and level reads (0, 0, -g): the accelerometer feels the lift that holds it up,
    pointing up, i.e. along -Z.
    """
    f_B = np.empty(3)
    kernels.specific_force(np.asarray(q_TD, dtype=float), np.asarray(a_T, dtype=float), float(g_mps2), f_B)
    return f_B


Sample = ImuSample | AttitudeSample | DgpsSample


class SensorSuite:
    """IMU, AHRS and DGPS emulation, seeded and deterministic.

    Parameters
    ----------
    params : SensorParams
        Sensor parameters (:meth:`SensorParams.ideal` for perfect sensors).
    seed : int or numpy.random.SeedSequence
        Root seed. The IMU, AHRS and DGPS each draw from their own PCG64 stream (children 0, 1, 2
        of ``SeedSequence(seed).spawn``), so changing or disabling one sensor never changes
        another's noise.
    t0_ns : int
        Start of the run, ns: each sensor's first sample is at its first period multiple >= t0_ns.
    step_ns : int, optional
        The caller's step. When given, every period and latency must be a multiple of it, so each
        sample instant and delivery falls exactly on a step (else ValueError naming the parameter).
    faults : plant.faults.FaultPlan, optional
        Injected sensor faults, applied by measurement instant. A noise burst draws from a fourth
        stream (child 3 of the root seed), so the sensors' own draws are those of a run without it.

    Notes
    -----
    Call :meth:`step` at every plant step, or only when ``t_ns >= next_due_ns`` to skip building
    the truth. If a step passes several sample instants of a sensor (a step longer than its period,
    or one that does not divide it), each instant still yields one sample, stamped with the instant
    and measured on the truth given to that step (a timing error of under one step).
    """

    def __init__(self, params: SensorParams, seed, *, t0_ns: int = 0, step_ns: int | None = None, faults=None):
        if not isinstance(params, SensorParams):
            raise TypeError(f"params must be SensorParams, got {type(params).__name__}")
        self.params = params
        if isinstance(seed, np.random.SeedSequence):
            root = seed
        else:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0 or a SeedSequence, got {seed!r}")
            root = np.random.SeedSequence(int(seed))
        t0_ns = _ns("t0_ns", t0_ns)
        rng_imu, rng_ahrs, rng_dgps = (np.random.Generator(np.random.PCG64(s)) for s in root.spawn(3))
        self.imu = ImuChannel(params.imu, rng_imu, t0_ns) if params.imu.enabled else None
        self.ahrs = AhrsChannel(params.ahrs, rng_ahrs, t0_ns) if params.ahrs.enabled else None
        self.dgps = DgpsChannel(params.dgps, rng_dgps, t0_ns) if params.dgps.enabled else None
        if faults is not None and faults.affects_sensors:
            if self.imu is not None and (faults.imu_bias is not None or faults.gyro_noise is not None):
                self.imu.fault = ImuFault(faults, np.random.Generator(np.random.PCG64(root.spawn(1)[0])))
            if self.dgps is not None:
                self.dgps.fault = faults
        self._channels: tuple[Channel, ...] = tuple(c for c in (self.imu, self.ahrs, self.dgps) if c is not None)
        self._latency_ns = {c.sample_type: c.latency_ns for c in self._channels}
        if step_ns is not None:
            _check_alignment(params, _ns("step_ns", step_ns))
        self._pending: list[tuple[int, int, int, Sample]] = []  # (due, t, channel index, sample)
        self._t_ns = t0_ns
        self._next_due_ns = self._earliest()

    @property
    def next_due_ns(self) -> int:
        """Earliest time at which :meth:`step` will return something (2**63 - 1: never)."""
        return self._next_due_ns

    @property
    def pending(self) -> tuple[tuple[int, Sample], ...]:
        """Measured but not yet delivered samples as (due_ns, sample), in delivery order."""
        return tuple((e[0], e[3]) for e in sorted(self._pending))

    def due_ns(self, sample: Sample) -> int:
        """Delivery time of a sample of this suite: its measurement time plus its sensor's latency."""
        try:
            return sample.t_ns + self._latency_ns[type(sample)]
        except KeyError:
            raise TypeError(f"this suite emits no {type(sample).__name__}") from None

    @property
    def imu_bias(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Current IMU bias (accelerometer m/s^2, gyro rad/s), body axes; None without an IMU."""
        return None if self.imu is None else (self.imu.bias[:3].copy(), self.imu.bias[3:].copy())

    def warm(self, truth: SensorTruth) -> None:
        """Load every sensor's compiled kernel now, on scratch copies of its state, so that a realtime
        loop's first samples do not wait for numba (a cold cache compiles for ~0.8 s). Changes no
        state and draws no random numbers: the samples that follow are the same with or without it.
        """
        for ch in self._channels:
            ch.warm(truth)

    def step(self, t_ns: int, truth: SensorTruth) -> list[Sample]:
        """Samples delivered at ``t_ns``: due at or before it and not yet delivered, in delivery order.

        Ties in delivery time go by measurement time, then IMU, AHRS, DGPS. ``truth`` is read only
        when some sensor samples at this step. ``t_ns`` must not decrease between calls.
        """
        if self._t_ns <= t_ns < self._next_due_ns:
            self._t_ns = t_ns
            return []
        return self._step(t_ns, truth)

    def _step(self, t_ns, truth) -> list[Sample]:
        t_ns = _ns("t_ns", t_ns)
        if t_ns < self._t_ns:
            raise ValueError(f"t_ns must not decrease: {t_ns} after {self._t_ns}")
        self._t_ns = t_ns
        pending = self._pending
        for index, ch in enumerate(self._channels):
            if ch.next_ns > t_ns:
                continue
            if not isinstance(truth, SensorTruth):
                raise TypeError(f"truth must be a SensorTruth, got {type(truth).__name__}")
            while ch.next_ns <= t_ns:
                sample = ch.measure(ch.next_ns, truth)
                if sample is not None:  # None: lost to an injected dropout
                    heapq.heappush(pending, (ch.next_ns + ch.latency_ns, ch.next_ns, index, sample))
                ch.next_ns += ch.period_ns
        out = []
        while pending and pending[0][0] <= t_ns:
            out.append(heapq.heappop(pending)[3])
        self._next_due_ns = self._earliest()
        return out

    def _earliest(self) -> int:
        due = self._pending[0][0] if self._pending else _NEVER
        for c in self._channels:  # a loop, not min() over a generator: this runs every sample step
            if c.next_ns < due:
                due = c.next_ns
        return due


def _ns(name: str, value) -> int:
    if type(value) is int and value >= 0:  # the common case first: every sample step passes here
        return value
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an integer number of ns, got {value!r}")
    try:
        value = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer number of ns, got {value!r}") from None
    if value < 0:
        raise ValueError(f"{name} must be >= 0 ns, got {value}")
    return value


def _check_alignment(params: SensorParams, step_ns: int) -> None:
    if step_ns <= 0:
        raise ValueError(f"step_ns must be > 0, got {step_ns}")
    for section, name, value_ns in (
        ("imu", "rate_hz", params.imu.period_ns),
        ("ahrs", "rate_hz", params.ahrs.period_ns),
        ("dgps", "rate_hz", params.dgps.period_ns),
        ("dgps", "latency_s", params.dgps.latency_ns),
    ):
        if getattr(params, section).enabled and value_ns % step_ns:
            value = getattr(getattr(params, section), name)
            raise ValueError(f"sensors.{section}.{name} = {value!r}: {value_ns} ns is not a multiple of the "
                             f"plant step {step_ns} ns")
