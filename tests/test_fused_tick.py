"""The in-process sensor tick (drogue_hil/fused_tick.py) and the controller's tick on its latch
(flight_controller/runner.py, FixedLatchTick) equal the sample path bit for bit.

The sample path is the definition: each sensor sample built by the suite, passed through
``link.messages.quantize`` and latched by ``MeasurementLatch.add``; the law ticked with
``FixedLaw.step`` on the latch's snapshot. Over random drogue motion (rich in gimbal-lock pitch,
half-millimetre baselines, signed zeros) and sensor configurations (defaults, ideal, correlated
DGPS error, a latency that is no multiple of the grid, sensors off, long stops, a controller clock
lagging by more than ``MAX_AHEAD_NS``), the fused tick leaves the same latch, float bits and
counters included, and refuses what the sample path refuses with the same error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.fused_tick import FusedSensors
from drogue_hil.simulation import load_gains
from flight_controller.law import FixedLaw
from flight_controller.measurements import ArrayLatch, MeasurementLatch
from flight_controller.runner import FixedLatchTick, LatchedCommand
from link.messages import quantize
from plant.sensors import DgpsParams, ImuParams, SensorParams, SensorSuite, SensorTruth

G = 9.80665
CHUNK = 2_500_000  # ns between rows of motion


def random_motion(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 13) rows of drogue motion: p (m), a (m/s^2), unit q, w (rad/s), with edge values."""
    m = np.empty((n, 13))
    m[:, 0:3] = rng.normal(0.0, 5.0, (n, 3)) + np.array([-20.0, 0.0, 8.0])
    half_mm = rng.random(n) < 0.3  # baselines on half millimetres, where rounding ties
    m[half_mm, 1] = (rng.integers(-5000, 5000, half_mm.sum()) + 0.5) / 1000.0
    m[rng.random(n) < 0.1, 2] = -1e-4  # rounds to a whole mm of -0.0 (ideal sensors: no error added)
    m[:, 3:6] = rng.normal(0.0, 3.0, (n, 3))
    q = rng.normal(size=(n, 4))
    gimbal = rng.random(n) < 0.2  # pitch of +-90 deg: the clamp of the Euler pitch
    q[gimbal] = np.array([1.0, 0.0, 1.0, 0.0]) * np.where(rng.random((gimbal.sum(), 1)) < 0.5, 1.0, -1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m[:, 6:10] = q
    m[:, 10:13] = rng.normal(0.0, 0.5, (n, 3))
    m[rng.random(n) < 0.1, 10] = -0.0
    return m


def latch_bits(latch) -> tuple:
    return latch.ints.tobytes(), latch.y.tobytes()


def drive(params: SensorParams, *, stops: int = 300, span: int = 4, lag_ticks: int = 0, seed: int = 3):
    """Run the fused tick and the sample path side by side on the same motion; compare after
    every stop. ``span``: rows per stop (the stop itself the last); ``lag_ticks``: how many stops
    the controller clock (the latch's now_ns) trails behind."""
    rng = np.random.default_rng(seed)
    fused_suite, sample_suite = SensorSuite(params, 11, step_ns=CHUNK), SensorSuite(params, 11, step_ns=CHUNK)
    fused_latch, sample_latch, dict_latch = ArrayLatch(), ArrayLatch(), MeasurementLatch()
    here = [np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)]
    fused = FusedSensors(fused_suite, fused_latch, span * CHUNK, here, G)
    t, ticks = 0, [0]
    for _ in range(stops):
        motion = random_motion(rng, span)
        rows, last = motion[:-1], motion[-1]
        for v, (a, b) in zip(here, ((0, 3), (3, 6), (6, 10), (10, 13))):
            v[:] = last[a:b]  # the plant's views, written in place
        now = t + span * CHUNK
        fused(t + CHUNK, CHUNK, rows, now)
        for i, m in enumerate(motion):
            truth = SensorTruth(m[0:3], m[3:6], m[6:10], m[10:13], G)
            for sample in sample_suite.step(t + (i + 1) * CHUNK, truth):
                sample_latch.add(quantize(sample))
                dict_latch.add(quantize(sample))
        t = now
        ticks.append(t)
        for latch in (fused_latch, sample_latch, dict_latch):
            latch.now_ns = ticks[max(len(ticks) - 1 - lag_ticks, 0)]
        assert latch_bits(fused_latch) == latch_bits(sample_latch), f"latch differs after the stop at {t} ns"
        assert sample_latch.latest == dict_latch.latest
        assert sample_latch.rejected_future == dict_latch.rejected_future
    return fused_latch


