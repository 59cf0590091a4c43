"""Zenoh round trip between two processes over TCP on 127.0.0.1: a 100-byte ping at 200 Hz, echoed
by a child process (peer mode, explicit endpoints, scouting off, :mod:`link.transport`).
Baseline in this process: the same ping-pong between two sessions of one process over loopback.

Prints one JSON object with --json: rtt_ms {p50, p99, max}, sent, received, lost, and the same for
the in-process baseline, with the p50 ratio two-process / in-process.
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run as a script, benchmarks/ comes first on sys.path and benchmarks/link.py would shadow the
# ``link`` package: put the project root there instead
if _sys.path and _Path(_sys.path[0]).resolve() == _Path(__file__).resolve().parent:
    _sys.path[0] = str(_Path(__file__).resolve().parent.parent)

import argparse
import json
import subprocess
import sys
import threading
import time

import numpy as np

from link import transport as tr

PAYLOAD_BYTES = 100
_HEADER = 16  # uint64 seq, int64 send time (monotonic ns), little endian


def echo(s, ping: str, pong: str, stop: threading.Event | None = None, max_s: float = 3600.0) -> None:
    """Publish back on ``pong`` whatever arrives on ``ping`` until ``b"stop"`` (or ``max_s``)."""
    pub = tr.Publisher(s, pong, block=True)
    done = stop or threading.Event()

    def on(r):
        if r.payload == b"stop":
            done.set()
        else:
            pub.put(r.payload)

    sub = tr.Subscriber(s, ping, on)
    done.wait(max_s)
    sub.close()
    pub.close()


def ping_pong(s, ping: str, pong: str, rate_hz: float, duration_s: float, peer_timeout_s: float = 10.0) -> dict:
    """Send ``rate_hz`` pings for ``duration_s``; return rtt statistics (ms) and counts."""
    rtt_ns = np.full(int(rate_hz * duration_s) + 1, -1, dtype=np.int64)

    def on(r):
        seq = int.from_bytes(r.payload[:8], "little")
        if seq < rtt_ns.size:
            rtt_ns[seq] = r.receive_ns - int.from_bytes(r.payload[8:16], "little", signed=True)

    sub = tr.Subscriber(s, pong, on)
    pub = tr.Publisher(s, ping, block=True)
    if not tr.wait_for_peer(pub, peer_timeout_s):
        raise RuntimeError(f"no echo subscribed to {ping!r} within {peer_timeout_s} s")
    time.sleep(0.2)  # let the echo's own publisher/subscriber declarations settle too
    pad = bytes(PAYLOAD_BYTES - _HEADER)
    period_ns = round(1e9 / rate_hz)
    n = rtt_ns.size - 1
    t0 = time.monotonic_ns()
    for seq in range(n):
        target = t0 + seq * period_ns
        while (wait := target - time.monotonic_ns()) > 0:
            time.sleep(wait * 1e-9)
        pub.put(seq.to_bytes(8, "little") + time.monotonic_ns().to_bytes(8, "little", signed=True) + pad)
    time.sleep(0.5)  # stragglers
    sub.close()
    got = rtt_ns[:n][rtt_ns[:n] >= 0] / 1e6
    stats = {"p50": None, "p99": None, "max": None}
    if got.size:
        p50, p99 = np.percentile(got, [50, 99])
        stats = {"p50": round(float(p50), 3), "p99": round(float(p99), 3), "max": round(float(got.max()), 3)}
    pub.put(b"stop")
    pub.close()
    return {"rtt_ms": stats, "sent": n, "received": int(got.size), "lost": n - int(got.size)}


def run_two_process(rate_hz: float, duration_s: float, prefix: str) -> dict:
    ep = tr.free_tcp_endpoint()
    with tr.session(listen=[ep]) as s:
        child = subprocess.Popen([sys.executable, __file__, "--role", "echo", "--connect", ep,
                                  "--prefix", prefix, "--max-s", str(duration_s + 30.0)])
        try:
            result = ping_pong(s, prefix + "/ping", prefix + "/pong", rate_hz, duration_s)
            child.wait(10.0)
        finally:
            if child.poll() is None:
                child.kill()
            child.wait(5.0)
    return result


def run_in_process(rate_hz: float, duration_s: float, prefix: str) -> dict:
    ep = tr.free_tcp_endpoint()
    with tr.session(listen=[ep]) as a, tr.session(listen=[], connect=[ep]) as b:
        stop = threading.Event()
        t = threading.Thread(target=echo, args=(b, prefix + "/ping", prefix + "/pong", stop), daemon=True)
        t.start()
        try:
            return ping_pong(a, prefix + "/ping", prefix + "/pong", rate_hz, duration_s)
        finally:
            stop.set()
            t.join(5.0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of two-process ping-pong")
    ap.add_argument("--baseline-duration", type=float, default=2.0, help="seconds of in-process baseline")
    ap.add_argument("--rate", type=float, default=200.0, help="ping rate, Hz")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--role", choices=("ping", "echo"), default="ping", help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--prefix", default=f"drogue/bench-rtt-{time.monotonic_ns()}", help=argparse.SUPPRESS)
    ap.add_argument("--max-s", type=float, default=3600.0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "echo":
        with tr.session(listen=[], connect=[a.connect]) as s:
            echo(s, a.prefix + "/ping", a.prefix + "/pong", max_s=a.max_s)
        return
    two = run_two_process(a.rate, a.duration, a.prefix + "/two")
    base = run_in_process(a.rate, a.baseline_duration, a.prefix + "/one")
    ratio = None
    if two["rtt_ms"]["p50"] and base["rtt_ms"]["p50"]:
        ratio = round(two["rtt_ms"]["p50"] / base["rtt_ms"]["p50"], 2)
    out = {"transport": "zenoh tcp 127.0.0.1 peer", "payload_bytes": PAYLOAD_BYTES, "rate_hz": a.rate,
           "duration_s": a.duration, **two, "in_process": base, "p50_ratio_vs_in_process": ratio}
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
