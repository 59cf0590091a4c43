"""Campaign throughput on Dask: a 40-run campaign (turbulence, 7 s, seeds 1-20, both arms) with 1
and 2 local workers, against the work its runs report themselves. Baseline in the same process:
the same campaign run in this process, one run after another (``--workers 0``).

For each worker count, on a fresh LocalCluster: a cold campaign (the workers import, load the
compiled kernels and the meshes and prepare the configuration during it), then the same campaign
into a fresh directory on the now warm cluster. Each campaign's wall time (``runs_s``: first
submit to last commit, cluster start excluded and given apart) is compared with the sum of its
runs' loop times (``duration / realtime_factor``: the simulation loop alone) and with the sum of
their own wall times (``wall_s``: simulate() from set-up to summary), each divided by the number
of workers. Targets: warm wall <= 1.5 x (sum of loop times / workers); 2 workers >= 1.7x faster
than 1. ``digests_equal_across_worker_counts``: every run's trajectory digest is the same in
process, on 1 worker and on 2.

Prints one JSON object with --json; ``load_avg`` is the machine's 1-minute load before and after
(the machine may be shared).
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run as a script, benchmarks/ comes first on sys.path and benchmarks/link.py would shadow the
# ``link`` package: put the project root there instead
if _sys.path and _Path(_sys.path[0]).resolve() == _Path(__file__).resolve().parent:
    _sys.path[0] = str(_Path(__file__).resolve().parent.parent)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sqlite3  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from drogue_hil.campaign import parse_spec, plan, run_campaign  # noqa: E402
from drogue_hil.campaign.engine import _local_cluster  # noqa: E402

SPEC = """[campaign]
name = "bench"
scenario = "{scenario}"
seeds = [1, {seeds}]
control = [true, false]
duration_s = {duration}
"""


def own_times(out: _Path) -> dict:
    con = sqlite3.connect(out / "campaign.sqlite")
    rows = con.execute("SELECT duration_s, realtime_factor, wall_s FROM runs WHERE status = 'ok'").fetchall()
    con.close()
    return {"runs": len(rows), "sum_loop_s": sum(d / f for d, f, _ in rows),
            "sum_run_wall_s": sum(w for _, _, w in rows)}


def figures(summary: dict, out: _Path, workers: int) -> dict:
    t = own_times(out)
    if summary["failed"] or not t["runs"]:
        con = sqlite3.connect(out / "campaign.sqlite")
        error = con.execute("SELECT error FROM runs WHERE status != 'ok' LIMIT 1").fetchone()
        con.close()
        raise SystemExit(f"campaign benchmark: {summary['failed']} runs failed, e.g. {error[0] if error else '?'}")
    wall = summary["timing"]["runs_s"]
    w = max(workers, 1)
    return {"runs_s": round(wall, 3), **{k: round(v, 3) if isinstance(v, float) else v for k, v in t.items()},
            "wall_over_loop_per_worker": round(wall / (t["sum_loop_s"] / w), 2),
            "wall_over_run_wall_per_worker": round(wall / (t["sum_run_wall_s"] / w), 2)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="turbulence")
    ap.add_argument("--duration", type=float, default=7.0, help="simulated time per run, s (default 7: the shipped campaigns)")
    ap.add_argument("--seeds", type=int, default=20, help="seeds 1..N, both arms: 2N runs")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from dask.distributed import Client

    load0 = os.getloadavg()[0]
    out = {"scenario": a.scenario, "duration_s": a.duration, "runs": 2 * a.seeds, "cores": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as tmp:
        d = _Path(tmp)
        spec = d / "spec.toml"
        spec.write_text(SPEC.format(scenario=a.scenario, seeds=a.seeds, duration=a.duration))
        p = plan(parse_spec(spec))
        run_campaign(p, d / "warmup", workers=0, quiet=True, plots=False)  # this process: kernels, meshes
        s = run_campaign(p, d / "inproc", workers=0, quiet=True, plots=False)
        out["in_process"] = figures(s, d / "inproc", 1)
        for n in (1, 2):
            t0 = time.perf_counter()
            cluster = _local_cluster(n)
            client = Client(cluster)
            start_s = time.perf_counter() - t0
            try:
                cold = run_campaign(p, d / f"cold{n}", client=client, quiet=True, plots=False)
                warm = run_campaign(p, d / f"warm{n}", client=client, quiet=True, plots=False)
            finally:
                client.close()
                cluster.close()
            out[f"workers_{n}"] = {"cluster_start_s": round(start_s, 2), "cold": figures(cold, d / f"cold{n}", n),
                                   "warm": figures(warm, d / f"warm{n}", n)}
        digests = []
        for name in ("inproc", "cold1", "warm1", "cold2", "warm2"):
            con = sqlite3.connect(d / name / "campaign.sqlite")
            digests.append(dict(con.execute("SELECT run_id, trajectory_digest FROM runs")))
            con.close()
        out["digests_equal_across_worker_counts"] = all(x == digests[0] for x in digests)
    w1, w2 = out["workers_1"], out["workers_2"]
    out["speedup_2_over_1"] = {k: round(w1[k]["runs_s"] / w2[k]["runs_s"], 2) for k in ("cold", "warm")}
    out["speedup_2_over_in_process"] = round(out["in_process"]["runs_s"] / w2["warm"]["runs_s"], 2)
    warm_fig = {n: out[f"workers_{n}"]["warm"] for n in (1, 2)}
    out["targets"] = {
        "warm_wall_le_1.5x_loop_per_worker": {f"workers_{n}": w["wall_over_loop_per_worker"] <= 1.5
                                              for n, w in warm_fig.items()},
        "warm_wall_le_1.5x_run_wall_per_worker": {f"workers_{n}": w["wall_over_run_wall_per_worker"] <= 1.5
                                                  for n, w in warm_fig.items()},
        "speedup_2_over_1_ge_1.7": {k: v >= 1.7 for k, v in out["speedup_2_over_1"].items()},
    }
    out["load_avg"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
    if a.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
