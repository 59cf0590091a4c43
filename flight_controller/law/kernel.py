"""The integer tick of the fixed-point law, compiled: sample checks, watchdog, predict, correct,
LQR, allocation and slew, on int64 only.

The arithmetic is that of the numpy toolkit in :mod:`flight_controller.fixedpoint`: exact int64
products of two words, one exact accumulator per row saturated once to int64 (the sum is kept as
``hi * 2**31 + lo`` as :func:`~flight_controller.fixedpoint.sum_sat64` does, so no gains can make
it wrap), round to nearest with ties away from zero, saturation into the target format, binary
angles. ``tests/law_oracle.py`` is the same law on that toolkit, the oracle this kernel is tested
against bit for bit.

Operands travel as named tuples: :class:`KernelGains` (constant, built once from the quantized
gains), :class:`WatchdogArrays` and :class:`LawState` (updated in place), :class:`Samples` (the
per-tick input buffers the caller fills).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from flight_controller import allocation as alloc
from flight_controller import fixedpoint as fp
from flight_controller import watchdog as wdk

_BAM_HALF = fp.BAM_HALF_TURN
_BAM_MASK = fp.BAM_TURN - 1
_LO_BITS = 31
_LO_MASK = (1 << _LO_BITS) - 1
_HI_LIMIT = 1 << (63 - _LO_BITS)
_INT64_MIN = fp.INT64_MIN
_INT64_MAX = fp.INT64_MAX
#: Most groups the step handles (its verdicts travel as bit masks of an int64).
MAX_GROUPS = 62
N_POLAR = alloc.N_POLAR_CONSTANTS  #: length of the polar allocation's constants (the kernel's switch)


class KernelGains(NamedTuple):
    """Constant integer operands of the tick.

    ``C`` (sum m_g, n) and ``L`` (n, sum m_g) stack the groups' matrices; group ``g`` owns
    rows/columns ``rows[g]:rows[g+1]``; ``group_cfg[g]`` = (C shift, L shift, y lo, y hi);
    ``cfg`` = (A shift, B shift, x lo, x hi, K shift, du lo, du hi, du_max, max_step);
    ``allocation``: the constants of :func:`flight_controller.allocation.allocate_bam` or
    ``allocate_polar_bam``, empty for the linear law. ``y_trim``, ``y_dev_max``: stacked raw
    trim and admissible deviation of the measurements.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L: np.ndarray
    K: np.ndarray
    rows: np.ndarray
    group_cfg: np.ndarray
    cfg: np.ndarray
    u_trim: np.ndarray
    y_trim: np.ndarray
    y_dev_max: np.ndarray
    allocation: np.ndarray


class WatchdogArrays(NamedTuple):
    """The watchdog's state and limits as the kernels of :mod:`flight_controller.watchdog` take them
    (ns; the three state arrays are updated in place)."""

    newest_valid: np.ndarray
    last_used: np.ndarray
    holdoff: np.ndarray
    timeouts: np.ndarray
    failsafe_index: int
    failsafe_timeout: int


class Samples(NamedTuple):
    """One tick's samples, per group ``g``: ``present[g]`` it has one; ``ok[g]`` it has an integer
    stamp and raw values of the right shape, in ``y[rows[g]:rows[g+1]]``; ``stamps[g]`` from
    :func:`~flight_controller.watchdog.kernel_stamp`."""

    present: np.ndarray
    ok: np.ndarray
    stamps: np.ndarray
    y: np.ndarray


class LawState(NamedTuple):
    """The law's state: estimate ``x`` (raw, state format), input deviation ``du`` the prediction
    applies (raw, deviation format; with the couple input two more entries), commands ``u`` (BAM)."""

    x: np.ndarray
    du: np.ndarray
    u: np.ndarray


def accumulators_cannot_overflow(matrix: fp.FixedMatrix, in_fmt: fp.QFormat) -> bool:
    """True if ``sum_j |raw_ij| * max|x_j| < 2**63`` for every row (Python ints, exact): then no
    accumulator of ``matrix @ x`` ever saturates."""
    largest_operand = max(-in_fmt.raw_min, in_fmt.raw_max)
    row_l1 = max((sum(abs(int(v)) for v in row) for row in matrix.raw.tolist()), default=0)
    return row_l1 * largest_operand <= fp.INT64_MAX


