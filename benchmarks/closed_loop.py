"""Closed-loop real-time factor in process: the 7 s combined scenario with control (40 segments,
all disturbances, noisy sensors), and the controller's cost per tick for the fixed-point and float
laws. Baseline in the same process: the same run without control (fins held at trim).

Prints one JSON object with --json: realtime_factor, realtime_factor_uncontrolled,
controller_tick_us {fixed, float}: medians over ``--repeats`` rounds (one run of each kind per
round, interleaved, so that a noisy stretch of a shared VM hits all kinds alike), and each
factor's range over the rounds under ``*_range``.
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
import statistics

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from drogue_hil.config import CONFIG_DIR, load_config  # noqa: E402
from drogue_hil.simulation import simulate  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=7.0)
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds; the medians are reported")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=a.duration))
    simulate(cfg, control=True, duration_s=0.05)  # compile and cache the meshes
    factors = {"fixed": [], "float": [], "uncontrolled": []}
    ticks = {"fixed": [], "float": []}
    for _ in range(max(a.repeats, 1)):
        for law in ("fixed", "float"):
            c = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, controller_law=law))
            r = simulate(c, control=True)
            ticks[law].append(r["controller_tick_us"])
            factors[law].append(r["realtime_factor"])
        factors["uncontrolled"].append(simulate(cfg, control=False)["realtime_factor"])

    def med(v):
        return round(statistics.median(v), 1)

    def rng(v):
        return [round(min(v), 1), round(max(v), 1)]

    out = {"scenario": "combined", "duration_s": a.duration, "repeats": max(a.repeats, 1),
           "realtime_factor": med(factors["fixed"]), "realtime_factor_range": rng(factors["fixed"]),
           "realtime_factor_float_law": med(factors["float"]),
           "realtime_factor_uncontrolled": med(factors["uncontrolled"]),
           "realtime_factor_uncontrolled_range": rng(factors["uncontrolled"]),
           "controller_tick_us": {k: med(v) for k, v in ticks.items()}}
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
