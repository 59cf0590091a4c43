"""``drogue-hil controller``: the flight-controller process of a two-process run.

It connects to the plant (default tcp/127.0.0.1:7447), runs the fixed-point law of the scenario's
gains file at the controller rate and sends signed fin commands (key from
``DROGUE_HIL_SIGNING_KEY`` or the config's ``link.signing_key_file``).
"""

from __future__ import annotations

import argparse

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
    p = sub.add_parser("controller", help="the flight-controller process of a two-process run",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_args(p)
    add_link_args(p)
    add_process_args(p, listen_default=False)
    p.add_argument("--no-control", action="store_true", help="command the trim angles only (PASSIVE)")
    p.add_argument("--epoch-ns", type=int, help=argparse.SUPPRESS)
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    from flight_controller.process import ControllerLinkOptions, ControllerProcess
    from flight_controller.runner import ControllerSide
    from link.clock import transport_scheduling
    from link.transport import session

    from ..simulation import load_controller

    cfg = scenario_config(args)
    key, _, down, keys = process_link(args, cfg)
    progress = progress_printer(args.json, "controller")
    gains, law = load_controller(cfg)
    lockstep = cfg.link.mode == "lockstep"
    side = ControllerSide(None if args.no_control else law, gains.u_trim_rad, lockstep=lockstep,
                          groups=gains.group_names)
    tick_ns = int(round(1e9 / cfg.design.controller_rate_hz))
    opt = ControllerLinkOptions(mode=cfg.link.mode, down=down, tick_ns=tick_ns,
                                phase_ns=int(round(cfg.link.controller_phase_us * 1e3)),
                                peer_timeout_s=cfg.link.peer_timeout_s, meet_timeout_s=cfg.link.meet_timeout_s,
                                epoch_ns=args.epoch_ns, spin_us=cfg.link.realtime_spin_us,
                                realtime_priority=max(cfg.link.realtime_priority - 1, 0) if cfg.link.realtime_priority else 0,
                                seed=cfg.scenario.seed if args.seed is None else args.seed)
    connect = args.zenoh_connect or [DEFAULT_ENDPOINT]
    transport = transport_scheduling(opt.realtime_priority) if not lockstep else "not requested (lockstep)"
    with session("peer", listen=args.zenoh_listen or [], connect=connect) as z:
        proc = ControllerProcess(side, z, keys, key, opt)
        progress(f"connecting to {', '.join(connect)}, prefix {keys.prefix}")
        report = proc.run()
    report.update(scenario=cfg.meta.name, process="controller", control=not args.no_control,
                  transport_scheduling=transport,
                  controller=cfg.scenario.controller_law if not args.no_control else None)
    write_report(args.report, report)
    return report


def human(r: dict) -> str:
    return "\n".join([
        f"controller: {r['scenario']} ({r['mode']}), {r['commands_sent']} commands in {r['wall_s']:.1f} s",
        f"  modes {r['controller_modes']}, fail-safe entries {r['failsafe_events']}, "
        f"rejected frames {r['rejected_frames']}, scheduling: {r['scheduling']}",
        f"  sensor->command {r['sensor_to_command_ms']}, tick {r['controller_tick_us']} us",
    ])
