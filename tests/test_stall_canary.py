"""The machine-stall canary of benchmarks/link.py: its overlap test and a short watch."""

from benchmarks.stall_canary import overlapping, watch


def test_a_miss_inside_a_stall_overlaps_and_one_elsewhere_does_not():
    epoch = 10_000_000_000
    stalls = [{"start_monotonic_ns": epoch + 2_000_000_000, "late_ns": 5_000_000}]
    misses = [{"t_s": 2.001, "late_ms": 3.0},   # deadline inside the stall
              {"t_s": 1.999, "late_ms": 2.0},   # late across the stall's start
              {"t_s": 2.5, "late_ms": 2.0}]     # half a second later: not the machine's
    assert overlapping(misses, epoch, stalls) == 2
    assert overlapping(misses, epoch, []) == 0


def test_watch_wakes_every_millisecond_and_stops_on_request():
    out = watch(0.05, 0, lambda: False)
    assert 10 <= out["wakeups"] <= 50  # 1 ms sleeps for 50 ms (more than 1 ms each on a busy VM)
    # a zero threshold counts every wake-up, since a sleep always overshoots a little
    assert out["stall_count"] == out["wakeups"] == len(out["stalls"])
    assert all(s["late_ns"] > 0 for s in out["stalls"])
    assert watch(10.0, 1_000_000, lambda: True)["wakeups"] == 0
