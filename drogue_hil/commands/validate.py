"""``drogue-hil validate``: the validation figures of the two readings of the paper (profiles
``paper`` and ``physics``): Dryden spectra with and without the printed 1/sqrt(pi), the
quasi-static gust response against its closed form, frequency responses, fin force per model
layer, and uncontrolled peak deviations over seeds per reading (README, Validation)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..validate import run_validation


def add_parser(sub) -> None:
    p = sub.add_parser("validate", help="regenerate the validation figures (docs/validation/)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("docs/validation"), help="output folder (default docs/validation)")
    p.add_argument("--seeds", type=int, default=20, help="seeds per reading in the box plots (default 20)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")

    def progress(msg: str) -> None:
        print(f"validate: {msg}", file=sys.stderr, flush=True)

    return run_validation(args.out, range(1, args.seeds + 1), progress=progress)


def human(r: dict) -> str:
    qs = r["quasi_static"]
    lines = [f"wrote {', '.join(r['figures'])} to {r['out']}",
             f"quasi-static slope {qs['hose_and_drogue']['slope_m']:.3f} m, trail {qs['hose_and_drogue']['trail_m']:.3f} m "
             f"(ratio {qs['slope_over_trail']:.4f}); drogue-only slope {qs['drogue']['slope_m']:.3f} m",
             "fin force at the physics incidence: " + ", ".join(f"{k} {v:.0f} N" for k, v in r["fin_force_n"].items())]
    for key, st in r["readings"].items():
        lines.append(f"{key}: peak y {st['y']['median']:.2f} ({st['y']['p10']:.2f}-{st['y']['p90']:.2f}) m, "
                     f"z {st['z']['median']:.2f} ({st['z']['p10']:.2f}-{st['z']['p90']:.2f}) m")
    return "\n".join(lines)
