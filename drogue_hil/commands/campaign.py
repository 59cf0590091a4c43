"""``drogue-hil campaign``: many runs of a scenario (seeds x grid x control arm) on Dask.

SPEC is a TOML file (see configs/campaigns/). Each finished run is committed at once to
DIR/campaign.sqlite; running the same command again on the same DIR runs only what is missing
(a different SPEC there is refused). DIR also gets runs.csv, summary.json and the plots.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config import known_profiles


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="many runs (seeds x grid x control arm) on Dask, resumable",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", type=Path, help="campaign file (TOML), e.g. configs/campaigns/wake.toml")
    p.add_argument("--out", type=Path, help="results directory (default runs/campaigns/<name>/)")
    p.add_argument("--workers", type=int,
                   help="local worker processes (default: one per core); 0 runs in this process")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need drogue-hil installed)")
    p.add_argument("--profile", default=None,
                   help=f"parameter profile: {' or '.join(known_profiles())}, or a TOML overlay path "
                        "(default: the spec's, else paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="set a config key for every run, e.g. --set scenario.ideal_sensors=true (repeatable)")
    p.add_argument("--retry-failed", action="store_true", help="run the runs recorded as failed again")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    from ..campaign import parse_spec, plan, run_campaign

    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    if args.scheduler and args.workers is not None:
        raise ValueError("give --workers or --scheduler, not both")
    spec = parse_spec(args.spec)
    p = plan(spec, profile=args.profile, sets=args.overrides)
    out = args.out or Path("runs") / "campaigns" / spec.name
    return run_campaign(p, out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet,
                        retry_failed=args.retry_failed, plots=not args.no_plots)


def _spread(d: dict | None, fmt: str = "{:.3f}") -> str:
    if not d:
        return "-"
    return f"{fmt.format(d['median'])} [{fmt.format(d['p10'])}, {fmt.format(d['p90'])}]"


def human(r: dict) -> str:
    where = ("nothing left to run" if not r["executed"] else
             f"on {r['workers']} worker(s)" if r["workers"] else "in this process")
    lines = [f"campaign {r['campaign']}: {r['completed']}/{r['runs']} runs completed, {r['failed']} failed "
             f"({r['executed']} run now, {r['skipped']} already done; {where}), {r['wall_s']:.1f} s",
             f"  capture: {r['capture_criterion']}",
             "  group                                   n   peak radial m (median [p10, p90])   capture (95 % CI)"
             "      suppression"]
    for g in r["groups"]:
        params = ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in g["params"].items() if k != "control")
        name = f"{params + ', ' if params else ''}{'control' if g['params']['control'] else 'no control'}"
        rate = "-" if g["capture_rate"] is None else (
            f"{g['capture_rate']:.0%} [{g['capture_rate_ci95'][0]:.0%}, {g['capture_rate_ci95'][1]:.0%}]"
            + (f" of {g['capture_known']}" if g["capture_known"] < g["n"] else ""))
        supp = _spread(g.get("suppression"), "{:.0%}") if "suppression" in g else ""
        lines.append(f"  {name:38s} {g['n']:3d}   {_spread(g['peak_radial_m']):34s} {rate:22s} {supp}")
    lines.append(f"  results: {r['database']}, {r['csv']}, {r['out_dir']}/summary.json")
    for p in r.get("plots", []):
        lines.append(f"  plot: {p}")
    return "\n".join(lines)
