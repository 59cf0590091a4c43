"""Running a campaign: the runs not yet in the results directory, on Dask, committed as they finish.

The client process submits one task per run to a ``dask.distributed`` cluster (a
:class:`~distributed.LocalCluster` of single-threaded worker processes, one per core unless told,
or the scheduler at ``--scheduler``), takes the results with ``as_completed`` and commits each at
once (:class:`~drogue_hil.campaign.store.Store`). ``workers=0`` runs the same tasks one after
another in this process (the reference the distributed results are compared against). Then it
exports ``runs.csv``, writes ``summary.json`` and draws the plots.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import hashlib
import json
import logging
import os
import sys
import time
import uuid
from pathlib import Path

from ..output import _clean
from . import stats
from .capture import LAST_WINDOW_S
from .spec import Plan, toml_value
from .store import Store
from .worker import Task, base_row, error_text, execute, release

SUMMARY_NAME = "summary.json"


def config_key(cfg) -> str:
    """The hash a worker keys its prepared configurations by (SHA-256 of the config's repr)."""
    return hashlib.sha256(repr(cfg).encode()).hexdigest()


def with_designs(plan: Plan, out_dir: Path, quiet: bool = False) -> tuple[Plan, list[dict]]:
    """``plan`` with a controller designed for each grid point when the grid changes what a design
    reads (:func:`drogue_hil.redesign.needs_design`) and neither the grid nor ``--set`` names a
    gains file: each point's ``design.gains_file`` then points at ``out_dir/gains/gains-<hash>.toml``
    (made once, reused by a rerun). Returns the plan and one record per designed point."""
    from ..redesign import design_key, gains_for, needs_design

    set_keys = [s.partition("=")[0].strip() for s in plan.sets]
    if not needs_design(plan.grid_keys) or "design.gains_file" in set_keys:
        return plan, []
    configs, overrides, records = [], [], []
    failed: dict[str, str] = {}  # design key -> error: points that differ only elsewhere fail alike
    for point, cfg, ov in zip(plan.spec.grid_points(), plan.configs, plan.point_overrides):
        if not quiet:
            print(f"campaign: controller for grid point {point}", file=sys.stderr, flush=True)
        key = design_key(cfg)
        try:
            if key in failed:
                raise RuntimeError(failed[key])
            path, check, made = gains_for(cfg, Path(out_dir) / "gains")
        except Exception as exc:  # the point's runs fail with it; the others go on
            failed.setdefault(key, error_text(exc))
            text = f"designing the controller for grid point {point} failed: {failed[key]}"
            print(f"campaign: {text}", file=sys.stderr, flush=True)
            configs.append(cfg)
            overrides.append(tuple(ov))
            records.append({"point": point, "gains_file": None, "designed_now": False, "nonlinear_check": None,
                            "error": text})
            continue
        if check is not None and not check["passed"]:
            print(f"campaign: warning: the design for {point} fails the nonlinear wake check (peak "
                  f"{check['peak_radial_m']:.3f} m > {check['limit_m']} m); its runs measure it anyway",
                  file=sys.stderr, flush=True)
        configs.append(dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, gains_file=str(path))))
        overrides.append(tuple(ov) + (f"design.gains_file={toml_value(str(path))}",))
        records.append({"point": point, "gains_file": str(path), "designed_now": made,
                        "nonlinear_check": check})
    return dataclasses.replace(plan, configs=tuple(configs), point_overrides=tuple(overrides)), records


def tasks_for(plan: Plan, runs, out_dir: Path, designs: list[dict] | None = None) -> list[Task]:
    keys = [config_key(c) for c in plan.configs]
    errors = {i: d.get("error") for i, d in enumerate(designs)} if designs else {}
    return [Task(run_id=r.run_id, point=r.point, params=dict(r.params), seed=r.seed, control=r.control,
                 setup_error=errors.get(r.point) if r.control else None,
                 mode=plan.spec.mode, cfg=plan.configs[r.point], cfg_key=keys[r.point],
                 scenario=str(plan.scenario_path), profile=plan.profile, overrides=plan.point_overrides[r.point],
                 duration_s=plan.spec.duration_s, out_dir=str(Path(out_dir).resolve() / "runs" / r.run_id))
            for r in runs]


def _progress(total: int, initial: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="campaign", unit="run", file=sys.stderr, disable=quiet,
                dynamic_ncols=True, smoothing=0.1)


def _local_cluster(workers: int | None):
    from dask.distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    # on loopback only; its HTTP (diagnostics) server on a free port, so that a second cluster
    # on the machine neither clashes nor warns
    return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                        env={"OPENBLAS_NUM_THREADS": "1"})


@contextlib.contextmanager
def _dask_client(workers: int | None, scheduler: str | None, client):
    """The client to run on: ``client`` as given (left open), or one connected to ``scheduler``,
    or one of a new LocalCluster (both closed on the way out). Waits for a first worker."""
    from dask.distributed import Client

    if client is not None:
        yield client
        return
    cluster = None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="30s")
        except OSError as exc:
            raise RuntimeError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    else:
        cluster = _local_cluster(workers)
        client = Client(cluster)
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            raise RuntimeError(f"no Dask worker joined {scheduler or 'the local cluster'} within 60 s") from None
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_dask(tasks: list[Task], commit, client) -> None:
    from dask.distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {client.submit(execute, t, key=f"drogue-run-{t.run_id}-{token}", pure=False): t for t in tasks}
    for fut in as_completed(futures):
        task = futures.pop(fut)
        try:
            row = fut.result()
        except Exception as exc:  # the worker died under the run (KilledWorker) or could not run it
            row = {**base_row(task), "status": "failed", "error": error_text(exc), "worker": None}
        commit(row)
        fut.release()


