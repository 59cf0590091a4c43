"""Sensor emulation: physics of the specific force, schedules, noise statistics, determinism, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from link.samples import AttitudeSample, DgpsSample, ImuSample
from plant.drogue import quat_from_euler
from plant.sensors import (
    AhrsParams, DgpsParams, ImuParams, SensorParams, SensorSuite, SensorTruth, specific_force,
)

G0 = 9.80665
DEG = math.pi / 180
MS = 1_000_000
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
P_REL = 1e-6  # two-sided probability of a chi-square bound failing by chance (fixed seeds: never flaky)


def truth(q=LEVEL, a=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), p=(-20.0, 1.0, 8.0), g=G0) -> SensorTruth:
    return SensorTruth(p_TD_T=p, a_TD_T=a, q_TD=q, omega_D=w, g_mps2=g)


def suite(params=None, seed=7, **kw) -> SensorSuite:
    return SensorSuite(SensorParams() if params is None else params, seed, **kw)


def only(kind, samples):
    return [s for s in samples if isinstance(s, kind)]


def run(s: SensorSuite, tr: SensorTruth, t_end_ns: int, dt_ns: int = MS):
    """Step every dt_ns over [0, t_end_ns); (delivery step, sample) pairs in delivery order."""
    out = []
    for t in range(0, t_end_ns, dt_ns):
        out += [(t, x) for x in s.step(t, tr)]
    return out


def collect(s: SensorSuite, tr: SensorTruth, kind, n: int):
    """The first n samples of one kind, stepping only at the suite's due times."""
    got = []
    while len(got) < n:
        got += only(kind, s.step(s.next_due_ns, tr))
    return got[:n]


def no_quant(**imu):
    """Default sensors without IMU quantization (its uniform error would bias the noise checks)."""
    return SensorParams(imu=ImuParams(accel_lsb_mps2=0.0, gyro_lsb_radps=0.0, **imu))


def alone(**section):
    """Only the given sensor(s) enabled, e.g. alone(dgps=DgpsParams(...)): long runs stay cheap."""
    off = dict(imu=ImuParams(enabled=False), ahrs=AhrsParams(enabled=False), dgps=DgpsParams(enabled=False))
    return SensorParams(**{**off, **section})


def assert_sigma(err: np.ndarray, sigma: float):
    """Each column's sample variance agrees with sigma^2 (chi-square, N - 1 dof) and std within 5 %."""
    n = err.shape[0]
    lo, hi = chi2.ppf(P_REL / 2, n - 1), chi2.ppf(1 - P_REL / 2, n - 1)
    for axis, col in enumerate(err.T):
        stat = (n - 1) * col.var(ddof=1) / sigma**2
        assert lo < stat < hi, f"axis {axis}: std {col.std(ddof=1):.6g}, expected {sigma:.6g}"
        assert abs(col.std(ddof=1) / sigma - 1.0) < 0.05


def assert_uncorrelated(err: np.ndarray):
    """No two columns correlated beyond sampling scatter (5 sigma of a zero correlation)."""
    c = np.corrcoef(err.T)
    off = c[~np.eye(len(c), dtype=bool)]
    assert np.abs(off).max() < 5 / math.sqrt(err.shape[0]), c


def rotvec_error(q_true, q_meas) -> np.ndarray:
    """Body-axis rotation vector taking the true attitude to the measured one, rad."""
    r_true = Rotation.from_quat(q_true, scalar_first=True)
    return (r_true.inv() * Rotation.from_quat(q_meas, scalar_first=True)).as_rotvec()


# --- specific force: sign convention and frames -----------------------------------------------------

@pytest.mark.parametrize("g", [G0, 9.81])
def test_level_drogue_at_rest_reads_minus_g_and_rates_pass_through(g):
    w = (0.1, -0.2, 0.3)
    imu = only(ImuSample, suite(SensorParams.ideal()).step(0, truth(w=w, g=g)))[0]
    assert imu.f_D == (0.0, 0.0, -g)  # the support force points up: -Z in a Z-down frame
    assert imu.omega_D == w


