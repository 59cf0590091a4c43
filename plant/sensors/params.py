"""Sensor parameters, declared PX4-style: one field per parameter with unit, default, bounds, doc.

Each field is declared with :func:`drogue_hil.schema.param`, the project's one parameter mechanism,
so a ``[sensors]`` table is built straight into :class:`SensorParams`, values are checked on
construction whoever constructs them (:func:`drogue_hil.schema.check_fields`), and
:func:`drogue_hil.schema.parameter_table` lists them.

Units are the ones datasheets quote (ug/sqrt(Hz), deg/s, g), named in the field; the emulators
convert them to SI once. Conventions shared by all sensors:

* a noise *density* ``d`` sampled at ``rate_hz`` gives white noise of 1-sigma ``d * sqrt(rate_hz)``
  per sample (the band-limited white noise of a sensor whose anti-alias filter passes Nyquist);
* a bias *random walk* ``q`` (per sqrt(s)) grows the bias by ``q * sqrt(1 / rate_hz)`` per sample;
* ``*_lsb_*`` = 0 means unquantized and ``*_range_*`` = 0 means no saturation;
* ``rate_hz`` must give a whole number of nanoseconds per period (sample instants are integer
  multiples of the period on the bench clock).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from drogue_hil.schema import check_fields, param, section

G0_MPS2 = 9.80665  #: standard gravity, for the g and ug units of the datasheet parameters
DEG = math.pi / 180.0


def _period_ns(obj, name: str = "rate_hz") -> int:
    rate = getattr(obj, name)
    period = 1e9 / rate
    if abs(period - round(period)) > 1e-6:
        raise ValueError(
            f"{type(obj).__name__}.{name} = {rate!r} Hz gives a period of {period:.3f} ns: choose a rate "
            f"whose period is a whole number of nanoseconds (1e9 / rate_hz integral)")
    return int(round(period))


def _check_adc(obj, lsb: str, rng: str, scale: float, lsb_unit: str, rng_unit: str) -> None:
    q, r = getattr(obj, lsb), getattr(obj, rng)
    if q > 0 and 0 < r * scale < q:
        raise ValueError(f"{type(obj).__name__}.{rng} = {r!r} {rng_unit} is smaller than one LSB "
                         f"({lsb} = {q!r} {lsb_unit})")


@dataclass(frozen=True)
class ImuParams:
    """Strapdown IMU at the drogue CG, aligned with the drogue body axes (specific force, rates)."""

    enabled: bool = param(True, doc="emulate this sensor")
    rate_hz: float = param(200.0, unit="Hz", min=1.0, max=100_000.0, doc="sample rate")
    accel_noise_ug_per_rthz: float = param(100.0, unit="ug/sqrt(Hz)", min=0.0, max=1e5,
                                           doc="accelerometer white-noise density")
    accel_bias_sigma_mg: float = param(2.0, unit="mg", min=0.0, max=1000.0,
                                       doc="1-sigma per axis of the turn-on bias, drawn once per run")
    accel_bias_walk_ug_per_rts: float = param(0.0, unit="ug/sqrt(s)", min=0.0, max=1e5,
                                              doc="accelerometer bias random walk (0: constant bias)")
    accel_lsb_mps2: float = param(0.001, unit="m/s^2", min=0.0, max=1.0,
                                  doc="accelerometer resolution (0: unquantized)")
    accel_range_g: float = param(16.0, unit="g", min=0.0, max=1000.0,
                                 doc="accelerometer full scale +-range (0: no saturation)")
    gyro_noise_dps_per_rthz: float = param(0.005, unit="deg/s/sqrt(Hz)", min=0.0, max=10.0,
                                           doc="gyro white-noise density")
    gyro_bias_sigma_dps: float = param(0.1, unit="deg/s", min=0.0, max=100.0,
                                       doc="1-sigma per axis of the turn-on gyro bias, drawn once per run")
    gyro_bias_walk_dps_per_rts: float = param(0.0, unit="deg/s/sqrt(s)", min=0.0, max=10.0,
                                              doc="gyro bias random walk (0: constant bias)")
    gyro_lsb_radps: float = param(1e-5, unit="rad/s", min=0.0, max=1.0,
                                  doc="gyro resolution (0: unquantized)")
    gyro_range_dps: float = param(2000.0, unit="deg/s", min=0.0, max=1e5,
                                  doc="gyro full scale +-range (0: no saturation)")

    def __post_init__(self):
        check_fields(self)
        _period_ns(self)
        _check_adc(self, "accel_lsb_mps2", "accel_range_g", G0_MPS2, "m/s^2", "g")
        _check_adc(self, "gyro_lsb_radps", "gyro_range_dps", DEG, "rad/s", "deg/s")

    @property
    def period_ns(self) -> int:
        """Sample period, ns."""
        return _period_ns(self)


@dataclass(frozen=True)
class AhrsParams:
    """AHRS output: attitude and bias-compensated body rates."""

    enabled: bool = param(True, doc="emulate this sensor")
    rate_hz: float = param(100.0, unit="Hz", min=1.0, max=100_000.0, doc="output rate")
    attitude_sigma_deg: float = param(0.1, unit="deg", min=0.0, max=10.0,
                                      doc="1-sigma per body axis of the white attitude-error rotation")
    rate_noise_dps_per_rthz: float = param(0.005, unit="deg/s/sqrt(Hz)", min=0.0, max=10.0,
                                           doc="white-noise density of the rates")

    def __post_init__(self):
        check_fields(self)
        _period_ns(self)

    @property
    def period_ns(self) -> int:
        """Output period, ns."""
        return _period_ns(self)


@dataclass(frozen=True)
class DgpsParams:
    """Differential GPS (RTK) baseline from the tanker reference point to the drogue."""

    enabled: bool = param(True, doc="emulate this sensor")
    rate_hz: float = param(20.0, unit="Hz", min=1.0, max=1000.0, doc="solution rate")
    sigma_m: float = param(0.02, unit="m", min=0.0, max=10.0,
                           doc="1-sigma per axis of the (stationary) position error")
    correlation_time_s: float = param(0.0, unit="s", min=0.0, max=3600.0,
                                      doc="time constant of the first-order Gauss-Markov error (0: white)")
    latency_s: float = param(0.05, unit="s", min=0.0, max=10.0,
                             doc="delay from the measurement instant to delivery")
    p_TA_T_m: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m", min=-1000.0, max=1000.0,
                                                 doc="tanker antenna (baseline origin) relative to the tanker CG, tanker axes")
    nsats: int = param(12, unit="", min=0, max=255, doc="satellites reported in the solution")

    def __post_init__(self):
        check_fields(self)
        _period_ns(self)

    @property
    def period_ns(self) -> int:
        """Solution period, ns."""
        return _period_ns(self)

    @property
    def latency_ns(self) -> int:
        """Delivery latency, ns."""
        return int(round(self.latency_s * 1e9))


@dataclass(frozen=True)
class SensorParams:
    """The drogue's sensor suite."""

    imu: ImuParams = section(ImuParams)
    ahrs: AhrsParams = section(AhrsParams)
    dgps: DgpsParams = section(DgpsParams)

    def __post_init__(self):
        check_fields(self)

    @classmethod
    def ideal(cls, like: SensorParams | None = None) -> SensorParams:
        """Perfect sensors (the paper's assumption): no noise, bias, quantization, saturation or latency.

        Rates, enabled flags and the antenna position are those of ``like`` (default: the defaults).
        """
        like = cls() if like is None else like
        return cls(
            imu=dataclasses.replace(
                like.imu, accel_noise_ug_per_rthz=0.0, accel_bias_sigma_mg=0.0, accel_bias_walk_ug_per_rts=0.0,
                accel_lsb_mps2=0.0, accel_range_g=0.0, gyro_noise_dps_per_rthz=0.0, gyro_bias_sigma_dps=0.0,
                gyro_bias_walk_dps_per_rts=0.0, gyro_lsb_radps=0.0, gyro_range_dps=0.0),
            ahrs=dataclasses.replace(like.ahrs, attitude_sigma_deg=0.0, rate_noise_dps_per_rthz=0.0),
            dgps=dataclasses.replace(like.dgps, sigma_m=0.0, latency_s=0.0),
        )
