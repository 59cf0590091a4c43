"""Point location benchmark: neighbor-cell walk vs scipy's Delaunay.find_simplex.

Both search the same tetrahedra: a graded point cloud (the wake generator's) is
triangulated by scipy, and our walk runs on scipy's simplices. 41 points move along a
swinging hose for ``--steps`` steps of 1 ms; the walk is warm-started from each
point's previous host and driven from compiled code, as the plant calls it.

Prints one JSON object with ``--json`` (numbers in microseconds per query point):
cells, warm_us_per_query, cold_us_per_query (hint -1 every step: bucket-grid start),
cold_centroid_us_per_query (paper's nearest-centroid start, then walk),
python_call_us_per_query (sample_batch called from Python once per step),
scipy_us_per_query (find_simplex, one call per step), speedup_vs_scipy (scipy / warm),
scipy_shuffled_us_per_query (the same with the 41 points in a random order per call),
agree_with_bruteforce (subset), stretched_warm_us_per_query (same cloud squashed 100x
in z and re-triangulated: boundary-layer-like cells), walk statistics, vtk_us_per_query
(only if the vtk wheel is importable), and load_s / peak_rss_mb of loading a
``--big-cells`` .vtu with connectivity and grid in a fresh process (``--skip-big``).

Usage::

    python benchmarks/point_location.py --json [--cells 1000000] [--steps 10000]
        [--big-cells 10000000 | --skip-big]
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
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant.flowfield.connectivity import face_neighbors  # noqa: E402
from plant.flowfield.generate import WAKE_MESH, TETS_PER_POINT, graded_points, orient  # noqa: E402
from plant.flowfield.grid import build_grid  # noqa: E402
from plant.flowfield.reference import brute_force_host  # noqa: E402
from plant.flowfield.walk import (  # noqa: E402
    C_FALLBACKS,
    C_QUERIES,
    C_STEPS,
    field_arrays,
    locate_batch,
    make_params,
    sample_batch,
)

POD = np.array([-20.0, 12.0, 2.0])  # default tow point, tanker axes


def say(msg: str) -> None:
    print(f"[point_location] {msg}", file=sys.stderr, flush=True)


def hose_trajectory(n_points: int, steps: int, dt: float = 1e-3) -> np.ndarray:
    """(steps, n, 3) positions of a hose swinging behind the pod (tanker axes, m)."""
    s = np.linspace(0.0, 1.0, n_points)
    base = POD + np.outer(s, [-20.0, 0.0, 0.0]) + np.outer(s**2, [0.0, 0.0, 4.0])
    t = np.arange(steps) * dt
    amp = np.outer(s**1.5, [0.3, 0.6, 0.8])  # swing grows towards the drogue
    phase = np.stack([np.sin(2 * np.pi * 0.9 * t), np.sin(2 * np.pi * 0.6 * t + 1.0),
                      np.sin(2 * np.pi * 0.75 * t + 2.0)], axis=1)  # fmt: skip
    return np.ascontiguousarray(base[None] + amp[None] * phase[:, None, :])


def build(points: np.ndarray):
    """scipy Delaunay and our FieldArrays over the same tetrahedra."""
    from scipy.spatial import Delaunay

    t0 = time.perf_counter()
    tri = Delaunay(points)
    t_del = time.perf_counter() - t0
    tets, dropped = orient(points, tri.simplices.astype(np.int64))
    nb = face_neighbors(tets, len(points))
    values = np.zeros((len(points), 3))
    fa = field_arrays(points, tets, nb, values, False, np.zeros(3), build_grid(points, tets),
                      params=make_params())  # fmt: skip
    return tri, fa, t_del, dropped


@numba.njit  # no cache: numba would not notice edits to the kernels it calls
def drive(fa, traj, hints, out, cold):
    """The plant's pattern: one sample_batch per step from compiled code."""
    n_out = 0
    for i in range(traj.shape[0]):
        if cold:
            hints[:] = -1
        n_out += sample_batch(fa, traj[i], hints, out)
    return n_out