CASES = {
    "defaults": (SensorParams(), {}),
    "ideal": (SensorParams.ideal(), {}),
    "correlated_dgps": (SensorParams(dgps=DgpsParams(correlation_time_s=0.3, sigma_m=0.5)), {}),
    "latency_off_grid": (SensorParams(dgps=DgpsParams(latency_s=0.0075, rate_hz=40.0)), {"span": 3}),
    "imu_off": (SensorParams(imu=ImuParams(enabled=False)), {}),
    "dgps_off": (SensorParams(dgps=DgpsParams(enabled=False)), {}),
    "long_stops": (SensorParams(), {"span": 300, "stops": 30}),  # more normals a call than a block holds
    "clock_lagging": (SensorParams(), {"span": 40, "stops": 60, "lag_ticks": 1}),  # 100 ms stops: some rejected
}


@pytest.mark.parametrize("name", CASES)
def test_fused_tick_latches_what_the_sample_path_latches(name):
    params, kw = CASES[name]
    latch = drive(params, **kw)
    assert latch.present.any()
    if name == "clock_lagging":
        assert latch.rejected_future > 0


def test_an_implausible_truth_raises_what_the_sample_path_raises():
    here = [np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)]
    fused = FusedSensors(SensorSuite(SensorParams(), 1, step_ns=CHUNK), ArrayLatch(), 4 * CHUNK, here, G)
    rows = random_motion(np.random.default_rng(0), 3)
    rows[1, 7] = math.nan
    with pytest.raises(ValueError) as sample_error:
        SensorTruth(rows[1, 0:3], rows[1, 3:6], rows[1, 6:10], rows[1, 10:13], G)
    with pytest.raises(ValueError) as fused_error:
        fused(CHUNK, CHUNK, rows, 4 * CHUNK)
    assert str(fused_error.value) == str(sample_error.value)


def test_a_baseline_beyond_the_wire_raises_what_quantize_raises():
    params = SensorParams(dgps=DgpsParams(latency_s=0.0))
    here = [np.array([3e6, 0.0, 0.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)]
    fused = FusedSensors(SensorSuite(params, 1, step_ns=CHUNK), ArrayLatch(), CHUNK, here, G)
    sample = SensorSuite(params, 1, step_ns=CHUNK).step(0, SensorTruth(*here, G))
    dgps = [s for s in sample if type(s).__name__ == "DgpsSample"]
    with pytest.raises(ValueError) as sample_error:
        quantize(dgps[0])
    with pytest.raises(ValueError) as fused_error:
        fused(0, CHUNK, np.zeros((0, 13)), 0)
    assert str(fused_error.value) == str(sample_error.value)


@pytest.fixture(scope="module")
def gains():
    return load_gains(load_config(CONFIG_DIR / "scenarios" / "combined.toml"))


def test_fixed_tick_on_the_latch_equals_the_law_step(gains):
    """Random latch contents (groups absent, stamps old, fresh, ahead of the tick, values out of
    range or not finite) and random tick times: the same command, estimate and verdicts."""
    rng = np.random.default_rng(5)
    law_a, law_b = FixedLaw.from_gains(gains), FixedLaw.from_gains(gains)
    latch = ArrayLatch()
    fast = FixedLatchTick.for_law(law_a, latch)
    assert fast is not None
    now, seen = 0, set()
    for _ in range(3000):
        now += int(rng.choice([0, 1, 10_000_000, 10_000_000, 10_000_000, 300_000_000]))
        for g in range(3):
            if rng.random() < 0.4:
                latch.present[g] = 1
                latch.stamps[g] = now - int(rng.choice([0, 5_000_000, 20_000_000, 2_000_000_000, -3_000_000]))
                latch.y[2 * g:2 * g + 2] = rng.normal(0.0, rng.choice([0.01, 0.1, 10.0]), 2)
                if rng.random() < 0.05:
                    latch.y[2 * g + int(rng.integers(2))] = rng.choice([math.nan, math.inf, -0.0])
            elif rng.random() < 0.05:
                latch.present[g] = 0
        a, b = fast(now), law_b.step(now, latch.snapshot())
        assert isinstance(a, LatchedCommand)
        assert a.t_ns == b.t_ns and a.mode is b.mode and (a.used, a.stale, a.rejected) == (b.used, b.stale, b.rejected)
        assert a.u_bam.tobytes() == b.u_bam.tobytes()
        assert a.u_rad.tobytes() == b.u_rad.tobytes() and a.u_rad_list == b.u_rad.tolist()
        assert a.x_hat.tobytes() == b.x_hat.tobytes()
        seen.add((a.mode.name, bool(a.rejected)))
    assert {m for m, _ in seen} >= {"NORMAL", "DEGRADED", "FAILSAFE"} and (True in {r for _, r in seen})


def test_fixed_tick_only_for_the_fixed_law(gains):
    from flight_controller.law import FloatLaw

    assert FixedLatchTick.for_law(FloatLaw(gains), ArrayLatch()) is None
    assert FixedLatchTick.for_law(None, ArrayLatch()) is None
