r"""Generate the synthetic strake-fin table from :mod:`plant.fins.model`.

Usage::

    python -m plant.fins.generate_table --out configs/aero/strake_fins.csv \
        [--step-deg 10] [--ab-step-deg 2] [--ab-max-deg 6] [--incidence-deg 15] [--profile physics]

The physics profile's table (the model layers on, see :mod:`plant.fins.model`)::

    python -m plant.fins.generate_table --profile physics --out configs/aero/strake_fins_physics.csv

Writes the CSV (format: :mod:`plant.fins.table`) and, beside it, a JSON sidecar with the same stem
holding the provenance: generator and version, model parameters, grid, and the CSV's SHA-256.
The output is deterministic (no timestamps, fixed number format): re-running with the same
arguments reproduces both files byte for byte. Default grid: alpha, beta -6..6 deg in 2 deg steps
(the paper's CFD range), delta 0..350 deg in 10 deg steps; the coefficients carry 7 significant
digits (trilinear interpolation of the model on this grid is within 0.5 % of each coefficient's
range, far coarser than the rounding).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .model import FIN_NAMES, FinModelParams, pair_coefficients
from .table import HEADER, FinTableArrays, table_from_grid, write_csv

GENERATOR_VERSION = 1
FLOAT_FORMAT = "%.7g"


def _grid(max_deg: float, step_deg: float, label: str) -> np.ndarray:
    n = max_deg / step_deg
    if step_deg <= 0 or max_deg < 0 or abs(n - round(n)) > 1e-9:
        raise SystemExit(f"generate_table: {label}: max {max_deg} must be a non-negative multiple of "
                         f"step {step_deg} > 0")
    return step_deg * np.arange(-round(n), round(n) + 1)


def build_table(params: FinModelParams, step_deg: float = 10.0, ab_step_deg: float = 2.0,
                ab_max_deg: float = 6.0) -> FinTableArrays:
    """Sample the model on the grid: alpha, beta in [-ab_max, ab_max] step ab_step; delta in
    [0, 360) step ``step_deg`` (which must divide 360)."""
    alpha = _grid(ab_max_deg, ab_step_deg, "--ab-step-deg/--ab-max-deg")
    n_delta = 360.0 / step_deg if step_deg > 0 else math.nan
    if not (math.isfinite(n_delta) and abs(n_delta - round(n_delta)) < 1e-9):
        raise SystemExit(f"generate_table: --step-deg {step_deg} must divide 360")
    delta = step_deg * np.arange(round(n_delta))
    A, B, D = np.meshgrid(np.radians(alpha), np.radians(alpha), np.radians(delta), indexing="ij")
    data = np.stack([pair_coefficients(params, fin, A, B, D) for fin in range(len(FIN_NAMES))])
    return table_from_grid(alpha, alpha, delta, data)


# Model layers added in generator version 1 without a version bump: recorded only when not at
# their default (off), so the shipped slender-wing table's sidecar stays byte for byte the same.
_LAYER_FIELDS = ("vortex_lift", "vortex_kv", "body_interference", "body_radius_forward_m", "body_radius_aft_m",
                 "q_ratio_forward", "q_ratio_aft", "cn_max")


def _recorded_parameters(params: FinModelParams) -> dict:
    default = asdict(FinModelParams())
    return {k: v for k, v in asdict(params).items() if k not in _LAYER_FIELDS or v != default[k]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plant.fins.generate_table",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("configs/aero/strake_fins.csv"), help="CSV to write")
    ap.add_argument("--step-deg", type=float, default=10.0, help="shaft-angle step, deg (divides 360)")
    ap.add_argument("--ab-step-deg", type=float, default=2.0, help="alpha and beta step, deg")
    ap.add_argument("--ab-max-deg", type=float, default=6.0, help="alpha and beta span +-, deg")
    ap.add_argument("--incidence-deg", type=float, default=None,
                    help=f"built-in plate incidence i0, deg (default {FinModelParams.incidence_deg:g}, or the profile's)")
    ap.add_argument("--profile", default=None,
                    help="take the fin model (fins.* keys: incidence and model layers) from this profile "
                         "over configs/stabilization.toml, e.g. physics")
    args = ap.parse_args(argv)
    try:
        params = FinModelParams()
        if args.profile:
            from drogue_hil.config import CONFIG_DIR, load_config
            from drogue_hil.fins_config import fin_model_params

            params = fin_model_params(load_config(CONFIG_DIR / "stabilization.toml", profile=args.profile))
        if args.incidence_deg is not None:
            params = replace(params, incidence_deg=args.incidence_deg)
    except ValueError as exc:
        raise SystemExit(f"generate_table: {exc}") from None
    tab = build_table(params, args.step_deg, args.ab_step_deg, args.ab_max_deg)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(args.out, tab, FLOAT_FORMAT)
    sidecar = {
        "generator": "plant.fins.generate_table",
        "generator_version": GENERATOR_VERSION,
        "model": "plant.fins.model (slender-wing strake pairs on rotating rings; see its docstring)",
        **({"profile": args.profile} if args.profile else {}),
        "model_parameters": _recorded_parameters(params),
        "grid": {"alpha_deg": [-args.ab_max_deg, args.ab_max_deg, args.ab_step_deg],
                 "beta_deg": [-args.ab_max_deg, args.ab_max_deg, args.ab_step_deg],
                 "delta_deg": [0.0, 360.0 - args.step_deg, args.step_deg],
                 "note": "[first, last, step]; delta periodic"},
        "columns": list(HEADER),
        "float_format": FLOAT_FORMAT,
        "csv_file": args.out.name,
        "csv_sha256": hashlib.sha256(args.out.read_bytes()).hexdigest(),
    }
    args.out.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes) and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
