"""Telemetry recorder cost, printed as JSON with ``--json``.

1. Throughput: a run's traffic at the bench's full signal rates (200 Hz IMU, 100 Hz attitude,
   20 Hz DGPS, 100 Hz fins, 100 Hz truth, 100 Hz plant records with a 40-link hose (41 nodes),
   100 Hz controller records, 4 Hz link records) through ``Recorder.on_payload`` and a flush every
   0.5 s of traffic, into real files. Baseline in this process: decoding the same payloads
   (``Decoder.decode``, ``records.decode``) without logging them. Reported: payloads and samples per
   second, the recorder's realtime factor (seconds of traffic per second of CPU), and the ratio of
   its time to the decode-only baseline.
2. Cost to a paced loop: a stand-in plant process (a 1 ms loop sleeping then spinning to each
   deadline, publishing that traffic over Zenoh when due) runs three times: nobody subscribed; a
   null sink process subscribed (counts payloads, nothing else: the cost of the transport itself);
   the recorder process attached. Reported per run: loop lateness p50/p99/max, deadline misses and
   the mean busy time per iteration; ratios recorder / null sink (the recorder's own cost) and
   recorder / nobody (everything). Lateness ratios use a floor of 10 us on the denominator, since
   an idle loop's p99 lateness can be a fraction of a microsecond.
3. The real thing (primary figure): ``drogue-hil run SCENARIO --mode realtime --duration D``
   (plant, controller and recorder processes) with and without the recorder (``--no-record``),
   ``--repeats`` times each, alternating. Reported per run, from its summary.json: the plant's
   (1 kHz) and the controller's (100 Hz) loop lateness p99, period jitter p99 and deadline misses
   (startup ones excluded), link losses; with the recorder also what it recorded against what was
   published and its throughput on real traffic (samples logged per second of its flush time).
   ``loop_ratio`` = plant loop lateness p99 without the recorder / with it (the median over the
   repeats; floor 10 us on both): lateness is what a paced loop suffers from a competing process
   (it measures when the loop got the CPU back, not how long its own work took), and the loops do
   not report a busy time. 1 = no cost, 0.5 = the recorder doubles the p99 lateness. On a shared
   2-core machine single runs scatter widely (one scheduler stall of 300 ms sets the max, not the
   p99): use ``--repeats`` >= 3 before reading much into the ratio.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
# run as a script, this file's folder comes first on sys.path and its name would shadow the package
sys.path[:] = [str(ROOT)] + [q for q in sys.path if Path(q or ".").resolve() != ROOT / "benchmarks"]

import argparse
import json
import signal
import subprocess
import tempfile
import time

import numpy as np

from link import records
from link.keys import Keys, new_run_id
from link.messages import Decoder, Stream
from link.signing import DEFAULT_KEY_ENV, SigningKey
from telemetry.recorder import Recorder
from telemetry.synthetic import RATES_HZ, make_traffic

_STREAMS = {"sensors/imu": Stream.IMU, "sensors/attitude": Stream.ATTITUDE, "sensors/dgps": Stream.DGPS,
            "truth/state": Stream.TRUTH, "cmd/fins": Stream.FINS, "heartbeat/plant": Stream.HEARTBEAT}


def throughput(duration_s: float, key: SigningKey) -> dict:
    tr = make_traffic(duration_s, key=key, poweroff=False)
    per_flush = int(len(tr.payloads) / (duration_s / 0.5))
    # baseline: decode only
    decoders = {k: Decoder(s, key=key if s is Stream.FINS else None, drop_stale=False) for k, s in _STREAMS.items()}
    t0 = time.process_time()
    for k, p, _ in tr.payloads:
        if k.startswith("telemetry/"):
            records.decode(p)
        else:
            decoders[k].decode(p)
    base_s = time.process_time() - t0
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(Path(d) / "b.rrd", Path(d) / "b.tlog", key=key)
        t0 = time.process_time()
        w0 = time.perf_counter()
        for i, (k, p, t) in enumerate(tr.payloads):
            rec.on_payload(k, p, t)
            if i % per_flush == per_flush - 1:
                rec.flush()
        rec.close()
        cpu_s = time.process_time() - t0
        wall_s = time.perf_counter() - w0
        size = (Path(d) / "b.rrd").stat().st_size
    n = len(tr.payloads)
    return {
        "traffic_s": duration_s, "rates_hz": RATES_HZ, "hose_nodes": 41, "payloads": n,
        "samples_logged": rec.samples_logged, "cpu_s": cpu_s, "wall_s": wall_s,
        "payloads_per_s": n / cpu_s, "samples_per_s": rec.samples_logged / cpu_s,
        "realtime_factor": duration_s / cpu_s, "cpu_share_at_full_rate": cpu_s / duration_s,
        "rrd_bytes_per_s_of_traffic": size / duration_s,
        "baseline_decode_only_s": base_s, "ratio_vs_decode_only": cpu_s / base_s,
        "flush_ms_mean": rec.stats()["flush_ms"]["mean"], "flush_ms_max": rec.stats()["flush_ms"]["max"],
    }


# the stand-in paced loop (child process) ---------------------------------------------------------------
def paced_loop(endpoint: str, prefix: str, duration_s: float, wait_subscriber: bool) -> dict:
    from link.transport import Publisher, session, wait_for_peer

    # the run's up key, which the recorder derives from the secret (no meeting: no session keys)
    key = SigningKey.from_env(DEFAULT_KEY_ENV).for_run(prefix).for_direction("up")
    tr = make_traffic(duration_s, key=key, poweroff=True)
    due: dict[int, list] = {}
    for k, p, t in tr.payloads:
        due.setdefault(t // 1_000_000, []).append((k, p))
    n_ms = round(duration_s * 1000) + 1
    late = np.zeros(n_ms, dtype=np.int64)
    busy = np.zeros(n_ms, dtype=np.int64)
    with session("peer", listen=[endpoint]) as s:
        pubs = {k: Publisher(s, f"{prefix}/{k}", block=False) for k in {k for k, _, _ in tr.payloads}}
        if wait_subscriber and not wait_for_peer(pubs["telemetry/plant"], 20.0):
            raise RuntimeError("no recorder subscribed")
        time.sleep(0.3)
        t0 = time.monotonic_ns()
        for i in range(n_ms):
            deadline = t0 + i * 1_000_000
            rest = deadline - time.monotonic_ns()
            if rest > 200_000:
                time.sleep((rest - 200_000) * 1e-9)
            while (now := time.monotonic_ns()) < deadline:
                pass
            late[i] = now - deadline
            for k, p in due.get(i, ()):
                pubs[k].put(p)
            busy[i] = time.monotonic_ns() - now
        time.sleep(0.2)
        for p in pubs.values():
            p.close()
    ms = late * 1e-6
    return {"iterations": n_ms, "lateness_ms": {"p50": float(np.percentile(ms, 50)),
                                                "p99": float(np.percentile(ms, 99)), "max": float(ms.max())},
            "busy_us_mean": float(busy.mean() * 1e-3), "busy_us_p99": float(np.percentile(busy, 99) * 1e-3),
            "deadline_misses_over_1ms": int(np.sum(late > 1_000_000))}


def null_sink(endpoint: str, prefix: str) -> None:
    """Subscribe to everything of the run and only count, until SIGTERM."""
    import threading

    from link.transport import Subscriber, session

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with session("peer", listen=[], connect=[endpoint]) as s:
        sub = Subscriber(s, f"{prefix}/**", callback=lambda r: None)
        stop.wait(600)
        sub.close()
    print(json.dumps({"received": sub.received}))


def _loop_run(duration_s: float, key: SigningKey, attach: str) -> dict:
    from link.transport import free_tcp_endpoint

    endpoint = free_tcp_endpoint()
    prefix = Keys.for_run(new_run_id()).prefix
    env = dict(os.environ, **{DEFAULT_KEY_ENV: key.hex()}, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory() as d:
        recorder = None
        if attach == "recorder":
            recorder = subprocess.Popen([sys.executable, "-m", "telemetry.recorder", "--prefix", prefix,
                                         "--connect", endpoint, "--out", d], cwd=ROOT, env=env,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        elif attach == "null_sink":
            recorder = subprocess.Popen([sys.executable, __file__, "--sink", endpoint, prefix], cwd=ROOT, env=env,
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            out = subprocess.run([sys.executable, __file__, "--loop", endpoint, prefix, str(duration_s)]
                                 + (["--wait-subscriber"] if recorder is not None else []),
                                 cwd=ROOT, env=env, capture_output=True, text=True, timeout=120 + duration_s,
                                 check=False)
            if out.returncode != 0:
                raise RuntimeError(f"paced loop failed: {out.stderr[-2000:]}")
            result = json.loads(out.stdout)
        finally:
            if recorder is not None:
                try:
                    # the recorder stops by itself after the POWEROFF heartbeat; the sink needs telling
                    recorder.wait(10 if attach == "recorder" else 0.5)
                except subprocess.TimeoutExpired:
                    recorder.send_signal(signal.SIGTERM)
                    recorder.wait(10)
        if attach == "null_sink":
            result["null_sink"] = json.loads(recorder.stdout.read() or "{}")
        if attach == "recorder":
            st = json.loads((Path(d) / "recorder.json").read_text())
            expected = make_traffic(duration_s, key=key, poweroff=True).counts
            result["recorder"] = {"frames": st["frames"], "rejected": st["rejected"],
                                  "payloads_published": sum(expected.values()),
                                  "payloads_missing": sum(expected.values()) - st["frames"],
                                  "frames_per_key": {k: v["frames"] for k, v in st["keys"].items()},
                                  "samples_logged": st["samples_logged"], "stopped_by": st["stopped_by"]}
    return result


# the real run ----------------------------------------------------------------------------------------
_FLOOR_MS = 0.01


def _loop(d: dict | None) -> dict | None:
    if not d:
        return None
    return {"lateness_p99_ms": d["lateness_ms"]["p99"], "lateness_max_ms": d["lateness_ms"]["max"],
            "period_jitter_p99_ms": d["period_jitter_ms"]["p99"],
            "deadline_misses": d["deadline_misses"],  # start-up misses are counted apart (link.clock)
            "miss_threshold_ms": d["miss_threshold_ms"], "iterations": d["iterations"]}


def real_run(scenario: str, duration_s: float, record: bool) -> dict:
    """One ``drogue-hil run ... --mode realtime``; its loop timing, losses and the recorder's figures."""
    with tempfile.TemporaryDirectory() as d:
        argv = [sys.executable, "-m", "drogue_hil.cli", "run", scenario, "--mode", "realtime",
                "--duration", repr(duration_s), "--out", d, "--json"] + ([] if record else ["--no-record"])
        p = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=180 + 3 * duration_s, check=False)
        try:
            s = json.loads((Path(d) / "summary.json").read_text())
        except (OSError, ValueError):
            raise RuntimeError(f"drogue-hil run wrote no summary (exit {p.returncode}): {p.stderr[-2000:]}") from None
        if s.get("failed"):
            raise RuntimeError(f"drogue-hil run failed: {s.get('error')}")
        out = {"recorder": record, "plant_loop": _loop(s["timing"]["plant_loop"]),
               "controller_loop": _loop(s["timing"]["controller_loop"]),
               "link_lost": {"up": s["link"]["up"]["lost"], "down": s["link"]["down"]["lost"]},
               "round_trip_ms": s["timing"]["round_trip_ms"], "scheduling": s["timing"]["scheduling"]}
        if record:
            rec = json.loads((Path(d) / "recorder.json").read_text())
            keys = rec["keys"]

            def got(k):
                return keys.get(k, {}).get("frames", 0)

            from drogue_hil.config import load_config, resolve_scenario_path

            rate_hz = load_config(resolve_scenario_path(scenario)).scenario.record_rate_hz
            plant_records = round(duration_s * rate_hz) + 1  # t = 0 included
            out["recording"] = {
                "sensor_frames": {"published": s["link"]["up"]["sent"],
                                  "recorded": sum(got(f"sensors/{x}") for x in ("imu", "attitude", "dgps"))},
                "fin_commands": {"sent": s["link"]["down"]["sent"], "recorded": got("cmd/fins")},
                "plant_records": {"expected": plant_records, "recorded": got("telemetry/plant")},
                "controller_records": {"ticks": s["link"]["down"]["sent"], "recorded": got("telemetry/controller")},
                "payloads": rec["frames"], "rejected": rec["rejected"], "samples_logged": rec["samples_logged"],
                "samples_per_s_of_flush_time": rec["samples_per_s"],
                # wall time inside flush (includes being preempted): an upper bound on its CPU share
                "flush_time_share_of_run": rec["flush_ms"]["total"] / 1e3 / duration_s,
                "flush_ms_mean": rec["flush_ms"]["mean"], "flush_ms_max": rec["flush_ms"]["max"],
                "rrd_bytes": (Path(d) / "run.rrd").stat().st_size,
            }
        return out


