"""``drogue-hil design``: trim, linearize and reduce the plant, compute the LQR and observer gains
(paper section 3.4), print the closed-loop eigenvalues and the loop margins, write the gains file."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from ..config import config_relative
from ._process_args import add_config_args, scenario_config


def add_parser(sub) -> None:
    p = sub.add_parser("design", help="compute the LQR and observer gains, write the gains file",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default="combined", help="scenario name or TOML path")
    add_config_args(p)
    p.add_argument("--out", help="gains file to write (default: the config's design.gains_file)")
    p.add_argument("--skip-nonlinear-check", action="store_true",
                   help="write the gains without the closed-loop run on the nonlinear plant")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    cfg = scenario_config(args)
    if args.out:
        import dataclasses

        cfg = dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, gains_file=args.out))

    def progress(msg):  # on stderr, with --json too (stdout holds only the JSON object)
        if not args.quiet:
            print(f"design: {msg}", file=sys.stderr, flush=True)

    from ..redesign import NonlinearCheckFailed, design_to_file

    try:
        r, check = design_to_file(cfg, check=not args.skip_nonlinear_check, progress=progress)
    except NonlinearCheckFailed as exc:
        raise RuntimeError(str(exc)) from None
    path = config_relative(cfg.design.gains_file)
    eig = r.closed_loop_eigenvalues
    return {
        "scenario": cfg.meta.name,
        "gains_file": str(path),
        "trim_fin_deg": np.degrees(r.u_trim),
        "trim_drogue_position_m": r.trim_eq.P_T[-1],
        "trim_alpha_deg": math.degrees(r.trim_eq.alpha_rad),
        "trim_beta_deg": math.degrees(r.trim_eq.beta_rad),
        "continuous_poles": np.linalg.eigvals(np.asarray(r.continuous.A)),
        "closed_loop_eigenvalues_abs": np.abs(eig),
        "closed_loop_stable": bool(np.max(np.abs(eig)) < 1.0),
        "K": r.gains.K,
        "margins": r.margins,
        "nonlinear_check": check,
        "checks": r.checks,
        "input": cfg.design.input,
        "units": ("balanced states; inputs: fin force at the drogue over the forward pair's force (checks.force_unit_n), "
                  "Q from Bryson's rule on (y, z) and the paper's other variables, R = (unit / bryson_force_n)^2"
                  if cfg.design.input == "force" else
                  "state (m, m, m/s, m/s, rad, rad, rad/s, rad/s), input rad; Q, R as the paper prints them, in these units"),
    }


def human(r: dict) -> str:
    lines = [f"design for {r['scenario']}: gains written to {r['gains_file']}",
             f"  trim fins (deg): forward {r['trim_fin_deg'][0]:.1f}, aft {r['trim_fin_deg'][1]:.1f}; "
             f"alpha {r['trim_alpha_deg']:.2f} deg, beta {r['trim_beta_deg']:.2f} deg",
             "  open-loop poles of the reduced model (rad/s): " + ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in r["continuous_poles"]),
             "  closed-loop |z|: " + ", ".join(f"{a:.3g}" for a in r["closed_loop_eigenvalues_abs"]),
             f"  stable: {r['closed_loop_stable']}"]
    for m in r["margins"]:
        lines.append(f"  loop at {m['input']} (other closed, {m['open_loop_unstable_poles']} unstable open-loop poles): "
                     f"gain margin +{m['gain_margin_db']:.1f} / {m['gain_reduction_margin_db']:.1f} dB, phase margin "
                     f"{m['phase_margin_deg']:.1f} deg, delay margin {m['delay_margin_ms']:.1f} ms at {m['crossover_rad_s']:.1f} rad/s, "
                     f"stability margin {m['stability_margin']:.2f}")
    lines.append(f"  checks: {r['checks']}")
    if r.get("nonlinear_check"):
        c = r["nonlinear_check"]
        lines.append(f"  nonlinear check ({c['duration_s']:g} s in the wake, scenario's sensors): peak {c['peak_radial_m'] * 1e3:.2f} mm, "
                     f"fins within {c['fin_max_deg']:.1f} deg of trim: {'passed' if c['passed'] else 'FAILED'}")
    return "\n".join(lines)