def shift(matrix: fp.FixedMatrix, in_fmt: fp.QFormat, out_fmt: fp.QFormat) -> int:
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
        # on the magnitude, as fp.rshift_round: no intermediate leaves int64 for any acc
        magnitude = acc if acc >= 0 else (np.int64(_INT64_MAX) if acc < -_INT64_MAX else -acc)
        q = (magnitude >> shift) + np.int64((magnitude & ((np.int64(1) << shift) - 1)) >= (np.int64(1) << (shift - 1)))
        if acc < 0:
            q = -q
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
    """``out = round_into(m @ v)``, each row's sum exact and saturated once to int64;
    ``m`` (r, c), ``v`` (c,), ``out`` (r,), every product of two words (|m v| <= 2**62)."""
    for i in range(m.shape[0]):
        acc_hi = np.int64(0)
        acc_lo = np.int64(0)
        for j in range(m.shape[1]):
            t = m[i, j] * v[j]
            acc_hi += t >> _LO_BITS
            acc_lo += t & _LO_MASK
        acc_hi += acc_lo >> _LO_BITS
        acc_lo &= _LO_MASK
        if acc_hi >= _HI_LIMIT:
            acc = np.int64(_INT64_MAX)
        elif acc_hi < -_HI_LIMIT:
            acc = np.int64(_INT64_MIN)
        else:
            acc = (acc_hi << _LO_BITS) + acc_lo
        out[i] = _round_into(acc, shift, lo, hi)


@numba.njit(cache=True)
def _bam_diff(a, b):
    return ((a - b + _BAM_HALF) & _BAM_MASK) - _BAM_HALF


@numba.njit(cache=True)
def tick(state, gains, fuse, dev, failsafe):
    """Predict, correct, LQR, allocate and slew on int64 (returns new ``x``, ``u``, ``du``).

    ``fuse[g]`` says whether to correct with group ``g``'s deviation ``dev[rows[g]:rows[g+1]]``;
    ``failsafe``: hold trim. The state is not written.
    """
    x, du, u = state.x, state.du, state.u
    A, B, C, L, K, rows, u_trim, allocation = (gains.A, gains.B, gains.C, gains.L, gains.K, gains.rows,
                                               gains.u_trim, gains.allocation)
    cfg, group_cfg = gains.cfg, gains.group_cfg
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
    polar = allocation.shape[0] == N_POLAR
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
def step(now, samples, watchdog, state, gains):
    """One whole tick on int64: check each present sample against its format and its admissible
    deviation around trim, offer it to the watchdog, then :func:`tick`.

    The watchdog arrays and the state are updated in place. Returns (new x, new u: copies of the
    state's, mode code, bit masks of the groups fused, stale and rejected).
    """
    present, ok, stamps, y = samples.present, samples.ok, samples.stamps, samples.y
    rows, group_cfg, y_trim, y_dev_max = gains.rows, gains.group_cfg, gains.y_trim, gains.y_dev_max
    n_groups = present.shape[0]
    fuse = np.zeros(n_groups, np.bool_)
    dev = np.zeros(gains.C.shape[0], np.int64)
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
        code = wdk.offer_kernel(watchdog.newest_valid, watchdog.last_used, watchdog.holdoff, watchdog.timeouts, g,
                                stamps[g], now, valid)
        if code == wdk.CODE_FUSE:
            fuse[g] = True
            used |= np.int64(1) << g
        else:
            for i in range(r0, r1):
                dev[i] = 0
            if code == wdk.CODE_REJECT:
                rejected |= np.int64(1) << g
    mode, stale = wdk.status_kernel(watchdog.newest_valid, watchdog.timeouts, watchdog.failsafe_index,
                                    watchdog.failsafe_timeout, now)
    xn, un, dun = tick(state, gains, fuse, dev, mode == wdk.FAILSAFE_CODE)
    for i in range(xn.shape[0]):
        state.x[i] = xn[i]
    for i in range(un.shape[0]):
        state.u[i] = un[i]
    for i in range(dun.shape[0]):
        state.du[i] = dun[i]
    return xn, un, mode, used, stale, rejected
