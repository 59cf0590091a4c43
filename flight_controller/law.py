"""The control law (paper section 3.4) as plain classes without middleware, PX4 style.

Every tick (``dt_s``, 100 Hz), on deviations from trim:

1. predict the estimate with the model: ``x = A x + B du`` (``du`` the input deviation applied
   since the last tick);
2. for each measurement group, in the gains file's order, with a new valid sample this tick:
   ``x = x + L_g (y_g - y_trim_g - C_g x)`` (constant-gain observer);
3. LQR: ``du* = -K x`` saturated to ``+-du_max_rad`` per shaft (``du* = 0`` in FAILSAFE: hold
   trim), target angle ``u_trim + du*`` wrapped to one turn;
4. rate limiter: move each shaft towards its target the short way round by at most
   ``slew_rate_dps * dt_s`` (4 deg per tick at 400 deg/s); the new ``du`` is the signed angle
   from trim to the new command.

With force allocation (the gains file's ``[allocation]``, :mod:`flight_controller.allocation`),
step 3 limits ``du*`` to ``+-allocation_du_max_rad`` and turns it into the ring angles that
produce the force ``F_0 + J du*`` exactly; step 4's ``du`` is then the equivalent linear input of
the applied angles, ``J^-1 (F(u) - F_0)``, so the prediction sees the force the fins made.
With the polar allocation of a force-unit design (:class:`flight_controller.allocation.PolarAllocation`, ``[allocation] kind = "polar"``) ``du`` *is*
the fin force (over the forward pair's), step 3 limits it to +-2 per axis and allocates it from
the applied angles (both branches, least travel), and step 4 moves both rings together
(:func:`flight_controller.allocation.coordinated_step_bam`) instead of each the short way.

:class:`FloatLaw` is the float64 reference; :class:`FixedLaw` runs the same law on integers:
:class:`FixedCore` holds only integers and uses no floating point (Q formats from
:func:`flight_controller.gains.quantize`, 64-bit accumulators, round to nearest, saturation,
binary angles). :class:`FixedLaw` is its boundary: it quantizes the float measurements once on
ingest, as a sensor driver would, and converts the result to floats for telemetry.
:func:`step_error_bound` states how far the two laws can be apart after one step.

The fixed-point tick runs as two compiled calls over preallocated buffers: the sensor-driver
ingest (:func:`flight_controller.measurements.quantize_groups`, floats to Q-format integers
exactly as ``fp.quantize``) and :func:`_core_step` (sample checks, watchdog, :func:`_tick`; integers
only). ``FixedCore._step_reference`` and ``FixedLaw._step_reference`` are the same law on the numpy
toolkit, the reference they are tested against bit for bit.

The law is called once per period; it does not re-discretize for late or missed ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numba
import numpy as np

from flight_controller import allocation as alloc
from flight_controller import fixedpoint as fp
from flight_controller import measurements as sensor_driver
from flight_controller import watchdog as wdk
from flight_controller.gains import TWO_PI, FixedGains, FixedGroup, Gains, GroupSpec, quantize
from flight_controller.params import LawParams
from flight_controller.watchdog import Mode, Verdict, Watchdog, kernel_stamp

__all__ = ["Command", "FixedCore", "FixedLaw", "FloatLaw", "Mode", "RawCommand",
           "StepErrorBound", "step_error_bound"]

Measurements = Mapping[str, tuple[int, np.ndarray]]
_BAM_HALF = fp.BAM_HALF_TURN
_BAM_MASK = fp.BAM_TURN - 1
_MODES = tuple(Mode)  # indexed by mode code
#: Most groups the compiled step handles (its verdicts travel as bit masks of an int64).
_MAX_GROUPS = 62
_N_POLAR = alloc.N_POLAR_CONSTANTS  #: length of the polar allocation's constants (the kernel's switch)


@dataclass(frozen=True, eq=False)
class Command:
    """The law's output for one tick.

    Attributes
    ----------
    t_ns : int
        Tick time the command was computed for (the caller's ``now_ns``).
    u_rad : ndarray, shape (p,)
        Shaft angle commands in [0, 2*pi) rad (for telemetry).
    u_bam : ndarray of int64, shape (p,)
        The same as binary angles in [0, 2**32) (for the wire).
    mode : Mode
    x_hat : ndarray, shape (n,)
        State estimate after this tick's corrections (deviation from trim, state units).
    used, stale, rejected : tuple of str
        Groups fused this tick; groups whose newest valid sample is older than their timeout;
        groups whose sample this tick was invalid.
    """

    t_ns: int
    u_rad: np.ndarray
    u_bam: np.ndarray
    mode: Mode
    x_hat: np.ndarray
    used: tuple[str, ...]
    stale: tuple[str, ...]
    rejected: tuple[str, ...]


def _command(**fields) -> Command:
    """A :class:`Command` from all its fields, without the frozen dataclass's ``__init__`` (one
    ``object.__setattr__`` per field): :meth:`FixedLaw.step` builds one every tick."""
    command = object.__new__(Command)
    command.__dict__.update(fields)
    return command


class RawCommand(NamedTuple):
    """Integer result of :meth:`FixedCore.step` (state in the core's Q format)."""

    t_ns: int
    u_bam: np.ndarray
    mode: Mode
    x_raw: np.ndarray
    used: tuple[str, ...]
    stale: tuple[str, ...]
    rejected: tuple[str, ...]


def _unknown_groups(measurements: Mapping, names: tuple[str, ...]) -> None:
    unknown = sorted(set(measurements) - set(names))
    if unknown:
        raise ValueError(f"unknown measurement group(s) {unknown}; the gains define {list(names)}")


def _make_watchdog(gains: Gains, failsafe_timeout_s: float) -> Watchdog:
    fs = gains.group(gains.failsafe_group)
    if failsafe_timeout_s < fs.timeout_s:
        raise ValueError(f"failsafe_timeout_s = {failsafe_timeout_s} s is shorter than the timeout "
                         f"of the failsafe group {fs.name!r} ({fs.timeout_s} s)")
    return Watchdog(gains.group_names, [round(g.timeout_s * 1e9) for g in gains.groups],
                    gains.failsafe_index, round(failsafe_timeout_s * 1e9))


# ----------------------------------------------------------------------------- float reference


def wrap_angle(angle_rad):
    """Angle(s) wrapped to [0, 2*pi) rad."""
    return np.mod(angle_rad, TWO_PI)


def angle_diff(a_rad, b_rad):
    """Shortest signed difference ``a - b`` in [-pi, pi) rad."""
    return np.mod(np.asarray(a_rad) - b_rad + math.pi, TWO_PI) - math.pi


def rate_limit_angle(previous_rad, target_rad, max_step_rad):
    """Move ``previous`` towards ``target`` the short way round by at most ``max_step_rad``."""
    step = np.clip(angle_diff(target_rad, previous_rad), -max_step_rad, max_step_rad)
    return wrap_angle(previous_rad + step)


class FloatLaw:
    """The control law in float64 (the reference the fixed-point law is checked against).

    Parameters
    ----------
    gains : Gains
    params : LawParams, optional
    """

    def __init__(self, gains: Gains, params: LawParams = LawParams()):
        self.gains = gains
        self.params = params
        self._step_rad = math.radians(params.slew_rate_dps) * gains.dt_s
        self._watchdog = _make_watchdog(gains, params.failsafe_timeout_s)
        #: the prediction's input matrix: B, or [B, B_couple] acting on [du_eq, couple]
        self._B = gains.B if gains.B_couple is None else np.hstack([gains.B, gains.B_couple])
        self.reset()

    def reset(self) -> None:
        """Start-up state: estimate at trim, command at trim, no samples seen (FAILSAFE)."""
        self._x = np.zeros(self.gains.n_states)
        self._u = wrap_angle(self.gains.u_trim_rad)
        self._du = np.zeros(self._B.shape[1])
        self._watchdog.reset()

    @property
    def x_hat(self) -> np.ndarray:
        """State estimate (deviation from trim)."""
        return self._x.copy()

    @property
    def u_rad(self) -> np.ndarray:
        """Last shaft angle command (rad)."""
        return self._u.copy()

    def set_state(self, x_hat, u_rad) -> None:
        """Overwrite the estimate and the last command (the watchdog state is kept)."""
        self._x = np.array(x_hat, dtype=np.float64).reshape(self.gains.n_states)
        self._u = wrap_angle(np.array(u_rad, dtype=np.float64).reshape(self.gains.n_inputs))
        self._du = self._equivalent(self._u)

    def _equivalent(self, u_rad: np.ndarray) -> np.ndarray:
        """The input deviation the prediction uses for the applied angles (rad; a half turn at most,
        as the fixed law's binary-angle deviation)."""
        a = self.gains.allocation
        if a is None:
            return angle_diff(u_rad, self.gains.u_trim_rad)
        du = a.equivalent(u_rad)
        if self.gains.B_couple is not None:
            du = np.concatenate([du, a.couple(u_rad)])
        return np.clip(du, -math.pi, math.pi)

    def warm(self) -> None:
        """Nothing to do: the float law is the reference, not the flight code (see :meth:`FixedLaw.warm`)."""

    def _deviation(self, g: GroupSpec, y) -> np.ndarray | None:
        try:
            y = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if y.shape != g.y_trim.shape or not np.isfinite(y).all():
            return None
        dev = y - g.y_trim
        return dev if np.all(np.abs(dev) <= g.y_dev_max) else None

    def step(self, now_ns: int, measurements: Measurements) -> Command:
        """Run one tick.

        Parameters
        ----------
        now_ns : int
            Tick time (ns), in the time base of the sample stamps; never decreasing.
        measurements : mapping of group name to (sample_ns, y)
            Newest sample of each group that has one: stamp (int ns) and raw measurement
            vector (m_g,) in the group's units. Missing groups simply have no new data.
        """
        g_all, wd = self.gains, self._watchdog
        now = wd.begin_tick(now_ns)
        _unknown_groups(measurements, g_all.group_names)
        x = g_all.A @ self._x + self._B @ self._du
        used, rejected = [], []
        for i, g in enumerate(g_all.groups):
            if g.name not in measurements:
                continue
            sample_ns, y = measurements[g.name]
            dev = self._deviation(g, y)
            verdict = wd.offer(i, sample_ns, now, dev is not None)
            if verdict is Verdict.FUSE:
                x = x + g.L @ (dev - g.C @ x)
                used.append(g.name)
            elif verdict is Verdict.REJECT:
                rejected.append(g.name)
        mode, stale = wd.status(now)
        allocation = g_all.allocation
        polar = isinstance(allocation, alloc.PolarAllocation)
        if mode is Mode.FAILSAFE:
            target = wrap_angle(g_all.u_trim_rad)
        elif polar:
            target = allocation.allocate(-(g_all.K @ x), self._u, self._step_rad)
        elif allocation is not None:
            lim = self.params.allocation_du_max_rad
            target = allocation.allocate(np.clip(-(g_all.K @ x), -lim, lim))
        else:
            du_target = np.clip(-(g_all.K @ x), -self.params.du_max_rad, self.params.du_max_rad)
            target = wrap_angle(g_all.u_trim_rad + du_target)
        if polar:
            self._u = alloc.coordinated_step(self._u, target, self._step_rad)
        else:
            self._u = rate_limit_angle(self._u, target, self._step_rad)
        self._du = self._equivalent(self._u)
        self._x = x
        return Command(now, self._u.copy(), fp.rad_to_bam(self._u), mode, x.copy(),
                       tuple(used), stale, tuple(rejected))


# ----------------------------------------------------------------------------- fixed point


# ----------------------------------------------------------------------------- integer kernel
#
# The compiled tick below is the same arithmetic as the numpy toolkit in ``fixedpoint`` (exact
# int64 products, one saturating 64-bit accumulator per row, round to nearest with ties away from
# zero, saturation into the target format, binary angles), but on scalars in one compiled loop.
# numba's int64 wraps on overflow, so it is used only when :func:`_accumulators_cannot_overflow`
# has proved at construction that no partial sum can leave int64; then the 64-bit saturation of
# ``fp.matvec`` never acts and the two agree bit for bit (tests/test_controller_law.py checks this
# against the toolkit path, ``FixedCore._step_reference``).


def _accumulators_cannot_overflow(matrix: fp.FixedMatrix, in_fmt: fp.QFormat) -> bool:
    """True if ``sum_j |raw_ij| * max|x_j| < 2**63`` for every row (Python ints, exact)."""
    largest_operand = max(-in_fmt.raw_min, in_fmt.raw_max)
    row_l1 = max((sum(abs(int(v)) for v in row) for row in matrix.raw.tolist()), default=0)
    return row_l1 * largest_operand <= fp.INT64_MAX


def _shift(matrix: fp.FixedMatrix, in_fmt: fp.QFormat, out_fmt: fp.QFormat) -> int:
    """Right shift (negative: left) from the accumulator's fraction bits to ``out_fmt``."""
    return matrix.fmt.frac_bits + in_fmt.frac_bits - out_fmt.frac_bits


@numba.njit(cache=True)
def _clamp(v, lo, hi):
    """``v`` limited to [lo, hi] (``hi`` wins if lo > hi, as ``np.clip``)."""
    if v < lo:
        v = lo
    return hi if v > hi else v


@numba.njit(cache=True)
def _round_into(acc, shift, lo, hi):
    """``acc * 2**-shift`` rounded (nearest, ties away from zero) and saturated to [lo, hi]."""
    if shift > 0:
        half = np.int64(1) << (shift - 1)
        q = (acc + half) >> shift if acc >= 0 else -((half - acc) >> shift)
    elif shift == 0:
        q = acc
    else:
        left = -shift
        if acc > (hi >> left):
            return hi
        if acc < -((-lo) >> left):
            return lo
        q = acc << left
    return _clamp(q, lo, hi)


@numba.njit(cache=True)
def _matvec_into(out, m, v, shift, lo, hi):
    """``out = round_into(m @ v)``; ``m`` (r, c), ``v`` (c,), ``out`` (r,)."""
    for i in range(m.shape[0]):
        acc = np.int64(0)
        for j in range(m.shape[1]):
            acc += m[i, j] * v[j]
        out[i] = _round_into(acc, shift, lo, hi)


@numba.njit(cache=True)
def _bam_diff(a, b):
    return ((a - b + _BAM_HALF) & _BAM_MASK) - _BAM_HALF


@numba.njit(cache=True)
def _tick(x, du, u, A, B, C, L, K, rows, group_cfg, fuse, dev, cfg, u_trim, failsafe, allocation):
    """One tick of the law on int64 (returns new ``x``, ``u``, ``du``).

    ``C`` (sum m_g, n) and ``L`` (n, sum m_g) stack the groups' matrices; group ``g`` owns
    rows/columns ``rows[g]:rows[g+1]``. ``group_cfg[g]`` = (C shift, L shift, y lo, y hi);
    ``fuse[g]`` says whether to correct with ``dev[rows[g]:rows[g+1]]``. ``cfg`` = (A shift,
    B shift, x lo, x hi, K shift, du lo, du hi, du_max, max_step); ``failsafe``: hold trim;
    ``allocation``: the constants of :func:`flight_controller.allocation.allocate_bam`, or empty
    for the linear law.
    """
    n, p = A.shape[0], K.shape[0]  # p commands; B has p columns, or 2 p with the couple input
    a_shift, b_shift, x_lo, x_hi, k_shift, d_lo, d_hi, du_max, max_step = (
        cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6], cfg[7], cfg[8])
    ax = np.empty(n, np.int64)
    bu = np.empty(n, np.int64)
    _matvec_into(ax, A, x, a_shift, x_lo, x_hi)
    _matvec_into(bu, B, du, b_shift, x_lo, x_hi)
    xn = np.empty(n, np.int64)
    for i in range(n):
        xn[i] = _clamp(ax[i] + bu[i], x_lo, x_hi)
    for g in range(fuse.shape[0]):
        if not fuse[g]:
            continue
        r0, r1 = rows[g], rows[g + 1]
        c_shift, l_shift, y_lo, y_hi = group_cfg[g, 0], group_cfg[g, 1], group_cfg[g, 2], group_cfg[g, 3]
        cx = np.empty(r1 - r0, np.int64)
        _matvec_into(cx, C[r0:r1], xn, c_shift, y_lo, y_hi)
        innovation = np.empty(r1 - r0, np.int64)
        for i in range(r1 - r0):
            innovation[i] = _clamp(dev[r0 + i] - cx[i], y_lo, y_hi)
        correction = np.empty(n, np.int64)
        _matvec_into(correction, L[:, r0:r1], innovation, l_shift, x_lo, x_hi)
        for i in range(n):
            xn[i] = _clamp(xn[i] + correction[i], x_lo, x_hi)
    kx = np.empty(p, np.int64)
    _matvec_into(kx, K, xn, k_shift, d_lo, d_hi)
    un = np.empty(p, np.int64)
    dun = np.zeros(B.shape[1], np.int64)
    allocate = allocation.shape[0] > 0
    polar = allocation.shape[0] == _N_POLAR
    targets = np.empty(p, np.int64)
    if allocate and not failsafe:
        if polar:
            targets[0], targets[1] = alloc.allocate_polar_bam(_clamp(-kx[0], d_lo, d_hi), _clamp(-kx[1], d_lo, d_hi),
                                                              u[0], u[1], allocation)
        else:
            targets[0], targets[1] = alloc.allocate_bam(_clamp(-kx[0], d_lo, d_hi), _clamp(-kx[1], d_lo, d_hi),
                                                        allocation)
    else:
        for i in range(p):
            target_dev = np.int64(0)
            if not failsafe:
                target_dev = _clamp(_clamp(-kx[i], d_lo, d_hi), -du_max, du_max)
            targets[i] = (u_trim[i] + target_dev) & _BAM_MASK
    if polar:
        un[0], un[1] = alloc.coordinated_step_bam(u[0], u[1], targets[0], targets[1], max_step)
    else:
        for i in range(p):
            step = _clamp(_bam_diff(targets[i], u[i]), -max_step, max_step)
            un[i] = (u[i] + step) & _BAM_MASK
            dun[i] = _bam_diff(un[i], u_trim[i])
    if allocate:
        dun[0], dun[1] = alloc.equivalent_bam(un[0], un[1], allocation, d_lo, d_hi)
        if B.shape[1] == 4:
            dun[2], dun[3] = alloc.couple_bam(un[1], u_trim[1], allocation, d_lo, d_hi)
    return xn, un, dun


