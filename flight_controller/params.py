"""Tunable parameters of the control law, declared PX4-style: one table, validated on use.

Per-group quantities (sample timeouts, physical bounds of each measurement) are vectors tied to
the measurement groups and live in the gains file; this table holds the scalar policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Mapping


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter: name (with unit suffix), unit, default, bounds, meaning."""

    name: str
    unit: str
    default: float
    min: float
    max: float
    description: str


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "du_max_rad", "rad", math.pi / 4, 0.01, 1.5,
        "Saturation of each commanded shaft-angle deviation |u - u_trim|, applied before the rate "
        "limiter. The fin forces vary roughly as sin(deviation) (paper Fig. 13b-15b): 45 deg keeps "
        "the linear model within 10 %. Kept below 90 deg so that the short way between two "
        "admissible commands never leaves the admissible arc.",
    ),
    ParamSpec(
        "allocation_du_max_rad", "rad", 1.5, 0.01, 2.0,
        "With force allocation (gains file [allocation]): limit of each linear command before it "
        "is read as a force request F_0 + J du. 1.5 rad asks for up to about the whole force disc "
        "of the two rings; the allocation itself keeps every request reachable.",
    ),
    ParamSpec(
        "slew_rate_dps", "deg/s", 400.0, 1.0, 3600.0,
        "Symmetric shaft slew-rate limit (paper section 3.4: 400 deg/s, i.e. 4 deg per 10 ms tick).",
    ),
    ParamSpec(
        "failsafe_timeout_s", "s", 0.5, 0.01, 10.0,
        "Age of the newest valid sample of the failsafe (position) group beyond which the law "
        "holds trim. Must not be shorter than that group's own timeout.",
    ),
)

_SPECS = {spec.name: spec for spec in PARAMS}


def param_spec(name: str) -> ParamSpec:
    """The declaration of parameter ``name``."""
    try:
        return _SPECS[name]
    except KeyError:
        raise KeyError(f"unknown control-law parameter {name!r}; known: {sorted(_SPECS)}") from None


@dataclass(frozen=True)
class LawParams:
    """Validated parameter values (defaults from :data:`PARAMS`)."""

    du_max_rad: float = _SPECS["du_max_rad"].default
    allocation_du_max_rad: float = _SPECS["allocation_du_max_rad"].default
    slew_rate_dps: float = _SPECS["slew_rate_dps"].default
    failsafe_timeout_s: float = _SPECS["failsafe_timeout_s"].default
    source: str = "<defaults>"

    def __post_init__(self):
        for spec in PARAMS:
            value = getattr(self, spec.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{self.source}: parameter {spec.name}: expected a number, got {value!r}")
            if not (math.isfinite(value) and spec.min <= value <= spec.max):
                raise ValueError(
                    f"{self.source}: parameter {spec.name} = {value!r} {spec.unit} outside "
                    f"[{spec.min}, {spec.max}] {spec.unit}"
                )
            object.__setattr__(self, spec.name, float(value))

    @classmethod
    def from_mapping(cls, values: Mapping[str, float], source: str = "<mapping>") -> LawParams:
        """Parameters from a mapping of names to values; unknown names are an error."""
        known = {f.name for f in fields(cls)} - {"source"}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{source}: unknown control-law parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**dict(values), source=source)
