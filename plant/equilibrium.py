"""Static equilibrium of the hose-drogue system, solved directly by shooting from the drogue.

At rest every node balances t_i n_i = F_i + t_(i+1) n_(i+1) (t_(n+1) = 0): starting at the drogue,
each link is aligned with the tension it carries, which fixes the next node up the hose. The shot
ends at some point P_0'; the whole shape is translated by p_0 - P_0' and shot again until the gap
closes (in uniform flow one translation suffices; in a flow field the loads depend on position).
Bending forces and the air velocity at the nodes are taken from the previous shape (fixed point,
under-relaxed when it stops contracting: with short stiff links the lagged bending would
otherwise diverge). The drogue's attitude is trimmed so that its aerodynamic moment vanishes.

The shot shape is then polished by Newton's method (MINPACK ``hybr``) on the dynamic right-hand
side itself: node accelerations and the drogue's pitch and yaw accelerations at rest, as functions
of the node positions and the drogue's pitch and yaw. The residual reported is the largest node
acceleration of that right-hand side at the solution: the equations the simulation integrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import fsolve, root

from .drogue import AERO_COEFFICIENTS, aero_loads, dcm_from_quat, quat_from_euler, quat_to_euler
from .dynamics import rhs
from .environment import air_velocity, drogue_air_velocity
from .hose import bending_forces, link_drag
from .model import HoseDrogueModel, StateLayout, make_work, pack_state

FinCoefFn = Callable[[float, float], np.ndarray]


@dataclass(frozen=True)
class Equilibrium:
    """A static configuration.

    Attributes
    ----------
    P_T : (n+1, 3) node positions incl. the tow point, m, tanker axes.
    q_TB : (4,) drogue attitude quaternion.
    tension_n : (n,) link tensions, N (link 1 at the tow point first).
    alpha_rad, beta_rad : drogue aerodynamic angles at trim, rad.
    residual_mps2 : largest node acceleration of the dynamic model at this state, m/s^2.
    converged : bool. iterations : int.
    """

    P_T: np.ndarray
    q_TB: np.ndarray
    tension_n: np.ndarray
    alpha_rad: float
    beta_rad: float
    residual_mps2: float
    converged: bool
    iterations: int

    @property
    def p_drogue_rel_T(self) -> np.ndarray:
        """Drogue (hose end) position relative to the tow point, tanker axes, m."""
        return self.P_T[-1] - self.P_T[0]

    def state(self) -> np.ndarray:
        """The model state vector at rest in this configuration."""
        n = self.P_T.shape[0] - 1
        return pack_state(self.P_T[1:], np.zeros((n, 3)), self.q_TB, np.zeros(3))


def _zero_fins(alpha: float, beta: float) -> np.ndarray:
    return np.zeros(6)


def trim_drogue(model: HoseDrogueModel, v_rel_T: np.ndarray, fin_coef_fn: FinCoefFn = _zero_fins):
    """Drogue attitude (zero roll) at which the pitch and yaw aerodynamic moments vanish.

    Returns
    -------
    q_TB : (4,) quaternion. F_T : (3,) aerodynamic force, N. alpha, beta : rad.
    """
    v = np.asarray(v_rel_T, dtype=float)
    yaw0 = math.atan2(-v[1], -v[0])
    pitch0 = math.atan2(v[2], math.hypot(v[0], v[1]))
    C = np.zeros((3, 3))
    F = np.zeros(3)
    M = np.zeros(3)
    ab = np.zeros(2)
    w0 = np.zeros(3)

    def loads(x):
        q = quat_from_euler(0.0, pitch0 + x[0], yaw0 + x[1])
        dcm_from_quat(q, C)
        aero_loads(C, v, w0, model.rho, model.aero_model, model.cds, model.s_ref, model.c_ref,
                   model.coef, np.zeros(6), F, M, ab)
        fin = np.asarray(fin_coef_fn(ab[0], ab[1]), dtype=float)
        aero_loads(C, v, w0, model.rho, model.aero_model, model.cds, model.s_ref, model.c_ref,
                   model.coef, fin, F, M, ab)
        return q, fin

    if model.aero_model == AERO_COEFFICIENTS:
        scale = 0.5 * model.rho * float(v @ v) * model.s_ref * model.c_ref

        def moments(x):
            loads(x)
            return [M[1] / scale, M[2] / scale]

        # a good start for the Newton polish, which trims the attitude exactly
        x, _, _, _ = fsolve(moments, [0.0, 0.0], xtol=1e-10, full_output=True)
    else:
        x = np.zeros(2)
    q, _ = loads(x)
    return q, F.copy(), float(ab[0]), float(ab[1])


def solve_equilibrium(
    model: HoseDrogueModel,
    env,
    *,
    t_s: float = 0.0,
    fin_coef_fn: FinCoefFn = _zero_fins,
    initial_P_T: np.ndarray | None = None,
    tol_m: float = 1e-10,
    max_iterations: int = 200,
) -> Equilibrium:
    """Solve the static configuration.

    Parameters
    ----------
    model : HoseDrogueModel.
    env : Environment, evaluated at time ``t_s`` (steady).
    fin_coef_fn : callable (alpha, beta) -> (6,) fin-increment coefficients (zero by default).
    initial_P_T : (n+1, 3) starting shape; default a straight hose trailing 10 deg down.
    tol_m : convergence on the largest node displacement between iterations and the closure gap, m.
    max_iterations : outer iterations.
    """
    n = model.n
    l = model.rest_length
    p0 = model.p0_T
    if initial_P_T is None:
        s = np.concatenate(([0.0], np.cumsum(l)))
        th = math.radians(10.0)
        P = p0 + np.stack([-s * math.cos(th), np.zeros_like(s), s * math.sin(th)], axis=1)
    else:
        P = np.array(initial_P_T, dtype=float)
    W = np.zeros((n + 1, 3))
    hints = np.full((2, n + 1), -1, dtype=np.int64)
    V2 = np.zeros((2, 3))
    W2 = np.zeros((2, 3))
    len1 = np.zeros(1)
    nh1 = np.zeros((1, 3))
    D1 = np.zeros((1, 3))
    Fb = np.zeros((n + 1, 3))
    tension = np.zeros(n)
    nhat = np.zeros((n, 3))

    def half_drag(i_link: int, direction: np.ndarray) -> np.ndarray:
        """Half the drag of link i_link (0-based, nodes i_link..i_link+1) for a given direction."""
        if not model.drag_on:
            return np.zeros(3)
        W2[0] = W[i_link]
        W2[1] = W[i_link + 1]
        len1[0] = l[i_link]
        nh1[0] = direction
        link_drag(V2, W2, len1, nh1, model.d_outer, model.rho, model.nu, model.cd_fixed, model.cf_fixed, D1)
        return 0.5 * D1[0]

    converged = False
    it = 0
    relax = 1.0
    last_change = math.inf
    q_TB = np.array([1.0, 0.0, 0.0, 0.0])
    alpha = beta = 0.0
    w_drogue = np.zeros(3)
    for it in range(1, max_iterations + 1):
        air_velocity(env, t_s, P, hints, W)
        drogue_air_velocity(env, t_s, P, W, w_drogue)  # W[n], plus a drogue-only gust
        Fb[:] = 0.0
        if model.bend_on:
            seg = P[1:] - P[:-1]
            lengths = np.linalg.norm(seg, axis=1)
            bending_forces(lengths, seg / lengths[:, None], model.ei, Fb)
        q_TB, F_dro, alpha, beta = trim_drogue(model, w_drogue, fin_coef_fn)
        newP = np.empty_like(P)
        newP[n] = P[n]
        carried = np.zeros(3)  # t_(i+1) n_(i+1)
        for i in range(n, 0, -1):
            base = Fb[i] + model.m_node[i] * model.g * np.array([0.0, 0.0, 1.0]) + carried
            if i == n:
                base = base + F_dro
            else:
                base = base + half_drag(i, nhat[i])  # the link below, already placed
            d = nhat[i - 1] if it > 1 else (P[i] - P[i - 1]) / l[i - 1]
            for _ in range(50):
                f = base + half_drag(i - 1, d)
                d_new = f / np.linalg.norm(f)
                if np.max(np.abs(d_new - d)) < 1e-15:
                    d = d_new
                    break
                d = d_new
            f = base + half_drag(i - 1, d)
            tension[i - 1] = np.linalg.norm(f)
            nhat[i - 1] = d
            carried = f
            newP[i - 1] = newP[i] - l[i - 1] * d
        gap = p0 - newP[0]
        newP += gap
        change = float(np.max(np.abs(newP - P)))
        if change > last_change:
            relax = max(0.5 * relax, 1e-3)
        last_change = change
        P = P + relax * (newP - P)
        if change < tol_m and float(np.max(np.abs(gap))) < tol_m:
            converged = True
            break
    P[0] = p0
    return _polish(model, env, t_s, fin_coef_fn, P, q_TB, it, converged)


def _polish(model, env, t_s, fin_coef_fn, P, q_TB, iterations, shot_converged) -> Equilibrium:
    """Newton on the dynamic model's accelerations at rest (see module notes)."""
    n = model.n
    lay = StateLayout(n)
    m = 3 * n  # the unknowns x: the node positions (3n), then the drogue's pitch and yaw offsets
    work = make_work(n)
    y = pack_state(P[1:], np.zeros((n, 3)), q_TB, np.zeros(3))
    ydot = np.zeros_like(y)
    _, pitch0, yaw0 = quat_to_euler(q_TB)
    scale = np.full(m + 2, 1.0)

    def residual(x):
        y[lay.positions] = x[:m]
        y[lay.quaternion] = quat_from_euler(0.0, pitch0 + x[m], yaw0 + x[m + 1])
        fin = np.asarray(fin_coef_fn(work.alpha_beta[0], work.alpha_beta[1]), dtype=float)
        rhs(t_s, y, ydot, model, env, fin, work)
        r = np.empty(m + 2)
        r[:m] = ydot[lay.velocities]  # the node accelerations
        r[m:] = ydot[lay.body_rates][1:]  # q', r'
        return r * scale

    x0 = np.concatenate([P[1:].ravel(), [0.0, 0.0]])
    residual(x0)  # sets alpha/beta for the fin lookup
    sol = root(residual, x0, method="hybr", options={"xtol": 1e-13})
    x = sol.x if np.max(np.abs(residual(sol.x))) <= np.max(np.abs(residual(x0))) else x0
    r = residual(x)
    acc = r[:m].reshape(n, 3)
    res = float(np.max(np.linalg.norm(acc, axis=1)))
    P = P.copy()
    P[1:] = x[:m].reshape(n, 3)
    q = y[lay.quaternion].copy()
    converged = bool(res < 1e-6 and np.max(np.abs(r[m:])) < 1e-6)
    return Equilibrium(P_T=P, q_TB=q, tension_n=work.tension.copy(), alpha_rad=float(work.alpha_beta[0]),
                       beta_rad=float(work.alpha_beta[1]), residual_mps2=res, converged=converged,
                       iterations=iterations)
