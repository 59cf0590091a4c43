"""The controller side of a run: sensor samples in, one fin command per tick out.

Pure of I/O, shared by every time mode: the in-process batch run calls it directly, the controller
process (:mod:`flight_controller.process`) feeds it from the wire. It knows the drogue only
through the samples it is offered and the gains file its law was built from.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from drogue_hil.compiled import exact_overload
from link.samples import FinCommand, FinMode, Sample, from_normal

from .law import Command
from .measurements import LATCH_GROUPS, ArrayLatch, MeasurementLatch, stage_latch
from .watchdog import NEVER_NS, Mode

_TWO_PI = 2.0 * math.pi
_MODE_NAMES = {m: m.name for m in Mode}  # a dict lookup is cheaper than the enum's name property


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` in [0, 2 pi) (the law's range) mapped to [-pi, pi] (the wire's), rad."""
    a = math.fmod(float(angle_rad), _TWO_PI)
    if a > math.pi:
        a -= _TWO_PI
    elif a < -math.pi:
        a += _TWO_PI
    return a


class ControllerSide:
    """Latch of the newest samples plus the control law, ticked at the controller rate.

    Parameters
    ----------
    law : FixedLaw or FloatLaw or None
        ``None`` runs uncontrolled: every tick commands the trim angles in PASSIVE mode, so an
        uncontrolled run exercises the same command path as a controlled one.
    u_trim_rad : array-like, shape (2,)
        Trim shaft angles (forward, aft), rad (the gains file's ``u_trim_rad``).
    lockstep : bool
        Mark every command as a lockstep command (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP).
    groups : tuple of str
        Measurement group names of the gains file (telemetry reports which were fused).

    Attributes
    ----------
    last : Command or None
        The law's full output of the last tick (estimate, mode, groups used), for telemetry.
    rejected_samples : dict of str to int
        Per measurement group, the samples the law rejected (implausible, or in the hold-off after
        an implausible one: :mod:`flight_controller.watchdog`), each counted once however many
        ticks it stayed the group's newest.
    """

    def __init__(self, law, u_trim_rad, *, lockstep: bool = False, groups: tuple[str, ...] = ()):
        self.law = law
        self.groups = tuple(groups)
        self.u_trim_rad = np.asarray(u_trim_rad, dtype=float).reshape(2)
        self.lockstep = bool(lockstep)
        self._trim_wire_rad = tuple(wrap_pi(u) for u in self.u_trim_rad)  # the PASSIVE command's angles
        self.latch = MeasurementLatch()
        self.last: Command | None = None
        self.mode_ticks: dict[str, int] = {}
        self.failsafe_entries = 0
        self._last_mode: Mode | None = None
        self.rejected_samples: dict[str, int] = {}
        self._last_rejected_ns: dict[str, int] = {}
        self._fixed_tick: FixedLatchTick | None = None

    def use_array_latch(self) -> ArrayLatch:
        """Replace the latch by an :class:`~flight_controller.measurements.ArrayLatch` (empty, the
        side not yet ticked) and return it, for a producer that writes it directly; the ticks
        then read it, the fixed-point law through :class:`FixedLatchTick`."""
        if self.mode_ticks or self.latch.latest:
            raise RuntimeError("use_array_latch: the controller side has already run")
        self.latch = ArrayLatch()
        self._fixed_tick = FixedLatchTick.for_law(self.law, self.latch)
        return self.latch

    def warm_up(self) -> None:
        """Run the law once on no data and reset it: a fresh process loads the compiled law now,
        not on its first real tick (tens of milliseconds)."""
        if self.law is not None:
            self.law.step(0, {})
            self.law.reset()

    def warm(self) -> None:
        """Bring the law's code and gains back into the caches ahead of a tick (changes nothing;
        :meth:`flight_controller.law.FixedLaw.warm`)."""
        if self.law is not None:
            self.law.warm()

    def offer(self, samples: Sample | Iterable[Sample]) -> None:
        """Take sensor samples (other sample types are ignored)."""
        if isinstance(samples, (list, tuple)):
            for s in samples:
                self.latch.add(s)
        else:
            self.latch.add(samples)

    def tick(self, now_ns: int) -> FinCommand:
        """The command for controller time ``now_ns`` (ns), from the newest samples offered."""
        self.latch.now_ns = now_ns  # samples stamped far beyond it are implausible (MeasurementLatch)
        if self.law is None:
            self._count("PASSIVE")
            return self._command(now_ns, *self._trim_wire_rad, FinMode.PASSIVE)
        fixed_tick = self._fixed_tick
        if fixed_tick is not None:
            c = fixed_tick(now_ns)
            u = c.u_rad_list
        else:
            c = self.law.step(now_ns, self.latch.snapshot())
            u = c.u_rad.tolist()  # Python floats in one call (the same values as float(c.u_rad[i]))
        self.last = c
        if c.rejected:
            self._count_rejected(c.rejected)
        law_mode = c.mode
        name, ticks = _MODE_NAMES[law_mode], self.mode_ticks
        ticks[name] = ticks.get(name, 0) + 1
        if law_mode is Mode.FAILSAFE:
            if self._last_mode is not Mode.FAILSAFE and self._last_mode is not None:
                self.failsafe_entries += 1
            mode = FinMode.FAILSAFE
        else:
            mode = FinMode.ACTIVE
        self._last_mode = law_mode
        return self._command(now_ns, wrap_pi(u[0]), wrap_pi(u[1]), mode)

    def _command(self, now_ns, fwd_rad: float, aft_rad: float, mode: FinMode) -> FinCommand:
        """The fin command of a tick; ``fwd_rad``, ``aft_rad`` Python floats from :func:`wrap_pi`."""
        if type(now_ns) is int and now_ns >= 0:
            # one command a tick, its fields normal already (floats from wrap_pi, a FinMode
            # member, a bool): built without FinCommand's conversions
            return from_normal(FinCommand, t_ns=now_ns, delta_fwd_rad=fwd_rad, delta_aft_rad=aft_rad, mode=mode,
                               lockstep=self.lockstep)
        return FinCommand(now_ns, fwd_rad, aft_rad, mode, self.lockstep)  # converts, or says what is wrong

    def _count_rejected(self, groups: tuple[str, ...]) -> None:
        latest = self.latch.latest  # the snapshot the law was given: nothing was offered since
        for g in groups:
            stamp = latest[g][0]
            if self._last_rejected_ns.get(g) != stamp:
                self._last_rejected_ns[g] = stamp
                self.rejected_samples[g] = self.rejected_samples.get(g, 0) + 1

    def _count(self, mode: str) -> None:
        self.mode_ticks[mode] = self.mode_ticks.get(mode, 0) + 1


