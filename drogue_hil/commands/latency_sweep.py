"""``drogue-hil latency-sweep``: injected link latency against loop stability, in lockstep.

Each step is a two-process lockstep run (``drogue-hil run --mode lockstep``) with the same fixed
latency injected in both directions, so the loop delay grows by twice the latency. A step counts
as unstable when the fin activity over the run's second half grows beyond ``--growth`` times the
zero-latency run's, or the drogue's peak deviation does: a loop past its delay margin first shows
as growing, then saturating, fin motion. The table sets the measured limit beside the delay
margin of the linear design (``drogue-hil design``), computed on the full linear plant with its
servos, loop broken at each fin input.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from ._process_args import add_config_args, scenario_config


def add_parser(sub) -> None:
    p = sub.add_parser("latency-sweep", help="link latency vs loop stability (lockstep runs)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default="wake", help="scenario (default wake: the linear regime)")
    p.add_argument("--latencies", default="0,5,10,20,30,40,60,80", help="one-way latencies, ms, comma-separated")
    p.add_argument("--duration", type=float, default=6.0, help="simulated time per run, s")
    p.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    add_config_args(p)
    p.add_argument("--growth", type=float, default=3.0, help="instability threshold: fin activity or peak growth")
    p.add_argument("--in-process", action="store_true",
                   help="run in process instead of two lockstep processes (equal sample for sample, faster)")
    p.add_argument("--json", action="store_true", help="print one JSON object (progress stays on stderr)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run, human=human, mode=None)


def _lockstep_run(args, latency_ms: float) -> dict:
    from ..launcher import Launcher, RunOptions

    cfg = scenario_config(args)
    opt = RunOptions(scenario=args.scenario, mode="lockstep", duration_s=args.duration, seed=args.seed,
                     link_args=["--latency-ms", str(latency_ms)], record=False, quiet=True)
    r = Launcher(cfg, opt).run()
    if r.get("failed"):
        raise RuntimeError(f"lockstep run at {latency_ms} ms failed: {r.get('error')}")
    return r


def _in_process_run(args, latency_ms: float) -> dict:
    from link.impairments import LinkProfile

    from ..simulation import simulate

    p = LinkProfile(latency_ms=latency_ms)
    r = simulate(scenario_config(args), seed=args.seed, up=p, down=p)
    r.pop("_series")
    return r


def run(args) -> dict:
    from ..design import design

    lat = [float(x) for x in args.latencies.split(",") if x.strip()]
    if not lat or any(not (0 <= x <= 60_000) for x in lat):
        raise ValueError(f"--latencies {args.latencies!r}: give latencies in 0..60000 ms, comma-separated")
    if 0.0 not in lat:
        lat = [0.0] + lat
    lat.sort()
    cfg = scenario_config(args)
    say = (lambda m: None) if getattr(args, "quiet", False) else (lambda m: print(f"latency-sweep: {m}", file=sys.stderr, flush=True))
    say("design margins (full linear plant with servos)")
    margins = design(cfg).margins
    dm = min(m["delay_margin_ms"] for m in margins)
    rows = []
    for L in lat:
        say(f"{L:g} ms one way ({'in process' if args.in_process else 'lockstep, two processes'})")
        r = (_in_process_run if args.in_process else _lockstep_run)(args, L)
        rows.append({"latency_ms": L, "loop_delay_added_ms": 2 * L,
                     "peak_radial_m": r["peak_deviation_m"]["radial"],
                     "fin_rms_second_half_rad": float(np.max(r["fin_activity_rad"]["rms_second_half"])),
                     "fin_max_rad": float(np.max(r["fin_activity_rad"]["max"])),
                     "trajectory_digest": r["trajectory_digest"]})
    base = rows[0]
    first_unstable = None
    for row in rows:
        grow_fin = row["fin_rms_second_half_rad"] / max(base["fin_rms_second_half_rad"], 1e-6)
        grow_peak = row["peak_radial_m"] / max(base["peak_radial_m"], 1e-6)
        row["fin_growth"], row["peak_growth"] = grow_fin, grow_peak
        row["stable"] = bool(grow_fin < args.growth and grow_peak < args.growth)
        if not row["stable"] and first_unstable is None:
            first_unstable = row["latency_ms"]
    return {
        "scenario": cfg.meta.name, "duration_s": args.duration, "mode": "in-process" if args.in_process else "lockstep",
        "rows": rows,
        "design_delay_margin_ms": dm, "design_margins": margins,
        "predicted_unstable_one_way_latency_ms": dm / 2 if math.isfinite(dm) else None,
        "measured_unstable_one_way_latency_ms": first_unstable,
        "explanation": (
            "The delay margin is the extra loop delay the linear loop tolerates, broken at the weaker "
            "fin input with the other closed; one-way latency L on both links adds 2L. Measured and "
            "predicted differ because (1) part of the uplink latency hits the DGPS group, whose own "
            "50 ms sensor latency the design already carries, and the slow position loop is not the "
            "one that crosses over; (2) the rate limiter (4 deg per tick) and the +-45 deg command "
            "bounds a growing oscillation into a limit cycle, so the measured limit is where the "
            "growth crosses the threshold; (3) beyond the attitude and rate groups' 50 ms timeout the "
            "watchdog stops fusing them (DEGRADED): the observer runs on DGPS alone, a slower loop "
            "that is stable again at large latencies."),
    }


def human(r: dict) -> str:
    lines = [f"latency sweep, {r['scenario']} ({r['mode']}, {r['duration_s']:g} s per run)",
             "  one-way ms  loop +ms  peak m   fin rms 2nd half rad  growth  stable"]
    for x in r["rows"]:
        lines.append(f"  {x['latency_ms']:9.1f}  {x['loop_delay_added_ms']:8.1f}  {x['peak_radial_m']:.4f}  "
                     f"{x['fin_rms_second_half_rad']:20.3f}  {max(x['fin_growth'], x['peak_growth']):6.2f}  "
                     f"{'yes' if x['stable'] else 'NO'}")
    lines.append(f"  design delay margin {r['design_delay_margin_ms']:.1f} ms of loop delay -> predicted limit "
                 f"{r['predicted_unstable_one_way_latency_ms']} ms one way; measured: "
                 f"{r['measured_unstable_one_way_latency_ms']} ms")
    return "\n".join(lines)