@numba.njit(cache=True)
def _core_step(now, present, ok, stamps, y, y_trim, y_dev_max, newest_valid, last_used, timeouts,
               failsafe_index, failsafe_timeout, x, du, u, A, B, C, L, K, rows, group_cfg, cfg, u_trim,
               allocation):
    """One whole tick of :meth:`FixedCore.step` on int64: sample checks, watchdog, :func:`_tick`.

    Per group ``g`` (order of the gains): ``present[g]`` it has a sample; ``ok[g]`` that sample
    has an integer stamp and raw values of the right shape, ``y[rows[g]:rows[g+1]]`` (checked
    here against the format and ``y_dev_max`` around ``y_trim``); ``stamps[g]`` from
    :func:`~flight_controller.watchdog.kernel_stamp`. The watchdog arrays and the state ``x``,
    ``du``, ``u`` are updated in place. Returns (new x, new u, mode code, bit masks of the groups
    fused, stale and rejected).
    """
    n_groups = present.shape[0]
    fuse = np.zeros(n_groups, np.bool_)
    dev = np.zeros(C.shape[0], np.int64)
    used, rejected = np.int64(0), np.int64(0)
    for g in range(n_groups):
        if not present[g]:
            continue
        r0, r1, y_lo, y_hi = rows[g], rows[g + 1], group_cfg[g, 2], group_cfg[g, 3]
        valid = ok[g]
        for i in range(r0, r1):
            if valid and (y[i] < y_lo or y[i] > y_hi):
                valid = False
        for i in range(r0, r1):
            if valid:
                # y and y_trim are words of the format: their difference is exact in int64
                d = _clamp(y[i] - y_trim[i], y_lo, y_hi)
                valid = -y_dev_max[i] <= d <= y_dev_max[i]
                dev[i] = d
        code = wdk.offer_kernel(newest_valid, last_used, timeouts, g, stamps[g], now, valid)
        if code == wdk.CODE_FUSE:
            fuse[g] = True
            used |= np.int64(1) << g
        else:
            for i in range(r0, r1):
                dev[i] = 0
            if code == wdk.CODE_REJECT:
                rejected |= np.int64(1) << g
    mode, stale = wdk.status_kernel(newest_valid, timeouts, failsafe_index, failsafe_timeout, now)
    xn, un, dun = _tick(x, du, u, A, B, C, L, K, rows, group_cfg, fuse, dev, cfg, u_trim,
                        mode == wdk.FAILSAFE_CODE, allocation)
    for i in range(xn.shape[0]):
        x[i] = xn[i]
    for i in range(un.shape[0]):
        u[i] = un[i]
    for i in range(dun.shape[0]):
        du[i] = dun[i]
    return xn, un, mode, used, stale, rejected


