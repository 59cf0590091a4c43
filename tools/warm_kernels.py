"""Compile the bench's numba kernels once, into their on-disk caches, before the test workers start.

On a fresh clone (as in CI) every kernel compiles on first use; with two pytest-xdist workers
both would compile the same kernels at the same time. A short closed-loop run of the default
scenario and profile, and one of the base configuration (the ring-angle law), reach nearly all of
them; the workers then load them from the cache. Usage: python tools/warm_kernels.py
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> int:
    t0 = time.perf_counter()
    from drogue_hil.commands._process_args import DEFAULT_PROFILE
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.simulation import simulate

    for profile in (DEFAULT_PROFILE, None):
        cfg = load_config(resolve_scenario_path("combined"), profile=profile)
        simulate(cfg, duration_s=0.05)
    print(f"warm_kernels: compiled (or loaded) the closed-loop kernels in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
