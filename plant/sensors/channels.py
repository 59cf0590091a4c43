"""One emulator per sensor: its schedule, its random stream and its state between samples.

A channel samples at the integer multiples of its period (fixed phase on the bench clock) and
tags each sample with the time it becomes available (measurement instant + latency).
"""

from __future__ import annotations

import math

import numpy as np

from link.samples import AttitudeSample, DgpsSample, ImuSample, from_normal

from . import kernels as k
from .params import DEG, G0_MPS2, AhrsParams, DgpsParams, ImuParams

_BLOCK = 256  # samples of standard normals drawn at a time (the sequence does not depend on it)


class _Normals:
    """Standard normals of one sensor, drawn in blocks of ``_BLOCK`` rows of ``width``."""

    def __init__(self, rng: np.random.Generator, width: int):
        self.rng = rng
        self.z = np.empty((_BLOCK, width))
        self.row = _BLOCK

    def next_row(self) -> int:
        if self.row == _BLOCK:
            self.rng.standard_normal(out=self.z)
            self.row = 0
        self.row += 1
        return self.row - 1


class Channel:
    """Schedule shared by the sensors: sample instants ``n * period_ns``, delivery ``latency_ns`` later.

    :meth:`measure` builds its sample with :func:`link.samples.from_normal`: its values are normal
    by construction (an int instant on the schedule, ``tolist()`` of a float64 output, parameters
    checked and converted by :mod:`.params`), so the sample's own checks could not change them.
    """

    sample_type: type
    latency_ns: int = 0

    def __init__(self, period_ns: int, t0_ns: int):
        self.period_ns = period_ns
        self.next_ns = -(-t0_ns // period_ns) * period_ns  # first instant at or after t0

    def measure(self, t_ns: int, truth):  # pragma: no cover - interface
        raise NotImplementedError

    def warm(self, truth) -> None:  # pragma: no cover - interface
        """Run the measurement kernel once on scratch copies of the channel's state: loads (or
        compiles) it now, not at the first sample of a realtime loop. Changes nothing."""
        raise NotImplementedError


class ImuChannel(Channel):
    """Specific force and body rates with white noise, turn-on bias, bias walk, LSB and saturation."""

    sample_type = ImuSample

    def __init__(self, p: ImuParams, rng: np.random.Generator, t0_ns: int):
        super().__init__(p.period_ns, t0_ns)
        dt_s = p.period_ns * 1e-9
        ug, rate = 1e-6 * G0_MPS2, 1.0 / dt_s
        # the turn-on bias comes first off the stream, then the per-sample blocks
        self.bias = rng.standard_normal(6) * np.repeat([p.accel_bias_sigma_mg * 1e-3 * G0_MPS2,
                                                        p.gyro_bias_sigma_dps * DEG], 3)
        self.cfg = np.zeros(8)
        self.cfg[k.ACC_SIGMA] = p.accel_noise_ug_per_rthz * ug * math.sqrt(rate)
        self.cfg[k.GYR_SIGMA] = p.gyro_noise_dps_per_rthz * DEG * math.sqrt(rate)
        self.cfg[k.ACC_WALK] = p.accel_bias_walk_ug_per_rts * ug * math.sqrt(dt_s)
        self.cfg[k.GYR_WALK] = p.gyro_bias_walk_dps_per_rts * DEG * math.sqrt(dt_s)
        self.cfg[k.ACC_LSB] = p.accel_lsb_mps2
        self.cfg[k.GYR_LSB] = p.gyro_lsb_radps
        self.cfg[k.ACC_LIMIT] = k.saturation_limit(p.accel_range_g * G0_MPS2, p.accel_lsb_mps2)
        self.cfg[k.GYR_LIMIT] = k.saturation_limit(p.gyro_range_dps * DEG, p.gyro_lsb_radps)
        self.noise = _Normals(rng, k.IMU_NORMALS)
        self.out = np.empty(6)
        self.no_extra = np.zeros(6)
        self.fault = None  #: an injected fault (plant.faults.ImuFault), set by the suite

    def measure(self, t_ns: int, truth) -> ImuSample:
        extra = self.no_extra if self.fault is None else self.fault.offset(t_ns)
        k.imu_measure(truth.q_TD, truth.omega_D, truth.a_TD_T, truth.g_mps2, self.noise.z, self.noise.next_row(),
                      self.cfg, self.bias, extra, self.out)
        v = tuple(self.out.tolist())
        return from_normal(ImuSample, t_ns=t_ns, f_D=v[:3], omega_D=v[3:])

    def warm(self, truth) -> None:
        k.imu_measure(truth.q_TD, truth.omega_D, truth.a_TD_T, truth.g_mps2, self.noise.z.copy(), 0, self.cfg,
                      self.bias.copy(), self.no_extra, np.empty(6))


class AhrsChannel(Channel):
    """Attitude perturbed by a small random rotation, rates with white noise."""

    sample_type = AttitudeSample

    def __init__(self, p: AhrsParams, rng: np.random.Generator, t0_ns: int):
        super().__init__(p.period_ns, t0_ns)
        self.cfg = np.array([p.attitude_sigma_deg * DEG,
                             p.rate_noise_dps_per_rthz * DEG * math.sqrt(1e9 / p.period_ns)])
        self.noise = _Normals(rng, k.AHRS_NORMALS)
        self.out = np.empty(7)

    def measure(self, t_ns: int, truth) -> AttitudeSample:
        k.ahrs_measure(truth.q_TD, truth.omega_D, self.noise.z, self.noise.next_row(), self.cfg, self.out)
        v = tuple(self.out.tolist())
        return from_normal(AttitudeSample, t_ns=t_ns, q_TD=v[:4], omega_D=v[4:])

    def warm(self, truth) -> None:
        k.ahrs_measure(truth.q_TD, truth.omega_D, self.noise.z.copy(), 0, self.cfg, np.empty(7))


class DgpsChannel(Channel):
    """Baseline tanker antenna -> drogue with Gauss-Markov (or white) error, delivered late."""

    sample_type = DgpsSample

    def __init__(self, p: DgpsParams, rng: np.random.Generator, t0_ns: int):
        super().__init__(p.period_ns, t0_ns)
        self.latency_ns = p.latency_ns
        self.p_TA_T = np.array(p.p_TA_T_m, dtype=float)
        dt_s = p.period_ns * 1e-9
        phi = math.exp(-dt_s / p.correlation_time_s) if p.correlation_time_s > 0 else 0.0
        self.cfg = np.array([phi, p.sigma_m * math.sqrt(1.0 - phi * phi)])
        # start in the stationary distribution, so the error statistics do not depend on time
        self.err = rng.standard_normal(3) * p.sigma_m
        self.noise = _Normals(rng, k.DGPS_NORMALS)
        self.accuracy_m = float(p.sigma_m)
        self.nsats = int(p.nsats)
        self.out = np.empty(3)
        self.fault = None  #: injected faults (plant.faults.FaultPlan), set by the suite

    def measure(self, t_ns: int, truth) -> DgpsSample | None:
        """The sample at ``t_ns``; None in an injected dropout (measured all the same, so the error
        process and the noise stream go on as without it)."""
        k.dgps_measure(truth.p_TD_T, self.p_TA_T, self.noise.z, self.noise.next_row(), self.cfg, self.err, self.out)
        f = self.fault
        if f is not None:
            if f.dgps_dropout is not None and f.dgps_dropout.active(t_ns):
                return None
            if f.dgps_jump is not None and f.dgps_jump.active(t_ns):
                self.out += f.dgps_jump_T_m
        return from_normal(DgpsSample, t_ns=t_ns, p_TD_T=tuple(self.out.tolist()), accuracy_m=self.accuracy_m,
                           nsats=self.nsats)

    def warm(self, truth) -> None:
        k.dgps_measure(truth.p_TD_T, self.p_TA_T, self.noise.z.copy(), 0, self.cfg, self.err.copy(), np.empty(3))