class FixedCore:
    """The control law on integers only.

    Everything the instance holds is an integer, an integer array, a string, a Q format or a
    :class:`~flight_controller.fixedpoint.FixedMatrix`; :meth:`step` uses no floating point.
    Floats appear only in the constructor, which turns the parameters into integers.

    Parameters
    ----------
    fixed : FixedGains
    params : LawParams, optional
    """

    def __init__(self, fixed: FixedGains, params: LawParams = LawParams()):
        gains = fixed.source
        self._x_fmt = fixed.x_fmt
        self._du_fmt = fixed.du_fmt
        self._A, self._B, self._K = fixed.A, fixed.B, fixed.K
        self._groups: tuple[FixedGroup, ...] = fixed.groups
        self._names = tuple(g.name for g in fixed.groups)
        self._u_trim = fixed.u_trim_bam
        self._du_max = int(fp.quantize(params.du_max_rad / TWO_PI, fixed.du_fmt))
        #: allocation constants (empty: the linear law); integers, set up here from floats once
        limit = alloc.POLAR_DU_MAX if fixed.allocation is not None and fixed.allocation.polar \
            else params.allocation_du_max_rad
        self._max_step = int(fp.quantize(params.slew_rate_dps / 360.0 * gains.dt_s, fixed.du_fmt))
        self._allocation = (np.zeros(0, np.int64) if fixed.allocation is None else fixed.allocation.with_limit(
            int(fp.quantize(limit / TWO_PI, fixed.du_fmt)), self._max_step))
        self._n, self._p = gains.n_states, gains.n_inputs
        self._watchdog = _make_watchdog(gains, params.failsafe_timeout_s)
        self._pack_kernel_operands(fixed)
        self.reset()

    def _pack_kernel_operands(self, fixed: FixedGains) -> None:
        xf, duf, groups = fixed.x_fmt, fixed.du_fmt, fixed.groups
        stages = [(fixed.A, xf), (fixed.B, duf), (fixed.K, xf)]
        stages += [(m, f) for g in groups for m, f in ((g.C, xf), (g.L, g.y_fmt))]
        #: True when the compiled tick is exact (else every step takes the toolkit path)
        self._compiled = all(_accumulators_cannot_overflow(m, f) for m, f in stages)
        self._C_all = np.concatenate([g.C.raw for g in groups], axis=0)
        self._L_all = np.concatenate([g.L.raw for g in groups], axis=1)
        self._rows = np.cumsum([0] + [g.C.shape[0] for g in groups]).astype(np.int64)
        self._group_cfg = np.array([[_shift(g.C, xf, g.y_fmt), _shift(g.L, g.y_fmt, xf),
                                     g.y_fmt.raw_min, g.y_fmt.raw_max] for g in groups], dtype=np.int64)
        self._cfg = np.array([_shift(fixed.A, xf, xf), _shift(fixed.B, duf, xf), xf.raw_min, xf.raw_max,
                              _shift(fixed.K, xf, duf), duf.raw_min, duf.raw_max,
                              self._du_max, self._max_step], dtype=np.int64)
        self._compiled = self._compiled and len(groups) <= _MAX_GROUPS
        # the one-call step: constant operands, and per-tick buffers the wrapper fills
        self._name_set = frozenset(self._names)
        self._shapes = tuple(g.y_trim.shape for g in groups)
        self._y_trim_all = np.concatenate([g.y_trim for g in groups]).astype(np.int64)
        self._y_dev_max_all = np.concatenate([g.y_dev_max for g in groups]).astype(np.int64)
        self._present = np.zeros(len(groups), dtype=np.bool_)
        self._ok = np.zeros(len(groups), dtype=np.bool_)
        self._stamps = np.zeros(len(groups), dtype=np.int64)
        self._y_raw = np.zeros(self._C_all.shape[0], dtype=np.int64)
        self._slices = tuple(slice(int(r0), int(r1)) for r0, r1 in zip(self._rows[:-1], self._rows[1:]))
        self._mask_names: dict[int, tuple[str, ...]] = {}

    def reset(self) -> None:
        """Start-up state: estimate at trim, command at trim, no samples seen (FAILSAFE)."""
        self._x = np.zeros(self._n, dtype=np.int64)
        self._u = self._u_trim.copy()
        self._du = np.zeros(self._B.shape[1], dtype=np.int64)
        self._watchdog.reset()

    @property
    def x_raw(self) -> np.ndarray:
        """State estimate, raw in the state Q format."""
        return self._x.copy()

    @property
    def u_bam(self) -> np.ndarray:
        """Last command, binary angles."""
        return self._u.copy()

    def set_state(self, x_raw, u_bam) -> None:
        """Overwrite the raw estimate and the last command (the watchdog state is kept)."""
        x = fp.as_int_array(x_raw, "x_raw").reshape(self._n)
        fp.require_in_format(x, self._x_fmt, "x_raw")
        self._x = x.copy()
        self._u = fp.bam_wrap(fp.as_int_array(u_bam, "u_bam").reshape(self._p))
        self._du = self._equivalent(self._u)

    def _equivalent(self, u_bam: np.ndarray) -> np.ndarray:
        """The input deviation the prediction uses for the applied angles (2^-32 turn)."""
        if not self._allocation.size:
            return fp.bam_diff(u_bam, self._u_trim)
        duf = self._du_fmt
        du = alloc.equivalent_bam(int(u_bam[0]), int(u_bam[1]), self._allocation, duf.raw_min, duf.raw_max)
        if self._B.shape[1] == 4:
            du += alloc.couple_bam(int(u_bam[1]), int(self._u_trim[1]), self._allocation, duf.raw_min, duf.raw_max)
        return np.array(du, dtype=np.int64)

    def _deviation(self, g: FixedGroup, y) -> np.ndarray | None:
        if y is None:
            return None
        try:
            y = fp.as_int_array(y, "measurement")
        except TypeError:
            return None
        if y.shape != g.y_trim.shape or np.any(y < g.y_fmt.raw_min) or np.any(y > g.y_fmt.raw_max):
            return None
        dev = fp.sub(y, g.y_trim, g.y_fmt)
        if np.any(dev > g.y_dev_max) or np.any(dev < -g.y_dev_max):
            return None
        return dev

    def step(self, now_ns: int, measurements: Mapping[str, tuple[int, np.ndarray | None]]) -> RawCommand:
        """Run one tick on raw integer measurements.

        Parameters
        ----------
        now_ns : int
            Tick time (ns), never decreasing.
        measurements : mapping of group name to (sample_ns, y_raw)
            ``y_raw``: int array (m_g,) of the raw measurement in the group's ``y_fmt``, or
            None for a sample already known to be invalid (it is rejected).
        """
        if not self._compiled:
            return self._step_reference(now_ns, measurements)
        now = self._watchdog.begin_tick(now_ns)
        if not self._name_set.issuperset(measurements):
            _unknown_groups(measurements, self._names)
        present, ok, y_raw = self._present, self._ok, self._y_raw
        for i, name in enumerate(self._names):
            present[i] = name in measurements
            if not present[i]:
                continue
            sample_ns, y = measurements[name]
            stamp = wdk.as_ns(sample_ns)
            good = stamp is not None and y is not None
            if good:
                try:
                    y = fp.as_int_array(y, "measurement")
                except TypeError:
                    good = False
            if good and y.shape == self._shapes[i]:
                y_raw[self._slices[i]] = y
            else:
                good = False
            ok[i] = good
            self._stamps[i] = 0 if stamp is None else kernel_stamp(stamp, now)
        return self._step_packed(now)

    def _step_packed(self, now: int) -> RawCommand:
        """The compiled tick on the samples the caller put into the per-tick buffers
        (``_present``, ``_ok``, ``_stamps``, ``_y_raw``; see :func:`_core_step`)."""
        wd = self._watchdog
        x, u, mode, used, stale, rejected = _core_step(
            now, self._present, self._ok, self._stamps, self._y_raw, self._y_trim_all,
            self._y_dev_max_all, wd.newest_valid_ns, wd.last_used_ns, wd.timeouts, wd.failsafe_index,
            wd.failsafe_timeout_ns, self._x, self._du, self._u, self._A.raw, self._B.raw, self._C_all,
            self._L_all, self._K.raw, self._rows, self._group_cfg, self._cfg, self._u_trim, self._allocation)
        return RawCommand(now, u, _MODES[mode], x, self._names_in(used), self._names_in(stale),
                          self._names_in(rejected))

    def _names_in(self, mask: int) -> tuple[str, ...]:
        """Names of the groups whose bit is set in ``mask``, in correction order (memoized)."""
        names = self._mask_names.get(mask)
        if names is None:
            names = tuple(n for i, n in enumerate(self._names) if (mask >> i) & 1)
            self._mask_names[mask] = names
        return names

    def _step_reference(self, now_ns: int, measurements: Mapping[str, tuple[int, np.ndarray | None]]) -> RawCommand:
        """:meth:`step` on the numpy toolkit (exact for any gains; the compiled tick's reference).

        Parameters
        ----------
        now_ns : int
            Tick time (ns), never decreasing.
        measurements : mapping of group name to (sample_ns, y_raw)
            ``y_raw``: int array (m_g,) of the raw measurement in the group's ``y_fmt``, or
            None for a sample already known to be invalid (it is rejected).
        """
        wd, xf, duf = self._watchdog, self._x_fmt, self._du_fmt
        now = wd.begin_tick(now_ns)
        _unknown_groups(measurements, self._names)
        x = fp.add(fp.matvec(self._A, self._x, xf, xf), fp.matvec(self._B, self._du, duf, xf), xf)
        used, rejected = [], []
        for i, g in enumerate(self._groups):
            if g.name not in measurements:
                continue
            sample_ns, y = measurements[g.name]
            dev = self._deviation(g, y)
            verdict = wd.offer(i, sample_ns, now, dev is not None)
            if verdict is Verdict.FUSE:
                innovation = fp.sub(dev, fp.matvec(g.C, x, xf, g.y_fmt), g.y_fmt)
                x = fp.add(x, fp.matvec(g.L, innovation, g.y_fmt, xf), xf)
                used.append(g.name)
            elif verdict is Verdict.REJECT:
                rejected.append(g.name)
        mode, stale = wd.status(now)
        if mode is Mode.FAILSAFE:
            target = fp.bam_add(self._u_trim, np.zeros(self._p, dtype=np.int64))
        elif self._allocation.size == _N_POLAR:
            d = fp.neg(fp.matvec(self._K, x, xf, duf), duf)
            target = np.array(alloc.allocate_polar_bam(int(d[0]), int(d[1]), int(self._u[0]), int(self._u[1]),
                                                       self._allocation), dtype=np.int64)
        elif self._allocation.size:
            d = fp.neg(fp.matvec(self._K, x, xf, duf), duf)
            target = np.array(alloc.allocate_bam(int(d[0]), int(d[1]), self._allocation), dtype=np.int64)
        else:
            du_target = np.clip(fp.neg(fp.matvec(self._K, x, xf, duf), duf), -self._du_max, self._du_max)
            target = fp.bam_add(self._u_trim, du_target)
        if self._allocation.size == _N_POLAR:
            self._u = np.array(alloc.coordinated_step_bam(int(self._u[0]), int(self._u[1]), int(target[0]),
                                                          int(target[1]), self._max_step), dtype=np.int64)
        else:
            self._u = fp.rate_limit_bam(self._u, target, self._max_step)
        self._du = self._equivalent(self._u)
        self._x = x
        return RawCommand(now, self._u.copy(), mode, x.copy(), tuple(used), stale, tuple(rejected))


