"""Wiring: configuration objects into the plant's numeric model, its environment, the fin table and
the trim (one place; the design, the in-process runs and the plant process all start here).

* :func:`model_from_config`, :func:`environment_from_config`: the hose-drogue model and the freestream;
* :func:`build_environment`: a scenario's environment (wake, bow wave, turbulence);
* :func:`fin_function`, :func:`load_fin_table`, :func:`trim_angles`: the fins and their trim angles;
* :func:`trim`: the operating point, the static equilibrium in the tanker wake alone with the fins
  at trim (what the design linearizes about and what a run holds);
* :class:`RunSetup`: what a run starts from (built by :func:`drogue_hil.simulation.setup_run`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from plant.drogue import (
    AERO_COEFFICIENTS,
    AERO_DRAG_AREA,
    CD0,
    CL_A,
    CL_P,
    CM_A,
    CM_Q,
    CN_B,
    CN_R,
    CY_B,
    N_COEF,
)
from plant.environment import Environment, freestream, make_environment
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.fins.model import vertical_trim
from plant.fins.table import fin_coefficients
from plant.model import HoseDrogueModel, build_model
from plant.turbulence import dryden_params, make_gust_track

from .config import Config
from .fins_config import fin_model_params, load_config_fin_table
from .flight import FlightCondition, flight_condition
from .flowfields import fresh_arrays, load_field

_DEG = 180.0 / math.pi


def drogue_coefficients(cfg: Config) -> np.ndarray:
    """Baseline coefficient vector (per radian) in the layout of ``plant.drogue``."""
    d = cfg.drogue
    c = np.zeros(N_COEF)
    c[CD0] = d.cd0
    c[CL_A] = d.cl_alpha_per_deg * _DEG
    c[CM_A] = d.cm_alpha_per_deg * _DEG
    c[CY_B] = d.cy_beta_per_deg * _DEG
    c[CN_B] = d.cn_beta_per_deg * _DEG
    c[CM_Q] = d.cm_q_per_rad
    c[CN_R] = d.cn_r_per_rad
    c[CL_P] = d.cl_p_per_rad
    return c


def model_from_config(cfg: Config, fc: FlightCondition | None = None) -> HoseDrogueModel:
    """The plant model of a configuration (air properties at the configured altitude)."""
    fc = fc or flight_condition(cfg)
    h, d = cfg.hose, cfg.drogue
    return build_model(
        segments=h.segments,
        length_m=h.length_m,
        linear_density_kg_per_m=h.linear_density_kg_per_m,
        outer_diameter_m=h.outer_diameter_m,
        inner_diameter_m=h.inner_diameter_m,
        youngs_modulus_pa=h.youngs_modulus_pa,
        drogue_mass_kg=d.mass_kg,
        tow_point_T_m=cfg.tanker.tow_point_m,
        density_kg_m3=fc.atmosphere.density_kg_m3,
        kinematic_viscosity_m2_s=fc.atmosphere.kinematic_viscosity_m2_s,
        gravity_mps2=cfg.flight.gravity_mps2,
        cd_normal=h.cd_normal,
        cf_tangential=h.cf_tangential,
        drag=h.drag,
        bending=h.bending,
        baumgarte_omega_rad_s=cfg.integration.baumgarte_omega_rad_s,
        baumgarte_zeta=cfg.integration.baumgarte_zeta,
        aero_model=AERO_COEFFICIENTS if d.aero_model == "coefficients" else AERO_DRAG_AREA,
        drag_area_m2=d.drag_area_m2,
        reference_area_m2=d.reference_area_m2,
        reference_length_m=d.reference_length_m,
        coefficients_per_rad=drogue_coefficients(cfg),
        inertia_kg_m2=d.inertia_kg_m2,
    )


def environment_from_config(cfg: Config, fc: FlightCondition | None = None) -> Environment:
    fc = fc or flight_condition(cfg)
    return freestream(fc.airspeed_mps, cfg.hose.segments + 1)


# gust track margin: stations up to this far forward of the drogue (whole hose plus margin)
_GUST_MARGIN_M = 60.0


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


def fin_function(tab):
    """(alpha, beta, delta_f, delta_a) -> (6,) fin increments from the table."""
    out = np.zeros(6)

    def f(alpha, beta, delta_f, delta_a):
        fin_coefficients(tab, alpha, beta, delta_f, delta_a, out)
        return out.copy()

    return f


def load_fin_table(cfg: Config):
    """The configuration's fin table, checked against its fin model, ``fins.force_scale`` applied."""
    return load_config_fin_table(cfg)


