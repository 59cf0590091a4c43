"""Closed-loop real-time factor in process: the 7 s combined scenario with control (40 segments,
all disturbances, noisy sensors), and the controller's cost per tick for the fixed-point and float
laws. Baselines in the same process, on the same scenario, seed and duration (the same gusts,
wake and bow wave): the same run without control (fins held at trim), and the plant alone.

The plant-alone legs build the run's plant as the closed loop does (:class:`PlantSide`, outside
the timed region) and then only step it, fins held at trim, with the plant's own API: ``plant``
in one :meth:`plant.plant.Plant.advance` call over the whole run (the kernel's own speed);
``plant_per_tick`` in one :meth:`plant.plant.Plant.advance_sampled` call per controller tick,
sampling the drogue's motion on the sensor grid, the kernel calls the closed loop makes without
anything around them. No sensors, quantising, link, law or recording runs in either.

Prints one JSON object with --json: realtime_factor, realtime_factor_uncontrolled,
realtime_factor_plant, realtime_factor_plant_per_tick, closed_loop_vs_plant (the closed loop's
factor over the plant's, per round), controller_tick_us {fixed, float}: medians over
``--repeats`` rounds (one run of each kind per round, interleaved, so that a noisy stretch of a
shared VM hits all kinds alike), and ranges over the rounds under ``*_range``.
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
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from drogue_hil.config import CONFIG_DIR, load_config  # noqa: E402
from drogue_hil.plant_side import PlantSide  # noqa: E402
from drogue_hil.simulation import load_gains, setup_run, simulate  # noqa: E402
from link.clock import gc_quiet  # noqa: E402


def plant_alone(cfg, u_trim_rad, per_tick: bool) -> float:
    """Real-time factor of the run's plant stepped alone over the run, fins at trim."""
    ps = PlantSide(cfg, setup_run(cfg, u_trim_rad=u_trim_rad))
    plant, dt, tick, chunk = ps.plant, ps.dt_ns, ps.tick_ns, ps.chunk_ns
    with gc_quiet(freeze=True):  # as simulate() times its loop
        t0 = time.perf_counter()
        if per_tick:
            advance_sampled = plant.advance_sampled
            for _ in range(ps.end_ns // tick):
                advance_sampled(tick // dt, chunk)
        else:
            plant.advance(ps.end_ns // dt)
        wall = time.perf_counter() - t0
    return plant.t_ns * 1e-9 / wall


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=7.0)
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds; the medians are reported")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=a.duration))
    u_trim = load_gains(cfg).u_trim_rad  # the trim simulate() holds the fins at
    simulate(cfg, control=True, duration_s=0.05)  # compile and cache the meshes
    plant_alone(dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=0.05)), u_trim, True)
    factors = {"fixed": [], "float": [], "uncontrolled": [], "plant": [], "plant_per_tick": []}
    ticks = {"fixed": [], "float": []}
    for _ in range(max(a.repeats, 1)):
        # the plant alone right before the fixed-point loop: the pair the ratio divides sees
        # the same stretch of machine noise
        factors["plant"].append(plant_alone(cfg, u_trim, per_tick=False))
        for law in ("fixed", "float"):
            c = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, controller_law=law))
            r = simulate(c, control=True)
            ticks[law].append(r["controller_tick_us"])
            factors[law].append(r["realtime_factor"])
            if law == "fixed":
                factors["plant_per_tick"].append(plant_alone(cfg, u_trim, per_tick=True))
        factors["uncontrolled"].append(simulate(cfg, control=False)["realtime_factor"])
    # per round, then the median: a noisy round moves both factors of its pair
    vs_plant = [f / p for f, p in zip(factors["fixed"], factors["plant"])]

    def med(v, nd=1):
        return round(statistics.median(v), nd)

    def rng(v, nd=1):
        return [round(min(v), nd), round(max(v), nd)]

    out = {"scenario": "combined", "duration_s": a.duration, "repeats": max(a.repeats, 1),
           "realtime_factor": med(factors["fixed"]), "realtime_factor_range": rng(factors["fixed"]),
           "realtime_factor_float_law": med(factors["float"]),
           "realtime_factor_uncontrolled": med(factors["uncontrolled"]),
           "realtime_factor_uncontrolled_range": rng(factors["uncontrolled"]),
           "realtime_factor_plant": med(factors["plant"]), "realtime_factor_plant_range": rng(factors["plant"]),
           "realtime_factor_plant_per_tick": med(factors["plant_per_tick"]),
           "realtime_factor_plant_per_tick_range": rng(factors["plant_per_tick"]),
           "closed_loop_vs_plant": med(vs_plant, 3), "closed_loop_vs_plant_range": rng(vs_plant, 3),
           "controller_tick_us": {k: med(v) for k, v in ticks.items()}}
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
