"""Controller tick cost: the compiled fixed-point law against its numpy reference path.

Shipped gains (configs/gains/stabilization.toml), all three measurement groups fresh every tick,
500 warm-up ticks then the mean over 2000. Baseline in this process: ``tests/law_oracle.py``'s
``OracleLaw`` (the same law on numpy, the compiled law's bit-exact oracle) and the float law. Prints JSON
with --json: ``fixed_us``, ``reference_us``, ``float_us``, ``speedup_vs_reference``.
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run as a script, benchmarks/ comes first on sys.path and benchmarks/link.py would shadow the
# ``link`` package: put the project root there instead
if _sys.path and _Path(_sys.path[0]).resolve() == _Path(__file__).resolve().parent:
    _sys.path[0] = str(_Path(__file__).resolve().parent.parent)
_sys.path.append(str(_Path(__file__).resolve().parent.parent / "tests"))  # the oracle

import argparse
import json
import time

import numpy as np

from drogue_hil.config import CONFIG_DIR
from flight_controller.gains import Gains
from flight_controller.gains import quantize
from flight_controller.law import FixedLaw, FloatLaw
from law_oracle import OracleLaw

TICK_NS = 10_000_000


def measurements(gains: Gains, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(1, n + 1):
        now = k * TICK_NS
        out.append((now, {g.name: (now - 1000, g.y_trim + rng.uniform(-0.02, 0.02, g.y_trim.shape) * g.y_dev_max)
                          for g in gains.groups}))
    return out


def per_tick_us(step, ms, warm: int = 500) -> float:
    for now, m in ms[:warm]:
        step(now, m)
    t0 = time.perf_counter()
    for now, m in ms[warm:]:
        step(now, m)
    return (time.perf_counter() - t0) / (len(ms) - warm) * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    gains = Gains.load(CONFIG_DIR / "gains" / "stabilization.toml")
    ms = measurements(gains, a.ticks + 500)
    fixed = per_tick_us(FixedLaw.from_gains(gains).step, ms)
    ref = per_tick_us(OracleLaw(quantize(gains)).step, ms)
    flt = per_tick_us(FloatLaw(gains).step, ms)
    out = {"states": gains.n_states, "fixed_us": round(fixed, 2), "reference_us": round(ref, 2),
           "float_us": round(flt, 2), "speedup_vs_reference": round(ref / fixed, 2)}
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    _sys.exit(main())
