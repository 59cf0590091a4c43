"""``drogue-hil``: the bench's single console entry point."""

from __future__ import annotations

import argparse
import sys

from .commands import (
    campaign,
    controller,
    design,
    equilibrium,
    latency_sweep,
    plant,
    run,
    simulate,
    validate,
)
from .output import emit_json
from .schema import ConfigError

COMMANDS = (run, simulate, equilibrium, design, plant, controller, latency_sweep, campaign, validate)


# Subcommands whose parser lives with their component: `drogue-hil NAME ARGS` is `main(ARGS)` there.
DELEGATED = {
    "turbulence": ("plant.turbulence.cli", "write a Dryden turbulence series (t_s,u_mps,v_mps,w_mps) to CSV"),
    "mesh": ("plant.flowfield.generate", "generate or inspect CFD stand-in meshes (mesh generate/info)"),
    "router": ("link.router", "a Zenoh router for runs across two hosts"),
    "record": ("telemetry.recorder", "the telemetry recorder process: every message of a run into Rerun and a .tlog"),
    "review": ("telemetry.review", "metrics, plots and a report of recorded flights (.rrd)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drogue-hil",
        description="Hardware-in-the-loop-style bench for an actively stabilized hose-drogue system.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in COMMANDS:
        mod.add_parser(sub)
    for name, (_, help_text) in DELEGATED.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in DELEGATED:
        import importlib

        return int(importlib.import_module(DELEGATED[argv[0]][0]).main(argv[1:]) or 0)
    parser = build_parser()
    args = parser.parse_args(argv)
    want_json = getattr(args, "json", False)
    try:
        result = args.func(args)
    except ConfigError as exc:
        print(f"drogue-hil {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, NotImplementedError, FileNotFoundError, RuntimeError, TimeoutError) as exc:
        print(f"drogue-hil {args.command}: {exc}", file=sys.stderr)
        return 2
    if isinstance(result, int):
        return result
    if want_json:
        emit_json(result)
    else:
        print(args.human(result))
    return 1 if result.get("failed") else 0


if __name__ == "__main__":
    sys.exit(main())