class FixedLatchTick:
    """:meth:`flight_controller.law.FixedLaw.step` on the samples of an
    :class:`~flight_controller.measurements.ArrayLatch`, without the measurement mapping: the same
    command, estimate and verdicts as ``law.step(now_ns, latch.snapshot())``.

    The latch's groups go straight into the law's sensor-driver buffers and through its quantizing
    ingest (:func:`~flight_controller.measurements.stage_latch`, one compiled call), then its
    core's compiled tick runs as in ``FixedLaw.step``. Built by :meth:`for_law` only for a law whose
    groups are latch groups of two values each (what the snapshot offers it); any other law ticks
    through ``law.step``. Two fin angles, one binary-angle step for both.
    """

    def __init__(self, law, latch: ArrayLatch):
        core = self.core = law.core
        self.law, self.latch = law, latch
        self.present, self.ok, self.stamps, self.y_raw = core.samples
        slot = np.array([LATCH_GROUPS.index(n) if n in LATCH_GROUPS else -1 for n in core.names], np.int64)
        buf = law.ingest
        args = (0, latch.ints, latch.y, slot, self.present, self.ok, self.stamps, buf.y, NEVER_NS, buf.rows,
                buf.scale, buf.raw_lo, buf.raw_hi, self.y_raw)
        # compiled now, on scratch buffers (changes nothing); then called through its exact entry point
        stage_latch(*(a.copy() if isinstance(a, np.ndarray) and i >= 4 else a for i, a in enumerate(args)))
        self._stage = exact_overload(stage_latch, args)
        self._stage_args = args[1:]
        self._rad_per_bam = float(law.rad_per_bam[0])

    @classmethod
    def for_law(cls, law, latch: ArrayLatch) -> FixedLatchTick | None:
        """The tick of ``law`` on ``latch``, or None where ``law.step`` must run (another law, a
        group the latch does not hold, or one whose vector is not two values)."""
        from .law import FixedLaw

        if type(law) is not FixedLaw or not set(LATCH_GROUPS) <= set(law.core.names):
            return None
        k = law.rad_per_bam
        if any(shape != (2,) for shape in law.core.group_shapes) or k.shape != (2,) or k[0] != k[1]:
            return None
        return cls(law, latch)

    def __call__(self, now_ns: int) -> LatchedCommand:
        core = self.core
        now = core.begin_tick(now_ns)
        self._stage(now, *self._stage_args)
        rc = core.run(now)
        k = self._rad_per_bam
        b0, b1 = rc.u_bam.tolist()
        command = object.__new__(LatchedCommand)  # frozen: its fields written as fast_command does
        command.__dict__.update(t_ns=now, u_bam=rc.u_bam, mode=rc.mode, used=rc.used, stale=rc.stale,
                                rejected=rc.rejected, u_rad_list=[b0 * k, b1 * k], x_raw=rc.x_raw, law=self.law)
        return command


class LatchedCommand(Command):
    """The :class:`~flight_controller.law.Command` of a :class:`FixedLatchTick`: ``u_rad`` and
    ``x_hat`` are built when first read (the telemetry reads them, the in-process run does not),
    with the values ``FixedLaw.step`` gives them: ``u_bam`` and ``x_raw`` times the law's binary-angle
    and state steps. ``u_rad_list``: ``u_rad`` as Python floats.
    """

    def __getattr__(self, name: str):  # only for attributes not in the instance dict
        d = self.__dict__
        if name == "u_rad":
            value = d["u_bam"] * d["law"].rad_per_bam
        elif name == "x_hat":
            value = d["x_raw"] * d["law"].x_lsb
        else:
            raise AttributeError(name)
        d[name] = value
        return value
