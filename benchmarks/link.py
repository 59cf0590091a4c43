"""Two-process bench timing: a realtime run and a lockstep run of plant and controller over Zenoh.

Prints (with ``--json``) the figures issue 5 asks for:

* from a realtime run (default 60 s of the combined scenario, no recorder): ``deadline_misses``
  (plant wake-ups more than 1 ms late, start-up excluded), ``worst_plant_miss_ms``,
  ``controller_jitter_p99_ms``, ``sensor_to_command_ms`` {p50, p99} (age of the newest IMU sample
  when its command leaves), ``round_trip_ms`` {p50, p99} (sensor -> command -> applied);
* ``machine_stalls`` and ``plant_misses_in_machine_stalls``: near-idle canaries at the highest
  SCHED_FIFO priority, one pinned to each CPU (benchmarks/stall_canary.py), watch the machine
  during the realtime run; a plant miss that overlaps one of their stalls happened while a CPU
  of the machine stood still;
* ``zenoh_rtt_ms`` {p50, p99}: a bare ping-pong between two processes on this machine, the
  transport's own floor for comparison (benchmarks/zenoh_rtt.py);
* from a lockstep run of the same scenario: ``lockstep_realtime_factor`` and, as its baseline,
  the in-process ``simulate`` factor in this process (``lockstep_vs_in_process``);
* ``signing``: the cost of MAVLink 2 signing on every sensor frame, in this process: encode and
  decode of IMU frames with and without the run key (medians of interleaved rounds), µs per frame,
  their ratio signed / unsigned, and the share of a 10 ms controller period that signing the
  frames of one period (2 IMU, 1 attitude, 1 step marker, 0.2 DGPS) costs the plant and the
  controller together. ``--signing-only`` measures just that.

Targets: no plant deadline missed by more than 1 ms, controller period jitter p99 <= 0.3 ms,
sensor -> command p99 <= 2 ms, lockstep >= 10x real time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# run as a script, this file's folder comes first on sys.path and its name would shadow the
# ``link`` package: put the project root there instead
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path[0] = str(ROOT)


def run(*args, timeout=900) -> dict:
    with tempfile.TemporaryDirectory() as d:
        p = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "run", *args, "--no-record", "--out", d, "--json"],
                           capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                           env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
        if p.returncode != 0:
            raise RuntimeError(f"drogue-hil run {' '.join(args)} failed: {p.stderr[-2000:]}")
        return json.loads(p.stdout)


def zenoh_rtt() -> dict:
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "zenoh_rtt.py"), "--json"], capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    if p.returncode != 0:
        return {"error": p.stderr[-500:]}
    rtt = json.loads(p.stdout)["rtt_ms"]
    return {"p50": rtt["p50"], "p99": rtt["p99"]}


def signing_cost(n: int = 2000, rounds: int = 7) -> dict:
    """Encode/decode cost of IMU frames with and without the run key (see the module docstring)."""
    import statistics
    import time

    from link.messages import PLANT, Decoder, Encoder, Stream
    from link.samples import ImuSample
    from link.signing import generate_key, signing_timestamp

    key, ts = generate_key().for_run("drogue/bench"), signing_timestamp()
    samples = [ImuSample(i * 5_000_000, (0.0, 0.0, -9.81), (0.0, 0.001 * i, 0.0)) for i in range(n)]
    legs = {"unsigned": None, "signed": key}
    got = {name: {"encode": [], "decode": []} for name in legs}
    for _ in range(rounds):
        for name, k in legs.items():
            enc = Encoder(PLANT, key=k, signing_timestamp=ts) if k else Encoder(PLANT)
            t0 = time.perf_counter()
            frames = [enc.encode(x) for x in samples]
            t1 = time.perf_counter()
            dec = Decoder(Stream.IMU, key=k, signing_timestamp=ts) if k else Decoder(Stream.IMU)
            t2 = time.perf_counter()
            decoded = [dec.decode(f) for f in frames]
            t3 = time.perf_counter()
            if any(d is None for d in decoded):
                raise RuntimeError(f"{name}: a frame failed to decode")
            got[name]["encode"].append((t1 - t0) / n * 1e6)
            got[name]["decode"].append((t3 - t2) / n * 1e6)
    med = {name: {op: statistics.median(v) for op, v in ops.items()} for name, ops in got.items()}
    extra_us = sum(med["signed"][op] - med["unsigned"][op] for op in ("encode", "decode"))
    frames_per_period = 2 + 1 + 1 + 0.2
    return {"us_per_frame": med,
            "signed_vs_unsigned": {op: med["signed"][op] / med["unsigned"][op] for op in ("encode", "decode")},
            "extra_us_per_frame": extra_us,
            "share_of_10ms_period": extra_us * frames_per_period / 10_000.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="combined")
    ap.add_argument("--duration", type=float, default=60.0, help="realtime run length, s")
    ap.add_argument("--lockstep-duration", type=float, default=7.0, help="lockstep run length, s")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--signing-only", action="store_true", help="only the signing cost (seconds, no processes)")
    a = ap.parse_args(argv)
    if a.signing_only:
        out = {"signing": signing_cost()}
        print(json.dumps(out) if a.json else out)
        return 0

    canaries = [subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / "stall_canary.py"), "--cpu", str(c)],
                                 stdout=subprocess.PIPE, text=True, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
                for c in sorted(os.sched_getaffinity(0))]
    try:
        rt = run(a.scenario, "--mode", "realtime", "--duration", str(a.duration), timeout=a.duration * 3 + 300)
    finally:
        for c in canaries:
            c.terminate()
        watches = [json.loads(c.communicate(timeout=30)[0] or "{}") for c in canaries]
    watch = {"stall_count": sum(w.get("stall_count", 0) for w in watches),
             "worst_late_ms": max((w.get("worst_late_ms", 0.0) for w in watches), default=None),
             "scheduling": sorted({w.get("scheduling") for w in watches}, key=str),
             "stalls": [s for w in watches for s in w.get("stalls", [])]}
    t = rt["timing"]
    pl, cl = t["plant_loop"], t["controller_loop"]
    from benchmarks.stall_canary import overlapping

    in_stalls = overlapping(pl.get("misses_at", []), pl["epoch_monotonic_ns"], watch["stalls"])
    ctrl_in_stalls = overlapping(cl.get("misses_at", []), cl["epoch_monotonic_ns"], watch["stalls"])
    ls = run(a.scenario, "--mode", "lockstep", "--duration", str(a.lockstep_duration))

    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.simulation import simulate

    ref = simulate(load_config(resolve_scenario_path(a.scenario)), duration_s=a.lockstep_duration)
    out = {
        "scenario": a.scenario,
        "realtime_duration_s": a.duration,
        "deadline_misses": rt["deadline_misses"],
        "startup_misses": pl.get("startup_misses"),
        "worst_plant_miss_ms": pl.get("worst_miss_ms"),
        "plant_lateness_ms": pl["lateness_ms"],
        "machine_stalls": {"count": watch["stall_count"], "worst_ms": watch["worst_late_ms"],
                           "canaries": len(watches), "canary_scheduling": watch["scheduling"]},
        "plant_misses_in_machine_stalls": in_stalls,
        "controller_jitter_p99_ms": cl["period_jitter_ms"]["p99"],
        "controller_deadline_misses": cl["deadline_misses"],
        "controller_misses_in_machine_stalls": ctrl_in_stalls,
        "sensor_to_command_ms": {k: t["sensor_to_command_ms"][k] for k in ("p50", "p99")},
        "round_trip_ms": {k: t["round_trip_ms"][k] for k in ("p50", "p99")},
        "link_up": {k: rt["link"]["up"][k] for k in ("sent", "received", "lost", "latency_ms")},
        "link_down": {k: rt["link"]["down"][k] for k in ("sent", "received", "lost", "latency_ms")},
        "scheduling": t["scheduling"],
        "zenoh_rtt_ms": zenoh_rtt(),
        "lockstep_realtime_factor": ls["realtime_factor"],
        "in_process_realtime_factor": ref["realtime_factor"],
        "lockstep_vs_in_process": ls["realtime_factor"] / ref["realtime_factor"],
        "lockstep_digest_equals_in_process": ls["trajectory_digest"] == ref["trajectory_digest"],
        "signing": signing_cost(),
    }
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
