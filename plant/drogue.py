"""Drogue terms: attitude kinematics, aerodynamic loads (paper eq. 29) and rigid-body rotation.

The drogue's CG is the last hose node (the simplest consistent coupling, docs/physics.md): translation
is shared with node n, so the hose load acts through the CG and only aerodynamic moments turn the
drogue. Body axes: X forward along the drogue axis, Y starboard, Z down. ``q_TB`` is the unit
quaternion (w, x, y, z) rotating body vectors into tanker axes.
"""

from __future__ import annotations

import math

import numpy as np
from .jit import inline_kernel

AERO_DRAG_AREA = 0
AERO_COEFFICIENTS = 1

# Layout of the coefficient vector ``coef`` (per radian).
CD0, CL_A, CM_A, CY_B, CN_B, CM_Q, CN_R, CL_P = range(8)
N_COEF = 8


@inline_kernel
def dcm_from_quat(q, C):
    """Rotation matrix C_TB (3, 3) of a unit quaternion q = (w, x, y, z): v_T = C_TB v_B."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    C[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    C[0, 1] = 2.0 * (x * y - w * z)
    C[0, 2] = 2.0 * (x * z + w * y)
    C[1, 0] = 2.0 * (x * y + w * z)
    C[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    C[1, 2] = 2.0 * (y * z - w * x)
    C[2, 0] = 2.0 * (x * z - w * y)
    C[2, 1] = 2.0 * (y * z + w * x)
    C[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@inline_kernel
def quat_derivative(q, w_B, qdot):
    """q' = 1/2 q (x) (0, w_B), w_B the body rates in rad/s."""
    p, qq, r = w_B[0], w_B[1], w_B[2]
    qdot[0] = 0.5 * (-q[1] * p - q[2] * qq - q[3] * r)
    qdot[1] = 0.5 * (q[0] * p + q[2] * r - q[3] * qq)
    qdot[2] = 0.5 * (q[0] * qq + q[3] * p - q[1] * r)
    qdot[3] = 0.5 * (q[0] * r + q[1] * qq - q[2] * p)


@inline_kernel
def rigid_body_rate_derivative(w_B, M_B, inertia, wdot):
    """Euler's equations for principal inertia: I w' = M - w x (I w), rad/s^2."""
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    p, q, r = w_B[0], w_B[1], w_B[2]
    wdot[0] = (M_B[0] - (iz - iy) * q * r) / ix
    wdot[1] = (M_B[1] - (ix - iz) * r * p) / iy
    wdot[2] = (M_B[2] - (iy - ix) * p * q) / iz


@inline_kernel
def aero_loads(C_TB, v_rel_T, w_B, rho, model, cds, s_ref, c_ref, coef, fin_coef, F_T, M_B, ab):
    """Aerodynamic force (tanker axes, N) and moment about the CG (body axes, N m) on the drogue.

    Parameters
    ----------
    C_TB : (3, 3) body-to-tanker rotation.
    v_rel_T : (3,) air velocity relative to the drogue, tanker axes, m/s.
    w_B : (3,) body rates, rad/s.
    rho : air density, kg/m^3.
    model : AERO_DRAG_AREA (F = 1/2 rho CdS |v| v) or AERO_COEFFICIENTS (paper eq. 29).
    cds : drag area, m^2. s_ref : reference area, m^2. c_ref : reference length, m.
    coef : (8,) baseline coefficients per radian (layout CD0.. CL_P).
    fin_coef : (6,) fin increments [CD, CL, CY, Cl, Cm, Cn] from the fin table, dimensionless.
    F_T, M_B : (3,) outputs. ab : (2,) output, angle of attack and sideslip, rad.

    Notes
    -----
    Body velocity relative to the air u_B = -C_BT v_rel; alpha = atan2(w, u), beta = asin(v/V).
    Wind-axis coefficients (C_D, C_Y, C_L) = (CD0 + dCD, CY_b beta + dCY, CL_a alpha + dCL) give
    F_B = q S C_BW (-C_D, C_Y, -C_L); moments q S c (Cl, Cm, Cn) with rate damping on (p, q, r) c/2V.
    """
    vx, vy, vz = v_rel_T[0], v_rel_T[1], v_rel_T[2]
    V2 = vx * vx + vy * vy + vz * vz
    V = math.sqrt(V2)
    # drogue velocity relative to air, body axes: u_B = -C_TB^T v_rel_T
    u = -(C_TB[0, 0] * vx + C_TB[1, 0] * vy + C_TB[2, 0] * vz)
    v = -(C_TB[0, 1] * vx + C_TB[1, 1] * vy + C_TB[2, 1] * vz)
    w = -(C_TB[0, 2] * vx + C_TB[1, 2] * vy + C_TB[2, 2] * vz)
    if V < 1e-9:
        for k in range(3):
            F_T[k] = 0.0
            M_B[k] = 0.0
        ab[0] = 0.0
        ab[1] = 0.0
        return
    alpha = math.atan2(w, u)
    sb = v / V
    if sb > 1.0:
        sb = 1.0
    elif sb < -1.0:
        sb = -1.0
    beta = math.asin(sb)
    ab[0] = alpha
    ab[1] = beta
    qbar = 0.5 * rho * V2
    if model == AERO_DRAG_AREA:
        k = 0.5 * rho * cds * V
        F_T[0] = k * vx
        F_T[1] = k * vy
        F_T[2] = k * vz
        for j in range(3):
            M_B[j] = 0.0
        return
    cD = coef[CD0] + fin_coef[0]
    cY = coef[CY_B] * beta + fin_coef[2]
    cL = coef[CL_A] * alpha + fin_coef[1]
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sbt = math.cos(beta), math.sin(beta)
    # F_B = q S C_BW (-cD, cY, -cL)
    fxw, fyw, fzw = -cD, cY, -cL
    fxb = ca * cb * fxw - ca * sbt * fyw - sa * fzw
    fyb = sbt * fxw + cb * fyw
    fzb = sa * cb * fxw - sa * sbt * fyw + ca * fzw
    qs = qbar * s_ref
    fxb *= qs
    fyb *= qs
    fzb *= qs
    for j in range(3):
        F_T[j] = C_TB[j, 0] * fxb + C_TB[j, 1] * fyb + C_TB[j, 2] * fzb
    h = c_ref / (2.0 * V)
    qsc = qs * c_ref
    M_B[0] = qsc * (coef[CL_P] * w_B[0] * h + fin_coef[3])
    M_B[1] = qsc * (coef[CM_A] * alpha + coef[CM_Q] * w_B[1] * h + fin_coef[4])
    M_B[2] = qsc * (coef[CN_B] * beta + coef[CN_R] * w_B[2] * h + fin_coef[5])


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Unit quaternion q_TB (w, x, y, z) from 3-2-1 Euler angles (yaw, pitch, roll), rad."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def quat_to_euler(q) -> tuple[float, float, float]:
    """3-2-1 Euler angles (roll, pitch, yaw), rad, of a unit quaternion q_TB (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_facing_wind(v_rel_T: np.ndarray) -> np.ndarray:
    """Attitude with the body X axis against the relative wind (alpha = beta = 0), zero roll."""
    d = -np.asarray(v_rel_T, dtype=float)
    yaw = math.atan2(d[1], d[0])
    pitch = math.atan2(-d[2], math.hypot(d[0], d[1]))
    return quat_from_euler(0.0, pitch, yaw)