def real_runs(scenario: str, duration_s: float, repeats: int) -> dict:
    runs = {"without_recorder": [], "with_recorder": []}
    for _ in range(repeats):  # alternate, so a slow spell of the shared machine hits both
        runs["without_recorder"].append(real_run(scenario, duration_s, record=False))
        runs["with_recorder"].append(real_run(scenario, duration_s, record=True))

    def med(side, loop, key):
        v = [r[loop][key] for r in runs[side] if r[loop] is not None and r[loop][key] is not None]
        return float(np.median(v)) if v else None

    def ratio(loop, key):
        a, b = med("without_recorder", loop, key), med("with_recorder", loop, key)
        return None if a is None or b is None else max(a, _FLOOR_MS) / max(b, _FLOOR_MS)

    return {"scenario": scenario, "duration_s": duration_s, "repeats": repeats, **runs,
            "loop_ratio": ratio("plant_loop", "lateness_p99_ms"),
            "loop_ratio_metric": "plant loop lateness p99, without recorder / with (median of repeats, 10 us floor)",
            "controller_lateness_p99_ratio": ratio("controller_loop", "lateness_p99_ms"),
            "plant_deadline_misses": {side: [r["plant_loop"]["deadline_misses"] for r in runs[side] if r["plant_loop"]]
                                      for side in runs},
            "plant_period_jitter_p99_ratio": ratio("plant_loop", "period_jitter_p99_ms"),
            "controller_period_jitter_p99_ratio": ratio("controller_loop", "period_jitter_p99_ms")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--traffic-s", type=float, default=4.0, help="seconds of traffic for the throughput part")
    p.add_argument("--loop-s", type=float, default=3.0, help="seconds of each paced-loop run")
    p.add_argument("--skip-loop", action="store_true", help="skip the stand-in paced loop (part 2)")
    p.add_argument("--skip-throughput", action="store_true", help="skip the in-process throughput (part 1)")
    p.add_argument("--skip-real", action="store_true", help="skip the real realtime runs (part 3)")
    p.add_argument("--scenario", default="combined", help="scenario of the real runs (default combined)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of each real run (default 10)")
    p.add_argument("--repeats", type=int, default=1, help="real runs with and without the recorder (default 1)")
    p.add_argument("--loop", nargs=3, metavar=("ENDPOINT", "PREFIX", "SECONDS"), help=argparse.SUPPRESS)
    p.add_argument("--wait-subscriber", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--sink", nargs=2, metavar=("ENDPOINT", "PREFIX"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.loop:
        print(json.dumps(paced_loop(args.loop[0], args.loop[1], float(args.loop[2]), args.wait_subscriber)))
        return 0
    if args.sink:
        null_sink(*args.sink)
        return 0
    if args.repeats < 1 or not args.duration > 0:
        p.error(f"--repeats must be >= 1 and --duration > 0, got {args.repeats} and {args.duration}")
    key = SigningKey.generate()
    result = {}
    if not args.skip_real:
        result["real_run"] = real_runs(args.scenario, args.duration, args.repeats)
    if not args.skip_throughput:
        result["throughput"] = throughput(args.traffic_s, key)
    if not args.skip_loop:
        runs = {a: _loop_run(args.loop_s, key, a) for a in ("nobody", "null_sink", "recorder")}
        rec, sink, idle = runs["recorder"], runs["null_sink"], runs["nobody"]

        def p99(r):
            return max(r["lateness_ms"]["p99"], 0.01)

        result["paced_loop"] = {
            **runs,
            "ratio_busy_recorder_vs_null_sink": rec["busy_us_mean"] / sink["busy_us_mean"],
            "ratio_busy_recorder_vs_nobody": rec["busy_us_mean"] / idle["busy_us_mean"],
            "ratio_lateness_p99_recorder_vs_null_sink": p99(rec) / p99(sink),
            "ratio_lateness_p99_recorder_vs_nobody": p99(rec) / p99(idle),
        }
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