@pytest.mark.parametrize("pitch_deg", [-30.0, 10.0, 45.0])
def test_pitched_drogue_reads_rotated_gravity(pitch_deg):
    th = pitch_deg * DEG
    imu = only(ImuSample, suite(SensorParams.ideal()).step(0, truth(q=quat_from_euler(0.0, th, 0.0))))[0]
    # nose up: the body x axis tilts towards the up-pointing support force, so f_x = +g sin(theta)
    np.testing.assert_allclose(imu.f_D, (G0 * math.sin(th), 0.0, -G0 * math.cos(th)), rtol=0, atol=1e-14)


def test_rolled_drogue_reads_rotated_gravity():
    ph = 25 * DEG
    imu = only(ImuSample, suite(SensorParams.ideal()).step(0, truth(q=quat_from_euler(ph, 0.0, 0.0))))[0]
    np.testing.assert_allclose(imu.f_D, (0.0, -G0 * math.sin(ph), -G0 * math.cos(ph)), rtol=0, atol=1e-14)


def test_forward_acceleration_reads_on_x():
    imu = only(ImuSample, suite(SensorParams.ideal()).step(0, truth(a=(1.0, 0.0, 0.0))))[0]
    assert imu.f_D == (1.0, 0.0, -G0)


def test_free_fall_reads_zero_and_general_attitude_matches_scipy():
    rng = np.random.default_rng(3)
    q = Rotation.random(random_state=rng).as_quat(scalar_first=True)
    np.testing.assert_allclose(specific_force(q, (0.0, 0.0, G0), G0), 0.0, rtol=0, atol=1e-15)
    for _ in range(20):
        q = Rotation.random(random_state=rng).as_quat(scalar_first=True)
        a = rng.normal(0, 5, 3)
        expected = Rotation.from_quat(q, scalar_first=True).inv().apply(a - (0.0, 0.0, G0))
        np.testing.assert_allclose(specific_force(q, a, G0), expected, rtol=0, atol=1e-13)


# --- schedules, phase and latency ---------------------------------------------------------------------

def test_rates_phase_and_dgps_latency_at_1ms_steps():
    s = suite()
    latency = SensorParams().dgps.latency_ns
    got = run(s, truth(), 1_000 * MS + latency)
    for kind, period, n in ((ImuSample, 5 * MS, 200), (AttitudeSample, 10 * MS, 100), (DgpsSample, 50 * MS, 20)):
        times = [x.t_ns for _, x in got if isinstance(x, kind) and x.t_ns < 1_000 * MS]
        assert times == [k * period for k in range(n)]
    for step_t, x in got:
        assert step_t == s.due_ns(x)
        assert step_t == x.t_ns + (latency if isinstance(x, DgpsSample) else 0)
    dues = [s.due_ns(x) for _, x in got]
    assert dues == sorted(dues)


def test_step_that_does_not_divide_the_periods_keeps_rates_and_phase():
    s = suite()
    got = run(s, truth(), 2_000 * MS, dt_ns=700_000)
    imu = [(t, x.t_ns) for t, x in got if isinstance(x, ImuSample)]
    assert [m for _, m in imu] == [k * 5 * MS for k in range(400)]
    assert all(0 <= t - m < 700_000 for t, m in imu)  # delivered at the first step at or after the instant
    dgps = [(t, x.t_ns) for t, x in got if isinstance(x, DgpsSample)]
    assert all(0 <= t - (m + 50 * MS) < 700_000 for t, m in dgps)


def test_nothing_between_due_times_and_pending_dgps_visible():
    s = suite()
    tr = truth()
    assert s.next_due_ns == 0
    s.step(0, tr)
    assert s.next_due_ns == 5 * MS
    assert [type(x) for _, x in s.pending] == [DgpsSample] and s.pending[0][0] == 50 * MS
    for t in range(1 * MS, 5 * MS, MS):
        assert s.step(t, None) == []  # the truth is not even looked at when nothing is due
    with pytest.raises(TypeError, match="SensorTruth"):
        s.step(5 * MS, None)


def test_start_time_and_step_alignment():
    s = suite(t0_ns=1_234_567)
    imu = collect(s, truth(), ImuSample, 2)
    assert [x.t_ns for x in imu] == [5 * MS, 10 * MS]
    SensorSuite(SensorParams(), 1, step_ns=MS)
    with pytest.raises(ValueError, match=r"sensors\.imu\.rate_hz = 200.0: 5000000 ns is not a multiple"):
        SensorSuite(SensorParams(), 1, step_ns=3 * MS)
    with pytest.raises(ValueError, match=r"sensors\.dgps\.latency_s"):
        SensorSuite(SensorParams(dgps=DgpsParams(latency_s=0.0725)), 1, step_ns=5 * MS)


