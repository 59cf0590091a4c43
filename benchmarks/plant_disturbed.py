"""Plant real-time factor with the disturbances on: each scenario's environment (wake and bow-wave
meshes searched by the neighbor-cell walk, Dryden gusts), 40 segments, one core, in process, after
compilation, fins held at trim. Baseline in the same process: the same plant in freestream.

Prints one JSON object with --json: {"freestream": rtf, "wake": rtf, "bow_wave": rtf,
"turbulence": rtf, "combined": rtf, ...} with the steady fields held per step (the default of
``simulate``), and the same with ``_per_stage`` lookups at every RK stage.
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
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from drogue_hil.config import CONFIG_DIR, load_config  # noqa: E402
from drogue_hil.simulation import setup_run  # noqa: E402
from plant.fins.actuators import make_actuators  # noqa: E402
from plant.environment import freestream, hold_steady_fields  # noqa: E402
from plant.plant import Plant  # noqa: E402


def rtf(setup, env, sim_s: float, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        dt_ns = setup.cfg.integration.dt_ns
        act = make_actuators(setup.table, setup.u_trim, 0.02, np.radians(400), 0.0)  # fresh state each repeat
        p = Plant(setup.model, env, setup.reference.state(), dt_ns, actuators=act)
        t0 = time.perf_counter()
        p.advance(int(round(sim_s * 1e9 / dt_ns)))
        best = min(best, time.perf_counter() - t0)
    return sim_s / best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sim-s", type=float, default=7.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    out = {"sim_s": a.sim_s, "segments": 40,
           "dt_ns": load_config(CONFIG_DIR / "scenarios" / "wake.toml").integration.dt_ns}
    for name in ("wake", "bow_wave", "turbulence", "combined"):
        s = setup_run(load_config(CONFIG_DIR / "scenarios" / f"{name}.toml"), duration_s=a.sim_s)
        if name == "wake":
            out["freestream"] = round(rtf(s, freestream(s.fc.airspeed_mps, s.model.n + 1), a.sim_s, a.repeats), 1)
        out[name] = round(rtf(s, hold_steady_fields(s.env), a.sim_s, a.repeats), 1)
        out[f"{name}_per_stage"] = round(rtf(s, s.env, a.sim_s, a.repeats), 1)
    out["combined_vs_freestream"] = round(out["combined"] / out["freestream"], 3)
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>24}: {v}")


if __name__ == "__main__":
    main()
