"""The control law on integers: :class:`FixedCore` (integers only, the flight code) and
:class:`FixedLaw`, its float boundary (a sensor driver that quantizes the measurements once on
ingest, and the conversion of the result for telemetry).

The core holds only integers, integer arrays, strings and Q formats; its tick is one compiled call
(:func:`flight_controller.law.kernel.step`) over preallocated buffers, and the float boundary's
ingest another (:func:`flight_controller.measurements.quantize_groups`, floats to Q-format
integers exactly as ``fp.quantize``). :func:`step_error_bound` states how far this law and the
float law (:class:`flight_controller.law.FloatLaw`) can be apart after one step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numpy as np

from drogue_hil.compiled import exact_overload
from flight_controller import allocation as alloc
from flight_controller import fixedpoint as fp
from flight_controller import measurements as sensor_driver
from flight_controller import watchdog as wdk
from flight_controller.gains import TWO_PI, FixedGains, Gains, quantize
from flight_controller.law import kernel
from flight_controller.law.common import (Command, Measurements, RawCommand, fast_command, make_watchdog,
                                          unknown_groups)
from flight_controller.params import LawParams, law_params_for
from flight_controller.watchdog import Mode, kernel_stamp

__all__ = ["FixedCore", "FixedLaw", "IngestBuffers", "StepErrorBound", "integer_parameters", "step_error_bound"]

_MODES = tuple(Mode)  # indexed by mode code


def integer_parameters(fixed: FixedGains, params: LawParams) -> tuple[int, int, np.ndarray]:
    """The law's parameters as integers of the deviation format: (``du_max``, slew step per tick,
    the allocation's constants with their limits, empty for the linear law)."""
    du_max = int(fp.quantize(params.du_max_rad / TWO_PI, fixed.du_fmt))
    max_step = int(fp.quantize(params.slew_rate_dps / 360.0 * fixed.source.dt_s, fixed.du_fmt))
    if fixed.allocation is None:
        return du_max, max_step, np.zeros(0, np.int64)
    limit = alloc.POLAR_DU_MAX if fixed.allocation.polar else params.allocation_du_max_rad
    return du_max, max_step, fixed.allocation.with_limit(int(fp.quantize(limit / TWO_PI, fixed.du_fmt)), max_step)


def equivalent_bam(u_bam: np.ndarray, u_trim_bam: np.ndarray, allocation: np.ndarray, n_inputs: int,
                   du_fmt: fp.QFormat) -> np.ndarray:
    """The input deviation the prediction uses for the applied angles ``u_bam`` (raw, ``du_fmt``):
    the binary-angle deviation from trim, or with an allocation the equivalent linear input (and
    the couple when the model has ``n_inputs`` = 4)."""
    if not allocation.size:
        return fp.bam_diff(u_bam, u_trim_bam)
    du = alloc.equivalent_bam(int(u_bam[0]), int(u_bam[1]), allocation, du_fmt.raw_min, du_fmt.raw_max)
    if n_inputs == 4:
        du += alloc.couple_bam(int(u_bam[1]), int(u_trim_bam[1]), allocation, du_fmt.raw_min, du_fmt.raw_max)
    return np.array(du, dtype=np.int64)