# --- noise, bias, quantization, saturation --------------------------------------------------------------

def test_imu_white_noise_matches_density_times_sqrt_rate():
    tr = truth(q=quat_from_euler(0.1, -0.2, 0.3), a=(0.5, -0.2, 0.1), w=(0.2, 0.1, -0.3))
    s = suite(no_quant())
    imu = collect(s, tr, ImuSample, 20_000)
    f_true = specific_force(tr.q_TD, tr.a_TD_T, G0)
    err_f = np.array([x.f_D for x in imu]) - f_true
    err_w = np.array([x.omega_D for x in imu]) - tr.omega_D
    assert_sigma(err_f, 100e-6 * G0 * math.sqrt(200.0))
    assert_sigma(err_w, 0.005 * DEG * math.sqrt(200.0))
    assert_uncorrelated(np.hstack([err_f, err_w]))
    b_f, b_w = s.imu_bias  # the white noise is around the constant bias
    np.testing.assert_allclose(err_f.mean(axis=0), b_f, atol=5 * 100e-6 * G0 * math.sqrt(200.0 / 20_000))


def test_ahrs_attitude_and_rate_noise():
    q_true = quat_from_euler(0.2, 0.05, 2.5)
    tr = truth(q=q_true, w=(0.01, 0.02, -0.03))
    att = collect(suite(alone(ahrs=AhrsParams())), tr, AttitudeSample, 20_000)
    q = np.array([x.q_TD for x in att])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
    assert (q[:, 0] >= 0).all()
    err = rotvec_error(q_true, q)
    err_w = np.array([x.omega_D for x in att]) - tr.omega_D
    assert_sigma(err, 0.1 * DEG)
    assert np.abs(err.mean(axis=0)).max() < 5 * 0.1 * DEG / math.sqrt(20_000)
    assert_sigma(err_w, 0.005 * DEG * math.sqrt(100.0))
    assert_uncorrelated(np.hstack([err, err_w]))


def test_ahrs_sign_canonical_near_w_zero():
    q_true = np.array([1e-4, 0.0, math.sqrt(1 - 1e-8), 0.0])  # 180 deg pitch-like flip region
    att = collect(suite(), truth(q=q_true), AttitudeSample, 500)
    q = np.array([x.q_TD for x in att])
    assert (q[:, 0] >= 0).all() and (q[:, 2] < 0).sum() > 100  # many outputs were flipped to w >= 0
    assert np.abs(rotvec_error(q_true, q)).max() < 6 * 0.1 * DEG  # still the same rotation


def test_dgps_white_noise_and_baseline_origin():
    p_TA = (3.0, -1.0, 0.5)
    tr = truth(p=(-20.0, 1.5, 8.0))
    dgps = collect(suite(alone(dgps=DgpsParams(p_TA_T_m=p_TA))), tr, DgpsSample, 20_000)
    err = np.array([x.p_TD_T for x in dgps]) - (tr.p_TD_T - p_TA)
    assert_sigma(err, 0.02)
    assert_uncorrelated(err)
    assert np.abs(err.mean(axis=0)).max() < 5 * 0.02 / math.sqrt(20_000)
    assert {(x.accuracy_m, x.nsats) for x in dgps} == {(0.02, 12)}


def test_dgps_gauss_markov_correlation():
    tau, rate, n = 1.0, 20.0, 20_000
    dgps = collect(suite(alone(dgps=DgpsParams(correlation_time_s=tau))), truth(), DgpsSample, n)
    err = np.array([x.p_TD_T for x in dgps]) - truth().p_TD_T
    phi = math.exp(-1.0 / (rate * tau))
    for col in err.T:
        c = col - col.mean()
        rho1 = (c[1:] @ c[:-1]) / (c @ c)
        assert abs(rho1 - phi) < 5 * math.sqrt((1 - phi**2) / n)
        # sampling std of s for an AR(1): sqrt((1 + phi^2) / (2 n (1 - phi^2))) relative, ~2.2 % here
        assert abs(col.std() / 0.02 - 1) < 5 * math.sqrt((1 + phi**2) / (2 * n * (1 - phi**2)))


