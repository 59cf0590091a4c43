"""Tunable parameters of the control law, declared PX4-style: one field each, unit, default, bounds.

Per-group quantities (sample timeouts, physical bounds of each measurement) are vectors tied to
the measurement groups and live in the gains file; this table holds the scalar policies. The
fields are declared with :func:`drogue_hil.schema.param`: :func:`drogue_hil.schema.build` makes
:class:`LawParams` from a table (naming file and key on bad input) and
:func:`drogue_hil.schema.parameter_table` lists them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from drogue_hil.schema import check_fields, param


@dataclass(frozen=True)
class LawParams:
    """Validated parameter values of the control law (checked on construction)."""

    du_max_rad: float = param(
        math.pi / 4, unit="rad", min=0.01, max=1.5,
        doc="Saturation of each commanded shaft-angle deviation |u - u_trim|, applied before the rate "
        "limiter. The fin forces vary roughly as sin(deviation) (paper Fig. 13b-15b): 45 deg keeps "
        "the linear model within 10 %. Kept below 90 deg so that the short way between two "
        "admissible commands never leaves the admissible arc.")
    allocation_du_max_rad: float = param(
        1.5, unit="rad", min=0.01, max=2.0,
        doc="With force allocation (gains file [allocation]): limit of each linear command before it "
        "is read as a force request F_0 + J du. 1.5 rad asks for up to about the whole force disc "
        "of the two rings; the allocation itself keeps every request reachable.")
    slew_rate_dps: float = param(
        400.0, unit="deg/s", min=1.0, max=3600.0,
        doc="Symmetric shaft slew-rate limit (paper section 3.4: 400 deg/s, i.e. 4 deg per 10 ms tick).")
    failsafe_timeout_s: float = param(
        0.5, unit="s", min=0.01, max=10.0,
        doc="Age of the newest valid sample of the failsafe (position) group beyond which the law "
        "holds trim. Must not be shorter than that group's own timeout.")

    def __post_init__(self):
        check_fields(self)


def slew_rate_range_dps() -> tuple[float, float]:
    """The declared (min, max) of :attr:`LawParams.slew_rate_dps`, deg/s."""
    f = {f.name: f for f in fields(LawParams)}["slew_rate_dps"]
    return float(f.metadata["min"]), float(f.metadata["max"])


def law_params_for(gains) -> LawParams:
    """The law's parameters for a gains set: the defaults, with the slew limit the design assumed
    (``gains.slew_rate_dps``) where the gains file names one."""
    return LawParams() if gains.slew_rate_dps is None else LawParams(slew_rate_dps=float(gains.slew_rate_dps))