def time_walk(fa, traj, cold: bool) -> tuple[float, dict]:
    k = traj.shape[1]
    hints = np.full(k, -1, dtype=np.int64)
    out = np.empty((k, 3))
    drive(fa, traj[:2], hints, out, cold)  # compile / warm up
    hints[:] = -1
    fa.counters[:] = 0
    t0 = time.perf_counter()
    n_out = drive(fa, traj, hints, out, cold)
    dt = time.perf_counter() - t0
    q = max(int(fa.counters[C_QUERIES]), 1)
    stats = {"outside": int(n_out), "steps_per_query": fa.counters[C_STEPS] / q,
             "fallbacks_per_query": fa.counters[C_FALLBACKS] / q}  # fmt: skip
    return dt / traj.shape[0] / k * 1e6, stats


def time_python_calls(fa, traj) -> float:
    k = traj.shape[1]
    hints = np.full(k, -1, dtype=np.int64)
    out = np.empty((k, 3))
    sample_batch(fa, traj[0], hints, out)
    t0 = time.perf_counter()
    for i in range(traj.shape[0]):
        sample_batch(fa, traj[i], hints, out)
    return (time.perf_counter() - t0) / traj.shape[0] / k * 1e6


def time_scipy(tri, traj, order=None) -> float:
    """find_simplex once per step; ``order`` permutes the points within each call."""
    tri.find_simplex(traj[0])  # builds scipy's lazy barycentric transforms
    if order is not None:
        traj = np.ascontiguousarray(traj[:, order])
    t0 = time.perf_counter()
    for i in range(traj.shape[0]):
        tri.find_simplex(traj[i])
    return (time.perf_counter() - t0) / traj.shape[0] / traj.shape[1] * 1e6


def time_vtk(points, tets, traj):
    """vtkStaticCellLocator.FindCell per query, or None without the vtk wheel."""
    try:
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    except ImportError:
        return None
    ug = vtk.vtkUnstructuredGrid()
    vp = vtk.vtkPoints()
    vp.SetData(numpy_to_vtk(points, deep=True))
    ug.SetPoints(vp)
    conn = np.hstack([np.full((len(tets), 1), 4), tets]).astype(np.int64).ravel()
    ca = vtk.vtkCellArray()
    ca.SetCells(len(tets), numpy_to_vtkIdTypeArray(conn, deep=True))
    ug.SetCells(vtk.VTK_TETRA, ca)
    loc = vtk.vtkStaticCellLocator()
    loc.SetDataSet(ug)
    loc.BuildLocator()
    flat = traj.reshape(-1, 3)
    t0 = time.perf_counter()
    for p in flat:
        loc.FindCell(p)
    return (time.perf_counter() - t0) / len(flat) * 1e6


def agreement(fa, tri, traj, n_check: int, rng) -> dict:
    """Our host vs brute force and vs scipy on a random subset of trajectory points."""
    flat = traj.reshape(-1, 3)
    q = flat[rng.choice(len(flat), size=min(n_check, len(flat)), replace=False)]
    hints = np.full(len(q), -1, dtype=np.int64)
    cells = np.empty(len(q), dtype=np.int64)
    w = np.empty((len(q), 4))
    locate_batch(fa, q, hints, cells, w)
    ref, _ = brute_force_host(fa.points, fa.tets, q)
    # Warm too: start each from a random cell far away.
    hints = rng.integers(0, fa.tets.shape[0], len(q))
    cells_w = np.empty_like(cells)
    locate_batch(fa, q, hints, cells_w, w)
    same_tets = fa.tets.shape[0] == tri.simplices.shape[0]
    sc = tri.find_simplex(q)
    return {
        "bruteforce": bool(np.array_equal(cells, ref) and np.array_equal(cells_w, ref)),
        "scipy": bool(same_tets and np.array_equal(cells, sc)),
        "checked": int(len(q)),
    }


LOAD_CHILD = """
import json, sys, time
sys.path.insert(0, {root!r})

def hwm_mb():
    # VmHWM belongs to this process image; ru_maxrss would include the parent's
    # peak from before the fork.
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024

t0 = time.perf_counter()
from plant.flowfield import FlowField
t_import = time.perf_counter() - t0
rss0 = hwm_mb()
t0 = time.perf_counter()
ff = FlowField.load({path!r}, progress=lambda m: print(m, file=sys.stderr, flush=True))
dt = time.perf_counter() - t0
s = ff.summary()
print(json.dumps({{"load_s": dt, "import_s": t_import, "tets": s["tets"],
    "points": s["points"], "timings_s": s["timings_s"], "folded_faces": s["folded_faces"],
    "peak_rss_mb": hwm_mb(), "rss_after_import_mb": rss0}}))
"""