class FixedLaw:
    """The fixed-point law with a float boundary; same interface as :class:`FloatLaw`.

    Parameters
    ----------
    fixed : FixedGains
        From :func:`flight_controller.gains.quantize`.
    params : LawParams, optional
    """

    def __init__(self, fixed: FixedGains, params: LawParams = LawParams()):
        self.fixed = fixed
        self.params = params
        self.core = FixedCore(fixed, params)
        self._groups = {g.name: g for g in fixed.groups}
        # sensor-driver buffers of the compiled step (floats stay here, outside the core)
        self._y = np.zeros(self.core._y_raw.shape, dtype=np.float64)
        self._scale = np.array([math.ldexp(1.0, g.y_fmt.frac_bits) for g in fixed.groups])
        self._raw_lo = np.array([g.y_fmt.raw_min for g in fixed.groups], dtype=np.int64)
        self._raw_hi = np.array([g.y_fmt.raw_max for g in fixed.groups], dtype=np.int64)
        self._x_lsb = fixed.x_fmt.lsb
        self._rad_per_bam = math.ldexp(2.0 * math.pi, -fp.BAM_BITS)
        # the per-tick hot path of step(): each group's slice of the buffer as a view, and the two
        # scale factors as arrays (array * array skips numpy's scalar promotion: the same products,
        # a third faster)
        core = self.core
        self._slots = tuple(zip(range(len(core._names)), core._names, core._shapes,
                                (self._y[sl] for sl in core._slices)))
        self._rad_per_bam_v = np.full(core._u.shape, self._rad_per_bam)
        self._x_lsb_v = np.full(core._x.shape, self._x_lsb)

    @classmethod
    def from_gains(cls, gains: Gains, params: LawParams = LawParams()) -> FixedLaw:
        """Quantize ``gains`` and build the law."""
        return cls(quantize(gains), params)

    def reset(self) -> None:
        self.core.reset()

    @property
    def x_hat(self) -> np.ndarray:
        """State estimate (deviation from trim, state units)."""
        return fp.to_float(self.core.x_raw, self.fixed.x_fmt)

    @property
    def u_rad(self) -> np.ndarray:
        """Last shaft angle command (rad)."""
        return fp.bam_to_rad(self.core.u_bam)

    def set_state(self, x_hat, u_rad) -> None:
        """Overwrite the estimate and the last command, quantized."""
        self.core.set_state(fp.quantize(x_hat, self.fixed.x_fmt), fp.rad_to_bam(u_rad))

    def _ingest(self, name: str, y) -> np.ndarray | None:
        """Sensor-driver step: float measurement to raw integers (None if not finite)."""
        g = self._groups[name]
        try:
            y = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if y.shape != g.y_trim.shape or not np.isfinite(y).all():
            return None
        return fp.quantize(y, g.y_fmt)

    def step(self, now_ns: int, measurements: Measurements) -> Command:
        """Run one tick (arguments as :meth:`FloatLaw.step`).

        Ingest and the whole integer tick each run as one compiled call; the result is
        bit-identical to :meth:`_step_reference`.
        """
        core = self.core
        if not core._compiled:
            return self._step_reference(now_ns, measurements)
        if not core._name_set.issuperset(measurements):
            _unknown_groups(measurements, core._names)
        present, ok, stamps = core._present, core._ok, core._stamps
        offered = []
        for i, name, shape, y_view in self._slots:
            if name not in measurements:
                present[i] = False
                continue
            present[i] = True
            sample_ns, y = measurements[name]
            try:
                y = np.asarray(y, dtype=np.float64)
            except (TypeError, ValueError):
                y = None
            good = y is not None and y.shape == shape
            if good:
                y_view[...] = y  # into self._y
            offered.append((i, wdk.as_ns(sample_ns), good))
        now = core._watchdog.begin_tick(now_ns)
        for i, stamp, good in offered:
            ok[i] = good and stamp is not None
            if stamp is not None:
                stamps[i] = kernel_stamp(stamp, now)
        sensor_driver.quantize_groups(self._y, core._rows, ok, self._scale, self._raw_lo, self._raw_hi,
                                      core._y_raw)
        rc = core._step_packed(now)
        return _command(t_ns=now, u_rad=rc.u_bam * self._rad_per_bam_v, u_bam=rc.u_bam, mode=rc.mode,
                        x_hat=rc.x_raw * self._x_lsb_v, used=rc.used, stale=rc.stale, rejected=rc.rejected)

    def warm(self) -> None:
        """Run the compiled ingest and tick once on scratch copies of the state; changes nothing.

        After a controller period asleep, the caches no longer hold the law's code and gains (a
        cold tick takes several times a warm one: docs/status.md, Performance). A realtime loop
        calls this a little before its deadline, off the critical path, so that the real tick
        finds them warm.
        """
        core = self.core
        if not core._compiled:
            return
        wd = core._watchdog
        now = wd.now_ns if wd.now_ns is not None else 0
        ok = np.ones_like(core._ok)
        y_raw = core._y_raw.copy()
        sensor_driver.quantize_groups(self._y, core._rows, ok, self._scale, self._raw_lo, self._raw_hi, y_raw)
        _core_step(now, np.ones_like(core._present), ok, core._stamps.copy(), y_raw, core._y_trim_all,
                   core._y_dev_max_all, wd.newest_valid_ns.copy(), wd.last_used_ns.copy(), wd.timeouts,
                   wd.failsafe_index, wd.failsafe_timeout_ns, core._x.copy(), core._du.copy(), core._u.copy(),
                   core._A.raw, core._B.raw, core._C_all, core._L_all, core._K.raw, core._rows, core._group_cfg,
                   core._cfg, core._u_trim, core._allocation)

    def _step_reference(self, now_ns: int, measurements: Measurements) -> Command:
        """:meth:`step` on numpy: :meth:`_ingest` and :meth:`FixedCore._step_reference`."""
        _unknown_groups(measurements, tuple(self._groups))
        raw = {name: (t, self._ingest(name, y)) for name, (t, y) in measurements.items()}
        rc = self.core._step_reference(now_ns, raw)
        return Command(rc.t_ns, fp.bam_to_rad(rc.u_bam), rc.u_bam, rc.mode,
                       fp.to_float(rc.x_raw, self.fixed.x_fmt), rc.used, rc.stale, rc.rejected)


