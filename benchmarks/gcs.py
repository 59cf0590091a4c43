"""Cost of the ground-station stream and of the spec-true .tlog, printed as JSON.

1. The loop's side of ``--gcs`` (:meth:`link.gcs.GcsStream.offer`), per call: on an instant that
   is not due (the common case: 20 Hz of 100 Hz records), on a due one (queued), and on a due one
   with the queue full (drop-oldest). Baseline in this process: encoding one truth sample for the
   bench's own link (``Encoder.encode``), which the plant does for every record anyway.
   ``offer_due_ratio`` = encode / offer (how many offers cost one truth frame).
2. The sender's work per instant (ATTITUDE, GLOBAL_POSITION_INT, HIGHRES_IMU and seven
   NAMED_VALUE_FLOATs: :meth:`link.gcs.GcsFrames.sample` plus the record decode), and the same
   per second of bench time at the default 20 Hz.
3. The ``.tlog``: a run's full-rate MAVLink traffic (:func:`telemetry.synthetic.make_traffic`)
   written raw (:class:`telemetry.tlog.TlogWriter`, the baseline) and made spec-true
   (:class:`telemetry.tlog.RunTlog`); per frame and per second of bench time, and the ratio.

Usage: ``python benchmarks/gcs.py [--rounds N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [q for q in sys.path if Path(q or ".").resolve() != ROOT / "benchmarks"]

from link import records  # noqa: E402
from link.gcs import GcsFrames, GcsStream  # noqa: E402
from link.geodetic import GeodeticOrigin  # noqa: E402
from link.messages import Encoder  # noqa: E402
from link.samples import PLANT, TruthSample  # noqa: E402
from link.signing import SigningKey  # noqa: E402
from telemetry.synthetic import make_traffic  # noqa: E402
from telemetry.tlog import RunTlog, TlogWriter  # noqa: E402

ORIGIN = GeodeticOrigin(alt_m=6000.0)


def _best(fn, n: int, rounds: int) -> float:
    """Best-of-``rounds`` mean seconds per call of ``fn(i)`` over ``n`` calls."""
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _truth(t_ns: int) -> TruthSample:
    return TruthSample(t_ns, (1.0, 0.0, 0.0, 0.0), (0.01, 0.02, 0.03), (-39.4, 12.5, 6.8), (0.1, 0.2, 0.3),
                       (0.1, 0.2, -9.7), 160.0, 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    n = 20_000
    truths = [_truth(k * 10_000_000) for k in range(n)]
    rec = records.encode("plant", 0, {"deviation_T": [0.0, 0.1, 0.2], "fin_rad": [5.5, 0.8],
                                      "fin_cmd_rad": [-0.75, 0.8], "failsafe": 0.0})
    enc = Encoder(PLANT)
    encode_s = _best(lambda i: enc.encode(truths[i]), n, args.rounds)

    # 1. the loop's side; the stream is never started, so nothing drains the queue
    s = GcsStream("udp:127.0.0.1:9", ORIGIN, rate_hz=20.0)
    s._next_ns = 1 << 62  # nothing due
    skip_s = _best(lambda i: s.offer([truths[i]], [rec]), n, args.rounds)
    s.close()
    due = GcsStream("udp:127.0.0.1:9", ORIGIN, rate_hz=1e9, capacity=n * args.rounds + 1)
    due_s = _best(lambda i: due.offer([truths[i]], [rec]) or setattr(due, "_next_ns", 0), n, args.rounds)
    due.close()
    full = GcsStream("udp:127.0.0.1:9", ORIGIN, rate_hz=1e9, capacity=8)
    full_s = _best(lambda i: full.offer([truths[i]], [rec]) or setattr(full, "_next_ns", 0), n, args.rounds)
    full.close()

    # 2. the sender's work per instant
    frames = GcsFrames(ORIGIN)
    m = 2000
    instant_s = _best(lambda i: frames.sample(truths[i], records.decode(rec)), m, args.rounds)

    # 3. the .tlog
    key = SigningKey.generate()
    traffic = make_traffic(2.0, key=key)
    wire = [(p, t) for k, p, t in traffic.payloads if not k.startswith("telemetry/")]
    with tempfile.TemporaryDirectory() as d:
        def raw(_):
            w = TlogWriter(Path(d) / "raw.tlog")
            for p, t in wire:
                w.write(p, t // 1000)
            w.close()

        def spec(_):
            w = RunTlog(Path(d) / "spec.tlog")
            w.start("lockstep", ORIGIN, 0)
            for p, t in wire:
                w.write(p, t, t)
            w.close()

        raw_s = _best(raw, 1, args.rounds)
        spec_s = _best(spec, 1, args.rounds)
    print(json.dumps({
        "offer_not_due_us": skip_s * 1e6, "offer_due_us": due_s * 1e6, "offer_due_queue_full_us": full_s * 1e6,
        "truth_encode_us": encode_s * 1e6, "offer_due_ratio": encode_s / due_s,
        "sender_per_instant_us": instant_s * 1e6, "sender_ms_per_bench_s_at_20hz": instant_s * 20 * 1e3,
        "tlog_frames_per_bench_s": len(wire) / 2.0,
        "tlog_raw_us_per_frame": raw_s / len(wire) * 1e6, "tlog_spec_us_per_frame": spec_s / len(wire) * 1e6,
        "tlog_spec_ms_per_bench_s": spec_s / 2.0 * 1e3, "tlog_spec_over_raw": spec_s / raw_s,
    }, indent=1))


if __name__ == "__main__":
    main()
