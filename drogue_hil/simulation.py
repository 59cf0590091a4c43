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

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from plant.environment import Environment, make_environment
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.turbulence import dryden_params, make_gust_track

from .assembly import FlightCondition, flight_condition, model_from_config
from .config import Config, config_relative
from .flowfields import fresh_arrays, load_field

# gust track margin: stations up to this far forward of the drogue (whole hose plus margin)
_GUST_MARGIN_M = 60.0


@dataclass
class RunSetup:
    cfg: Config
    fc: FlightCondition
    model: object
    env: Environment
    reference: Equilibrium
    seed: int
    duration_s: float
    table: object = None
    u_trim: np.ndarray = None

    @property
    def p_ref_T(self) -> np.ndarray:
        return self.reference.P_T[-1].copy()


def build_environment(cfg: Config, fc: FlightCondition, n_points: int, p_drogue_ref_T: np.ndarray,
                      seed: int, duration_s: float, progress=None) -> Environment:
    """The scenario's environment; the receiver path and gust station follow the reference drogue.

    Turbulence: ``turbulence.filter`` picks the shaping-filter normalisation, ``turbulence.scope``
    whether the gust acts along the whole hose or on the drogue alone (docs/parameters.md).
    """
    w_inf = (-fc.airspeed_mps, 0.0, 0.0)
    kw = {}
    if cfg.wake.enabled:
        f = load_field(cfg, "wake", fc, progress)
        kw.update(wake=fresh_arrays(f), wake_w_inf_T=f.freestream)
    if cfg.bow_wave.enabled:
        b = cfg.bow_wave
        f = load_field(cfg, "bow_wave", fc, progress)
        p0 = np.asarray(p_drogue_ref_T) + np.asarray(b.offset_m) + np.array([-b.start_behind_drogue_m, 0.0, 0.0])
        v = np.array([b.closing_speed_mps, 0.0, 0.0])
        travel = max(b.start_behind_drogue_m - b.stop_behind_drogue_m, 0.0)
        t_stop = b.start_s + (travel / b.closing_speed_mps if b.closing_speed_mps > 0 else 0.0)
        kw.update(bow=fresh_arrays(f), bow_w_inf=f.freestream,
                  receiver=np.concatenate([p0, v, [b.start_s, t_stop]]))
    if cfg.turbulence.enabled:
        t = cfg.turbulence
        params = dryden_params(cfg.flight.altitude_m, fc.airspeed_mps, t.intensity, scale_lengths=t.scale_lengths,
                               filter=t.filter)
        kw["gust"] = make_gust_track(params, duration_s + 1.0, t.dt_s, seed, x_ref_m=float(p_drogue_ref_T[0]),
                                     max_offset_m=_GUST_MARGIN_M)
        kw["gust_scope"] = t.scope
    return make_environment(w_inf, n_points, **kw)


@dataclass(frozen=True)
class Prepared:
    """The seed-independent part of a run's set-up, reusable by every run of one configuration.

    No run writes into it: the plant starts from a copy of the reference state, the law is built
    afresh from ``gains`` (:func:`make_law`) and the environment, whose mesh-walk counters a run
    writes, is built per run (:func:`build_environment`, :func:`drogue_hil.flowfields.fresh_arrays`).
    """

    fc: FlightCondition
    model: object
    table: object
    u_trim: np.ndarray
    reference: Equilibrium
    gains: object = None


def prepare_run(cfg: Config, *, u_trim_rad=None, gains=None, progress=None) -> Prepared:
    """Flight condition, model, fin table and reference (wake-only equilibrium, fins at trim)."""
    from .design import fin_function, load_fin_table, trim_angles

    fc = flight_condition(cfg)
    model = model_from_config(cfg, fc)
    n_points = model.n + 1
    wake_only = dataclasses.replace(cfg, bow_wave=dataclasses.replace(cfg.bow_wave, enabled=False),
                                    turbulence=dataclasses.replace(cfg.turbulence, enabled=False))
    env_ref = build_environment(wake_only, fc, n_points, np.zeros(3), cfg.scenario.seed, cfg.scenario.duration_s,
                                progress)
    table = load_fin_table(cfg)
    if u_trim_rad is None and gains is not None:
        u_trim_rad = gains.u_trim_rad
    u0 = np.asarray(trim_angles(cfg) if u_trim_rad is None else u_trim_rad, dtype=float)
    fins = fin_function(table)
    reference = solve_equilibrium(model, env_ref, fin_coef_fn=lambda a, b: fins(a, b, u0[0], u0[1]))
    if not reference.converged:
        raise RuntimeError(f"{cfg.source}: reference equilibrium did not converge "
                           f"(residual {reference.residual_mps2:.3g} m/s^2)")
    return Prepared(fc, model, table, u0, reference, gains)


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


def load_controller(cfg: Config):
    """The flight-controller law of the scenario, from its gains file."""
    gains = load_gains(cfg)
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
        "_series": ps.series_arrays(),
    }