# ----------------------------------------------------------------------------- error bound


@dataclass(frozen=True)
class StepErrorBound:
    """Worst-case distance between the fixed and the float law after one step.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Bound on ``|x_fixed - x_float|`` per state (state units).
    x_lsb : ndarray, shape (n,)
        The same in lsb of the state format.
    u_rad : float
        Bound on the shortest angle between the two commands (rad).
    u_bam : int
        The same in binary-angle lsb (2**-32 turn), including the rounding of the float
        command to a binary angle.
    """

    x: np.ndarray
    x_lsb: np.ndarray
    u_rad: float
    u_bam: int


def step_error_bound(fixed: FixedGains, params: LawParams = LawParams()) -> StepErrorBound:
    """Bound the fixed-vs-float difference after one step from the same state.

    Both laws start the tick from the same estimate and last command (the float law's set to the
    fixed law's values) and receive the same measurements. The bound holds when the estimate is
    within the design envelope ``|x| <= x_dev_max``, ``|du| <= du_max_rad`` and every measurement
    is within ``y_dev_max`` of trim (so nothing saturates), for any subset of fresh groups.

    It adds, through the step, with absolute values of the matrices: the entry errors of the
    quantized matrices times the largest operand, half an lsb per rounding (two in the predict,
    one per C and L product, one for K), one lsb of measurement quantization (sample and trim),
    half a binary-angle lsb each for the quantized trim, ``du_max`` and slew step, and a slack
    for the float law's own rounding. The limiter and the clamp do not amplify differences.
    """
    g, q = fixed.source, fixed.dequantize()
    lx, lb = fixed.x_fmt.lsb, TWO_PI * 2.0**-fp.BAM_BITS
    X = g.x_dev_max.astype(np.float64)
    B, Bq = g.B, q.B
    if g.B_couple is not None:
        B, Bq = np.hstack([g.B, g.B_couple]), np.hstack([q.B, q.B_couple])
    DU = np.full(B.shape[1], params.du_max_rad)
    err = (np.abs(q.A - g.A) @ X + np.abs(Bq - B) @ DU + np.abs(B) @ np.full(B.shape[1], 0.5 * lb)
           + 2 * 0.5 * lx)
    mag = np.abs(g.A) @ X + np.abs(B) @ DU
    for gs, gq, fg in zip(g.groups, q.groups, fixed.groups):
        ly = fg.y_fmt.lsb
        innovation_mag = gs.y_dev_max + np.abs(gs.C) @ mag
        innovation_err = ly + np.abs(gq.C - gs.C) @ mag + np.abs(gs.C) @ err + 0.5 * ly
        err = err + np.abs(gq.L - gs.L) @ innovation_mag + np.abs(gs.L) @ innovation_err + 0.5 * lx
        mag = mag + np.abs(gs.L) @ innovation_mag
    du_err = np.abs(q.K - g.K) @ mag + np.abs(g.K) @ err + 0.5 * lb
    u_err = float(np.max(du_err)) + 3 * 0.5 * lb
    x_bound = err * (1 + 1e-9) + 1e-12 * mag
    u_rad = u_err * (1 + 1e-9) + 1e-12
    return StepErrorBound(x=x_bound, x_lsb=x_bound / lx, u_rad=u_rad, u_bam=math.ceil(u_rad / lb + 0.5))
