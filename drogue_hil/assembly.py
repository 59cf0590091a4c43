"""Wiring: configuration objects into the plant's numeric model and environment (one place)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.atmosphere import AtmosphereState, isa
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
from plant.environment import Environment, freestream
from plant.model import HoseDrogueModel, build_model

from .config import Config

_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class FlightCondition:
    """Resolved flight condition: atmosphere and true airspeed (m/s)."""

    atmosphere: AtmosphereState
    airspeed_mps: float

    @property
    def dynamic_pressure_pa(self) -> float:
        return 0.5 * self.atmosphere.density_kg_m3 * self.airspeed_mps**2


def flight_condition(cfg: Config) -> FlightCondition:
    return FlightCondition(isa(cfg.flight.altitude_m), cfg.flight.true_airspeed_mps())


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