def big_load(cells: int) -> dict:
    from plant.flowfield.generate import cached_field

    say(f"big mesh: {cells} cells (generated once, cached)")
    t0 = time.perf_counter()
    path = cached_field("wake", {"cells": cells}, progress=say)
    gen_s = time.perf_counter() - t0
    root = str(Path(__file__).resolve().parents[1])
    code = LOAD_CHILD.format(root=root, path=str(path))
    say(f"loading {path} in a fresh process")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"loading {path} failed:\n{res.stderr}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out.update(path=str(path), file_mb=os.path.getsize(path) / 2**20, generate_or_cache_s=gen_s)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=float, default=1e6, help="tetrahedra of the search mesh")
    ap.add_argument("--steps", type=int, default=10_000, help="time steps of the trajectory")
    ap.add_argument("--points", type=int, default=41, help="query points per step")
    ap.add_argument("--cold-steps", type=int, default=2000, help="steps timed cold")
    ap.add_argument("--check", type=int, default=400, help="points checked by brute force")
    ap.add_argument("--big-cells", type=float, default=1e7, help="cells of the load test")
    ap.add_argument("--skip-big", action="store_true", help="skip the big-mesh load test")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cells = int(args.cells)

    say(f"point cloud for ~{cells} cells")
    pts = graded_points(WAKE_MESH, POD, int(cells / TETS_PER_POINT), rng)
    tri, fa, t_del, dropped = build(pts)
    say(f"{fa.tets.shape[0]} tets (scipy Delaunay {t_del:.1f} s, {dropped} flat dropped)")
    traj = hose_trajectory(args.points, args.steps)
    cold_traj = traj[: min(args.cold_steps, args.steps)]

    warm, warm_stats = time_walk(fa, traj, cold=False)
    cold, cold_stats = time_walk(fa, cold_traj, cold=True)
    fa.params[2] = 1.0
    cold_c, cold_c_stats = time_walk(fa, cold_traj, cold=True)
    fa.params[2] = 0.0
    py_call = time_python_calls(fa, traj)
    say("scipy find_simplex")
    scipy_us = time_scipy(tri, traj)
    # find_simplex starts each point from the previous one's simplex within a call:
    # hose nodes in order help it; in random order each point walks from afar.
    scipy_shuffled = time_scipy(tri, cold_traj, rng.permutation(args.points))
    agree = agreement(fa, tri, traj, args.check, rng)
    vtk_us = time_vtk(fa.points, fa.tets, cold_traj)

    say("stretched mesh (z squashed 100x, re-triangulated)")
    squash = np.array([1.0, 1.0, 0.01])
    tri_s, fa_s, _, _ = build(pts * squash)
    traj_s = np.ascontiguousarray(traj * squash)
    s_warm, s_stats = time_walk(fa_s, traj_s, cold=False)
    s_agree = agreement(fa_s, tri_s, traj_s, args.check // 2, rng)
    del tri_s, fa_s

    result = {
        "cells": int(fa.tets.shape[0]),
        "points_per_step": args.points,
        "steps": args.steps,
        "warm_us_per_query": warm,
        "cold_us_per_query": cold,
        "cold_centroid_us_per_query": cold_c,
        "python_call_us_per_query": py_call,
        "scipy_us_per_query": scipy_us,
        "speedup_vs_scipy": scipy_us / warm,
        "scipy_shuffled_us_per_query": scipy_shuffled,
        "speedup_vs_scipy_shuffled": scipy_shuffled / warm,
        "speedup_python_call_vs_scipy": scipy_us / py_call,
        "agree_with_bruteforce": agree["bruteforce"] and s_agree["bruteforce"],
        "agree_with_scipy": agree["scipy"],
        "checked_points": agree["checked"] + s_agree["checked"],
        "warm_walk": warm_stats,
        "cold_walk": cold_stats,
        "cold_centroid_walk": cold_c_stats,
        "stretched_warm_us_per_query": s_warm,
        "stretched_walk": s_stats,
        "vtk_us_per_query": vtk_us,
    }
    if not args.skip_big:
        big = big_load(int(args.big_cells))
        result.update(load_s=big["load_s"], peak_rss_mb=big["peak_rss_mb"], big=big)
    else:
        result.update(load_s=None, peak_rss_mb=None)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
