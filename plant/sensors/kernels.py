"""Measurement kernels: pure functions of truth, pre-drawn standard normals and sensor state.

Every kernel reads row ``row`` of a block ``z`` of standard normals with a fixed layout, so the
random numbers a sensor consumes never depend on which of its noise terms are switched on: setting
one sigma to zero leaves every other term's sequence unchanged.

Configuration vectors hold per-sample (discrete) values, converted once from the parameters:
sigma of a white term, sigma of one bias random-walk step, LSB (0: none), saturation limit on the
LSB grid (0: none).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..jit import FASTMATH, kernel

# IMU configuration vector layout and normals per sample
ACC_SIGMA, GYR_SIGMA, ACC_WALK, GYR_WALK, ACC_LSB, GYR_LSB, ACC_LIMIT, GYR_LIMIT = range(8)
IMU_NORMALS = 12  # accel noise, gyro noise, accel bias walk, gyro bias walk (3 each)

ATT_SIGMA, RATE_SIGMA = range(2)
AHRS_NORMALS = 6  # attitude error rotation, rate noise

GM_PHI, GM_DRIVE = range(2)
DGPS_NORMALS = 3


@kernel
def adc(x, lsb, limit):
    """Round ``x`` to the LSB grid (``lsb`` > 0) and clamp to +-``limit`` (``limit`` > 0)."""
    if lsb > 0.0:
        x = math.floor(x / lsb + 0.5) * lsb
    if limit > 0.0:
        x = min(max(x, -limit), limit)
    return x


@kernel
def _sum_is_finite(v):
    total = 0.0
    for i in range(v.shape[0]):
        total += v[i]
    return math.isfinite(total)


_C_VECTOR = numba.float64[::1]


# Compiled for exactly these types, eagerly: any other argument (another dtype, a non-contiguous
# array, a list) is a TypeError instead of a new specialization, so the caller needs no Python
# type checks of its own (numba's dispatcher makes them anyway).
@numba.njit(numba.boolean(_C_VECTOR, _C_VECTOR, _C_VECTOR, _C_VECTOR, numba.float64, numba.float64),
            cache=True, fastmath=set(FASTMATH), error_model="numpy")
def truth_ok(p_D_T, a_D_T, q_TB, w_B, g, quat_tol):
    """True when a sensor truth passes the checks of :class:`plant.sensors.suite.SensorTruth`.

    The same tests in one compiled call: shapes (3,), (3,), (4,), (3,); each vector's sum is
    finite (NaN and inf propagate into it); ``g`` is finite; ``|q_TB|`` is within ``quat_tol`` of
    1; every sum taken in the same order as there, so that the two accept exactly the same values.
    Arguments: C-contiguous float64 arrays and floats, else TypeError.
    """
    if p_D_T.shape[0] != 3 or a_D_T.shape[0] != 3 or q_TB.shape[0] != 4 or w_B.shape[0] != 3:
        return False
    if not (_sum_is_finite(p_D_T) and _sum_is_finite(a_D_T) and _sum_is_finite(q_TB)
            and _sum_is_finite(w_B) and math.isfinite(g)):
        return False
    norm2 = 0.0
    for i in range(q_TB.shape[0]):
        norm2 += q_TB[i] * q_TB[i]
    return abs(math.sqrt(norm2) - 1.0) <= quat_tol


@kernel
def specific_force(q_TB, a_T, g, f_B):
    """f_B = C_BT (a_T - g_T), g_T = (0, 0, g): what an accelerometer at the CG reads, m/s^2."""
    w, x, y, z = q_TB[0], q_TB[1], q_TB[2], q_TB[3]
    d0, d1, d2 = a_T[0], a_T[1], a_T[2] - g
    # rows of C_BT are the columns of C_TB (plant.drogue.dcm_from_quat)
    f_B[0] = (1.0 - 2.0 * (y * y + z * z)) * d0 + 2.0 * (x * y + w * z) * d1 + 2.0 * (x * z - w * y) * d2
    f_B[1] = 2.0 * (x * y - w * z) * d0 + (1.0 - 2.0 * (x * x + z * z)) * d1 + 2.0 * (y * z + w * x) * d2
    f_B[2] = 2.0 * (x * z + w * y) * d0 + 2.0 * (y * z - w * x) * d1 + (1.0 - 2.0 * (x * x + y * y)) * d2


@kernel
def imu_measure(q_TB, w_B, a_T, g, z, row, cfg, bias, extra, out):
    """One IMU sample into ``out`` (6,): specific force (m/s^2) then rates (rad/s), body axes.

    ``bias`` (6,) is the bias at this sample; it is advanced by one random-walk step afterwards.
    ``extra`` (6,) is added before the ADC (injected faults, :mod:`plant.faults`); its zeros add
    nothing, not even a sign change of a zero.
    """
    specific_force(q_TB, a_T, g, out)
    for i in range(3):
        f = out[i] + bias[i] + cfg[ACC_SIGMA] * z[row, i]
        w = w_B[i] + bias[3 + i] + cfg[GYR_SIGMA] * z[row, 3 + i]
        if extra[i] != 0.0:
            f += extra[i]
        if extra[3 + i] != 0.0:
            w += extra[3 + i]
        out[i] = adc(f, cfg[ACC_LSB], cfg[ACC_LIMIT])
        out[3 + i] = adc(w, cfg[GYR_LSB], cfg[GYR_LIMIT])
    for i in range(3):
        bias[i] += cfg[ACC_WALK] * z[row, 6 + i]
        bias[3 + i] += cfg[GYR_WALK] * z[row, 9 + i]


@kernel
def ahrs_measure(q_TB, w_B, z, row, cfg, out):
    """One AHRS output into ``out`` (7,): attitude q_TB (w, x, y, z), then rates (rad/s).

    The attitude is the truth turned by a small body-axis rotation ``exp(dtheta)`` with
    ``dtheta ~ N(0, sigma^2 I)`` (so the error rotation vector has exactly that distribution),
    normalized, with w >= 0.
    """
    s = cfg[ATT_SIGMA]
    e0, e1, e2 = s * z[row, 0], s * z[row, 1], s * z[row, 2]
    angle = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    ew, k = 1.0, 0.0
    if angle > 0.0:
        ew, k = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
    ex, ey, ez = k * e0, k * e1, k * e2
    w, x, y, zz = q_TB[0], q_TB[1], q_TB[2], q_TB[3]
    qw = w * ew - x * ex - y * ey - zz * ez
    qx = w * ex + x * ew + y * ez - zz * ey
    qy = w * ey - x * ez + y * ew + zz * ex
    qz = w * ez + x * ey - y * ex + zz * ew
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if qw < 0.0:
        n = -n
    out[0], out[1], out[2], out[3] = qw / n, qx / n, qy / n, qz / n
    for i in range(3):
        out[4 + i] = w_B[i] + cfg[RATE_SIGMA] * z[row, 3 + i]


@kernel
def dgps_measure(p_D_T, p_TA_T, z, row, cfg, err, out):
    """One baseline into ``out`` (3,): p_D_T - p_TA_T + err, m; then err takes one Gauss-Markov step.

    err_(k+1) = phi err_k + drive n_k with phi = exp(-T / tau), drive = sigma sqrt(1 - phi^2), so a
    stationary err (sigma per axis) stays stationary; phi = 0 is white noise.
    """
    for i in range(3):
        out[i] = p_D_T[i] - p_TA_T[i] + err[i]
        err[i] = cfg[GM_PHI] * err[i] + cfg[GM_DRIVE] * z[row, i]


def saturation_limit(range_si: float, lsb: float) -> float:
    """The largest value on the LSB grid within +-range (0: no saturation)."""
    if range_si <= 0.0 or lsb <= 0.0:
        return float(range_si)
    return float(np.floor(range_si / lsb * (1.0 + 1e-12)) * lsb)
