"""The controller side of a run: sensor samples in, one fin command per tick out.

Pure of I/O, shared by every time mode: the in-process batch run calls it directly, the controller
process (:mod:`flight_controller.process`) feeds it from the wire. It knows the drogue only
through the samples it is offered and the gains file its law was built from.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from link.samples import FinCommand, FinMode, Sample

from .law import Command
from .measurements import MeasurementLatch
from .watchdog import Mode

_TWO_PI = 2.0 * math.pi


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
    """

    def __init__(self, law, u_trim_rad, *, lockstep: bool = False, groups: tuple[str, ...] = ()):
        self.law = law
        self.groups = tuple(groups)
        self.u_trim_rad = np.asarray(u_trim_rad, dtype=float).reshape(2)
        self.lockstep = bool(lockstep)
        self.latch = MeasurementLatch()
        self.last: Command | None = None
        self.mode_ticks: dict[str, int] = {}
        self.failsafe_entries = 0
        self._last_mode: Mode | None = None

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
        if self.law is None:
            fwd, aft = (wrap_pi(u) for u in self.u_trim_rad)
            self._count("PASSIVE")
            return FinCommand(now_ns, fwd, aft, FinMode.PASSIVE, self.lockstep)
        c = self.law.step(now_ns, self.latch.snapshot())
        self.last = c
        self._count(c.mode.name)
        if c.mode is Mode.FAILSAFE and self._last_mode is not Mode.FAILSAFE and self._last_mode is not None:
            self.failsafe_entries += 1
        self._last_mode = c.mode
        mode = FinMode.FAILSAFE if c.mode is Mode.FAILSAFE else FinMode.ACTIVE
        return FinCommand(now_ns, wrap_pi(c.u_rad[0]), wrap_pi(c.u_rad[1]), mode, self.lockstep)

    def _count(self, mode: str) -> None:
        self.mode_ticks[mode] = self.mode_ticks.get(mode, 0) + 1
