"""In-process batch runs (``drogue-hil simulate``): the plant (and, from the fin issue on, the
controller) called directly, no transport. The fast path for design, validation and Monte Carlo.

Set-up of a run, in one place:
1. the reference: the static equilibrium in the tanker wake alone (what the controller holds);
2. the full environment: wake, the receiver's bow wave approaching from ``start_behind_drogue_m``
   aft of the reference drogue position at ``closing_speed_mps``, and Dryden turbulence seeded from
   the scenario seed with its reference station at the drogue;
3. the plant starts at rest in the reference configuration.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from plant.equilibrium import Equilibrium

from .assembly import RunSetup, build_environment, trim
from .config import Config, config_relative
from .flight import FlightCondition, flight_condition


@dataclass(frozen=True)
class Prepared:
    """The seed-independent part of a run's set-up, reusable by every run of one configuration.

    No run writes into it: the plant starts from a copy of the reference state, the law is built
    afresh from ``gains`` (:func:`make_law`) and the environment, whose mesh-walk counters a run
    writes, is built per run (:func:`drogue_hil.assembly.build_environment`,
    :func:`drogue_hil.flowfields.fresh_arrays`).
    """

    fc: FlightCondition
    model: object
    table: object
    u_trim: np.ndarray
    reference: Equilibrium
    gains: object = None


def prepare_run(cfg: Config, *, u_trim_rad=None, gains=None, progress=None) -> Prepared:
    """Flight condition, model, fin table and reference (:func:`drogue_hil.assembly.trim`: the
    wake-only equilibrium with the fins at ``u_trim_rad``, else the gains' trim, else the config's)."""
    fc = flight_condition(cfg)
    if u_trim_rad is None and gains is not None:
        u_trim_rad = gains.u_trim_rad
    op = trim(cfg, fc=fc, u_trim_rad=u_trim_rad, progress=progress)
    return Prepared(fc, op.model, op.table, op.u_trim, op.equilibrium, gains)


def setup_run(cfg: Config, *, seed: int | None = None, duration_s: float | None = None, progress=None,
              u_trim_rad=None, prepared: Prepared | None = None) -> RunSetup:
    """Reference (wake-only equilibrium with the fins at trim) and the full environment.

    ``prepared`` (:func:`prepare_run` of the same ``cfg``) skips the seed-independent part.
    """
    seed = cfg.scenario.seed if seed is None else int(seed)
    duration_s = cfg.scenario.duration_s if duration_s is None else float(duration_s)
    p = prepare_run(cfg, u_trim_rad=u_trim_rad, progress=progress) if prepared is None else prepared
    env = build_environment(cfg, p.fc, p.model.n + 1, p.reference.P_T[-1], seed, duration_s, progress)
    return RunSetup(cfg, p.fc, p.model, env, p.reference, seed, duration_s, p.table, p.u_trim)


def load_gains(cfg: Config):
    """The scenario's gains file (:class:`flight_controller.gains.Gains`)."""
    from flight_controller.gains import Gains

    path = config_relative(cfg.design.gains_file)
    if not path.exists():
        raise FileNotFoundError(f"{cfg.source}: design.gains_file {str(path)!r} not found: run `drogue-hil design` first")
    return Gains.load(path)


def make_law(cfg: Config, gains):
    """A fresh flight-controller law of the scenario (fixed point or its float reference)."""
    from flight_controller.law import FixedLaw, FloatLaw

    return FixedLaw.from_gains(gains) if cfg.scenario.controller_law == "fixed" else FloatLaw(gains)


def slew_mismatch(cfg: Config, gains) -> str | None:
    """A one-line notice when the law's slew limit (the gains file's, else the law's default) is not
    the plant's ``fins.servo_rate_max_deg_s``; None when they agree."""
    from flight_controller.params import law_params_for

    law_dps, plant_dps = law_params_for(gains).slew_rate_dps, cfg.fins.servo_rate_max_deg_s
    if law_dps == plant_dps:
        return None
    return (f"{gains.source}: the law slews at {law_dps:g} deg/s, the plant's rings at fins.servo_rate_max_deg_s = "
            f"{plant_dps:g} deg/s (run `drogue-hil design` with the same settings for a law that uses them)")


