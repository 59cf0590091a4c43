"""Fixed-step classical Runge-Kutta (RK4), separate from any right-hand side.

``f(t_s, y, ydot, *args)`` writes dy/dt into ``ydot``. Time is carried as integer nanoseconds so
that steps never accumulate rounding; the float seconds handed to ``f`` are derived from it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _normalize_quaternion(y, q0):
    if q0 >= 0:
        s = np.sqrt(y[q0] ** 2 + y[q0 + 1] ** 2 + y[q0 + 2] ** 2 + y[q0 + 3] ** 2)
        for k in range(4):
            y[q0 + k] /= s


# Not cached: numba's cache cannot hold functions that take another dispatcher as an argument
# ("underlying object has vanished" on reload). Compiling these small loops costs ~0.3 s per process.
@njit
def rk4_steps(f, y, t_ns, dt_ns, n_steps, quat_index, args):
    """Advance ``y`` in place by ``n_steps`` RK4 steps of ``dt_ns``; returns the new time in ns.

    Parameters
    ----------
    f : njit function f(t_s, y, ydot, *args).
    y : (N,) state, updated in place.
    t_ns, dt_ns : int, start time and step, ns.
    n_steps : int.
    quat_index : int, start of a unit quaternion in y to renormalize after each step (-1: none).
    args : tuple passed through to f.

    Notes
    -----
    y_(k+1) = y_k + dt/6 (k1 + 2 k2 + 2 k3 + k4); the quaternion is projected back to unit norm.
    """
    stages = np.empty((5, y.shape[0]))
    return _rk4_loop(f, y, t_ns, dt_ns, n_steps, quat_index, args, stages)


# Without reference counting (numba's private ``_nrt=False``; nothing here allocates or returns
# an array): with it, every call of ``f`` increfs and decrefs each array in ``args`` (about 60
# atomic operations per call), which numba's pruning pass cannot remove across the loop.
@njit(_nrt=False)
def _rk4_loop(f, y, t_ns, dt_ns, n_steps, quat_index, args, stages):
    """The stepping loop of :func:`rk4_steps`; ``stages`` : (5, N) scratch (k1..k4, y_trial)."""
    dt = dt_ns * 1e-9
    for _ in range(n_steps):
        t = t_ns * 1e-9
        for stage in range(4):
            f(rk4_stage_time(stage, t, dt), rk4_stage_input(stage, y, stages), stages[stage], *args)
            rk4_after_stage(stage, y, stages, dt)
        rk4_combine(y, stages[0], stages[1], stages[2], stages[3], dt, quat_index)
        t_ns += dt_ns
    return t_ns


# The scheme in pieces, for steppers bound to one right-hand side (binding it at compile time,
# instead of passing it as an argument, lets numba cache them). A step is
#     for stage in range(4):
#         f(rk4_stage_time(stage, t, dt), rk4_stage_input(stage, y, stages), stages[stage])
#         rk4_after_stage(stage, y, stages, dt)
#     rk4_combine(y, stages[0], stages[1], stages[2], stages[3], dt, quat_index)
# with ``stages`` (5, N): k1..k4 and the stage state.
@njit(cache=True)
def rk4_stage_time(stage, t, dt):
    """Time of RK4 stage 0..3, s: t, t + dt/2, t + dt/2, t + dt."""
    if stage == 0:
        return t
    if stage == 3:
        return t + dt
    return t + 0.5 * dt


# inlined at the numba-IR level: it returns a view of ``stages``, which a compiled call without
# reference counting (the steppers') may not
@njit(cache=True, inline="always")
def rk4_stage_input(stage, y, stages):
    """State at which stage 0..3 is evaluated: y itself, then the stage state ``stages[4]``."""
    return y if stage == 0 else stages[4]


@njit(cache=True)
def rk4_after_stage(stage, y, stages, dt):
    """The next stage's state from stage ``stage``'s slope: y + dt/2 k1, y + dt/2 k2, y + dt k3."""
    if stage < 2:
        rk4_stage_state(y, stages[stage], 0.5 * dt, stages[4])
    elif stage == 2:
        rk4_stage_state(y, stages[2], dt, stages[4])


@njit(cache=True)
def rk4_stage_state(y, k, h, out):
    """out = y + h k (the state at which the next stage is evaluated)."""
    for i in range(y.shape[0]):
        out[i] = y[i] + h * k[i]


@njit(cache=True)
def rk4_combine(y, k1, k2, k3, k4, dt, quat_index):
    """y += dt/6 (k1 + 2 k2 + 2 k3 + k4), then renormalize the quaternion at ``quat_index``."""
    for i in range(y.shape[0]):
        y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    _normalize_quaternion(y, quat_index)
