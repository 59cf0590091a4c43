"""``drogue-hil plant``: the plant process of a two-process run (see ``drogue-hil run``).

Start it in one terminal and ``drogue-hil controller`` in another (same scenario, same prefix,
same ``DROGUE_HIL_SIGNING_KEY``): the plant listens (default tcp/127.0.0.1:7447), the controller
connects; the run starts when they have met.
"""

from __future__ import annotations

import argparse
import time

from ._process_args import (
    DEFAULT_ENDPOINT,
    add_link_args,
    add_process_args,
    add_scenario_args,
    process_link,
    progress_printer,
    scenario_config,
    write_report,
)


def add_parser(sub) -> None:
    p = sub.add_parser("plant", help="the plant process (physics, sensors) of a two-process run",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_args(p)
    add_link_args(p)
    add_process_args(p, listen_default=True)
    p.add_argument("--wait-recorder", action="store_true", help="do not start before the recorder has subscribed")
    p.add_argument("--no-control", action="store_true",
                   help="the run is uncontrolled (recorded in run_info; the controller decides)")
    add_gcs_args(p)
    p.set_defaults(func=run, human=human)


def add_gcs_args(p: argparse.ArgumentParser) -> None:
    """``--gcs`` and ``--geodetic-origin`` (also on ``run``, which passes them to its plant)."""
    from link.gcs import DEFAULT_ENDPOINT

    p.add_argument("--gcs", nargs="?", const=DEFAULT_ENDPOINT, default=None, metavar="udp:HOST:PORT",
                   help="also send a MAVLink 2 stream of the drogue to a ground station (MAVProxy, QGroundControl: "
                        f"mavproxy.py --master=udpin:127.0.0.1:14550); bare --gcs: {DEFAULT_ENDPOINT}")
    p.add_argument("--geodetic-origin", default=None, metavar="LAT,LON[,ALT_M]",
                   help="where the tanker CG sits for the ground station and the .tlog's positions (deg, deg, m; "
                        "default PX4 SITL's home 47.397742,8.545594 at the scenario's flight altitude)")


def run(args) -> dict:
    from link.gcs import GcsStream, parse_endpoint
    from link.geodetic import GeodeticOrigin
    from link.impairments import NONE
    from link.clock import transport_scheduling
    from link.transport import session
    from plant.process import PlantLinkOptions, PlantProcess, log_line

    from ..plant_side import PlantSide
    from ..simulation import load_controller, setup_run

    cfg = scenario_config(args)
    origin = GeodeticOrigin.parse(args.geodetic_origin, cfg.flight.altitude_m) if args.geodetic_origin \
        else GeodeticOrigin(alt_m=cfg.flight.altitude_m)
    if args.gcs is not None:
        parse_endpoint(args.gcs)  # fail before the set-up
    key, up, down, keys = process_link(args, cfg)
    progress = progress_printer(args.json, "plant")
    progress(f"setting up {cfg.meta.name} ({cfg.link.mode})")
    gains, _ = load_controller(cfg)
    s = setup_run(cfg, seed=args.seed, u_trim_rad=gains.u_trim_rad)
    lockstep = cfg.link.mode == "lockstep"
    side = PlantSide(cfg, s, up=up if lockstep else NONE, down=down if lockstep else NONE, telemetry=True)
    listen = args.zenoh_listen or [DEFAULT_ENDPOINT]
    opt = PlantLinkOptions(mode=cfg.link.mode, up=up, down=down, peer_timeout_s=cfg.link.peer_timeout_s,
                           meet_timeout_s=cfg.link.meet_timeout_s, wait_for_recorder=args.wait_recorder,
                           spin_us=cfg.link.realtime_spin_us, seed=s.seed,
                           realtime_priority=cfg.link.realtime_priority,
                           run_info={"scenario": cfg.meta.name, "seed": s.seed, "source": cfg.source,
                                     "control": not args.no_control, "profile": cfg.profile or None,
                                     "geodetic_origin": origin.as_list(),
                                     "duration_s": side.end_ns * 1e-9, "segments": s.model.n})
    transport = transport_scheduling(opt.realtime_priority) if not lockstep else "not requested (lockstep)"
    with session("peer", listen=listen, connect=args.zenoh_connect or []) as z:
        # started after transport_scheduling: in realtime it runs with the transport threads (link.gcs)
        gcs = GcsStream(args.gcs, origin).start() if args.gcs is not None else None
        proc = PlantProcess(side, z, keys, key, opt, gcs=gcs)
        log_line(f"listening on {', '.join(listen)}, prefix {keys.prefix}: waiting for the controller")
        if gcs is not None:
            log_line(f"MAVLink for a ground station to {args.gcs}")
        try:
            t0 = time.perf_counter()
            report = proc.run()
        finally:
            proc.close()
            if gcs is not None:
                gcs.close()
        progress(f"done in {time.perf_counter() - t0:.1f} s")
    report.update(scenario=cfg.meta.name, seed=s.seed, process="plant", transport_scheduling=transport,
                  gcs=gcs.stats() if gcs is not None else None)
    write_report(args.report, report)
    return report


def human(r: dict) -> str:
    pk = r["peak_deviation_m"]
    lines = [f"plant: {r['scenario']} (seed {r['seed']}, {r['mode']}) {r['duration_s']:.2f} s in {r['wall_s']:.1f} s",
             f"  peak deviation y {pk['y']:.3f} m  z {pk['z']:.3f} m  radial {pk['radial']:.3f} m",
             f"  commands {r['commands']}, rejected {r['rejected_commands']}, "
             f"fail-safe events {r['plant_failsafe_events']}, scheduling: {r['scheduling']}",
             f"  digest {r['trajectory_digest']}"]
    if r.get("controller_lost_at_s") is not None:
        lines.append(f"  controller lost at t = {r['controller_lost_at_s']:.2f} s")
    if r.get("gcs"):
        g = r["gcs"]
        lines.append(f"  ground station {g['endpoint']}: {g['sent_instants']} instants sent, {g['dropped']} dropped")
    return "\n".join(lines)
