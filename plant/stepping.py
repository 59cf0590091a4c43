"""Stepping the whole plant: RK4 steps of the hose and drogue with the fins' servos and
fin-increment lookup, the steady fields held per step, the drogue's motion sampled on the way.

Per integration step of length h, one evaluation of each slow input, taken at the middle of the
step and held over the four RK4 stages (the midpoint rule, so the hold costs O(h^2) globally,
not the O(h) of a hold at the step's start):
- the steady flow fields (if the environment holds them per step), sampled at the nodes' predicted
  midpoint positions P + h/2 V and at t + h/2;
- the servos move toward the command (lag, 400 deg/s slew, shortest way round; discrete at the
  step), and the fin increments are looked up at the shaft angle halfway through that move;
- alpha and beta for that lookup are extrapolated linearly from their values at the midpoints of
  the two previous steps (``FinActuators.alpha_beta_mid_rad``). Those come from the RK4 midpoint
  stages, which see the same held fields as the forces; the values at a step's end would not (they
  see the fields of the step's middle, an O(h) error that would make the whole scheme first order).
``tests/test_plant_convergence.py`` measures the order.
"""

from __future__ import annotations

import math
import numpy as np

from .dynamics import rhs
from .environment import ON_HELD, sample_steady_fields
from .fins.servo import servo_step_rings
from .fins.table import fin_coefficients
from .integrator import rk4_after_stage, rk4_combine, rk4_stage_input, rk4_stage_time
from .jit import borrowing_kernel, inline_kernel
from .model import drogue_offset, quaternion_offset, rate_offset, velocity_offset

# The right-hand side inlined at the numba-IR level, for the one call site in the stepping loop of
# :func:`advance_with_fins`. Called instead, each stage passes its ~90 arrays by value through the
# stack, and whether LLVM inlines the call depends on unrelated edits (docs/status.md, Performance).
_rhs_inline = inline_kernel(rhs.py_func)

_TWO_PI = 2.0 * math.pi


@inline_kernel
def _all_finite(y):
    """True if no entry of ``y`` is NaN or infinite."""
    for i in range(y.shape[0]):
        if not math.isfinite(y[i]):
            return False
    return True


@inline_kernel
def _short_way(d):
    """An angle difference mapped to [-pi, pi), rad (the servo moves less than half a turn a step)."""
    return d - _TWO_PI * math.floor(d / _TWO_PI + 0.5)


@borrowing_kernel
def rk4_step(y, t_ns, dt_ns, quat_index, model, env, fin_coef, work, stages):
    """One RK4 step of the plant's right-hand side (``plant.integrator`` scheme); returns t + dt, ns.

    ``stages`` (5, N) is scratch for k1..k4 and the stage state.
    """
    dt = dt_ns * 1e-9
    t = t_ns * 1e-9
    for stage in range(4):  # one inlined right-hand side (see ``_rhs_inline``)
        _rhs_inline(rk4_stage_time(stage, t, dt), rk4_stage_input(stage, y, stages), stages[stage], model, env,
                    fin_coef, work)
        rk4_after_stage(stage, y, stages, dt)
    rk4_combine(y, stages[0], stages[1], stages[2], stages[3], dt, quat_index)
    return t_ns + dt_ns


@borrowing_kernel
def plant_steps(y, t_ns, dt_ns, n_steps, quat_index, model, env, fin_coef, work, stages):
    """``n_steps`` RK4 steps with fixed fin increments; refreshes ``work`` at the end; returns t, ns
    (-1 if the state is no longer finite)."""
    for _ in range(n_steps):
        t_ns = rk4_step(y, t_ns, dt_ns, quat_index, model, env, fin_coef, work, stages)
    rhs(t_ns * 1e-9, y, stages[0], model, env, fin_coef, work)
    return t_ns if _all_finite(y) else -1


@borrowing_kernel
def _sample_motion(t_ns, y, model, env, fin_coef, work, stages, row):
    """Refresh ``work`` for the state ``y`` at ``t_ns`` and copy the drogue's motion into ``row`` (13,).

    A call of its own (once per grid point, not per stage), so that the stepping loop keeps a single
    inlined copy of the right-hand side.
    """
    n = model.n
    rhs(t_ns * 1e-9, y, stages[0], model, env, fin_coef, work)
    ip, iq, iw = drogue_offset(n), quaternion_offset(n), rate_offset(n)
    for k in range(3):
        row[k] = y[ip + k]
        row[3 + k] = work.A[n, k]
        row[10 + k] = y[iw + k]
    for k in range(4):
        row[6 + k] = y[iq + k]


