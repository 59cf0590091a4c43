"""Freshness and health of the measurement groups, and the law's operating mode.

Integers only (nanoseconds), shared by the float reference law and the fixed-point law so that
both take the same decisions from the same messages.

A group that delivers an invalid sample (out of its bounds, non-finite, malformed) is distrusted
for its timeout after it: its samples in that hold-off are rejected too, so that a sensor gone wild
cannot slip the few samples that happen to fall inside the bounds into the estimate; the group
goes stale and the law DEGRADED as for a lost sensor. A sample merely stamped ahead of the tick is
rejected without a hold-off (clock skew is not a sick sensor).

The bookkeeping lives in three int64 arrays (newest valid and last used stamp, end of the
hold-off, per group) so that
the compiled fixed-point tick (:func:`offer_kernel`, :func:`status_kernel`, called from
``flight_controller.law``) and the Python methods here share one state and one set of rules.
"Never" is the stamp :data:`NEVER_NS`: tick times are limited to
[:data:`NOW_MIN_NS`, :data:`NOW_MAX_NS`] and timeouts to :data:`TIMEOUT_MAX_NS`, so a stamp at or
before ``NEVER_NS`` is older than every timeout at every admissible tick, exactly as a group
never heard from, and no age computed here can overflow int64.
"""

from __future__ import annotations

import enum
from typing import Sequence

import numba
import numpy as np


class Mode(enum.IntEnum):
    """Operating mode reported with every command."""

    NORMAL = 0  #: every group has a valid sample within its timeout
    DEGRADED = 1  #: some group is stale or invalid; the observer runs on the others
    FAILSAFE = 2  #: the failsafe (position) group is stale beyond the failsafe timeout: hold trim


class Verdict(enum.Enum):
    """What to do with one offered sample."""

    FUSE = "fuse"  #: new, valid and recent: correct the estimate with it
    IGNORE = "ignore"  #: valid but already used, older than one already used, or too old
    REJECT = "reject"  #: invalid (bad timestamp, from the future, non-finite or out of bounds), or in the hold-off after an invalid one


#: Latest admissible tick time (ns, about 146 years of bench time).
NOW_MAX_NS = 1 << 62
#: Earliest admissible tick time (ns).
NOW_MIN_NS = -(1 << 61)
#: Largest magnitude of a timeout (ns).
TIMEOUT_MAX_NS = 1 << 60
#: Stamp standing for "no sample yet"; older stamps are clamped to it (they are equally stale).
NEVER_NS = 1 - (1 << 62)

#: Verdict codes of :func:`offer_kernel`.
CODE_FUSE, CODE_IGNORE, CODE_REJECT = 1, 2, 3
_NORMAL, _DEGRADED, _FAILSAFE = int(Mode.NORMAL), int(Mode.DEGRADED), int(Mode.FAILSAFE)
FAILSAFE_CODE = _FAILSAFE


