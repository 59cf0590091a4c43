"""link.clock.Pacer: deadlines on the monotonic grid, the early hook, catching up after a stall."""

from __future__ import annotations

import time

from link.clock import Pacer

PERIOD_NS = 10_000_000


def test_early_hook_runs_ahead_of_each_deadline_and_never_after_it():
    epoch = time.monotonic_ns()
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=200_000, phase_ns=1_500_000)
    calls, ticks = [], []
    for _ in range(8):
        t = pacer.wait(early=lambda: calls.append(time.monotonic_ns()), early_ns=3_000_000)
        ticks.append(t)
        woke = time.monotonic_ns()
        deadline = epoch + t
        assert woke >= deadline
        assert calls[-1] < deadline  # before the tick ...
        # ... and not much sooner than asked (sleep may overshoot on a loaded machine, not undershoot)
        assert deadline - calls[-1] <= 3_000_000 + 100_000
    assert len(calls) == 8
    assert all(t % PERIOD_NS == 1_500_000 for t in ticks)  # on the phase-shifted grid
    assert all(b - a == PERIOD_NS for a, b in zip(ticks, ticks[1:]))


def test_a_stall_skips_the_early_hook_and_catches_up_to_the_newest_instant():
    epoch = time.monotonic_ns()
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=100_000)
    pacer.wait()
    time.sleep(0.035)  # miss three deadlines
    calls = []
    t = pacer.wait(early=lambda: calls.append(1), early_ns=1_000_000)
    assert calls == []  # the deadline was already past: nothing is done "ahead" of it
    assert t >= 3 * PERIOD_NS and (time.monotonic_ns() - epoch) - t < PERIOD_NS
    assert pacer.stats.lateness_ns[-1] >= 2 * PERIOD_NS