#: Columns of a motion row of :func:`advance_with_fins`: p_D_T, a_D_T, q_TB, w_B.
MOTION_COLUMNS = 13


@borrowing_kernel
def advance_with_fins(y, t_ns, dt_ns, n_steps, quat_index, model, env, fin_coef, work, act, stages,
                      every_ns, motion):
    """``n_steps`` steps of servo update, fin lookup and one RK4 step; returns the new time, ns, or
    -1 if the state is no longer finite (checked here: a numpy check in the caller cost ~4 us a
    call in the closed loop).

    Each step holds the steady fields and the fin increments at their midpoint values (module
    notes). On entry ``work.alpha_beta`` must describe the current state (the caller's refresh);
    it seeds the alpha/beta history the first two steps lack. ``work`` describes the final state
    on return.

    On the way, at every step end before the last whose time is a multiple of ``every_ns`` (ns),
    ``work`` is refreshed for that state, exactly as a call ending there would leave it, and the
    drogue's motion is copied into the next row of ``motion`` (K, 13; :data:`MOTION_COLUMNS`):
    p_D_T (m), a_D_T (m/s^2), q_TB, w_B (rad/s), what :meth:`plant.plant.Plant.drogue_motion`
    would show then. So one call does what would otherwise take several (in the closed loop a
    call costs ~10 us of argument unboxing), to the last bit the same. ``motion`` needs a row for
    each such time.
    """
    dt = dt_ns * 1e-9
    h = 0.5 * dt
    n = model.n
    mid = act.state.alpha_beta_mid_rad
    angle, servo = act.state.angle_rad, act.params.servo
    rows = 0
    for s in range(n_steps):
        t = t_ns * 1e-9
        if env.params.on[ON_HELD] != 0:
            for i in range(n):
                for k in range(3):
                    work.P[i + 1, k] = y[3 * i + k] + h * y[velocity_offset(n) + 3 * i + k]
            work.out_of_mesh[0] += sample_steady_fields(env, t + h, work.P, work.hints)
        f0 = angle[0]
        a0 = angle[1]
        servo_step_rings(angle, act.cmd_rad, dt, servo[0], servo[1], servo[2], servo[3], angle,
                         act.state.measured_rad)
        if mid[1, 0] == mid[1, 0]:
            alpha, beta = 2.0 * mid[0, 0] - mid[1, 0], 2.0 * mid[0, 1] - mid[1, 1]
        elif mid[0, 0] == mid[0, 0]:  # one step of history: hold its value
            alpha, beta = mid[0, 0], mid[0, 1]
        else:  # none: the current state's
            alpha, beta = work.alpha_beta[0], work.alpha_beta[1]
        fin_coefficients(act.params.table, alpha, beta, f0 + 0.5 * _short_way(angle[0] - f0),
                         a0 + 0.5 * _short_way(angle[1] - a0), fin_coef)
        # RK4 (the scheme of ``rk4_step``), keeping alpha and beta of the first midpoint stage. The
        # stages loop around one inlined right-hand side (see ``_rhs_inline``; inlined at all four
        # sites the kernel took two minutes to compile).
        for stage in range(4):
            _rhs_inline(rk4_stage_time(stage, t, dt), rk4_stage_input(stage, y, stages), stages[stage], model,
                        env, fin_coef, work)
            if stage == 1:
                for c in range(2):
                    mid[1, c] = mid[0, c]
                    mid[0, c] = work.alpha_beta[c]
            rk4_after_stage(stage, y, stages, dt)
        rk4_combine(y, stages[0], stages[1], stages[2], stages[3], dt, quat_index)
        t_ns += dt_ns
        if s + 1 < n_steps and t_ns % every_ns == 0:
            _sample_motion(t_ns, y, model, env, fin_coef, work, stages, motion[rows])
            rows += 1
    rhs(t_ns * 1e-9, y, stages[0], model, env, fin_coef, work)
    return t_ns if _all_finite(y) else -1
