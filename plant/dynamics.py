"""Right-hand side of the hose-drogue equations, assembled from the pure terms of ``hose`` and
``drogue`` and the flow of ``environment``.

    P_i' = V_i,   m_i V_i' = F_i - t_i n_i + t_(i+1) n_(i+1)   (i = 1..n, tensions from the constraints)
    q_TB' = 1/2 q_TB (x) w_B,   I w_B' = M_aero - w_B x I w_B
"""

from __future__ import annotations

import numpy as np
from .jit import borrowing_kernel, kernel

from .drogue import aero_loads, dcm_from_quat, quat_derivative, rigid_body_rate_derivative
from .environment import air_velocity, drogue_air_velocity
from .hose import link_geometry_and_drag, node_accelerations, node_forces, solve_tensions
from .model import quaternion_offset, rate_offset, velocity_offset


@borrowing_kernel
def rhs(t_s, y, ydot, model, env, fin_coef, work):
    """Time derivative of the state.

    Parameters
    ----------
    t_s : float, time, s.
    y : (6n+7,) state (see ``plant.model``). ydot : (6n+7,) output.
    model : HoseDrogueModel. env : Environment.
    fin_coef : (6,) fin-increment coefficients [CD, CL, CY, Cl, Cm, Cn], held over the step.
    work : Work, scratch and diagnostics (tensions, drogue loads, alpha/beta).

    Notes
    -----
    The hose and drogue kernels are inlined here; ``sub``, ``diag``, ``sup`` and ``rhs`` of
    ``work`` (the tension solve's scratch) and ``A`` serve them as scratch before the tension solve.
    """
    n = model.n
    iv, iq, iw = velocity_offset(n), quaternion_offset(n), rate_offset(n)
    P, V, W, F = work.P, work.V, work.W, work.F
    for k in range(3):
        P[0, k] = model.p0_T[k]
        V[0, k] = 0.0
    for i in range(n):
        for k in range(3):
            P[i + 1, k] = y[3 * i + k]
            V[i + 1, k] = y[iv + 3 * i + k]
    work.out_of_mesh[0] += air_velocity(env, t_s, P, work.hints, W)
    link_geometry_and_drag(P, V, W, model.drag_on, model.d_outer, model.rho, model.nu, model.cd_fixed,
                           model.cf_fixed, work.r, work.length, work.nhat, work.D,
                           work.sub, work.sup, work.rhs, work.diag)

    q = y[iq: iq + 4]
    w_B = y[iw: iw + 3]
    dcm_from_quat(q, work.C_TB)
    drogue_air_velocity(env, t_s, P, W, work.v_rel_T)
    for k in range(3):
        work.v_rel_T[k] = work.v_rel_T[k] - V[n, k]
    aero_loads(work.C_TB, work.v_rel_T, w_B, model.rho, model.aero_model, model.cds, model.s_ref,
               model.c_ref, model.coef, fin_coef, work.F_aero_T, work.M_aero_B, work.alpha_beta)

    # external node forces: gravity, half of each adjacent link's drag, bending, drogue aero
    node_forces(work.D, work.length, work.nhat, model.m_node, model.g, model.ei, model.bend_on, work.F_aero_T,
                F, work.A, work.sub)
    solve_tensions(work.r, work.length, work.nhat, V, F, model.m_inv, model.rest_length,
                   model.bg_omega, model.bg_zeta, work.sub, work.diag, work.sup, work.rhs, work.tension)
    node_accelerations(F, work.tension, work.nhat, model.m_inv, work.A)

    for i in range(iv):
        ydot[i] = y[iv + i]  # P' = V
    for i in range(n):
        for k in range(3):
            ydot[iv + 3 * i + k] = work.A[i + 1, k]
    quat_derivative(q, w_B, ydot[iq: iq + 4])
    rigid_body_rate_derivative(w_B, work.M_aero_B, model.inertia, ydot[iw: iw + 3])


@kernel
def link_length_error(y, model):
    """Largest relative link-length error max |(|r_i| - l_i) / l_i|, dimensionless."""
    n = model.n
    worst = 0.0
    px, py, pz = model.p0_T[0], model.p0_T[1], model.p0_T[2]
    for i in range(n):
        x, yy, z = y[3 * i], y[3 * i + 1], y[3 * i + 2]
        li = np.sqrt((x - px) ** 2 + (yy - py) ** 2 + (z - pz) ** 2)
        e = abs(li - model.rest_length[i]) / model.rest_length[i]
        if e > worst:
            worst = e
        px, py, pz = x, yy, z
    return worst


@kernel
def mechanical_energy(y, model):
    """Kinetic plus gravitational energy of the hose nodes and drogue, J (potential zero at Z = 0).

    Notes
    -----
    E = sum 1/2 m_i |V_i|^2 - m_i g Z_i + 1/2 w_B . I w_B (Z is down).
    """
    n = model.n
    e = 0.0
    for i in range(n):
        m = model.m_node[i + 1]
        iv = velocity_offset(n) + 3 * i
        vx, vy, vz = y[iv], y[iv + 1], y[iv + 2]
        e += 0.5 * m * (vx * vx + vy * vy + vz * vz) - m * model.g * y[3 * i + 2]
    w = y[rate_offset(n): rate_offset(n) + 3]
    for k in range(3):
        e += 0.5 * model.inertia[k] * w[k] * w[k]
    return e
