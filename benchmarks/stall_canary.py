"""Machine-stall canary: an almost idle process that notices when the whole machine stops.

It sleeps 1 ms at a time at the highest SCHED_FIFO priority (where allowed), pinned to one CPU
(``--cpu``), and records every wake-up that comes more than ``--threshold-ms`` late. At that
priority nothing in the bench can keep it off its core for long, so a late wake-up means that
CPU itself stalled (on a VM each virtual CPU is a host thread the hypervisor may pause on its
own; or the kernel was busy): a plant deadline miss at the same moment is the machine's, not the
loop's. Run one per CPU. It costs about 1 % of a core. Where SCHED_FIFO is refused (its
``scheduling`` says so) it runs as an ordinary process, and then also counts the time the bench's
own realtime loops keep it waiting: its stalls are an upper bound on the machine's.

Runs until ``--duration`` s have passed or it gets SIGTERM/SIGINT, then prints one JSON object:
``scheduling``, ``wakeups``, ``stalls`` [{"start_monotonic_ns", "late_ns"}] (the first 1000),
``stall_count``, ``worst_late_ms``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path[0] = str(Path(__file__).resolve().parent.parent)

from link.clock import realtime_scheduling  # noqa: E402

_SLEEP_NS = 1_000_000
_MAX_KEPT = 1000


def watch(duration_s: float, threshold_ns: int, stop) -> dict:
    """Sleep-and-check loop; ``stop()`` true ends it early."""
    stalls: list[tuple[int, int]] = []
    count = worst = wakeups = 0
    end = time.monotonic_ns() + int(duration_s * 1e9)
    now = time.monotonic_ns()
    while now < end and not stop():
        target = now + _SLEEP_NS
        time.sleep(_SLEEP_NS * 1e-9)
        now = time.monotonic_ns()
        wakeups += 1
        late = now - target
        if late > threshold_ns:
            count += 1
            worst = max(worst, late)
            if len(stalls) < _MAX_KEPT:
                stalls.append((target, late))
    return {"wakeups": wakeups, "stall_count": count, "worst_late_ms": worst / 1e6,
            "threshold_ms": threshold_ns / 1e6,
            "stalls": [{"start_monotonic_ns": t, "late_ns": late} for t, late in stalls]}


def overlapping(misses: list[dict], epoch_monotonic_ns: int, stalls: list[dict], slack_ns: int = 200_000) -> int:
    """How many loop misses (``LoopStats.as_dict()["misses_at"]``) overlap a canary stall.

    A miss covers [deadline, deadline + lateness] on the monotonic clock, a stall [its wake-up
    target, + its lateness]; ``slack_ns`` widens both for the canary's own 1 ms granularity.
    """
    spans = [(s["start_monotonic_ns"] - slack_ns, s["start_monotonic_ns"] + s["late_ns"] + slack_ns) for s in stalls]
    hit = 0
    for m in misses:
        a = epoch_monotonic_ns + int(round(m["t_s"] * 1e9))
        b = a + int(round(m["late_ms"] * 1e6))
        if any(lo <= b and a <= hi for lo, hi in spans):
            hit += 1
    return hit


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="longest watch, s")
    ap.add_argument("--threshold-ms", type=float, default=1.0, help="lateness counted as a stall")
    ap.add_argument("--priority", type=int, default=99, help="SCHED_FIFO priority (0: none)")
    ap.add_argument("--cpu", type=int, help="pin to this CPU")
    a = ap.parse_args(argv)
    if a.cpu is not None:
        os.sched_setaffinity(0, {a.cpu})
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    sched = realtime_scheduling(a.priority)
    out = watch(a.duration, int(a.threshold_ms * 1e6), lambda: bool(stopping))
    print(json.dumps({"scheduling": sched, "cpu": a.cpu, **out}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
