"""Command-line options shared by ``plant``, ``controller`` and ``run``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from ..config import Config, known_profiles, load_config, resolve_scenario_path

DEFAULT_SCENARIO = "combined"
DEFAULT_PROFILE = "paper"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help="name under configs/scenarios/ (wake, bow_wave, turbulence, combined) or a TOML path")
    p.add_argument("--mode", choices=("realtime", "lockstep"), help="time mode (default: the config's link.mode)")
    p.add_argument("--duration", type=float, help="simulated time, s (default: the scenario's)")
    p.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    add_config_args(p)


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--profile`` and repeatable ``--set KEY=VALUE`` (see docs/parameters.md)."""
    p.add_argument("--profile", default=DEFAULT_PROFILE,
                   help=f"parameter profile: {' or '.join(known_profiles())}, or a TOML overlay path "
                        f"(default {DEFAULT_PROFILE}; docs/parameters.md)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="set any config key, e.g. --set turbulence.intensity=light (repeatable; TOML values)")


def add_link_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--link-profile", help="impairment profile: a name under configs/links/ or a TOML path")
    p.add_argument("--latency-ms", type=float, help="fixed one-way latency, both directions, ms")
    p.add_argument("--jitter-ms", type=float, help="jitter (standard deviation), both directions, ms")
    p.add_argument("--loss", type=float, help="Bernoulli loss probability, both directions, 0..1")


def add_process_args(p: argparse.ArgumentParser, *, listen_default: bool) -> None:
    p.add_argument("--prefix", default=None, help="Zenoh key prefix of the run (default: <link.key_root>/bench)")
    p.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT",
                   help=f"listen here (repeatable){' (default ' + DEFAULT_ENDPOINT + ')' if listen_default else ''}")
    p.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"connect here (repeatable){'' if listen_default else ' (default ' + DEFAULT_ENDPOINT + ')'}")
    p.add_argument("--report", type=Path, help="also write the JSON report to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def scenario_config(args) -> Config:
    cfg = load_config(resolve_scenario_path(args.scenario), profile=getattr(args, "profile", None),
                      overrides=getattr(args, "overrides", ()))
    if getattr(args, "seed", None) is not None:  # checked here, before any child process starts
        from ..config import Scenario
        from ..schema import checked

        checked(Scenario, "seed", args.seed, source="--seed")
    if getattr(args, "duration", None) is not None:
        if not args.duration > 0:
            raise ValueError(f"--duration must be positive, got {args.duration}")
        cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=args.duration))
    if getattr(args, "mode", None) is not None:
        cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, mode=args.mode))
    return cfg


def process_link(args, cfg: Config):
    """``(link keys, up profile, down profile, keys)`` of a plant or controller process. The link
    keys are the run's two direction keys (:meth:`link.signing.LinkKeys.of_run` of
    :meth:`link.signing.SigningKey.for_run` of the configured secret and the prefix); the process
    signs its meeting heartbeats with them and everything else with the session keys the meeting
    gives (:mod:`link.handshake`)."""
    from link.keys import Keys
    from link.signing import LinkKeys

    from ..linkconfig import run_profiles, signing_key

    up, down = run_profiles(cfg, args.link_profile, args.latency_ms, args.jitter_ms, args.loss)
    keys = Keys(args.prefix or f"{cfg.link.key_root}/bench")
    # the run's own keys: a frame signed under another prefix never verifies here
    return LinkKeys.of_run(signing_key(cfg).for_run(keys.prefix)), up, down, keys


def write_report(path: Path | None, report: dict) -> None:
    if path is None:
        return
    from ..output import _clean

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(report)))
    os.replace(tmp, path)  # whoever reads it never sees half a report


def progress_printer(quiet: bool, label: str):
    def progress(msg: str) -> None:
        if not quiet:
            sys.stderr.write(f"{label}: {msg}\n")
            sys.stderr.flush()
    return progress
