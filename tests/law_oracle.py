"""The fixed-point law on the numpy toolkit of :mod:`flight_controller.fixedpoint` and the Python
watchdog: the oracle the compiled law (:class:`flight_controller.law.FixedCore`,
:class:`flight_controller.law.FixedLaw`) is tested against bit for bit, for any gains and input.

It shares with the law only the gains, the integer parameters
(:func:`flight_controller.law.fixed_law.integer_parameters`) and the allocation's integer
kernels, which have their own tests; the tick itself is written here again, in array operations.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from flight_controller import allocation as alloc
from flight_controller import fixedpoint as fp
from flight_controller.gains import FixedGains, FixedGroup
from flight_controller.law import Command, Measurements, Mode, RawCommand
from flight_controller.law.common import make_watchdog, unknown_groups
from flight_controller.law.fixed_law import equivalent_bam, integer_parameters
from flight_controller.params import LawParams
from flight_controller.watchdog import Verdict


class OracleCore:
    """:class:`flight_controller.law.FixedCore` on the numpy toolkit (same constructor, ``step``,
    ``set_state``, ``x_raw``, ``u_bam``)."""

    def __init__(self, fixed: FixedGains, params: LawParams = LawParams()):
        self._fixed = fixed
        self._x_fmt, self._du_fmt = fixed.x_fmt, fixed.du_fmt
        self._A, self._B, self._K = fixed.A, fixed.B, fixed.K
        self._groups: tuple[FixedGroup, ...] = fixed.groups
        self._names = tuple(g.name for g in fixed.groups)
        self._u_trim = fixed.u_trim_bam
        self._du_max, self._max_step, self._allocation = integer_parameters(fixed, params)
        self._n, self._p = fixed.source.n_states, fixed.source.n_inputs
        self._watchdog = make_watchdog(fixed.source, params.failsafe_timeout_s)
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(self._n, dtype=np.int64)
        self._u = self._u_trim.copy()
        self._du = np.zeros(self._B.shape[1], dtype=np.int64)
        self._watchdog.reset()

    @property
    def x_raw(self) -> np.ndarray:
        return self._x.copy()

    @property
    def u_bam(self) -> np.ndarray:
        return self._u.copy()

    def set_state(self, x_raw, u_bam) -> None:
        x = fp.as_int_array(x_raw, "x_raw").reshape(self._n)
        fp.require_in_format(x, self._x_fmt, "x_raw")
        self._x = x.copy()
        self._u = fp.bam_wrap(fp.as_int_array(u_bam, "u_bam").reshape(self._p))
        self._du = equivalent_bam(self._u, self._u_trim, self._allocation, self._B.shape[1], self._du_fmt)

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
        wd, xf, duf = self._watchdog, self._x_fmt, self._du_fmt
        now = wd.begin_tick(now_ns)
        unknown_groups(measurements, self._names)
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
        polar = self._allocation.size == alloc.N_POLAR_CONSTANTS
        if mode is Mode.FAILSAFE:
            target = fp.bam_add(self._u_trim, np.zeros(self._p, dtype=np.int64))
        elif polar:
            d = fp.neg(fp.matvec(self._K, x, xf, duf), duf)
            target = np.array(alloc.allocate_polar_bam(int(d[0]), int(d[1]), int(self._u[0]), int(self._u[1]),
                                                       self._allocation), dtype=np.int64)
        elif self._allocation.size:
            d = fp.neg(fp.matvec(self._K, x, xf, duf), duf)
            target = np.array(alloc.allocate_bam(int(d[0]), int(d[1]), self._allocation), dtype=np.int64)
        else:
            du_target = np.clip(fp.neg(fp.matvec(self._K, x, xf, duf), duf), -self._du_max, self._du_max)
            target = fp.bam_add(self._u_trim, du_target)
        if polar:
            self._u = np.array(alloc.coordinated_step_bam(int(self._u[0]), int(self._u[1]), int(target[0]),
                                                          int(target[1]), self._max_step), dtype=np.int64)
        else:
            self._u = fp.rate_limit_bam(self._u, target, self._max_step)
        self._du = equivalent_bam(self._u, self._u_trim, self._allocation, self._B.shape[1], self._du_fmt)
        self._x = x
        return RawCommand(now, self._u.copy(), mode, x.copy(), tuple(used), stale, tuple(rejected))


class OracleLaw:
    """:class:`flight_controller.law.FixedLaw` on numpy: ``fp.quantize`` on ingest, then
    :class:`OracleCore`."""

    def __init__(self, fixed: FixedGains, params: LawParams = LawParams()):
        self.fixed = fixed
        self.core = OracleCore(fixed, params)
        self._groups = {g.name: g for g in fixed.groups}

    def set_state(self, x_hat, u_rad) -> None:
        self.core.set_state(fp.quantize(x_hat, self.fixed.x_fmt), fp.rad_to_bam(u_rad))

    def _ingest(self, name: str, y) -> np.ndarray | None:
        g = self._groups[name]
        try:
            y = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if y.shape != g.y_trim.shape or not np.isfinite(y).all():
            return None
        return fp.quantize(y, g.y_fmt)

    def step(self, now_ns: int, measurements: Measurements) -> Command:
        unknown_groups(measurements, tuple(self._groups))
        raw = {name: (t, self._ingest(name, y)) for name, (t, y) in measurements.items()}
        rc = self.core.step(now_ns, raw)
        return Command(rc.t_ns, fp.bam_to_rad(rc.u_bam), rc.u_bam, rc.mode,
                       fp.to_float(rc.x_raw, self.fixed.x_fmt), rc.used, rc.stale, rc.rejected)