def run_campaign(plan: Plan, out_dir: Path, *, workers: int | None = None, scheduler: str | None = None,
                 client=None, quiet: bool = False, retry_failed: bool = False, plots: bool = True) -> dict:
    """Run what ``out_dir`` does not hold yet, then summarize everything it holds.

    Parameters
    ----------
    plan : Plan
        The resolved campaign (:func:`drogue_hil.campaign.spec.plan`).
    out_dir : Path
        Results directory: ``campaign.sqlite``, ``runs.csv``, ``summary.json``, plots, ``runs/``.
    workers : int, optional
        Worker processes of the local cluster (default: one per core); 0 runs in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (its workers need this package installed).
    client : distributed.Client, optional
        An existing client to run on (kept open).
    quiet : bool
        No progress bar.
    retry_failed : bool
        Run again the runs recorded as failed (default: they count as finished).
    plots : bool
        Draw the PNGs.

    Raises
    ------
    SpecMismatch
        When ``out_dir`` holds another specification's results.
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    store = Store(out_dir, plan.spec_hash(), plan.normalized(), plan.grid_keys)
    try:
        plan, designs = with_designs(plan, out_dir, quiet)
    except BaseException:
        store.close()
        raise
    try:
        finished = store.finished()
        todo = [r for r in plan.runs if r.run_id not in finished or (retry_failed and finished[r.run_id] != "ok")]
        timing = {}
        n_workers = 0
        bar = _progress(len(plan.runs), len(plan.runs) - len(todo), quiet)
        failed_now = 0

        def commit(row: dict) -> None:
            nonlocal failed_now
            store.commit(row)
            failed_now += row["status"] != "ok"
            bar.set_postfix(failed=failed_now, refresh=False)
            bar.update(1)

        try:
            if todo and workers == 0 and scheduler is None and client is None:
                t1 = time.perf_counter()
                try:
                    for task in tasks_for(plan, todo, out_dir, designs):
                        commit(execute(task))
                finally:
                    release()
                timing["runs_s"] = time.perf_counter() - t1
            elif todo:
                t1 = time.perf_counter()
                with _dask_client(workers, scheduler, client) as c:
                    n_workers = len(c.scheduler_info(n_workers=-1)["workers"])
                    timing["cluster_start_s"] = time.perf_counter() - t1
                    t2 = time.perf_counter()
                    _run_dask(tasks_for(plan, todo, out_dir, designs), commit, c)
                    timing["runs_s"] = time.perf_counter() - t2
        finally:
            bar.close()
        rows = store.rows()
        csv_path = store.export_csv()
    finally:
        store.close()
    points = plan.spec.grid_points()
    arms = list(plan.spec.control)
    summary = {
        "campaign": plan.spec.name,
        "runs": len(plan.runs),
        "completed": sum(r["status"] == "ok" for r in rows),
        "failed": sum(r["status"] != "ok" for r in rows),
        "workers": n_workers,
        "wall_s": time.perf_counter() - t0,
        "executed": len(todo),
        "skipped": len(plan.runs) - len(todo),
        "mode": plan.spec.mode,
        "scenario": plan.configs[0].meta.name,
        "profile": plan.profile,
        "sets": list(plan.sets),
        "grid": {k: list(v) for k, v in plan.spec.grid.items()},
        "seeds": list(plan.spec.seeds),
        "duration_s": plan.spec.duration_s,
        "capture_radius_m": sorted({c.scenario.capture_radius_m for c in plan.configs}),
        "capture_criterion": capture_criterion(plan),
        "spec_hash": plan.spec_hash(),
        "timing": timing,
        "out_dir": str(out_dir),
        "database": str(out_dir / "campaign.sqlite"),
        "csv": str(csv_path),
        "groups": stats.groups(rows, points, arms),
        "designs": designs,
        "finished_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    if plots and summary["completed"]:
        from .plots import draw

        summary["plots"] = [str(p) for p in draw(out_dir, plan, rows)]
    write_summary(out_dir / SUMMARY_NAME, summary)
    return summary


def capture_criterion(plan: Plan) -> str:
    """The capture criterion the campaign's runs were judged by, in words."""
    bow = {c.bow_wave.enabled for c in plan.configs}
    parts = []
    if True in bow:
        parts.append("radial deviation <= Rc at the probe's contact time")
    if False in bow:
        parts.append(f"max radial deviation over the last {LAST_WINDOW_S:g} s <= Rc")
    basis = ("recorded series" if plan.spec.mode == "simulate"
             else "bound from peak/final radial (no series in lockstep)")
    return "; ".join(parts) + f" ({basis})"


def write_summary(path: Path, summary: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_clean(summary), indent=1))
    os.replace(tmp, path)
