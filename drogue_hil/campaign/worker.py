"""One campaign run, as a worker process executes it: :func:`execute` takes a :class:`Task` and
returns its result row, a failed row (with the error text) when the run raises.

A worker keeps what runs of one configuration share, keyed by the hash of that configuration
(:attr:`Task.cfg_key`): the gains, the fin table, the model and the reference equilibrium
(:class:`drogue_hil.simulation.Prepared`). The compiled kernels and the loaded meshes stay with
the process anyway (numba's dispatchers, :func:`drogue_hil.flowfields.load_field`'s cache). What a
run writes is built per run: the environment (fresh mesh-walk counters), plant, servos, sensors,
law. After a new configuration is prepared, the worker's heap is collected once and frozen out
of the collector's view for good (:func:`link.clock.hold_frozen`), so that the collection every
run starts with (``link.clock.gc_quiet``) walks only that run's objects (0.1 ms instead of
70-100 ms a run).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy, when this process imports it first

import datetime  # noqa: E402
import socket  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from collections import OrderedDict  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

from link.clock import hold_frozen, release_frozen  # noqa: E402

from ..config import Config  # noqa: E402
from .capture import Capture, capture_from_series, capture_from_summary, contact_time_s  # noqa: E402

#: prepared configurations kept per worker process (most recently used)
CACHE_SIZE = 16
_PREPARED: OrderedDict = OrderedDict()


@dataclass(frozen=True)
class Task:
    """Everything a worker needs for one run (pickled to it)."""

    run_id: str
    point: int
    params: dict
    seed: int
    control: bool
    mode: str
    cfg: Config
    cfg_key: str  #: hash of the grid point's configuration
    scenario: str  #: the scenario file (lockstep children load it again)
    profile: str
    overrides: tuple[str, ...] = ()
    duration_s: float | None = None
    out_dir: str | None = None  #: lockstep: the launcher's output folder
    setup_error: str | None = None  #: the grid point's controller could not be designed: the run fails with this


def prepared_for(task: Task):
    """The worker's :class:`~drogue_hil.simulation.Prepared` of the task's configuration."""
    from ..simulation import load_gains, prepare_run

    p = _PREPARED.get(task.cfg_key)
    if p is not None:
        _PREPARED.move_to_end(task.cfg_key)
        return p
    p = prepare_run(task.cfg, gains=load_gains(task.cfg))
    _PREPARED[task.cfg_key] = p
    while len(_PREPARED) > CACHE_SIZE:
        _PREPARED.popitem(last=False)
    hold_frozen()
    return p


def warm_up(cfg: Config) -> int:
    """Load the simulation's modules, compiled kernels and ``cfg``'s meshes into this process
    (one 10 ms run); returns the process id."""
    from ..simulation import simulate

    simulate(cfg, control=True, duration_s=0.01)
    return os.getpid()


def release() -> None:
    """Forget the prepared configurations and unfreeze the heap (after runs in a caller's own
    process, which is left as it was)."""
    _PREPARED.clear()
    release_frozen()


def cache_info() -> dict:
    """What this process holds (for tests and diagnostics)."""
    return {"pid": os.getpid(), "configs": list(_PREPARED), "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def _simulate(task: Task) -> tuple[dict, Capture]:
    from ..simulation import simulate

    cfg = task.cfg
    r = simulate(cfg, control=task.control, seed=task.seed, duration_s=task.duration_s, prepared=prepared_for(task))
    s = r.pop("_series")
    cap = capture_from_series(s["t_s"], s["p_D_T"], r["reference_position_m"], cfg.scenario.capture_radius_m,
                              contact_time_s(cfg, r["duration_s"]))
    return r, cap


def _lockstep(task: Task) -> tuple[dict, Capture]:
    from ..launcher import Launcher, RunOptions

    cfg = task.cfg
    link_args = ["--profile", task.profile] + [a for o in task.overrides for a in ("--set", o)]
    opt = RunOptions(scenario=task.scenario, mode="lockstep", control=task.control, duration_s=task.duration_s,
                     seed=task.seed, link_args=link_args, record=False, quiet=True, out_dir=Path(task.out_dir))
    r = Launcher(cfg, opt).run()
    if r.get("failed") or r.get("peak_deviation_m") is None:
        raise RuntimeError(f"lockstep run failed: {r.get('error') or 'no summary'} (files in {opt.out_dir})")
    cap = capture_from_summary(r, cfg.scenario.capture_radius_m, cfg.scenario.settling_s,
                               contact_time_s(cfg, r["duration_s"]))
    return r, cap


def metrics_row(r: dict, cap: Capture) -> dict:
    """The metric columns of a run's row from its summary and capture verdict."""
    pk, rms, fin = r["peak_deviation_m"], r["rms_deviation_m"], r["final_deviation_m"]
    return {
        "duration_s": r["duration_s"],
        "peak_y_m": pk["y"], "peak_z_m": pk["z"], "peak_radial_m": pk["radial"],
        "rms_y_m": rms["y"], "rms_z_m": rms["z"], "final_y_m": fin["y"], "final_z_m": fin["z"],
        "captured": cap.captured, "capture_radial_m": cap.radial_m, "capture_t_s": cap.t_s,
        "capture_basis": cap.basis, "capture_radius_m": r["capture_radius_m"],
        "within_capture_radius": r["within_capture_radius"], "out_of_mesh_lookups": r["out_of_mesh_lookups"],
        "realtime_factor": r["realtime_factor"], "trajectory_digest": r["trajectory_digest"],
    }


def base_row(task: Task) -> dict:
    return {"run_id": task.run_id, "point": task.point, **task.params, "seed": task.seed, "control": task.control,
            "profile": task.profile, "scenario": task.cfg.meta.name, "mode": task.mode,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def error_text(exc: BaseException) -> str:
    """``Type: message (at file:line in function)`` of the innermost frame."""
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    tb = traceback.extract_tb(exc.__traceback__)
    if tb:
        f = tb[-1]
        text += f" (at {Path(f.filename).name}:{f.lineno} in {f.name})"
    return text


def execute(task: Task) -> dict:
    """Run one task; its row (status ``ok``, or ``failed`` with ``error``). Never raises for a run's error."""
    t0 = time.perf_counter()
    row = base_row(task)
    try:
        if task.setup_error is not None:
            raise RuntimeError(task.setup_error)
        r, cap = (_simulate if task.mode == "simulate" else _lockstep)(task)
        row.update(metrics_row(r, cap), status="ok", wall_s=r["wall_s"])
    except Exception as exc:  # a run that raises is a result too
        row.update(status="failed", error=error_text(exc), wall_s=time.perf_counter() - t0)
    row["finished_utc"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return row