def as_ns(value) -> int | None:
    """``value`` as an int if it is an integer (bool excluded), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        return None
    return int(value)


def kernel_stamp(stamp: int, now_ns: int) -> int:
    """``stamp`` (int ns, tick ``now_ns``) as an int64 the kernels treat exactly as the stamp
    itself: later than the tick becomes ``now_ns + 1``, at or before ``NEVER_NS`` becomes it."""
    if stamp > now_ns:
        return now_ns + 1
    return stamp if stamp > NEVER_NS else NEVER_NS


@numba.njit(cache=True)
def offer_kernel(newest_valid, last_used, holdoff, timeouts, index, stamp, now, valid):
    """Verdict code for one sample of group ``index`` (see :meth:`Watchdog.offer`).

    ``stamp`` comes from :func:`kernel_stamp`; ``valid`` is False for an invalid sample or a
    stamp that is not an integer. Updates ``newest_valid``, ``last_used`` and ``holdoff`` (the
    tick until which the group is distrusted) (int64, (G,)).
    """
    if not valid:
        holdoff[index] = now + timeouts[index]
        return CODE_REJECT
    if stamp > now or now < holdoff[index]:
        return CODE_REJECT
    if stamp > newest_valid[index]:
        newest_valid[index] = stamp
    if stamp <= last_used[index] or now - stamp > timeouts[index]:
        return CODE_IGNORE
    last_used[index] = stamp
    return CODE_FUSE


@numba.njit(cache=True)
def status_kernel(newest_valid, timeouts, failsafe_index, failsafe_timeout, now):
    """(mode code, bit mask of the stale groups) at tick ``now`` (see :meth:`Watchdog.status`)."""
    stale = np.int64(0)
    for g in range(newest_valid.shape[0]):
        if now - newest_valid[g] > timeouts[g]:
            stale |= np.int64(1) << g
    if now - newest_valid[failsafe_index] > failsafe_timeout:
        return np.int64(_FAILSAFE), stale
    if stale != 0:
        return np.int64(_DEGRADED), stale
    return np.int64(_NORMAL), stale


class Watchdog:
    """Per-group sample bookkeeping.

    Parameters
    ----------
    names : sequence of str
        Group names, in correction order.
    timeouts_ns : sequence of int
        Per group: a sample older than this is not used, and the group counts as stale when its
        newest valid sample is older than this.
    failsafe_index : int
        Index of the group whose loss triggers FAILSAFE (the position group).
    failsafe_timeout_ns : int
        Age of that group's newest valid sample beyond which the mode is FAILSAFE.

    Attributes
    ----------
    newest_valid_ns, last_used_ns : ndarray of int64, shape (G,)
        Per group, the newest valid stamp seen and the stamp last fused (``NEVER_NS``: none).
    holdoff_until_ns : ndarray of int64, shape (G,)
        Per group, the tick before which its samples are rejected: the last invalid sample's tick
        plus the group's timeout.
    timeouts : ndarray of int64, shape (G,)
        ``timeouts_ns`` as an array (for the kernels).
    """

    def __init__(self, names: Sequence[str], timeouts_ns: Sequence[int], failsafe_index: int,
                 failsafe_timeout_ns: int):
        self.names = tuple(names)
        self.timeouts_ns = tuple(int(t) for t in timeouts_ns)
        self.failsafe_index = int(failsafe_index)
        self.failsafe_timeout_ns = int(failsafe_timeout_ns)
        if len(self.timeouts_ns) != len(self.names):
            raise ValueError("Watchdog: one timeout per group")
        for name, t in zip(self.names + ("failsafe",), self.timeouts_ns + (self.failsafe_timeout_ns,)):
            if abs(t) > TIMEOUT_MAX_NS:
                raise ValueError(f"Watchdog: timeout of {name!r} = {t} ns exceeds {TIMEOUT_MAX_NS} ns")
        self.timeouts = np.array(self.timeouts_ns, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Forget every sample (start-up state: FAILSAFE until the position group arrives)."""
        self.last_used_ns = np.full(len(self.names), NEVER_NS, dtype=np.int64)
        self.newest_valid_ns = np.full(len(self.names), NEVER_NS, dtype=np.int64)
        self.holdoff_until_ns = np.full(len(self.names), NEVER_NS, dtype=np.int64)
        self.now_ns: int | None = None

    def begin_tick(self, now_ns) -> int:
        """Check the tick time (integer ns, never decreasing) and return it as int."""
        now = as_ns(now_ns)
        if now is None:
            raise TypeError(f"now_ns must be an integer number of nanoseconds, got {now_ns!r}")
        if self.now_ns is not None and now < self.now_ns:
            raise ValueError(f"tick time went backwards: {now} ns after {self.now_ns} ns")
        if not NOW_MIN_NS <= now <= NOW_MAX_NS:
            raise ValueError(f"tick time {now} ns outside [{NOW_MIN_NS}, {NOW_MAX_NS}] ns")
        self.now_ns = now
        return now

    def offer(self, index: int, sample_ns, now_ns: int, valid: bool) -> Verdict:
        """Classify one sample of group ``index`` offered at tick ``now_ns``."""
        stamp = as_ns(sample_ns)
        if not valid or stamp is None:
            self.holdoff_until_ns[index] = now_ns + self.timeouts_ns[index]
            return Verdict.REJECT
        if stamp > now_ns or now_ns < self.holdoff_until_ns[index]:
            return Verdict.REJECT
        if stamp < NEVER_NS:
            stamp = NEVER_NS  # equally stale, and representable
        if stamp > self.newest_valid_ns[index]:
            self.newest_valid_ns[index] = stamp
        if stamp <= self.last_used_ns[index] or now_ns - stamp > self.timeouts_ns[index]:
            return Verdict.IGNORE
        self.last_used_ns[index] = stamp
        return Verdict.FUSE

    def status(self, now_ns: int) -> tuple[Mode, tuple[str, ...]]:
        """Mode and the names of the stale groups at tick ``now_ns``."""
        ages = [now_ns - t for t in self.newest_valid_ns.tolist()]
        stale = tuple(name for name, age, limit in zip(self.names, ages, self.timeouts_ns) if age > limit)
        if ages[self.failsafe_index] > self.failsafe_timeout_ns:
            return Mode.FAILSAFE, stale
        return (Mode.DEGRADED if stale else Mode.NORMAL), stale