def trim_angles(cfg: Config) -> tuple[float, float]:
    """Trim ring angles (delta_f, delta_a), rad: vertical resultant at alpha = beta = 0.

    The force-unit design (``design.input = "force"``) trims at the rings' opposition
    (Delta = 180 deg): the net fin force is then the smallest the pairs can make (their
    difference, a few N), so the reachable force disc is centred on the operating point.
    """
    relative = (math.radians(cfg.design.force_trim_relative_deg) if cfg.design.input == "force"
                else math.radians(cfg.fins.trim_relative_deg))
    # the model behind cfg.fins.table (defaults: FinModelParams())
    return vertical_trim(fin_model_params(cfg), relative)


class OperatingPoint(NamedTuple):
    """The trim a design linearizes about and a run holds (:func:`trim`)."""

    model: HoseDrogueModel
    env: Environment          #: the tanker wake alone (no bow wave, no turbulence) unless given
    table: object             #: the fin table (:func:`load_fin_table`)
    u_trim: np.ndarray        #: (2,) ring angles (delta_f, delta_a), rad
    equilibrium: Equilibrium  #: static equilibrium in ``env`` with the fins at ``u_trim``


def trim(cfg: Config, env: Environment | None = None, *, fc: FlightCondition | None = None,
         u_trim_rad=None, progress=None) -> OperatingPoint:
    """Operating point: model, environment, fin table, trim angles and the static equilibrium.

    Parameters
    ----------
    cfg : the configuration.
    env : the environment to trim in; None: the scenario's with the tanker wake alone (bow wave and
        turbulence off, reference drogue position at the origin).
    fc : the flight condition of ``cfg`` (None: :func:`flight_condition`).
    u_trim_rad : (2,) ring angles to hold, rad; None: :func:`trim_angles` (a run flying a gains
        file passes the file's ``u_trim_rad``).
    progress : callable(str) or None, told when a flow field is generated.

    Raises
    ------
    RuntimeError
        If the equilibrium does not converge.
    """
    fc = fc or flight_condition(cfg)
    model = model_from_config(cfg, fc)
    if env is None:
        wake_only = dataclasses.replace(cfg, bow_wave=dataclasses.replace(cfg.bow_wave, enabled=False),
                                        turbulence=dataclasses.replace(cfg.turbulence, enabled=False))
        # seed and duration shape only the turbulence, which is off here
        env = build_environment(wake_only, fc, model.n + 1, np.zeros(3), 0, 0.0, progress)
    table = load_fin_table(cfg)
    u0 = np.asarray(trim_angles(cfg) if u_trim_rad is None else u_trim_rad, dtype=float)
    fins = fin_function(table)
    eq = solve_equilibrium(model, env, fin_coef_fn=lambda a, b: fins(a, b, u0[0], u0[1]))
    if not eq.converged:
        raise RuntimeError(f"{cfg.source}: trim equilibrium did not converge (residual {eq.residual_mps2:.3g} m/s^2)")
    return OperatingPoint(model, env, table, u0, eq)


@dataclass
class RunSetup:
    """What a run starts from (:func:`drogue_hil.simulation.setup_run`): the reference (the trim in
    the wake alone, what the controller holds) and the run's full environment."""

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