def test_imu_bias_constant_within_a_run():
    params = no_quant(accel_noise_ug_per_rthz=0.0, gyro_noise_dps_per_rthz=0.0)
    s = suite(params)
    imu = collect(s, truth(), ImuSample, 200)
    assert len({x.f_D for x in imu}) == 1 and len({x.omega_D for x in imu}) == 1
    b_f, b_w = s.imu_bias
    assert imu[0].f_D == (0.0 + b_f[0], 0.0 + b_f[1], -G0 + b_f[2])
    assert imu[0].omega_D == tuple(b_w)


def test_imu_bias_drawn_at_configured_sigma_across_seeds():
    params = no_quant(accel_noise_ug_per_rthz=0.0, gyro_noise_dps_per_rthz=0.0)
    biases = np.array([np.concatenate(SensorSuite(params, seed).imu_bias) for seed in range(2000)])
    assert len({tuple(b) for b in biases}) == 2000  # every seed its own bias
    # pool the three axes of each sensor: 6000 draws
    assert_sigma(biases[:, :3].reshape(-1, 1), 2e-3 * G0)
    assert_sigma(biases[:, 3:].reshape(-1, 1), 0.1 * DEG)
    assert np.abs(biases.mean(axis=0) / np.repeat([2e-3 * G0, 0.1 * DEG], 3)).max() < 5 / math.sqrt(2000)


def test_imu_bias_random_walk_increments():
    q_a, q_g = 50.0, 0.01  # ug/sqrt(s), deg/s/sqrt(s)
    params = no_quant(accel_noise_ug_per_rthz=0.0, gyro_noise_dps_per_rthz=0.0, accel_bias_sigma_mg=0.0,
                      gyro_bias_sigma_dps=0.0, accel_bias_walk_ug_per_rts=q_a, gyro_bias_walk_dps_per_rts=q_g)
    imu = collect(suite(params), truth(), ImuSample, 20_001)
    assert imu[0].f_D == (0.0, 0.0, -G0) and imu[0].omega_D == (0.0, 0.0, 0.0)  # walk starts at zero bias
    d_f = np.diff(np.array([x.f_D for x in imu]), axis=0)
    d_w = np.diff(np.array([x.omega_D for x in imu]), axis=0)
    assert_sigma(d_f, q_a * 1e-6 * G0 * math.sqrt(0.005))
    assert_sigma(d_w, q_g * DEG * math.sqrt(0.005))


def test_quantization_grid_and_error_bound():
    rng = np.random.default_rng(11)
    truths = [truth(q=Rotation.random(random_state=rng).as_quat(scalar_first=True), a=rng.normal(0, 20, 3),
                    w=rng.normal(0, 2, 3)) for _ in range(300)]
    quant, raw = suite(), suite(no_quant())  # same seed: same noise, quantization the only difference
    for tr in truths:
        (q,), (u,) = collect(quant, tr, ImuSample, 1), collect(raw, tr, ImuSample, 1)
        for lsb, qv, uv in ((1e-3, q.f_D, u.f_D), (1e-5, q.omega_D, u.omega_D)):
            qv = np.array(qv)
            np.testing.assert_array_equal(qv, np.round(qv / lsb) * lsb)  # integer multiples of the LSB
            assert np.all(np.abs(qv - np.array(uv)) <= lsb / 2 * (1 + 1e-6))


def test_saturation_clamps_to_full_scale():
    tr = truth(a=(300.0, -300.0, 0.0), w=(50.0, -50.0, 1.0))  # ~31 g, ~2900 deg/s
    imu = collect(suite(), tr, ImuSample, 1)[0]
    for v, lim, lsb in ((imu.f_D[:2], 16 * G0, 1e-3), (imu.omega_D[:2], 2000 * DEG, 1e-5)):
        assert v[0] == -v[1] and lim - lsb < v[0] <= lim
    assert abs(imu.omega_D[2] - 1.0) < 0.02  # within range: not clamped
    exact = SensorParams.ideal(SensorParams())
    exact = dataclasses.replace(exact, imu=dataclasses.replace(exact.imu, accel_range_g=16.0, gyro_range_dps=2000.0))
    imu = collect(suite(exact), tr, ImuSample, 1)[0]
    assert imu.f_D[:2] == (16 * G0, -16 * G0) and imu.omega_D[:2] == (2000 * DEG, -2000 * DEG)
    assert imu.omega_D[2] == 1.0 and imu.f_D[2] == -G0


