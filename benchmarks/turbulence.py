"""Turbulence benchmark: series generation and per-step gust lookup, as ratios vs in-process baselines.

- generation: the numba recursion of ``generate`` vs ``scipy.signal.dlsim`` on the same exact
  discrete model and the same noise (outputs are checked to agree);
- lookup: ``gust_batch`` over the hose stations vs three ``numpy.interp`` calls per time step.

Prints one JSON object. Usage: ``python benchmarks/turbulence.py [--duration-s 600 --dt-s 0.01
--stations 41 --steps 20000]``.
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run as a script, benchmarks/ comes first on sys.path and benchmarks/link.py would shadow the
# ``link`` package: put the project root there instead
if _sys.path and _Path(_sys.path[0]).resolve() == _Path(__file__).resolve().parent:
    _sys.path[0] = str(_Path(__file__).resolve().parent.parent)

import argparse
import json
import time

import numpy as np
from scipy.signal import dlsim

from plant.turbulence import discrete_model, dryden_params, generate, gust_batch, make_gust_track
from plant.turbulence.filters import N_STATES


def _best_of(repeats, fn):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=600.0)
    parser.add_argument("--dt-s", type=float, default=0.01)
    parser.add_argument("--stations", type=int, default=41)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    params = dryden_params(6000.0, 165.0, "severe")
    generate(params, 1.0, args.dt_s, 0)  # compile / load the cache outside the timing
    t_gen = _best_of(args.repeats, lambda: generate(params, args.duration_s, args.dt_s, 7))

    # Baseline: the same recursion through scipy's dlsim with the same draws.
    model = discrete_model(params, args.dt_s)
    rng = np.random.Generator(np.random.PCG64(7))
    x0 = model.chol_p @ rng.standard_normal(N_STATES)
    n = generate(params, args.duration_s, args.dt_s, 7)[0].size
    noise = np.vstack([rng.standard_normal((n - 1, N_STATES)), np.zeros((1, N_STATES))])
    system = (model.phi, model.chol_q, model.c, np.zeros((3, N_STATES)), args.dt_s)
    t_dlsim = _best_of(args.repeats, lambda: dlsim(system, noise, x0=x0))
    agree = np.allclose(dlsim(system, noise, x0=x0)[1], generate(params, args.duration_s, args.dt_s, 7)[1],
                        rtol=1e-9, atol=1e-9)

    track = make_gust_track(params, args.steps * 1e-3, 1e-3, 7, x_ref_m=-30.0, max_offset_m=40.0)
    x = np.linspace(-30.0, -5.0, args.stations)
    out = np.empty((args.stations, 3))
    times = np.arange(args.steps) * 1e-3
    gust_batch(track, 0.0, x, out)

    def ours():
        for t in times:
            gust_batch(track, t, x, out)

    grid = track.t0_s + np.arange(track.gust_T_mps.shape[0]) * track.dt_s

    def baseline():
        for t in times:
            tau = t + (x - track.x_ref_m) / track.V_mps
            for k in range(3):
                out[:, k] = np.interp(tau, grid, track.gust_T_mps[:, k])

    t_lookup = _best_of(args.repeats, ours)
    t_interp = _best_of(args.repeats, baseline)
    print(json.dumps({
        "benchmark": "turbulence",
        "samples": int(n),
        "generate_s": t_gen,
        "generate_speedup_vs_dlsim": t_dlsim / t_gen,
        "generate_matches_dlsim": bool(agree),
        "stations": args.stations,
        "lookup_us_per_step": 1e6 * t_lookup / args.steps,
        "lookup_speedup_vs_numpy_interp": t_interp / t_lookup,
    }))


if __name__ == "__main__":
    main()
