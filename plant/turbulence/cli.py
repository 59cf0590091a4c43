"""``drogue-hil turbulence``: write a Dryden gust series at the drogue station to CSV."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from plant.turbulence.filters import generate
from plant.turbulence.milspec import FILTERS, INTENSITIES, dryden_params

CSV_COLUMNS = ("t_s", "u_mps", "v_mps", "w_mps")


def write_turbulence_csv(
    path,
    altitude_m: float,
    airspeed_mps: float,
    intensity: str,
    duration_s: float,
    dt_s: float,
    seed: int,
    scale_lengths: str = "mil-f-8785c",
    filter: str = "dryden",
) -> dict:
    """Generate a gust series at the drogue (reference) station and write it as CSV.

    Columns ``t_s,u_mps,v_mps,w_mps``: time, s, and the gust in tanker axes, m/s (u forward,
    v right, w down; see the package docstring). The series is the reference-station series of
    a :func:`~plant.turbulence.make_gust_track` with the same seed and dt.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    altitude_m, airspeed_mps, intensity, scale_lengths, filter
        See :func:`~plant.turbulence.dryden_params`.
    duration_s, dt_s, seed
        See :func:`~plant.turbulence.generate`.

    Returns
    -------
    dict
        JSON-ready summary: inputs, ``sigma_mps`` and ``scale_length_m`` per component, the
        achieved ``sample_std_mps``, ``samples`` and ``out``.
    """
    params = dryden_params(altitude_m, airspeed_mps, intensity, scale_lengths, filter=filter)
    t_s, uvw = generate(params, duration_s, dt_s, seed)
    path = Path(path)
    np.savetxt(path, np.column_stack([t_s, uvw]), fmt="%.10g", delimiter=",",
               header=",".join(CSV_COLUMNS), comments="")
    std = uvw.std(axis=0)
    return {
        "altitude_m": float(altitude_m),
        "airspeed_mps": params.V_mps,
        "intensity": intensity.strip().lower(),
        "scale_lengths": params.spec,
        "filter": params.filter,
        "duration_s": float(duration_s),
        "dt_s": float(dt_s),
        "seed": int(seed),
        "samples": int(t_s.size),
        "sigma_mps": dict(zip("uvw", params.sigma_mps.tolist())),
        "scale_length_m": dict(zip("uvw", params.L_m.tolist())),
        "sample_std_mps": dict(zip("uvw", std.tolist())),
        "out": str(path),
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drogue-hil turbulence",
        description="Write a seeded MIL-F-8785C Dryden gust series at the drogue station to CSV.",
    )
    parser.add_argument("--altitude-m", type=float, required=True, help="altitude, m (609.6 to 24384)")
    parser.add_argument("--airspeed-mps", type=float, required=True, help="true airspeed, m/s")
    parser.add_argument("--intensity", required=True, help=f"one of {', '.join(INTENSITIES)}")
    parser.add_argument("--duration-s", type=float, required=True, help="series length, s")
    parser.add_argument("--dt-s", type=float, required=True, help="sample interval, s")
    parser.add_argument("--seed", type=int, required=True, help="non-negative random seed")
    parser.add_argument("--filter", default="dryden", choices=FILTERS,
                        help="shaping-filter normalisation: dryden (variance sigma^2, eq. 22-24) or paper_eq25 "
                             "(the printed eq. 25 with its 1/sqrt(pi): variance sigma^2/pi)")
    parser.add_argument("--out", required=True, help="output CSV file")
    parser.add_argument("--json", action="store_true", help="print one JSON summary object")
    return parser


def main(argv=None) -> int:
    """Entry point of the ``turbulence`` subcommand; returns the exit status (2 on bad input)."""
    args = build_parser().parse_args(argv)
    try:
        summary = write_turbulence_csv(
            args.out, args.altitude_m, args.airspeed_mps, args.intensity,
            args.duration_s, args.dt_s, args.seed, filter=args.filter,
        )
    except (ValueError, OSError) as error:
        print(f"drogue-hil turbulence: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        sigma, std = summary["sigma_mps"], summary["sample_std_mps"]
        print(
            f"wrote {summary['samples']} samples to {summary['out']}: {summary['intensity']} "
            f"turbulence at {summary['altitude_m']:g} m, {summary['airspeed_mps']:g} m/s; "
            "sigma u/v/w = " + "/".join(f"{sigma[k]:.3f}" for k in "uvw")
            + " m/s, sample std = " + "/".join(f"{std[k]:.3f}" for k in "uvw") + " m/s"
        )
    return 0