# --- ideal sensors ----------------------------------------------------------------------------------------

def test_ideal_sensors_equal_truth():
    rng = np.random.default_rng(5)
    s = suite(SensorParams.ideal())
    for k in range(50):
        q = Rotation.random(random_state=rng).as_quat(scalar_first=True)
        tr = truth(q=q, a=rng.normal(0, 5, 3), w=rng.normal(0, 1, 3), p=rng.normal(0, 10, 3))
        t = k * 50 * MS
        got = [x for x in s.step(t, tr) if x.t_ns == t]  # (earlier instants were caught up on this truth)
        assert [type(x) for x in got] == [ImuSample, AttitudeSample, DgpsSample]  # all due, zero latency
        imu, att, dgps = got
        assert imu.omega_D == tuple(tr.omega_D) and att.omega_D == tuple(tr.omega_D)
        assert imu.f_D == tuple(specific_force(q, tr.a_TD_T, G0))
        assert dgps.p_TD_T == tuple(tr.p_TD_T)
        np.testing.assert_allclose(att.q_TD, q if q[0] >= 0 else -q, rtol=0, atol=4e-16)


def test_ideal_keeps_rates_and_enabled_flags():
    like = SensorParams(imu=ImuParams(rate_hz=400.0), dgps=DgpsParams(enabled=False, latency_s=0.1))
    ideal = SensorParams.ideal(like)
    assert ideal.imu.rate_hz == 400.0 and not ideal.dgps.enabled and ideal.dgps.latency_s == 0.0
    assert SensorParams.ideal().ahrs.rate_hz == 100.0


# --- determinism and stream independence ------------------------------------------------------------------

def _trace(params, seed, t_end=300 * MS):
    return [x for _, x in run(SensorSuite(params, seed), truth(q=quat_from_euler(0.1, 0.2, 0.3)), t_end)]


def test_same_seed_same_samples_different_seed_different():
    a, b, c = _trace(SensorParams(), 42), _trace(SensorParams(), 42), _trace(SensorParams(), 43)
    assert a == b
    for kind in (ImuSample, AttitudeSample, DgpsSample):
        ka, kc = only(kind, a), only(kind, c)
        assert len(ka) == len(kc) and all(x != y for x, y in zip(ka, kc))
    assert _trace(SensorParams(), np.random.SeedSequence(42)) == a


def test_changing_one_sensor_leaves_the_others_noise_alone():
    base = _trace(SensorParams(), 9)
    quiet_dgps = _trace(SensorParams(dgps=DgpsParams(sigma_m=0.0, correlation_time_s=2.0)), 9)
    no_dgps = _trace(SensorParams(dgps=DgpsParams(enabled=False)), 9)
    no_ahrs = _trace(SensorParams(ahrs=AhrsParams(enabled=False)), 9)
    for other in (quiet_dgps, no_dgps, no_ahrs):
        assert only(ImuSample, other) == only(ImuSample, base)
    assert only(AttitudeSample, quiet_dgps) == only(AttitudeSample, base)
    assert only(DgpsSample, no_ahrs) == only(DgpsSample, base)
    assert only(DgpsSample, no_dgps) == [] and only(DgpsSample, quiet_dgps) != only(DgpsSample, base)


def test_switching_gyro_noise_off_keeps_the_accelerometer_sequence():
    a = only(ImuSample, _trace(SensorParams(), 4))
    b = only(ImuSample, _trace(SensorParams(imu=ImuParams(gyro_noise_dps_per_rthz=0.0)), 4))
    assert [x.f_D for x in a] == [x.f_D for x in b] and [x.omega_D for x in a] != [x.omega_D for x in b]


# --- parameters and input errors ---------------------------------------------------------------------------