class FixedCore:
    """The control law on integers only.

    Everything the instance holds is an integer, an integer array, a string or a Q format;
    :meth:`step` uses no floating point. Floats appear only in the constructor, which turns the
    parameters into integers.

    Parameters
    ----------
    fixed : FixedGains
    params : LawParams, optional
        The law's parameters; None: :func:`flight_controller.params.law_params_for` the gains (the
        defaults with the gains file's slew limit).
    """

    def __init__(self, fixed: FixedGains, params: LawParams | None = None):
        params = law_params_for(fixed.source) if params is None else params
        gains, groups = fixed.source, fixed.groups
        if len(groups) > kernel.MAX_GROUPS:
            raise ValueError(f"{len(groups)} measurement groups: the fixed-point law takes at most {kernel.MAX_GROUPS}")
        xf, duf = fixed.x_fmt, fixed.du_fmt
        self._x_fmt, self._du_fmt = xf, duf
        self._names = tuple(g.name for g in groups)
        self._name_set = frozenset(self._names)
        self._shapes = tuple(g.y_trim.shape for g in groups)
        self._n, self._p, self._n_du = gains.n_states, gains.n_inputs, fixed.B.shape[1]
        du_max, max_step, allocation = integer_parameters(fixed, params)
        rows = np.cumsum([0] + [g.C.shape[0] for g in groups]).astype(np.int64)
        self._slices = tuple(slice(int(r0), int(r1)) for r0, r1 in zip(rows[:-1], rows[1:]))
        self._gains = kernel.KernelGains(
            A=fixed.A.raw, B=fixed.B.raw,
            C=np.concatenate([g.C.raw for g in groups], axis=0),
            L=np.ascontiguousarray(np.concatenate([g.L.raw for g in groups], axis=1)),
            K=fixed.K.raw, rows=rows,
            group_cfg=np.array([[kernel.shift(g.C, xf, g.y_fmt), kernel.shift(g.L, g.y_fmt, xf),
                                 g.y_fmt.raw_min, g.y_fmt.raw_max] for g in groups], dtype=np.int64),
            cfg=np.array([kernel.shift(fixed.A, xf, xf), kernel.shift(fixed.B, duf, xf), xf.raw_min, xf.raw_max,
                          kernel.shift(fixed.K, xf, duf), duf.raw_min, duf.raw_max, du_max, max_step],
                         dtype=np.int64),
            u_trim=fixed.u_trim_bam.astype(np.int64),
            y_trim=np.concatenate([g.y_trim for g in groups]).astype(np.int64),
            y_dev_max=np.concatenate([g.y_dev_max for g in groups]).astype(np.int64),
            allocation=allocation)
        #: the per-tick input buffers (filled by :meth:`step` or by the float boundary)
        self.samples = kernel.Samples(present=np.zeros(len(groups), np.bool_), ok=np.zeros(len(groups), np.bool_),
                                      stamps=np.zeros(len(groups), np.int64), y=np.zeros(rows[-1], np.int64))
        self._watchdog = make_watchdog(gains, params.failsafe_timeout_s)
        self._mask_names: dict[int, tuple[str, ...]] = {}
        self.reset()
        # the compiled tick for exactly these operands' types (all held for the core's life, written
        # in place): called without the dispatcher's per-call type resolution of the named tuples
        scratch = kernel.LawState(*(a.copy() for a in self.state))
        wd = self._watchdog_arrays
        args = (0, kernel.Samples(*(a.copy() for a in self.samples)),
                wd._replace(newest_valid=wd.newest_valid.copy(), last_used=wd.last_used.copy(),
                            holdoff=wd.holdoff.copy()), scratch, self._gains)
        kernel.step(*args)  # compiled, or loaded from the cache, now
        self._step_kernel = exact_overload(kernel.step, args)

    def reset(self) -> None:
        """Start-up state: estimate at trim, command at trim, no samples seen (FAILSAFE)."""
        self.state = kernel.LawState(x=np.zeros(self._n, np.int64), du=np.zeros(self._n_du, np.int64),
                                     u=self._gains.u_trim.copy())
        wd = self._watchdog
        wd.reset()
        self._watchdog_arrays = kernel.WatchdogArrays(wd.newest_valid_ns, wd.last_used_ns, wd.holdoff_until_ns,
                                                      wd.timeouts, wd.failsafe_index, wd.failsafe_timeout_ns)

    @property
    def names(self) -> tuple[str, ...]:
        """The measurement groups, in correction order."""
        return self._names

    @property
    def group_shapes(self) -> tuple[tuple[int, ...], ...]:
        """Each group's measurement vector shape, in correction order."""
        return self._shapes

    @property
    def x_raw(self) -> np.ndarray:
        """State estimate, raw in the state Q format."""
        return self.state.x.copy()

    @property
    def u_bam(self) -> np.ndarray:
        """Last command, binary angles."""
        return self.state.u.copy()

    def set_state(self, x_raw, u_bam) -> None:
        """Overwrite the raw estimate and the last command (the watchdog state is kept)."""
        x = fp.as_int_array(x_raw, "x_raw").reshape(self._n)
        fp.require_in_format(x, self._x_fmt, "x_raw")
        u = fp.bam_wrap(fp.as_int_array(u_bam, "u_bam").reshape(self._p))
        self.state.x[:] = x
        self.state.u[:] = u
        self.state.du[:] = equivalent_bam(u, self._gains.u_trim, self._gains.allocation, self._n_du, self._du_fmt)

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
        now = self._watchdog.begin_tick(now_ns)
        if not self._name_set.issuperset(measurements):
            unknown_groups(measurements, self._names)
        present, ok, stamps, y_raw = self.samples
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
            stamps[i] = 0 if stamp is None else kernel_stamp(stamp, now)
        return self.run(now)

    def begin_tick(self, now_ns) -> int:
        """Start a tick at ``now_ns`` (integer ns, never decreasing) for a caller that fills
        :attr:`samples` itself, then calls :meth:`run`."""
        return self._watchdog.begin_tick(now_ns)

    def run(self, now: int) -> RawCommand:
        """The compiled tick on :attr:`samples` (see :func:`flight_controller.law.kernel.step`)."""
        x, u, mode, used, stale, rejected = self._step_kernel(now, self.samples, self._watchdog_arrays, self.state,
                                                              self._gains)
        return RawCommand(now, u, _MODES[mode], x, self._names_in(used), self._names_in(stale),
                          self._names_in(rejected))

    def warm(self) -> None:
        """Run the compiled tick once on scratch copies of the state and buffers; changes nothing."""
        wd = self._watchdog_arrays
        now = self._watchdog.now_ns if self._watchdog.now_ns is not None else 0
        s = self.samples
        scratch = kernel.Samples(np.ones_like(s.present), np.ones_like(s.ok), s.stamps.copy(), s.y.copy())
        kernel.step(now, scratch, wd._replace(newest_valid=wd.newest_valid.copy(), last_used=wd.last_used.copy(),
                                              holdoff=wd.holdoff.copy()),
                    kernel.LawState(*(a.copy() for a in self.state)), self._gains)

    def _names_in(self, mask: int) -> tuple[str, ...]:
        """Names of the groups whose bit is set in ``mask``, in correction order (memoized)."""
        names = self._mask_names.get(mask)
        if names is None:
            names = tuple(n for i, n in enumerate(self._names) if (mask >> i) & 1)
            self._mask_names[mask] = names
        return names


