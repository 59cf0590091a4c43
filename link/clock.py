"""Clocks and pacing of the realtime processes.

A realtime loop paces on the monotonic clock: it sleeps until ``spin_ns`` before the deadline, then
spins on ``time.monotonic_ns()`` for the last stretch (the OS wakes a sleeper up to a few hundred
microseconds late; spinning absorbs that). Each process measures its own loop: lateness of every
wake-up against its deadline, the period between consecutive wake-ups, and deadline misses.

``SCHED_FIFO`` removes the VM's occasional multi-millisecond stalls (docs/physics.md); it is asked
for, and when refused the loop runs anyway and says so in its report.

Garbage collection: :func:`freeze_setup` before a loop, :func:`gc_quiet` around it.

Bench time: every process of a run counts nanoseconds from one epoch on ``CLOCK_MONOTONIC`` (the
launcher passes it down; it is system-wide on one host), so stamps taken in one process mean the
same instant in another.
"""

from __future__ import annotations

import contextlib
import gc
import os
import time
from array import array
from dataclasses import dataclass
from typing import Callable

import numpy as np


def realtime_scheduling(priority: int = 50) -> str:
    """Ask for SCHED_FIFO at ``priority`` for the calling thread; return what happened, in words.

    The answer is ``"SCHED_FIFO <priority>"``, ``"refused: <reason>"`` or, for ``priority`` 0,
    ``"not requested"``; the caller reports it.
    """
    if priority <= 0:
        return "not requested (priority 0)"
    if not hasattr(os, "sched_setscheduler"):
        return "refused: this platform has no sched_setscheduler"
    try:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        prio = min(max(int(priority), lo), hi)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        return f"SCHED_FIFO {prio}"
    except (PermissionError, OSError) as e:
        return f"refused: {e.strerror or e}"


def transport_scheduling(loop_priority: int) -> str:
    """SCHED_FIFO one above ``loop_priority`` for the calling thread and the threads it starts next.

    Call it on the loop's thread just before opening the transport session, then let the loop
    lower itself to ``loop_priority`` (:func:`realtime_scheduling`). Threads inherit their
    creator's policy, so Zenoh's runtime threads and the Python threads started later run above
    the loop. Why: those threads take the GIL to hand samples to Python; at SCHED_OTHER any
    ordinary process (the recorder, a test run) can preempt one while it holds the GIL, and the
    realtime loop then waits a whole time slice for it: with a test suite running beside the bench,
    plant deadline misses of 1-22 ms at moments when an idle canary at top priority
    (benchmarks/stall_canary.py) saw no stall. Their work is
    short and event-driven, so running them above the loop costs it microseconds.
    Returns what happened, in words (``"not requested"`` for ``loop_priority`` 0).
    """
    if loop_priority <= 0:
        return "not requested (priority 0)"
    return realtime_scheduling(loop_priority + 1)


def thread_scheduling() -> dict[str, int]:
    """How many of this process's threads run under each policy, e.g. ``{"SCHED_FIFO 51": 8}``.

    Linux only (reads /proc/self/task); ``{}`` elsewhere. Threads that exit while being read are
    skipped.
    """
    names = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
             if hasattr(os, n)}
    out: dict[str, int] = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tids:
        try:
            policy = os.sched_getscheduler(int(tid))
            prio = os.sched_getparam(int(tid)).sched_priority
        except OSError:
            continue
        label = names.get(policy, str(policy)) + (f" {prio}" if prio else "")
        out[label] = out.get(label, 0) + 1
    return dict(sorted(out.items()))


def percentiles_ms(values_ns) -> dict:
    """``{"p50", "p99", "max"}`` in ms of a sequence of int ns (all None when it is empty)."""
    if not len(values_ns):
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values_ns, dtype=float) / 1e6
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}


@dataclass
class LoopStats:
    """Timing of a paced loop: lateness and period per iteration (int ns), deadline misses.

    A *miss* is a wake-up later than ``miss_ns`` after its deadline. Misses in the first
    ``warmup_ns`` of the loop (a fresh process loading its compiled code, the peer doing the same)
    are counted apart, in ``startup_misses``.
    """

    period_ns: int
    miss_ns: int
    warmup_ns: int = 0
    epoch_ns: int = 0  # monotonic time of bench time 0: places ``miss_at_ns`` on the machine's clock

    def __post_init__(self):
        self.lateness_ns = array("q")
        self.actual_period_ns = array("q")
        self.misses = 0
        self.startup_misses = 0
        self.worst_miss_ns = 0
        self.miss_at_ns: list[tuple[int, int]] = []  # (deadline in bench time, lateness), first 100

    def add(self, lateness_ns: int, period_ns: int | None, at_ns: int = 0) -> None:
        self.lateness_ns.append(lateness_ns)
        if period_ns is not None:
            self.actual_period_ns.append(period_ns)
        if lateness_ns > self.miss_ns and at_ns < self.warmup_ns:
            self.startup_misses += 1
        elif lateness_ns > self.miss_ns:
            self.misses += 1
            self.worst_miss_ns = max(self.worst_miss_ns, lateness_ns)
            if len(self.miss_at_ns) < 100:
                self.miss_at_ns.append((at_ns, lateness_ns))

    def as_dict(self) -> dict:
        """``lateness_ms`` and ``period_jitter_ms`` (|period - nominal|) as {p50, p99, max}, misses."""
        jitter = array("q", (abs(p - self.period_ns) for p in self.actual_period_ns))
        return {"iterations": len(self.lateness_ns), "period_ms": self.period_ns / 1e6,
                "lateness_ms": percentiles_ms(self.lateness_ns), "period_jitter_ms": percentiles_ms(jitter),
                "deadline_misses": self.misses, "miss_threshold_ms": self.miss_ns / 1e6,
                "startup_misses": self.startup_misses, "warmup_ms": self.warmup_ns / 1e6,
                "worst_miss_ms": self.worst_miss_ns / 1e6, "epoch_monotonic_ns": self.epoch_ns,
                "misses_at": [{"t_s": t / 1e9, "late_ms": late / 1e6} for t, late in self.miss_at_ns]}


