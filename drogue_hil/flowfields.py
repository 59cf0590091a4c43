"""Flow fields of a scenario: the tanker wake and the receiver's bow wave, from a mesh file or a
generated (cached) stand-in, loaded once per process."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from plant.flowfield.field import FlowField
from plant.flowfield.generate import cached_field

from .flight import FlightCondition
from .config import Config, FlowFieldSource
from .schema import ConfigError


@functools.lru_cache(maxsize=8)
def _load(path: str, velocity_key: str) -> FlowField:
    return FlowField.load(path, velocity_key=velocity_key)


def field_path(cfg: Config, kind: str, src: FlowFieldSource, fc: FlightCondition, progress=None) -> Path:
    """The mesh file of a field source, generating the stand-in on first use."""
    if src.mesh != "generated":
        p = Path(src.mesh)
        if not p.is_absolute():
            p = Path(cfg.source).resolve().parent / p
        if not p.exists():
            raise ConfigError(cfg.source, f"{kind}.mesh", f"mesh file {str(p)!r} not found")
        return p
    params = {"airspeed": fc.airspeed_mps, "density": fc.atmosphere.density_kg_m3, "cells": src.cells}
    if kind == "wake":
        params["pod"] = list(cfg.tanker.tow_point_m)
    else:
        params["pressure"] = fc.atmosphere.pressure_pa
    params.update(src.model)
    try:
        return cached_field(kind, params, progress=progress)
    except ValueError as exc:
        raise ConfigError(cfg.source, f"{kind}.model", str(exc)) from None


def load_field(cfg: Config, kind: str, fc: FlightCondition, progress=None) -> FlowField:
    src = cfg.wake if kind == "wake" else cfg.bow_wave
    path = field_path(cfg, kind, src, fc, progress)
    try:
        return _load(str(path), src.velocity_key)
    except ValueError as exc:
        raise ConfigError(cfg.source, f"{kind}.mesh", f"{path}: {exc}") from None


def fresh_arrays(field: FlowField):
    """The field's arrays with private counters, so runs in one process do not share counts."""
    fa = field.arrays
    return fa._replace(counters=np.zeros_like(fa.counters))
