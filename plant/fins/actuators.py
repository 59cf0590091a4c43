"""The two fin rings as the plant steps them (numba-passable): servo parameters, ring state and
the command, apart.

The plant's stepper (:func:`plant.stepping.advance_with_fins`) moves the rings toward the command
each step (:func:`plant.fins.servo.servo_step_rings`) and looks the fin increments up at the
angle halfway through that move.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .table import FinTableArrays


class ServoParams(NamedTuple):
    """Parameters of the fins.

    table : FinTableArrays.
    servo : (4,) [tau_s, rate_max_forward_rad_s, rate_max_aft_rad_s, quant_rad] (s, rad/s, rad/s,
        rad; a rate limit of each ring's own, so that an injected fault can slow or stop one ring:
        :mod:`plant.faults`).
    """

    table: FinTableArrays
    servo: np.ndarray


class RingState(NamedTuple):
    """State of the rings.

    angle_rad : (2,) shaft angles (forward, aft), rad. measured_rad : (2,) encoder readings, rad.
    alpha_beta_mid_rad : (2, 2) alpha and beta at the midpoints of the last step (row 0) and of the
        one before (row 1), rad: state of the midpoint extrapolation, NaN until those steps exist.
    """

    angle_rad: np.ndarray
    measured_rad: np.ndarray
    alpha_beta_mid_rad: np.ndarray


class FinActuators(NamedTuple):
    """Fin parameters, state and input. cmd_rad : (2,) commanded angles (forward, aft), rad."""

    params: ServoParams
    state: RingState
    cmd_rad: np.ndarray


def make_actuators(table: FinTableArrays, angle0_rad, tau_s: float, rate_max_rad_s: float, quant_rad: float) -> FinActuators:
    """Rings at ``angle0_rad`` (2,), rad, commanded there, with servo lag ``tau_s`` (s), slew limit
    ``rate_max_rad_s`` (rad/s, both rings) and encoder quantum ``quant_rad`` (rad; 0: exact)."""
    a = np.asarray(angle0_rad, dtype=float).reshape(2).copy()
    return FinActuators(
        params=ServoParams(table=table, servo=np.array([tau_s, rate_max_rad_s, rate_max_rad_s, quant_rad], dtype=float)),
        state=RingState(angle_rad=a, measured_rad=a.copy(), alpha_beta_mid_rad=np.full((2, 2), np.nan)),
        cmd_rad=a.copy())