def load_controller(cfg: Config):
    """The flight-controller law of the scenario, from its gains file (warns, :class:`UserWarning`,
    when the law's slew limit is not the plant's: :func:`slew_mismatch`)."""
    gains = load_gains(cfg)
    notice = slew_mismatch(cfg, gains)
    if notice:
        warnings.warn(notice, stacklevel=2)
    return gains, make_law(cfg, gains)


def simulate(cfg: Config, *, control: bool = True, seed: int | None = None, duration_s: float | None = None,
             progress=None, up=None, down=None, prepared: Prepared | None = None) -> dict:
    """Run a scenario in process; returns the run summary (docs/design.md) plus recorded series.

    The plant side (:class:`drogue_hil.plant_side.PlantSide`) and the controller side
    (:class:`flight_controller.runner.ControllerSide`) are the very objects the two processes run;
    here they are called directly, every sample and command passed through its MAVLink encoding
    (:func:`link.messages.quantize`) so that a lockstep run over the wire sees bit-identical values.
    With ``control`` the law runs every controller period on the newest samples; without, every
    tick commands the trim angles (PASSIVE). ``up``/``down`` are link impairment profiles applied
    in sim time. ``prepared``: :func:`prepare_run` of this ``cfg`` with its ``gains``, kept by a
    caller that runs one configuration many times (campaign workers); the results are the same.
    The returned dict has the JSON summary keys and a private ``_series`` entry.
    """
    from flight_controller.runner import ControllerSide
    from link.clock import gc_quiet
    from link.impairments import NONE
    from link.messages import quantize

    from .plant_side import PlantSide

    t_wall0 = time.perf_counter()
    if prepared is None:
        gains, law = load_controller(cfg)
    elif prepared.gains is None:
        raise ValueError("simulate(prepared=...) needs prepare_run(cfg, gains=load_gains(cfg))")
    else:
        gains, law = prepared.gains, make_law(cfg, prepared.gains)
    s = setup_run(cfg, seed=seed, duration_s=duration_s, progress=progress, u_trim_rad=gains.u_trim_rad,
                  prepared=prepared)
    ps = PlantSide(cfg, s, up=up or NONE, down=down or NONE)
    cs = ControllerSide(law if control else None, gains.u_trim_rad)
    # where no link impairment or fault needs the sample objects, the sensors measure, quantize
    # and latch in one compiled call per plant stop (drogue_hil.fused_tick)
    ps.latch_sensors(cs.use_array_latch())
    cs.warm_up()  # load the compiled law now, not inside the first timed tick
    controller_s = 0.0
    advance_to, offer, tick, push_command, clock = ps.advance_to, cs.offer, cs.tick, ps.push_command, time.perf_counter
    with gc_quiet(freeze=True):
        t_sim0 = clock()
        for t_k in range(ps.tick_ns, ps.end_ns + 1, ps.tick_ns):
            for sample in advance_to(t_k):
                offer(quantize(sample))
            c0 = clock()
            cmd = tick(t_k)
            controller_s += clock() - c0
            push_command(quantize(cmd))
            if progress and t_k % 1_000_000_000 == 0:
                progress(f"t = {t_k * 1e-9:.2f} s")
        sim_wall = clock() - t_sim0
    n_ticks = max(sum(cs.mode_ticks.values()), 1)
    summary = ps.summary()
    return {
        "scenario": cfg.meta.name,
        "profile": cfg.profile or None,
        "seed": s.seed,
        "control": control,
        **summary,
        "wall_s": time.perf_counter() - t_wall0,
        "realtime_factor": summary["duration_s"] / sim_wall if sim_wall > 0 else None,
        "disturbances": {"wake": cfg.wake.enabled, "bow_wave": cfg.bow_wave.enabled,
                         "turbulence": cfg.turbulence.enabled},
        "sensors": "ideal" if cfg.scenario.ideal_sensors else "noisy",
        "controller": cfg.scenario.controller_law if control else None,
        "controller_tick_us": controller_s / n_ticks * 1e6 if control else None,
        "failsafe_events": cs.failsafe_entries + ps.failsafe_events,
        "controller_modes": dict(sorted(cs.mode_ticks.items())),
        "rejected_samples": dict(sorted(cs.rejected_samples.items())),
        "_series": ps.series_arrays(),
    }
