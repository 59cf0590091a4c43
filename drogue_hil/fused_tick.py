"""The in-process run's sensor tick in one compiled call: measure, quantize as the wire does, latch.

:func:`drogue_hil.simulation.simulate` hands the controller side every sensor sample through its
MAVLink encoding. Where nothing else needs the samples (no link impairment, no fault: the
plant side decides, :meth:`drogue_hil.plant_side.PlantSide.latch_sensors`), :func:`sense` does
per plant stop what :meth:`plant.sensors.SensorSuite.step`, :func:`link.messages.quantize` and
:meth:`flight_controller.measurements.MeasurementLatch.add` do per sample, on arrays, and writes
the controller's :class:`~flight_controller.measurements.ArrayLatch`:

* the measurement kernels of :mod:`plant.sensors.kernels` on the sensors' own state and their own
  standard normals, row by row of the same streams (:class:`FusedSensors` draws them ahead in
  blocks: the values of one stream do not depend on how its draws are cut);
* the wire's rounding: stamps floored to the message's microseconds or milliseconds, float fields
  to float32, the DGPS baseline to whole millimetres (round half to even, as ``round``), with the
  encoder's checks (finite float32 values, unit quaternions within 1e-3 before and after the
  rounding, the int32 range);
* the latch's group values (:data:`~flight_controller.measurements.LATCH_GROUPS`), its newest-stamp
  rule and its ``MAX_AHEAD_NS`` check.

``tests/test_fused_tick.py`` holds it equal to the sample path.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from drogue_hil.compiled import exact_overload
from link.messages import MAX_AHEAD_NS, quantize
from link.samples import AttitudeSample, DgpsSample, ImuSample
from plant.sensors import SensorTruth
from plant.sensors import kernels as k

# clock layout (int64): per channel its next sample instant (NEVER when disabled), period, noise
# row and the rows it may use in one call; the DGPS latency and delivery ring; the error report
IMU, AHRS, DGPS = range(3)
NEXT, PERIOD, ROW, MARGIN = 0, 3, 6, 9  # + channel
LATENCY, HEAD, COUNT, ERR_T, ERR_ROW = 12, 13, 14, 15, 16
CLOCK_SIZE = 17
NEVER = 2**63 - 1
_BLOCK = 256  # rows of normals drawn ahead at least (the streams do not depend on it)

#: latch slots (flight_controller.measurements.LATCH_GROUPS)
SLOT_DGPS, SLOT_ATT, SLOT_IMU = range(3)

#: :func:`sense` error codes (negative; a result >= 0 is the mask of channels to refill)
BAD_TRUTH, BAD_IMU, BAD_AHRS, BAD_DGPS, NO_NORMALS = -1, -2, -3, -4, -5

_FLT_MAX = 3.4028234663852886e38
_QUAT_TOL = 1e-3  # link.samples.quat_norm_ok
_TRUTH_QUAT_TOL = 1e-6  # plant.sensors.suite._QUAT_NORM_TOL
_I32_LO, _I32_HI = -(1 << 31), (1 << 31) - 1


#: the float state (float64): each sensor's configuration, state and output buffer, at these offsets
F_FIELDS = (("imu_cfg", 8), ("imu_bias", 6), ("imu_extra", 6), ("imu_out", 6), ("ahrs_cfg", 2), ("ahrs_out", 7),
            ("dgps_cfg", 2), ("dgps_err", 3), ("dgps_p_TA_T", 3), ("dgps_out", 3))
F_OFFSET = {name: sum(n for _, n in F_FIELDS[:i]) for i, (name, _) in enumerate(F_FIELDS)}
F_SIZE = sum(n for _, n in F_FIELDS)
IMU_CFG, IMU_BIAS, IMU_EXTRA, IMU_OUT, AHRS_CFG, AHRS_OUT, DGPS_CFG, DGPS_ERR, DGPS_P_TA_T, DGPS_OUT = (
    F_OFFSET[name] for name, _ in F_FIELDS)


class FusedState(NamedTuple):
    """Everything :func:`sense` reads and writes (arrays, updated in place).

    ``clock`` (int64, ``CLOCK_SIZE``): the layout above. ``z_*``: each sensor's block of standard
    normals (rows, width of its kernel), consumed from row ``clock[ROW + channel]``. ``f``
    (float64, ``F_SIZE``): the channels' configuration and state (:mod:`plant.sensors.channels`)
    and their output buffers, at the offsets of ``F_FIELDS`` (``imu_extra`` stays zero).
    ``pend_t`` (P,), ``pend_p`` (P, 3): DGPS samples measured but not yet delivered (a ring:
    ``clock[HEAD]``, ``clock[COUNT]``), instant ns and baseline m. ``latch_ints``, ``latch_y``: the
    controller's :class:`~flight_controller.measurements.ArrayLatch` (``ints``, ``y``).
    """

    clock: np.ndarray
    z_imu: np.ndarray
    z_ahrs: np.ndarray
    z_dgps: np.ndarray
    f: np.ndarray
    pend_t: np.ndarray
    pend_p: np.ndarray
    latch_ints: np.ndarray
    latch_y: np.ndarray


_jit = numba.njit(cache=True, error_model="numpy")


@_jit
def _f32(x):
    """``x`` as float32 (the wire's rounding) back in float64; NaN when it is no finite float32."""
    if not (math.isfinite(x) and abs(x) <= _FLT_MAX):
        return np.nan
    return np.float64(np.float32(x))


@_jit
def _unit(q0, q1, q2, q3):
    """:func:`link.samples.quat_norm_ok`: the sum of squares in the same order."""
    n2 = 0.0
    n2 += q0 * q0
    n2 += q1 * q1
    n2 += q2 * q2
    n2 += q3 * q3
    n = math.sqrt(n2)
    return math.isfinite(n) and abs(n - 1.0) <= _QUAT_TOL


@_jit
def _latch(st, slot, t_ns, a, b):
    """:meth:`~flight_controller.measurements.MeasurementLatch.add` of one group value (the
    latch's ints: present (G,), stamps (G,), now, rejected)."""
    li, g = st.latch_ints, st.latch_y.shape[0] // 2
    if t_ns > li[2 * g] + MAX_AHEAD_NS:
        li[2 * g + 1] += 1
        return
    if not li[slot] or t_ns >= li[g + slot]:
        li[slot] = 1
        li[g + slot] = t_ns
        st.latch_y[2 * slot] = a
        st.latch_y[2 * slot + 1] = b


@_jit
def _truth_ok(p, a, q, w, g):
    """:func:`plant.sensors.kernels.truth_ok` on non-contiguous views."""
    if not (math.isfinite(p[0] + p[1] + p[2]) and math.isfinite(a[0] + a[1] + a[2])
            and math.isfinite(q[0] + q[1] + q[2] + q[3]) and math.isfinite(w[0] + w[1] + w[2])
            and math.isfinite(g)):
        return False
    n2 = 0.0
    for i in range(4):
        n2 += q[i] * q[i]
    return abs(math.sqrt(n2) - 1.0) <= _TRUTH_QUAT_TOL


@_jit
def _imu(st, t, p, a, q, w, g):
    c = st.clock
    row = c[ROW + IMU]
    if row >= st.z_imu.shape[0]:
        return NO_NORMALS
    f = st.f
    o = f[IMU_OUT:IMU_OUT + 6]
    k.imu_measure(q, w, a, g, st.z_imu, row, f[IMU_CFG:IMU_CFG + 8], f[IMU_BIAS:IMU_BIAS + 6],
                  f[IMU_EXTRA:IMU_EXTRA + 6], o)
    c[ROW + IMU] = row + 1
    wy, wz = _f32(o[4]), _f32(o[5])
    for i in range(6):
        if math.isnan(_f32(o[i])):
            return BAD_IMU
    _latch(st, SLOT_IMU, (t // 1000) * 1000, wz, wy)
    return 0


@_jit
def _ahrs(st, t, q, w):
    c = st.clock
    row = c[ROW + AHRS]
    if row >= st.z_ahrs.shape[0]:
        return NO_NORMALS
    o = st.f[AHRS_OUT:AHRS_OUT + 7]
    k.ahrs_measure(q, w, st.z_ahrs, row, st.f[AHRS_CFG:AHRS_CFG + 2], o)
    c[ROW + AHRS] = row + 1
    if not _unit(o[0], o[1], o[2], o[3]):
        return BAD_AHRS
    for i in range(4, 7):
        if math.isnan(_f32(o[i])):
            return BAD_AHRS
    qw, qx, qy, qz = _f32(o[0]), _f32(o[1]), _f32(o[2]), _f32(o[3])
    if not _unit(qw, qx, qy, qz):  # NaN (not a float32) fails it too
        return BAD_AHRS
    # flight_controller.measurements.euler_pitch_yaw, its clamps written as min/max evaluate them
    s = 2.0 * (qw * qy - qz * qx)
    s = s if s < 1.0 else 1.0
    s = s if s > -1.0 else -1.0
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    _latch(st, SLOT_ATT, (t // 1_000_000) * 1_000_000, pitch, yaw)
    return 0


@_jit
def _dgps(st, t, p):
    c = st.clock
    row = c[ROW + DGPS]
    if row >= st.z_dgps.shape[0]:
        return NO_NORMALS
    f = st.f
    o = f[DGPS_OUT:DGPS_OUT + 3]
    k.dgps_measure(p, f[DGPS_P_TA_T:DGPS_P_TA_T + 3], st.z_dgps, row, f[DGPS_CFG:DGPS_CFG + 2],
                   f[DGPS_ERR:DGPS_ERR + 3], o)
    c[ROW + DGPS] = row + 1
    n = st.pend_t.shape[0]
    i = (c[HEAD] + c[COUNT]) % n
    st.pend_t[i] = t
    for j in range(3):
        st.pend_p[i, j] = o[j]
    c[COUNT] += 1
    return 0


@_jit
def _deliver(st, ts):
    """Deliver the DGPS samples due at ``ts``: quantized (whole mm) and latched."""
    c = st.clock
    n = st.pend_t.shape[0]
    while c[COUNT] > 0 and st.pend_t[c[HEAD]] + c[LATENCY] <= ts:
        h = c[HEAD]
        t = st.pend_t[h]
        for j in range(3):
            x = st.pend_p[h, j]
            r = np.rint(x * 1000.0) if math.isfinite(x) else np.nan
            if not (r >= _I32_LO and r <= _I32_HI):  # NaN fails it too
                c[ERR_T] = t
                for i in range(3):
                    st.f[DGPS_OUT + i] = st.pend_p[h, i]
                return BAD_DGPS
        # the baseline's y and z in whole mm, back in m (+ 0.0: an int has no negative zero)
        y_m = (np.rint(st.pend_p[h, 1] * 1000.0) + 0.0) / 1000.0
        z_m = (np.rint(st.pend_p[h, 2] * 1000.0) + 0.0) / 1000.0
        c[HEAD] = (h + 1) % n
        c[COUNT] -= 1
        _latch(st, SLOT_DGPS, (t // 1_000_000) * 1_000_000, y_m, z_m)
    return 0


@_jit
def _point(st, ts, p, a, q, w, g):
    """Everything due at grid time ``ts`` (ns) with the drogue's motion there: samples of each
    sensor in IMU, AHRS, DGPS order (each instant up to ``ts``), then the deliveries."""
    c = st.clock
    due = min(c[NEXT + IMU], c[NEXT + AHRS], c[NEXT + DGPS])
    if c[COUNT] > 0:
        due = min(due, st.pend_t[c[HEAD]] + c[LATENCY])
    if ts < due:
        return 0
    if not _truth_ok(p, a, q, w, g):
        return BAD_TRUTH
    while c[NEXT + IMU] <= ts:
        c[ERR_T] = c[NEXT + IMU]
        r = _imu(st, c[NEXT + IMU], p, a, q, w, g)
        if r:
            return r
        c[NEXT + IMU] += c[PERIOD + IMU]
    while c[NEXT + AHRS] <= ts:
        c[ERR_T] = c[NEXT + AHRS]
        r = _ahrs(st, c[NEXT + AHRS], q, w)
        if r:
            return r
        c[NEXT + AHRS] += c[PERIOD + AHRS]
    while c[NEXT + DGPS] <= ts:
        r = _dgps(st, c[NEXT + DGPS], p)
        if r:
            return r
        c[NEXT + DGPS] += c[PERIOD + DGPS]
    return _deliver(st, ts)


@_jit
def sense(t_first, chunk, motion, now, p, a, q, w, g, st):
    """The sensors over one plant stop, into the latch.

    Parameters
    ----------
    t_first, chunk : int
        Time of the first row of ``motion`` and the spacing of its rows, ns.
    motion : ndarray, shape (K, 13)
        The drogue's motion at the grid times passed (:meth:`plant.plant.Plant.advance_sampled`).
    now : int
        The stop, ns (after the rows).
    p, a, q, w : ndarray, shapes (3,), (3,), (4,), (3,)
        The drogue's motion at the stop (:meth:`plant.plant.Plant.drogue_motion`): p_D_T (m),
        a_D_T (m/s^2), q_TB, w_B (rad/s).
    g : float
        Gravity, m/s^2.
    st : FusedState

    Returns
    -------
    int
        >= 0: bit ``c`` set when channel ``c`` has fewer normals left than one call may use (the
        caller draws more before the next call). < 0: an error code, the stop where it occurred in
        ``clock[ERR_ROW]`` (-1: the stop itself), the instant in ``clock[ERR_T]`` and the values
        in the channel's output buffer.
    """
    c = st.clock
    for i in range(motion.shape[0]):
        m = motion[i]
        r = _point(st, t_first + i * chunk, m[0:3], m[3:6], m[6:10], m[10:13], g)
        if r:
            c[ERR_ROW] = i
            return r
    r = _point(st, now, p, a, q, w, g)
    if r:
        c[ERR_ROW] = -1
        return r
    refill = 0
    if st.z_imu.shape[0] - c[ROW + IMU] < c[MARGIN + IMU]:
        refill |= 1 << IMU
    if st.z_ahrs.shape[0] - c[ROW + AHRS] < c[MARGIN + AHRS]:
        refill |= 1 << AHRS
    if st.z_dgps.shape[0] - c[ROW + DGPS] < c[MARGIN + DGPS]:
        refill |= 1 << DGPS
    return refill


class FusedSensors:
    """A sensor suite's channels run by :func:`sense`, latching into an ``ArrayLatch``.

    Takes over the suite's state (its channels' schedules, biases, error processes and random
    streams): from then on this object measures and the suite must not be stepped.

    Parameters
    ----------
    suite : plant.sensors.SensorSuite
        Fault-free (no injected sensor fault) and with nothing measured and undelivered.
    latch : flight_controller.measurements.ArrayLatch
    span_ns : int
        The longest stretch of plant time one call covers, ns: each sensor keeps the normals of
        that many samples drawn ahead.
    motion : tuple of ndarray
        The plant's :meth:`~plant.plant.Plant.drogue_motion` views.
    g_mps2 : float
    """

    def __init__(self, suite, latch, span_ns: int, motion, g_mps2: float):
        if suite.pending:
            raise ValueError("FusedSensors: the suite has samples in flight")
        clock = np.zeros(CLOCK_SIZE, np.int64)
        self._rngs: list = [None, None, None]
        blocks = []
        for index, ch in enumerate((suite.imu, suite.ahrs, suite.dgps)):
            width = (k.IMU_NORMALS, k.AHRS_NORMALS, k.DGPS_NORMALS)[index]
            if ch is None:
                clock[NEXT + index], clock[PERIOD + index] = NEVER, 1
                blocks.append(np.zeros((0, width)))
                continue
            margin = -(-span_ns // ch.period_ns) + 1  # samples one call may take
            left = ch.noise.z[ch.noise.row:]  # drawn, not yet used: they come first
            z = np.empty((max(_BLOCK, 2 * margin, len(left)), width))
            z[z.shape[0] - len(left):] = left
            clock[NEXT + index], clock[PERIOD + index] = ch.next_ns, ch.period_ns
            clock[ROW + index], clock[MARGIN + index] = z.shape[0] - len(left), margin
            self._rngs[index] = ch.noise.rng
            blocks.append(z)
        imu, ahrs, dgps = suite.imu, suite.ahrs, suite.dgps
        n_pending = 1 if dgps is None else dgps.latency_ns // dgps.period_ns + 2
        f = np.zeros(F_SIZE)
        v = self.f = {name: f[F_OFFSET[name]:F_OFFSET[name] + n] for name, n in F_FIELDS}  # named views
        if imu is not None:
            v["imu_cfg"][:], v["imu_bias"][:] = imu.cfg, imu.bias
        if ahrs is not None:
            v["ahrs_cfg"][:] = ahrs.cfg
        if dgps is not None:
            v["dgps_cfg"][:], v["dgps_err"][:], v["dgps_p_TA_T"][:] = dgps.cfg, dgps.err, dgps.p_TA_T
            clock[LATENCY] = dgps.latency_ns
            # the fields the latch does not keep, checked once as every delivery would check them
            quantize(DgpsSample(0, (0.0, 0.0, 0.0), dgps.accuracy_m, dgps.nsats))
        self.state = FusedState(clock, *blocks, f=f, pend_t=np.zeros(n_pending, np.int64),
                                pend_p=np.zeros((n_pending, 3)), latch_ints=latch.ints, latch_y=latch.y)
        self._dgps = dgps
        for index in range(3):
            self._refill_if_short(index)
        self.motion, self.g_mps2 = tuple(motion), float(g_mps2)
        args = (0, 1, np.zeros((0, 13)), 0, *self.motion, self.g_mps2, self.state)
        scratch = FusedState(*(a.copy() for a in self.state))
        scratch.clock[NEXT:NEXT + 3] = NEVER  # nothing due: compiles (or loads) without measuring
        sense(*args[:-1], scratch)
        self._sense = exact_overload(sense, args)
        self._tail = args[4:]

    def __call__(self, t_first: int, chunk: int, rows: np.ndarray, now: int) -> None:
        """:func:`sense` over one plant stop: ``rows`` from :meth:`~plant.plant.Plant.advance_sampled`
        (the first at ``t_first``, then every ``chunk`` ns), the stop at ``now`` (ns)."""
        r = self._sense(t_first, chunk, rows, now, *self._tail)
        if r:
            self._after(r, rows)

    def _after(self, r: int, rows: np.ndarray) -> None:
        if r < 0:
            self._raise(r, rows)
        for index in range(3):
            if r >> index & 1:
                self._refill_if_short(index)

    def _refill_if_short(self, index: int) -> None:
        """Move the unused normals of a sensor to the front of its block and draw the rest."""
        c, z = self.state.clock, self.state[1 + index]
        row = int(c[ROW + index])
        if c[NEXT + index] == NEVER or z.shape[0] - row >= c[MARGIN + index]:
            return
        left = z.shape[0] - row
        z[:left] = z[row:].copy()
        self._rngs[index].standard_normal(out=z[left:])
        c[ROW + index] = 0

    def _raise(self, code: int, rows: np.ndarray):
        """The error the sample path raises for what :func:`sense` refused."""
        st = self.state
        t = int(st.clock[ERR_T])
        if code == BAD_TRUTH:
            i = int(st.clock[ERR_ROW])
            m = self.motion if i < 0 else (rows[i, 0:3], rows[i, 3:6], rows[i, 6:10], rows[i, 10:13])
            SensorTruth(*(np.array(v) for v in m), self.g_mps2)
        elif code == BAD_IMU:
            out = self.f["imu_out"]
            quantize(ImuSample(t, out[:3], out[3:]))
        elif code == BAD_AHRS:
            out = self.f["ahrs_out"]
            quantize(AttitudeSample(t, out[:4], out[4:]))
        elif code == BAD_DGPS:
            quantize(DgpsSample(t, self.f["dgps_out"], self._dgps.accuracy_m, self._dgps.nsats))
        raise RuntimeError(f"fused sensor tick: error {code} at t = {t} ns that the sample path accepts")
