"""link.clock.Pacer: deadlines on the monotonic grid, the early hook, catching up after a stall.

The default tests drive the pacer with a simulated clock (deterministic on any machine); the
`realtime` ones check the same promises against the real monotonic clock (make test-realtime).
"""

from __future__ import annotations

import time

import pytest

from link.clock import Pacer

PERIOD_NS = 10_000_000


class SimClock:
    """A monotonic clock that advances only when slept on, or by ``read_ns`` at every reading
    (so that a spin loop on it terminates); ``stall`` jumps it forward as a preempted process would."""

    def __init__(self, start_ns: int = 1_000_000_000, read_ns: int = 1_000):
        self.t = start_ns
        self.read_ns = read_ns
        self.sleeps: list[float] = []

    def now(self) -> int:
        self.t += self.read_ns
        return self.t

    def sleep(self, s: float) -> None:
        assert s >= 0
        self.sleeps.append(s)
        self.t += round(s * 1e9)

    def stall(self, ns: int) -> None:
        self.t += ns


def test_early_hook_runs_ahead_of_each_deadline_and_the_tick_never_before_it():
    clk = SimClock()
    epoch = clk.t
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=200_000, phase_ns=1_500_000, clock=clk.now, sleep=clk.sleep)
    calls, ticks = [], []
    for k in range(8):
        t = pacer.wait(early=lambda: calls.append(clk.t), early_ns=3_000_000)
        ticks.append(t)
        deadline = epoch + t
        assert clk.t >= deadline  # woke at or after the deadline ...
        assert clk.t - deadline < 10 * clk.read_ns  # ... by the spin's resolution, not a sleep's
        assert calls[-1] < deadline  # the hook ran before the tick ...
        if k > 0:  # ... as early as asked (the first deadline, 1.5 ms after the start, comes sooner)
            assert deadline - calls[-1] == pytest.approx(3_000_000, abs=10 * clk.read_ns)
    assert len(calls) == 8
    assert all(t % PERIOD_NS == 1_500_000 for t in ticks)  # on the phase-shifted grid
    assert all(b - a == PERIOD_NS for a, b in zip(ticks, ticks[1:]))
    assert pacer.stats.misses == 0


def test_a_stall_skips_the_early_hook_and_catches_up_to_the_newest_instant():
    clk = SimClock()
    epoch = clk.t
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=100_000, clock=clk.now, sleep=clk.sleep)
    pacer.wait()
    clk.stall(35_000_000)  # miss three deadlines
    calls = []
    t = pacer.wait(early=lambda: calls.append(1), early_ns=1_000_000)
    assert calls == []  # the deadline was already past: nothing is done "ahead" of it
    assert t == 4 * PERIOD_NS  # the newest grid instant already past: 10 + 35 ms -> 40 ms
    assert pacer.stats.lateness_ns[-1] >= 2 * PERIOD_NS
    assert pacer.wait() == 5 * PERIOD_NS  # and on the grid again, no burst of missed iterations


def test_lateness_past_the_miss_threshold_counts_as_a_miss():
    clk = SimClock()
    pacer = Pacer(PERIOD_NS, clk.t, spin_ns=100_000, miss_ns=1_000_000, warmup_ns=0, clock=clk.now, sleep=clk.sleep)
    pacer.wait()
    clk.stall(PERIOD_NS + 500_000)  # 0.5 ms late: not a miss
    pacer.wait()
    clk.stall(PERIOD_NS + 2_000_000)  # 2 ms late: a miss
    pacer.wait()
    assert pacer.stats.misses == 1


@pytest.mark.realtime
def test_real_clock_early_hook_runs_ahead_of_each_deadline_and_never_after_it():
    epoch = time.monotonic_ns()
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=200_000, phase_ns=1_500_000)
    calls = []
    for _ in range(8):
        t = pacer.wait(early=lambda: calls.append(time.monotonic_ns()), early_ns=3_000_000)
        deadline = epoch + t
        assert time.monotonic_ns() >= deadline
        assert calls[-1] < deadline
        # not much sooner than asked (sleep may overshoot on a loaded machine, not undershoot)
        assert deadline - calls[-1] <= 3_000_000 + 100_000


@pytest.mark.realtime
def test_real_clock_stall_catches_up_to_the_newest_instant():
    epoch = time.monotonic_ns()
    pacer = Pacer(PERIOD_NS, epoch, spin_ns=100_000)
    pacer.wait()
    time.sleep(0.035)  # miss three deadlines
    t = pacer.wait()
    assert t >= 3 * PERIOD_NS and (time.monotonic_ns() - epoch) - t < PERIOD_NS