class IngestBuffers(NamedTuple):
    """The float side of :class:`FixedLaw`'s sensor driver, for callers that fill its input buffer
    themselves (:class:`flight_controller.runner.FixedLatchTick`) and quantize it as ``step`` does
    (:func:`flight_controller.sensor_driver.quantize_groups`)."""

    y: np.ndarray        #: (m,) float64, every group's measurement vector end to end, in its units
    rows: np.ndarray     #: the groups' row ranges in ``y`` (the core's gains rows)
    scale: np.ndarray    #: (n_groups,) 2^frac_bits of each group's Q format
    raw_lo: np.ndarray   #: (n_groups,) int64, the smallest raw value of each group's format
    raw_hi: np.ndarray   #: (n_groups,) int64, the largest


class FixedLaw:
    """The fixed-point law with a float boundary; same interface as :class:`~flight_controller.law.FloatLaw`.

    Parameters
    ----------
    fixed : FixedGains
        From :func:`flight_controller.gains.quantize`.
    params : LawParams, optional
        The law's parameters; None: :func:`flight_controller.params.law_params_for` the gains (the
        defaults with the gains file's slew limit).
    """

    def __init__(self, fixed: FixedGains, params: LawParams | None = None):
        params = law_params_for(fixed.source) if params is None else params
        self.fixed = fixed
        self.params = params
        self.core = core = FixedCore(fixed, params)
        # sensor-driver buffers (floats stay here, outside the core)
        self._y = np.zeros(core.samples.y.shape, dtype=np.float64)
        self._rows = core._gains.rows
        self._scale = np.array([math.ldexp(1.0, g.y_fmt.frac_bits) for g in fixed.groups])
        self._raw_lo = np.array([g.y_fmt.raw_min for g in fixed.groups], dtype=np.int64)
        self._raw_hi = np.array([g.y_fmt.raw_max for g in fixed.groups], dtype=np.int64)
        # the per-tick hot path: each group's slice of the buffer as a view, and the two scale
        # factors as arrays (array * array skips numpy's scalar promotion: the same products)
        self._slots = tuple(zip(range(len(core.names)), core.names, core._shapes,
                                (self._y[sl] for sl in core._slices)))
        self._rad_per_bam_v = np.full(core.state.u.shape, math.ldexp(2.0 * math.pi, -fp.BAM_BITS))
        self._x_lsb_v = np.full(core.state.x.shape, fixed.x_fmt.lsb)

    @property
    def ingest(self) -> IngestBuffers:
        """The sensor driver's buffers (written by ``step``; shared, not copies)."""
        return IngestBuffers(self._y, self._rows, self._scale, self._raw_lo, self._raw_hi)

    @property
    def rad_per_bam(self) -> np.ndarray:
        """(n_inputs,) rad per binary-angle step: ``u_rad = u_bam * rad_per_bam``."""
        return self._rad_per_bam_v

    @property
    def x_lsb(self) -> np.ndarray:
        """(n_states,) state units per raw step: ``x_hat = x_raw * x_lsb``."""
        return self._x_lsb_v

    @classmethod
    def from_gains(cls, gains: Gains, params: LawParams | None = None) -> FixedLaw:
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

    def step(self, now_ns: int, measurements: Measurements) -> Command:
        """Run one tick (arguments as :meth:`flight_controller.law.FloatLaw.step`): the sensor
        driver quantizes each fresh measurement (a non-finite or misshapen one is rejected), then
        the core's compiled tick runs."""
        core = self.core
        if not core._name_set.issuperset(measurements):
            unknown_groups(measurements, core.names)
        present, ok, stamps, y_raw = core.samples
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
        now = core.begin_tick(now_ns)
        for i, stamp, good in offered:
            ok[i] = good and stamp is not None
            if stamp is not None:
                stamps[i] = kernel_stamp(stamp, now)
        sensor_driver.quantize_groups(self._y, self._rows, ok, self._scale, self._raw_lo, self._raw_hi, y_raw)
        rc = core.run(now)
        return fast_command(t_ns=now, u_rad=rc.u_bam * self._rad_per_bam_v, u_bam=rc.u_bam, mode=rc.mode,
                            x_hat=rc.x_raw * self._x_lsb_v, used=rc.used, stale=rc.stale, rejected=rc.rejected)

    def warm(self) -> None:
        """Run the compiled ingest and tick once on scratch copies of the state; changes nothing.

        After a controller period asleep, the caches no longer hold the law's code and gains (a
        cold tick takes several times a warm one). A realtime loop calls this a little before its
        deadline, off the critical path, so that the real tick finds them warm.
        """
        ok = np.ones_like(self.core.samples.ok)
        sensor_driver.quantize_groups(self._y, self._rows, ok, self._scale, self._raw_lo, self._raw_hi,
                                      self.core.samples.y.copy())
        self.core.warm()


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


def step_error_bound(fixed: FixedGains, params: LawParams | None = None) -> StepErrorBound:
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
    params = law_params_for(fixed.source) if params is None else params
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
