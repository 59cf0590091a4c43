"""Fin servo model: first-order lag on the circle, rate limit, quantized encoder.

The rings turn continuously (paper section 3.4: no angle saturation, rate limit 400 deg/s). Per
step of length dt, for each of the two shafts:

    e      = wrap_pi(cmd - angle)                   short way round, in [-pi, pi)
    step   = e (1 - exp(-dt / tau))                 exact zero-order-hold step of the lag 1/(tau s + 1)
    step   = clip(step, -rate_max dt, rate_max dt)  symmetric rate limit
    angle' = wrap_2pi(angle + step)                 in [0, 2 pi)
    meas   = wrap_2pi(q round(angle' / q))          encoder reading, q = 2 pi / 2^bits

The encoder rounds to the nearest count (a half-count offset calibrated out), so the reading is
within q/2 of the true angle on the circle. tau = 0 gives a pure rate limiter; q = 0 an ideal
encoder. A command exactly opposite the shaft (|e| = pi) turns it the negative way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import kernel

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ServoParams:
    """Fin servo parameters.

    Attributes
    ----------
    tau_s : first-order lag time constant, s (>= 0; 0 = no lag).
    rate_max_deg_s : symmetric rate limit, deg/s (> 0; paper: 400).
    encoder_bits : encoder resolution, bits per turn (1..32).
    """

    tau_s: float = 0.02
    rate_max_deg_s: float = 400.0
    encoder_bits: int = 12

    def __post_init__(self):
        for name in ("tau_s", "rate_max_deg_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"ServoParams.{name}: expected a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.tau_s < 0.0:
            raise ValueError(f"ServoParams.tau_s must be >= 0 s, got {self.tau_s}")
        if self.rate_max_deg_s <= 0.0:
            raise ValueError(f"ServoParams.rate_max_deg_s must be > 0, got {self.rate_max_deg_s}")
        bits = self.encoder_bits
        if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 32:
            raise ValueError(f"ServoParams.encoder_bits must be an integer in 1..32, got {bits!r}")

    @property
    def rate_max_rad_s(self) -> float:
        return math.radians(self.rate_max_deg_s)

    @property
    def quant_rad(self) -> float:
        """Encoder quantum 2 pi / 2^bits, rad."""
        return _TWO_PI / 2 ** self.encoder_bits


@kernel
def _wrap_2pi(x):
    y = x - _TWO_PI * math.floor(x / _TWO_PI)
    if y >= _TWO_PI:  # x a hair below a multiple of 2 pi
        y -= _TWO_PI
    return y


@kernel
def servo_step(angle_rad, cmd_rad, dt_s, tau_s, rate_max_rad_s, quant_rad, out_angle, out_measured):
    """Advance both shafts by one step (module docstring).

    Parameters
    ----------
    angle_rad : (2,) shaft angles, rad. cmd_rad : (2,) commanded angles, rad (any real value).
    dt_s : step, s. tau_s : lag time constant, s (<= 0: none). rate_max_rad_s : rate limit, rad/s.
    quant_rad : encoder quantum, rad (<= 0: exact reading).
    out_angle : (2,) new shaft angles in [0, 2 pi), rad (may alias ``angle_rad``).
    out_measured : (2,) encoder readings in [0, 2 pi), rad.
    """
    servo_step_rings(angle_rad, cmd_rad, dt_s, tau_s, rate_max_rad_s, rate_max_rad_s, quant_rad,
                     out_angle, out_measured)


@kernel
def servo_step_rings(angle_rad, cmd_rad, dt_s, tau_s, rate_fwd_rad_s, rate_aft_rad_s, quant_rad, out_angle,
                     out_measured):
    """:func:`servo_step` with a rate limit of each shaft's own, rad/s (>= 0; 0 holds the shaft where
    it is: an injected stuck ring, :mod:`plant.faults`)."""
    gain = 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt_s / tau_s)
    for i in range(2):
        max_step = (rate_fwd_rad_s if i == 0 else rate_aft_rad_s) * dt_s
        e = _wrap_2pi(cmd_rad[i] - angle_rad[i] + math.pi) - math.pi
        step = e * gain
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        a = _wrap_2pi(angle_rad[i] + step)
        out_angle[i] = a
        out_measured[i] = _wrap_2pi(quant_rad * math.floor(a / quant_rad + 0.5)) if quant_rad > 0.0 else a


def servo_step_checked(params: ServoParams, angle_rad, cmd_rad, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Checked wrapper of :func:`servo_step`: returns (new angles, encoder readings), (2,) rad."""
    angle = np.ascontiguousarray(angle_rad, dtype=np.float64)
    cmd = np.ascontiguousarray(cmd_rad, dtype=np.float64)
    for label, a in (("angle_rad", angle), ("cmd_rad", cmd)):
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"servo: {label} must be 2 finite angles (forward, aft), got {a!r}")
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"servo: dt_s must be a positive finite step, got {dt_s!r}")
    out_angle, out_meas = np.empty(2), np.empty(2)
    servo_step(angle, cmd, float(dt_s), params.tau_s, params.rate_max_rad_s, params.quant_rad,
               out_angle, out_meas)
    return out_angle, out_meas
