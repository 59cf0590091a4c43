"""The control law in float64: the reference the fixed-point law is held to (its step bound,
:func:`flight_controller.law.step_error_bound`), and the law of the float-controller runs.

One tick (``dt_s``): predict ``x = A x + B du``; correct with each fresh valid group,
``x += L_g (y_g - y_trim_g - C_g x)``; LQR ``-K x`` (saturated, or turned into ring angles by the
allocation); slew the rings towards the target at most ``slew_rate_dps * dt_s``.
"""

from __future__ import annotations

import math

import numpy as np

from flight_controller import allocation as alloc
from flight_controller import fixedpoint as fp
from flight_controller.gains import TWO_PI, Gains, GroupSpec
from flight_controller.law.common import Command, Measurements, make_watchdog, unknown_groups
from flight_controller.params import LawParams, law_params_for
from flight_controller.watchdog import Mode, Verdict

__all__ = ["FloatLaw", "angle_diff", "rate_limit_angle", "wrap_angle"]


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
        None: :func:`flight_controller.params.law_params_for` the gains (the defaults with the gains
        file's slew limit).
    """

    def __init__(self, gains: Gains, params: LawParams | None = None):
        params = law_params_for(gains) if params is None else params
        self.gains = gains
        self.params = params
        self._step_rad = math.radians(params.slew_rate_dps) * gains.dt_s
        self._watchdog = make_watchdog(gains, params.failsafe_timeout_s)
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
        unknown_groups(measurements, g_all.group_names)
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
