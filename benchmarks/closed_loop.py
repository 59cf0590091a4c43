"""Closed-loop real-time factor in process: the 7 s combined scenario with control (40 segments,
all disturbances, noisy sensors), and the controller's cost per tick for the fixed-point and float
laws. Baseline in the same process: the same run without control (fins held at trim).

Prints one JSON object with --json: realtime_factor, realtime_factor_uncontrolled,
controller_tick_us {fixed, float}.
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run as a script, benchmarks/ comes first on sys.path and benchmarks/link.py would shadow the
# ``link`` package: put the project root there instead
if _sys.path and _Path(_sys.path[0]).resolve() == _Path(__file__).resolve().parent:
    _sys.path[0] = str(_Path(__file__).resolve().parent.parent)

import argparse
import dataclasses
import json
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from drogue_hil.config import CONFIG_DIR, load_config  # noqa: E402
from drogue_hil.simulation import simulate  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=7.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=a.duration))
    simulate(cfg, control=True, duration_s=0.05)  # compile and cache the meshes
    ticks = {}
    results = {}
    for law in ("fixed", "float"):
        c = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, controller_law=law))
        r = simulate(c, control=True)
        ticks[law] = round(r["controller_tick_us"], 1)
        results[law] = r
    base = simulate(cfg, control=False)
    out = {"scenario": "combined", "duration_s": a.duration,
           "realtime_factor": round(results["fixed"]["realtime_factor"], 1),
           "realtime_factor_float_law": round(results["float"]["realtime_factor"], 1),
           "realtime_factor_uncontrolled": round(base["realtime_factor"], 1),
           "controller_tick_us": ticks}
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