def freeze_setup() -> None:
    """Collect once and freeze everything built during set-up out of the collector's view.

    Call it before the loop's clock matters (before the peers meet): the first full collection of
    a process holding meshes and compiled kernels takes ~100 ms.
    """
    gc.collect()
    gc.freeze()


_HELD_FROZEN = False


def hold_frozen() -> None:
    """Collect and freeze this process's heap for good (a worker that runs many loops).

    :func:`gc_quiet` then knows the heap is frozen without asking ``gc.get_freeze_count()``,
    which walks every frozen object (16 ms per call with a simulation's 2e5 objects frozen).
    """
    global _HELD_FROZEN
    freeze_setup()
    _HELD_FROZEN = True


def release_frozen() -> None:
    """Undo :func:`hold_frozen`: the whole heap back in the collector's view."""
    global _HELD_FROZEN
    _HELD_FROZEN = False
    gc.unfreeze()


@contextlib.contextmanager
def gc_quiet(freeze: bool = False):
    """No cyclic garbage collection in the body: a loop.

    A loop allocates thousands of short-lived objects per simulated second and makes no reference
    cycles worth collecting, yet every allocation counts towards the next collection, and older
    generations walk everything set-up left behind: measured, a quarter to a third of a
    simulation step went into collections, and a full one stalls a realtime loop for
    milliseconds. Results do not depend on it (collection only frees unreachable objects).
    ``freeze``: :func:`freeze_setup` first, and unfreeze on the way out if nothing was frozen
    before. Re-entrant and exception-safe: the collector is re-enabled only if it was on.
    """
    was_enabled = gc.isenabled()
    was_frozen = _HELD_FROZEN or gc.get_freeze_count() > 0
    if freeze:
        freeze_setup()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        if freeze and not was_frozen:
            gc.unfreeze()


class Pacer:
    """Wake up at ``epoch_ns + phase_ns + k * period_ns`` (monotonic), k = 1, 2, ...

    Parameters
    ----------
    period_ns : int
    epoch_ns : int
        Monotonic time of bench time 0, ns.
    spin_ns : int
        Sleep until this long before each deadline, then spin.
    phase_ns : int
        Offset of the deadlines from the period grid (the controller ticks just after the sensor
        instants so it sees them).
    miss_ns : int
        Lateness counted as a deadline miss.
    warmup_ns : int
        Misses before this bench time count as start-up misses.
    clock, sleep : callable, optional
        The monotonic clock (ns) and the sleep (s) it paces on; ``time.monotonic_ns`` and
        ``time.sleep`` unless a test drives it with a simulated clock.

    A loop that falls more than a period behind does not burst through the missed iterations:
    :meth:`wait` returns the newest instant already past and the caller catches up at once.
    """

    def __init__(self, period_ns: int, epoch_ns: int, *, spin_ns: int = 300_000, phase_ns: int = 0,
                 miss_ns: int | None = None, warmup_ns: int = 100_000_000,
                 clock: Callable[[], int] = time.monotonic_ns, sleep: Callable[[float], object] = time.sleep):
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.epoch_ns = int(epoch_ns)
        self.spin_ns = int(spin_ns)
        self.phase_ns = int(phase_ns)
        self.stats = LoopStats(self.period_ns, int(miss_ns if miss_ns is not None else period_ns), int(warmup_ns),
                               self.epoch_ns)
        self._now, self._sleep = clock, sleep
        self._k = max((clock() - self.epoch_ns - self.phase_ns) // self.period_ns, -1)
        self._last_wake: int | None = None

    def bench_ns(self) -> int:
        """Bench time now, ns (may be negative before the epoch)."""
        return self._now() - self.epoch_ns

    def wait(self, early: Callable[[], object] | None = None, early_ns: int = 0) -> int:
        """Sleep and spin until the next deadline; return the bench time to catch up to, ns.

        Normally that is the deadline just reached. After a stall longer than a period it is the
        newest grid instant already past: the caller catches up in one go (a plant integrates the
        missed steps at once) instead of bursting through the missed iterations.

        ``early``, if given, is called ``early_ns`` before the deadline (at once if that is
        already past, never after the deadline): work that can be done ahead of the tick, such as
        decoding the samples that have arrived, so that the tick itself starts with less to do.
        """
        self._k += 1
        deadline = self.epoch_ns + self.phase_ns + self._k * self.period_ns
        clock, sleep = self._now, self._sleep
        now = clock()
        if early is not None and now < deadline:
            ahead = deadline - early_ns - now
            if ahead > 0:
                sleep(ahead * 1e-9)
            early()
            now = clock()
        if now < deadline:
            sleep_ns = deadline - self.spin_ns - now
            if sleep_ns > 0:
                sleep(sleep_ns * 1e-9)
            while (now := clock()) < deadline:
                pass
        lateness = now - deadline
        self.stats.add(lateness, None if self._last_wake is None else now - self._last_wake,
                       deadline - self.epoch_ns)
        self._last_wake = now
        if lateness >= self.period_ns:
            self._k += lateness // self.period_ns
        return self.phase_ns + self._k * self.period_ns
