"""``drogue-hil run``: plant, flight controller and recorder as separate processes.

Starts the three processes, waits for them to meet over Zenoh, runs the scenario, stops them and
prints the run summary (docs/design.md). Files go to ``runs/<run id>/`` (or beside ``--rrd``): the
Rerun recording, the MAVLink .tlog, each process's report and log, and ``summary.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._process_args import (
    add_link_args,
    add_scenario_args,
    scenario_config,
    write_report,
)
from .plant import add_gcs_args


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="plant, controller and recorder as separate processes (the main job)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_args(p)
    add_link_args(p)
    p.add_argument("--no-control", action="store_true", help="the controller commands trim only (PASSIVE)")
    p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                   help="the plant listens here, the others connect to it (default: a free 127.0.0.1 port)")
    p.add_argument("--rrd", type=Path, help="Rerun recording to write (default runs/<run id>/run.rrd)")
    p.add_argument("--out", type=Path, help="output folder (default runs/<run id>/)")
    p.add_argument("--no-record", action="store_true", help="run without the recorder process")
    add_gcs_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    from ..launcher import Launcher, RunOptions
    from ..linkconfig import run_profiles

    cfg = scenario_config(args)
    run_profiles(cfg, args.link_profile, args.latency_ms, args.jitter_ms, args.loss)  # fail here, not in a child
    link_args = ["--profile", args.profile] + [a for o in args.overrides for a in ("--set", o)]
    for flag, v in (("--link-profile", args.link_profile), ("--latency-ms", args.latency_ms),
                    ("--jitter-ms", args.jitter_ms), ("--loss", args.loss)):
        if v is not None:
            link_args += [flag, str(v)]
    opt = RunOptions(scenario=args.scenario, mode=cfg.link.mode, control=not args.no_control,
                     duration_s=args.duration, seed=args.seed, link_args=link_args, listen=args.zenoh_listen,
                     out_dir=args.out, rrd=args.rrd, record=not args.no_record, quiet=args.json,
                     plant_args=gcs_plant_args(args))
    launcher = Launcher(cfg, opt)
    summary = launcher.run()
    write_report(launcher.out / "summary.json", summary)
    return summary


def gcs_plant_args(args) -> list[str]:
    """``--gcs`` / ``--geodetic-origin`` for the plant child, checked here (fail before any child starts)."""
    from link.gcs import parse_endpoint
    from link.geodetic import GeodeticOrigin

    out = []
    if args.gcs is not None:
        parse_endpoint(args.gcs)
        out += ["--gcs", args.gcs]
    if args.geodetic_origin is not None:
        GeodeticOrigin.parse(args.geodetic_origin)
        out += ["--geodetic-origin", args.geodetic_origin]
    return out


def human(r: dict) -> str:
    if r.get("peak_deviation_m") is None:
        return f"run {r['run_id']} FAILED: {r.get('error')}\n  processes: {r['processes']}"
    pk, rms, fin = r["peak_deviation_m"], r["rms_deviation_m"], r["final_deviation_m"]
    t = r["timing"]
    lines = [
        f"run {r['run_id']}: {r['scenario']} ({r['mode']}, seed {r['seed']}, control {'on' if r['control'] else 'off'}, "
        f"{r['duration_s']:.1f} s in {r['wall_s']:.1f} s wall)",
        f"  peak deviation   y {pk['y']:.3f} m   z {pk['z']:.3f} m   radial {pk['radial']:.3f} m",
        f"  rms deviation    y {rms['y']:.3f} m   z {rms['z']:.3f} m",
        f"  final deviation  y {fin['y']:+.3f} m   z {fin['z']:+.3f} m",
        f"  within Rc = {r['capture_radius_m']:.2f} m: {'yes' if r['within_capture_radius'] else 'NO'}",
    ]
    for d, name in (("up", "sensors  plant -> controller"), ("down", "commands controller -> plant")):
        ln = r["link"][d]
        lat = ln["latency_ms"] or {}
        lines.append(f"  {name}: sent {_n(ln['sent'])}, received {_n(ln['received'])}, lost {_n(ln['lost'])}, latency p50 "
                     f"{_ms(lat.get('p50'))} p99 {_ms(lat.get('p99'))} max {_ms(lat.get('max'))} ({r['link']['latency_clock']})")
    if r["mode"] == "realtime":
        pl, cl = t["plant_loop"] or {}, t["controller_loop"] or {}
        lines.append(f"  plant loop: lateness p99 {_ms((pl.get('lateness_ms') or {}).get('p99'))}, deadline misses "
                     f"{r['deadline_misses']}; controller jitter p99 {_ms((cl.get('period_jitter_ms') or {}).get('p99'))}")
        lines.append(f"  sensor->command p99 {_ms((t['sensor_to_command_ms'] or {}).get('p99'))}, sensor->command->applied "
                     f"p99 {_ms((t['round_trip_ms'] or {}).get('p99'))}")
        sc = t["scheduling"]
        lines.append("  scheduling: " + "; ".join(
            f"{side} {sc.get(side)} (transport threads {sc.get(side + '_transport')})" for side in ("plant", "controller")))
    lines.append(f"  fail-safe events {_n(r['failsafe_events'])}, rejected commands {_n(r['rejected_commands'])}, "
                 f"digest {r['trajectory_digest']}")
    by_reason = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in (r.get("rejected") or {}).items() if v)
    lines.append(f"  rejected frames from the plant {_n(r.get('rejected_sensor_frames'))}"
                 + (f" ({by_reason})" if by_reason else "")
                 + f"; telemetry records dropped {_n(r.get('telemetry_dropped'))}")
    if r.get("controller_lost_at_s") is not None:
        lines.append(f"  CONTROLLER LOST at t = {r['controller_lost_at_s']:.2f} s: the plant flew on in fail-safe")
    if r.get("recording"):
        lines.append(f"  recording: {r['recording']}")
    lines.append(f"  files: {r['output_dir']}/")
    if r.get("failed"):
        lines.append(f"  FAILED: {r.get('error')}")
    return "\n".join(lines)


def _n(v) -> str:
    """A count, or "unknown" where the side that counts it left no report."""
    return "unknown" if v is None else str(v)


def _ms(v) -> str:
    return "-" if v is None else f"{v:.2f} ms"
