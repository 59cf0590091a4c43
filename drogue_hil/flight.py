"""The flight condition of a configuration: the ISA atmosphere at the configured altitude and the
true airspeed."""

from __future__ import annotations

from dataclasses import dataclass

from plant.atmosphere import AtmosphereState, isa

from .config import Config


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
