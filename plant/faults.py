"""Injected faults (ArduPilot-SITL style): what goes wrong, from when, for how long, how badly.

A :class:`FaultPlan` holds one :class:`Window` per configured fault, in integer sim-time ns on
the plant's step grid, and the fault's size. The plant side applies it; every time mode drives the
same plant side in sim time, so ``simulate``, lockstep and realtime apply the very same faults:

* sensor faults (IMU bias step, gyro noise burst, DGPS dropout and jump) act on the samples whose
  measurement instant lies in the window (:class:`plant.sensors.SensorSuite`);
* servo faults (a ring stuck or slowed, extra lag on both) set the servo parameters the stepping
  kernel reads, for the steps that start in the window (:meth:`FaultPlan.servo_params`);
* a controller pause is silence on the command link: commands entering the link in the window
  never arrive (in a realtime ``drogue-hil run`` the launcher stops the controller process instead).

A window is ``[start_ns, end_ns)``, both rounded up to a step; a fault asked for lasts at least one step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RINGS = ("forward", "aft")  #: fin rings, in the order of the servo arrays


@dataclass(frozen=True)
class Window:
    """When a fault acts: ``start_ns <= t < end_ns``, sim time, ns."""

    name: str
    start_ns: int
    end_ns: int

    def active(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns < self.end_ns


def window(name: str, start_s: float, duration_s: float, step_ns: int) -> Window | None:
    """The window of a fault starting at ``start_s`` for ``duration_s`` (s; 0: None, no fault),
    its ends rounded up to the step grid of ``step_ns``."""
    if not duration_s > 0.0:
        return None
    start = -(-round(start_s * 1e9) // step_ns) * step_ns
    end = -(-round((start_s + duration_s) * 1e9) // step_ns) * step_ns
    return Window(name, start, max(end, start + step_ns))


def _zeros(n: int):
    return field(default_factory=lambda: np.zeros(n))


@dataclass(frozen=True, eq=False)
class FaultPlan:
    """The faults of one run. A fault whose window is None is off.

    Attributes
    ----------
    imu_bias, imu_bias_B : Window, ndarray (6,)
        IMU bias step: accelerometer (m/s^2) then gyro (rad/s) bias added, body axes.
    gyro_noise, gyro_noise_radps : Window, float
        Gyro noise burst: extra white noise, rms per axis and sample, rad/s.
    dgps_dropout : Window
        No DGPS sample is delivered from the instants in it.
    dgps_jump, dgps_jump_T_m : Window, ndarray (3,)
        DGPS jump: offset added to the measured baseline, tanker axes, m.
    fin_stuck, fin_stuck_ring : Window, int
        The ring (0 forward, 1 aft) holds its angle.
    fin_slow, fin_slow_ring, fin_slow_factor : Window, int, float
        The ring's slew limit times the factor, in (0, 1].
    servo_lag, servo_lag_s : Window, float
        Both servos' first-order time constant plus this, s.
    controller_pause : Window
        No command from the controller arrives.
    """

    imu_bias: Window | None = None
    imu_bias_B: np.ndarray = _zeros(6)
    gyro_noise: Window | None = None
    gyro_noise_radps: float = 0.0
    dgps_dropout: Window | None = None
    dgps_jump: Window | None = None
    dgps_jump_T_m: np.ndarray = _zeros(3)
    fin_stuck: Window | None = None
    fin_stuck_ring: int = 0
    fin_slow: Window | None = None
    fin_slow_ring: int = 0
    fin_slow_factor: float = 1.0
    servo_lag: Window | None = None
    servo_lag_s: float = 0.0
    controller_pause: Window | None = None

    def __post_init__(self):
        for ring in (self.fin_stuck_ring, self.fin_slow_ring):
            if ring not in (0, 1):
                raise ValueError(f"FaultPlan: a ring is 0 (forward) or 1 (aft), got {ring!r}")
        if not 0.0 < self.fin_slow_factor <= 1.0:
            raise ValueError(f"FaultPlan.fin_slow_factor must be in (0, 1], got {self.fin_slow_factor!r}")
        for name in ("gyro_noise_radps", "servo_lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"FaultPlan.{name} must be finite and >= 0, got {v!r}")

    @property
    def windows(self) -> tuple[Window, ...]:
        """The faults that are on, by start time."""
        ws = (self.imu_bias, self.gyro_noise, self.dgps_dropout, self.dgps_jump, self.fin_stuck, self.fin_slow,
              self.servo_lag, self.controller_pause)
        return tuple(sorted((w for w in ws if w is not None), key=lambda w: (w.start_ns, w.name)))

    @property
    def affects_sensors(self) -> bool:
        return any(w is not None for w in (self.imu_bias, self.gyro_noise, self.dgps_dropout, self.dgps_jump))

    def servo_params(self, t_ns: int, tau_s: float, rate_max_rad_s: float) -> tuple[float, float, float]:
        """(tau_s, forward rate limit, aft rate limit) of the servos for a step starting at ``t_ns``,
        from the nominal ones (s, rad/s); with no servo fault active, exactly the nominal values."""
        tau, rates = tau_s, [rate_max_rad_s, rate_max_rad_s]
        if self.servo_lag is not None and self.servo_lag.active(t_ns):
            tau = tau_s + self.servo_lag_s
        if self.fin_slow is not None and self.fin_slow.active(t_ns):
            rates[self.fin_slow_ring] = rate_max_rad_s * self.fin_slow_factor
        if self.fin_stuck is not None and self.fin_stuck.active(t_ns):
            rates[self.fin_stuck_ring] = 0.0
        return tau, rates[0], rates[1]

    def silent(self, t_ns: int) -> bool:
        """True when a command entering the link at ``t_ns`` is lost to a controller pause."""
        return self.controller_pause is not None and self.controller_pause.active(t_ns)


class ImuFault:
    """The IMU's share of a plan: the offset each sample gets before its ADC (bias step, noise burst).

    The burst draws from a stream of its own (``rng``), so the sensor's own noise is that of a run
    without it.
    """

    def __init__(self, plan: FaultPlan, rng: np.random.Generator):
        self.plan = plan
        self.rng = rng
        self.extra = np.zeros(6)

    def offset(self, t_ns: int) -> np.ndarray:
        """The offset (6,) of the sample at ``t_ns``: accelerometer m/s^2, gyro rad/s (a buffer, reused)."""
        p, x = self.plan, self.extra
        x[:] = 0.0
        if p.imu_bias is not None and p.imu_bias.active(t_ns):
            x += p.imu_bias_B
        if p.gyro_noise is not None and p.gyro_noise.active(t_ns):
            x[3:] += p.gyro_noise_radps * self.rng.standard_normal(3)
        return x