@pytest.mark.parametrize("cls, kw, match", [
    (ImuParams, dict(rate_hz=-5), r"ImuParams\.rate_hz = -5 Hz: out of bounds \[1\.0, 100000\.0\]"),
    (ImuParams, dict(rate_hz=300), r"ImuParams\.rate_hz = 300\.0 Hz gives a period of 3333333\.333 ns"),
    (ImuParams, dict(accel_noise_ug_per_rthz=math.nan), r"ImuParams\.accel_noise_ug_per_rthz = nan .*finite"),
    (ImuParams, dict(accel_lsb_mps2=0.5, accel_range_g=0.01), r"ImuParams\.accel_range_g = 0\.01 g is smaller"),
    (ImuParams, dict(enabled="yes"), r"ImuParams\.enabled must be true or false, got 'yes'"),
    (AhrsParams, dict(attitude_sigma_deg=-0.1), r"AhrsParams\.attitude_sigma_deg = -0\.1 deg"),
    (DgpsParams, dict(latency_s="0.05"), r"DgpsParams\.latency_s must be a number s, got '0\.05'"),
    (DgpsParams, dict(nsats=300), r"DgpsParams\.nsats = 300: out of bounds"),
    (DgpsParams, dict(nsats=1.5), r"DgpsParams\.nsats must be an integer, got 1\.5"),
    (DgpsParams, dict(p_TA_T_m=(0.0, 1.0)), r"DgpsParams\.p_TA_T_m must be 3 numbers m, got \(0\.0, 1\.0\)"),
    (DgpsParams, dict(p_TA_T_m=(0.0, 1.0, 5e3)), r"DgpsParams\.p_TA_T_m = \(0\.0, 1\.0, 5000\.0\) m: out of"),
])
def test_bad_parameters_name_the_parameter_and_value(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


def test_bad_suite_and_truth_inputs():
    with pytest.raises(ValueError, match="seed must be an integer >= 0.*-1"):
        SensorSuite(SensorParams(), -1)
    with pytest.raises(ValueError, match="seed.*1.5"):
        SensorSuite(SensorParams(), 1.5)
    with pytest.raises(TypeError, match="params must be SensorParams, got ImuParams"):
        SensorSuite(ImuParams(), 1)
    with pytest.raises(TypeError, match="SensorParams.imu must be a ImuParams"):
        SensorParams(imu=AhrsParams())
    with pytest.raises(ValueError, match=r"SensorTruth\.a_TD_T must have shape \(3,\), got \(2,\)"):
        truth(a=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"SensorTruth\.p_TD_T must be finite, got \[nan, 0\.0, 0\.0\]"):
        truth(p=(math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"SensorTruth\.q_TD must be a unit quaternion, got norm 2\.0"):
        truth(q=(2.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="SensorTruth.g_mps2"):
        truth(g=math.inf)
    s = suite()
    s.step(10 * MS, truth())
    with pytest.raises(ValueError, match="t_ns must not decrease: 9000000 after 10000000"):
        s.step(9 * MS, truth())
    with pytest.raises(TypeError, match="t_ns must be an integer number of ns, got 0.015"):
        s.step(0.015, truth())
    with pytest.raises(TypeError, match="this suite emits no DgpsSample"):
        SensorSuite(SensorParams(dgps=DgpsParams(enabled=False)), 1).due_ns(DgpsSample(0, (0, 0, 0)))


def test_parameter_table_is_complete_and_loads_from_toml_tables():
    from drogue_hil.schema import ConfigError, build, parameter_table

    rows = parameter_table(SensorParams)
    assert len(rows) == len({r.name for r in rows}) == 23
    for r in rows:
        assert r.doc, r.name
        if not r.name.endswith(".enabled"):
            assert all(r.min <= v <= r.max for v in np.atleast_1d(r.default)), r.name
    p = build(SensorParams, {"imu": {"rate_hz": 400}, "dgps": {"p_TA_T_m": [1, 2, 3]}}, "s.toml")
    assert p.imu.rate_hz == 400.0 and p.dgps.p_TA_T_m == (1.0, 2.0, 3.0) and p.ahrs == AhrsParams()
    with pytest.raises(ConfigError, match=r"s\.toml: imu\.accel_range_g: value -1 g out of bounds"):
        build(SensorParams, {"imu": {"accel_range_g": -1}}, "s.toml")


def test_warming_the_kernels_changes_no_sample():
    """``SensorSuite.warm`` runs each kernel on scratch state: the samples after it are the very
    ones of a suite never warmed (same noise draws, same bias walk, same DGPS error)."""
    tr = truth(a=(0.3, -0.2, 0.1), w=(0.01, 0.02, -0.03))
    cold, warm = suite(seed=11), suite(seed=11)
    bias_before = warm.imu_bias
    warm.warm(tr)
    np.testing.assert_array_equal(warm.imu_bias[0], bias_before[0])
    a, b = run(cold, tr, 300 * MS), run(warm, tr, 300 * MS)
    assert len(a) == len(b) > 60
    assert a == b
