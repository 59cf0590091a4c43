"""Plant real-time factor: the stabilization case (freestream), one core, in process, after compile.

Prints one JSON object with --json: segments, sim_s, wall_s, realtime_factor for 40 segments and
``scaling`` {segments: realtime_factor} for 20, 40, 80 and 160 segments; with --per-eval also
``us_per_eval`` {segments: wall time per right-hand-side evaluation, RK4 bookkeeping included, us}.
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
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from drogue_hil.assembly import environment_from_config, model_from_config  # noqa: E402
from drogue_hil.config import CONFIG_DIR, load_config  # noqa: E402
from plant.equilibrium import solve_equilibrium  # noqa: E402
from plant.stepping import plant_steps  # noqa: E402
from plant.model import make_work, quaternion_offset, unpack_state  # noqa: E402


def realtime_factor(segments: int, sim_s: float, repeats: int = 3) -> tuple[float, float, int]:
    """(real-time factor, best wall time in s, right-hand-side evaluations) of a ``sim_s`` run."""
    cfg = load_config(CONFIG_DIR / "stabilization.toml")
    cfg = dataclasses.replace(cfg, hose=dataclasses.replace(cfg.hose, segments=segments))
    model, env = model_from_config(cfg), environment_from_config(cfg)
    y0 = solve_equilibrium(model, env).state()
    _, V, _, _ = unpack_state(y0, model.n)
    V[:, 1] = 1.0  # a lateral disturbance so the step does real work
    dt_ns = cfg.integration.dt_ns
    steps = int(round(sim_s * 1e9 / dt_ns))
    args = (model, env, np.zeros(6), make_work(model.n), np.zeros((5, y0.size)))
    plant_steps(y0.copy(), 0, dt_ns, 2, quaternion_offset(model.n), *args)  # compile / load cache
    best = float("inf")
    for _ in range(repeats):
        y = y0.copy()
        t0 = time.perf_counter()
        plant_steps(y, 0, dt_ns, steps, quaternion_offset(model.n), *args)
        best = min(best, time.perf_counter() - t0)
        assert np.all(np.isfinite(y))
    return sim_s / best, best, 4 * steps  # RK4: four evaluations per step


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sim-s", type=float, default=7.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--per-eval", action="store_true", help="also report the wall time per RHS evaluation")
    a = ap.parse_args(argv)
    scaling = {}
    per_eval = {}
    wall40 = None
    for n in (20, 40, 80, 160):
        rtf, wall, evals = realtime_factor(n, a.sim_s)
        scaling[n] = round(rtf, 1)
        per_eval[n] = round(wall / evals * 1e6, 3)
        if n == 40:
            wall40 = wall
    out = {"segments": 40, "sim_s": a.sim_s, "wall_s": round(wall40, 4), "realtime_factor": scaling[40],
           "scaling": scaling}
    if a.per_eval:
        out["us_per_eval"] = per_eval
    if a.json:
        print(json.dumps(out))
    else:
        print(f"40 segments: {a.sim_s} s simulated in {wall40 * 1e3:.1f} ms = {scaling[40]}x real time")
        for n, r in scaling.items():
            extra = f"  ({per_eval[n]:.2f} us per evaluation)" if a.per_eval else ""
            print(f"  {n:4d} segments: {r:8.1f}x real time{extra}")


if __name__ == "__main__":
    main()
