"""Latency sweep: where the loop loses stability against the design's delay margin.

In process (equal to the lockstep runs sample for sample: tests/test_processes.py), so that the
whole sweep fits in the default suite.
"""

import argparse

from drogue_hil.commands import latency_sweep


def test_loop_loses_stability_near_the_predicted_latency():
    args = argparse.Namespace(scenario="wake", latencies="0,10,20,40", duration=6.0, seed=None, growth=3.0,
                              in_process=True, json=True, mode=None)
    r = latency_sweep.run(args)
    stable = {row["latency_ms"]: row["stable"] for row in r["rows"]}
    assert stable[0.0] and stable[10.0] and stable[20.0]
    assert not stable[40.0]
    predicted, measured = r["predicted_unstable_one_way_latency_ms"], r["measured_unstable_one_way_latency_ms"]
    assert predicted is not None and 10.0 < predicted < 40.0  # design: 45 ms of loop delay
    assert 0.5 * predicted < measured <= 2.0 * predicted
    # the peak deviation is reported at every step and grows once the loop is gone
    assert r["rows"][-1]["peak_radial_m"] > 3 * r["rows"][0]["peak_radial_m"]
