"""``drogue-hil router``: a Zenoh router for set-ups where plant and controller run on two hosts.

The zenohd binary is not on PyPI, but a zenoh-python session opened in ``router`` mode with a
listen endpoint routes between the ``client`` sessions that connect to it, so the bench ships its
own. Scouting stays off: clients name the router's endpoint explicitly.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time

from link.transport import TransportError, open_session

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drogue-hil router", description=__doc__.splitlines()[0])
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to connect to (repeatable)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout at exit")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the router until a signal (or ``--duration``); return the exit code."""
    args = build_parser().parse_args(argv)
    listen = args.listen or [DEFAULT_LISTEN]
    if args.duration is not None and not args.duration >= 0:
        print(f"drogue-hil router: --duration must be >= 0, got {args.duration}", file=sys.stderr)
        return 2
    try:
        s = open_session(mode="router", listen=listen, connect=args.connect)
    except (TransportError, ValueError) as e:
        print(f"drogue-hil router: {e}", file=sys.stderr)
        return 2
    # the handler only appends to a list: it takes no lock, so it cannot deadlock against the main
    # thread whatever that thread holds when the signal arrives (Event.set takes the event's lock)
    stopping: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, _frame: stopping.append(signum))
    t0 = time.monotonic()
    end = math.inf if args.duration is None else t0 + args.duration
    zid = str(s.zid())
    try:
        # Human line on stderr, so that --json keeps stdout to the one summary object.
        print(f"router {zid} listening on {', '.join(listen)}", file=sys.stderr, flush=True)
        while not stopping and (now := time.monotonic()) < end:
            time.sleep(min(0.05, end - now))  # a signal is seen within 50 ms
        summary = {"router": zid, "listen": listen, "connect": args.connect,
                   "uptime_s": round(time.monotonic() - t0, 3),
                   "routers": len(s.info.routers_zid()), "peers": len(s.info.peers_zid())}
    finally:
        s.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"router {zid} stopped after {summary['uptime_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
