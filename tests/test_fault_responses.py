"""Closed-loop responses to the injected faults (issue 18, point 5): what the loop and its fail-safes do
with an IMU bias step, a gyro noise burst, a stuck or slowed fin ring and extra servo lag.

Every run is an in-process ``simulate`` of the wake scenario (the drogue held in the tanker wake) with
the default profile (``paper``), seed 1, 5 s; each fault acts from 1.0 s for 2.5 s and a fault-free
run on the same seed is the baseline. Same seed, same noise: up to the fault's start a faulty run is
the baseline to the bit, so every difference after it is the fault's (each test checks both).

The law's plausibility verdicts are not in the run summary: the runs here log each tick's mode and
rejected groups from the controller side, and the plant side's events (fault starts and ends).
The instability criterion is the latency sweep's (``drogue_hil/commands/latency_sweep.py``, default
``--growth 3``): fin activity over the run's second half, or the peak deviation, above 3x the baseline's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import drogue_hil.plant_side as plant_side
import flight_controller.runner as runner
from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.simulation import load_gains, prepare_run, simulate

WAKE = CONFIG_DIR / "scenarios" / "wake.toml"
PROFILE = "paper"  # the default profile
S = 1_000_000_000  # ns per s
DURATION_S = 5.0
T0_S, WINDOW_S = 1.0, 2.5  # every fault: [1.0, 3.5) s
T1_S = T0_S + WINDOW_S
GROWTH = 3.0  # latency_sweep's default instability threshold
#: smallest delay margin of the paper design's full-plant check (README, Controller: f_y 62 ms, f_z 68 ms);
#: the gains file does not carry its margins
DELAY_MARGIN_S = 0.062


def config(*overrides):
    return load_config(WAKE, profile=PROFILE, overrides=overrides)


def faults(name, **size):
    """``--set`` overrides of one fault over the common window."""
    out = [f"faults.{name}_start_s={T0_S}", f"faults.{name}_duration_s={WINDOW_S}"]
    return tuple(out + [f"faults.{k}={v!r}".replace("'", '"') for k, v in size.items()])


class Run:
    """A ``simulate`` summary with what the controller decided each tick and the plant's events."""

    def __init__(self, summary, ticks, events):
        self.summary = summary
        se = summary["_series"]
        self.t = se["t_s"]
        self.dev = se["p_D_T"] - summary["reference_position_m"]  # (N, 3) m, tanker axes
        self.radial = np.hypot(self.dev[:, 1], self.dev[:, 2])
        self.fin, self.cmd = se["fin_rad"], se["cmd_rad"]
        self.tick_ns = np.array([t for t, _, _ in ticks])
        self.mode = np.array([m for _, m, _ in ticks])
        self.rejected = [r for _, _, r in ticks]
        self.events = [(e.t_ns, e.text) for e in events]

    def during(self, a_s=T0_S, b_s=T1_S):
        return (self.t >= a_s - 1e-9) & (self.t < b_s - 1e-9)


@pytest.fixture(scope="module")
def prepared():
    cfg = config()
    return prepare_run(cfg, gains=load_gains(cfg))


@pytest.fixture(scope="module")
def run(prepared):
    """``run(*overrides)``: a :class:`Run`, cached per set of overrides."""
    cache = {}

    def go(*overrides):
        if overrides in cache:
            return cache[overrides]
        ticks, sides = [], []

        class LoggedController(runner.ControllerSide):
            def tick(self, now_ns):
                cmd = super().tick(now_ns)
                ticks.append((now_ns, self.last.mode.name, self.last.rejected))
                return cmd

        class KeptPlantSide(plant_side.PlantSide):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                sides.append(self)

        with pytest.MonkeyPatch.context() as mp:  # simulate imports both classes when called
            mp.setattr(runner, "ControllerSide", LoggedController)
            mp.setattr(plant_side, "PlantSide", KeptPlantSide)
            summary = simulate(config(*overrides), duration_s=DURATION_S, prepared=prepared)
        cache[overrides] = Run(summary, ticks, sides[0].events)
        return cache[overrides]

    return go


@pytest.fixture(scope="module")
def base(run):
    return run()


@pytest.fixture(scope="module")
def gains(prepared):
    return prepared.gains


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def assert_the_fault_acted_from_its_start(r: Run, base: Run, name: str):
    """Bit-identical to the baseline before the fault, different after its start; its start and end
    are plant events at their sim instants and in the summary's ``faults``."""
    before, after = r.t < T0_S - 1e-9, r.t >= T0_S - 1e-9
    for a, b in ((r.dev, base.dev), (r.fin, base.fin), (r.cmd, base.cmd)):
        assert np.array_equal(a[before], b[before])
    assert not np.array_equal(r.cmd[after], base.cmd[after])
    assert r.summary["faults"] == [{"name": name, "start_s": T0_S, "end_s": T1_S}]
    assert [e for e in r.events if "fault" in e[1]] == [
        (round(T0_S * S), f"fault: {name} starts ({WINDOW_S:g} s)"), (round(T1_S * S), f"fault: {name} ends")]
    assert not any("fault" in e[1] for e in base.events)


def assert_no_failsafe(r: Run, base: Run):
    """No fail-safe engaged: no FAILSAFE tick beyond the start-up ones (before the first DGPS sample),
    none of the plant's, nothing rejected."""
    s = r.summary
    assert s["failsafe_events"] == s["plant_failsafe_events"] == 0
    assert s["controller_modes"].get("FAILSAFE", 0) == base.summary["controller_modes"]["FAILSAFE"]
    assert not any(r.rejected)


def assert_stable(r: Run, base: Run):
    """The latency sweep's stability test against the baseline (fin activity of the second half, peak)."""
    fin = r.summary["fin_activity_rad"]["rms_second_half"] / base.summary["fin_activity_rad"]["rms_second_half"]
    peak = r.radial.max() / base.radial.max()
    assert np.all(fin < GROWTH) and peak < GROWTH, (fin, peak)


# --- IMU bias step --------------------------------------------------------------------------------
def test_a_bias_on_sensors_the_law_does_not_read_changes_nothing(run, base):
    """The law's IMU group is (omega_z, omega_y): accelerometer and roll-rate biases must not reach it."""
    r = run(*faults("imu_bias", imu_bias_accel_mps2=[0.5, -0.5, 0.5], imu_bias_gyro_radps=[0.1, 0.0, 0.0]))
    assert r.summary["trajectory_digest"] == base.summary["trajectory_digest"]
    assert np.array_equal(r.cmd, base.cmd)
    assert r.summary["faults"] == [{"name": "imu_bias", "start_s": T0_S, "end_s": T1_S}]
    assert (round(T0_S * S), f"fault: imu_bias starts ({WINDOW_S:g} s)") in r.events


GYRO_BIAS_RADPS = 0.01  # 0.57 deg/s: a MEMS bias step, 5.7x the sensor's turn-on bias sigma (0.1 deg/s)


def _bias_run(run, b):
    return run(*faults("imu_bias", imu_bias_gyro_radps=[0.0, b, -b]))


def test_a_gyro_bias_within_the_plausibility_bound_trips_nothing_and_the_hold_stays_bounded(run, base, gains):
    """A pitch and yaw rate bias far inside the 5 rad/s bound is fused like any good sample: no
    verdict, no mode change. The loop is linear about trim, so a constant bias gives a constant
    offset proportional to it (2x the bias: 2x the offset, same direction, within 20 %) that stays
    inside the capture radius and decays once the bias is gone: a stable loop's answer to a step (an
    unstable one neither scales nor decays). The rings hold that offset away from trim, so the latency
    sweep's fin-activity test (deviation from trim) does not apply here."""
    imu = gains.group("imu")
    assert GYRO_BIAS_RADPS < 0.01 * float(np.min(imu.y_dev_max))
    one, two = _bias_run(run, GYRO_BIAS_RADPS), _bias_run(run, 2 * GYRO_BIAS_RADPS)
    for r in (one, two):
        assert_the_fault_acted_from_its_start(r, base, "imu_bias")
        assert_no_failsafe(r, base)
        assert set(r.summary["controller_modes"]) == {"FAILSAFE", "NORMAL"}
    # the offset over the window's last second, against the baseline's (same noise): linear in the bias
    late = base.during(T1_S - 1.0, T1_S)
    off1, off2 = ((r.dev - base.dev)[late, 1:].mean(axis=0) for r in (one, two))
    ratio = np.linalg.norm(off2) / np.linalg.norm(off1)
    assert 1.6 < ratio < 2.4, ratio
    assert off1 @ off2 / (np.linalg.norm(off1) * np.linalg.norm(off2)) > 0.95
    w = base.during()
    assert one.radial[w].max() > 1.5 * base.radial[w].max()  # the bias acted on the drogue
    capture = config().scenario.capture_radius_m
    assert two.radial.max() < capture
    tail = base.t >= DURATION_S - 0.5  # 1 s after the bias ends
    assert two.radial[tail].max() < 0.5 * two.radial[w].max()


def test_a_gyro_bias_beyond_the_plausibility_bound_is_rejected_every_tick(run, base, gains):
    """6 rad/s on the pitch rate exceeds the imu group's 5 rad/s bound: every tick of the window
    rejects the sample, and the ticks of the hold-off after it (the group's timeout after its last
    invalid sample, flight_controller/watchdog.py) reject the good samples too; the group goes stale
    one timeout (50 ms) after its last valid sample and the law runs DEGRADED on DGPS and attitude
    until the hold-off ends; no fail-safe, the hold kept."""
    imu = gains.group("imu")
    bias = 6.0
    assert bias > imu.y_dev_max[1]
    r = run(*faults("imu_bias", imu_bias_gyro_radps=[0.0, bias, 0.0]))
    assert_the_fault_acted_from_its_start(r, base, "imu_bias")
    tick_s = 1.0 / config().design.controller_rate_hz
    timeout_ticks = round(imu.timeout_s / tick_s)
    in_window = (r.tick_ns >= T0_S * S) & (r.tick_ns < T1_S * S)
    # the last invalid sample comes at the window's last tick: the hold-off ends one timeout later
    end_ns = T1_S * S - tick_s * S + imu.timeout_s * S
    held_off = (r.tick_ns >= T0_S * S) & (r.tick_ns < end_ns)
    assert all(rej == ("imu",) for rej, inside in zip(r.rejected, held_off) if inside)
    assert not any(rej for rej, inside in zip(r.rejected, held_off) if not inside)
    n_window = round(WINDOW_S / tick_s)
    assert int(in_window.sum()) == n_window and int(held_off.sum()) == n_window + timeout_ticks - 1
    degraded = r.mode == "DEGRADED"
    assert np.all(held_off[degraded])  # only then, and back to NORMAL with the first sample after the hold-off
    # stale one timeout after the last good sample (before the window) until the hold-off ends: the window
    assert abs(int(degraded.sum()) - n_window) <= 1  # one tick: where the last good sample falls
    assert np.all(r.mode[r.tick_ns >= end_ns] == "NORMAL")
    s = r.summary
    assert s["failsafe_events"] == s["plant_failsafe_events"] == 0
    assert s["controller_modes"]["FAILSAFE"] == base.summary["controller_modes"]["FAILSAFE"]
    assert_stable(r, base)
    assert r.radial.max() < 1.5 * base.radial.max()  # on DGPS and attitude alone: 15 mm against 20 mm


# --- gyro noise burst -----------------------------------------------------------------------------
GYRO_BURST_RADPS = 30.0  # the largest the config admits; 6x the imu group's bound


def _p_valid(gains, sigma):
    """Probability that one sample of the burst passes the imu group's bound on both axes
    (the drogue's true rates and the sensor's own noise are below 1e-2 rad/s: neglected)."""
    return float(np.prod([math.erf(b / (sigma * math.sqrt(2))) for b in gains.group("imu").y_dev_max]))


def test_a_gyro_noise_burst_beyond_the_bound_is_rejected_and_counted(run, base, gains):
    """rms 30 rad/s: a sample passes the 5 rad/s bound on both axes with p = erf(5/(30 sqrt 2))^2
    = 1.8 %, so the first tick of the window is all but surely an invalid sample, and every later
    tick of the burst falls in the hold-off an invalid sample renews (the chance of a hold-off's
    5 ticks all valid is p^5 ~ 2e-9): all 250 ticks reject the gyro, and the hold-off's ticks after
    the burst too. The group is DEGRADED (stale) from one timeout into the burst until the hold-off
    ends; DGPS is untouched, so no FAILSAFE and no plant fail-safe."""
    imu = gains.group("imu")
    assert _p_valid(gains, GYRO_BURST_RADPS) < 0.02
    r = run(*faults("gyro_noise", gyro_noise_radps=GYRO_BURST_RADPS))
    assert_the_fault_acted_from_its_start(r, base, "gyro_noise")
    in_window = (r.tick_ns >= T0_S * S) & (r.tick_ns < T1_S * S)
    tick_s = 1.0 / config().design.controller_rate_hz
    end_ns = T1_S * S - tick_s * S + imu.timeout_s * S  # one timeout after the burst's last tick
    held_off = (r.tick_ns >= T0_S * S) & (r.tick_ns < end_ns)
    n = int(in_window.sum())
    rejected = sum(1 for rej, inside in zip(r.rejected, in_window) if inside and rej == ("imu",))
    assert rejected == n
    # counted in the summary, each sample once: the 200 Hz gyro gives a new one every tick
    assert r.summary["rejected_samples"] == {"imu": int(held_off.sum())}
    assert base.summary["rejected_samples"] == {}
    assert not any(rej for rej, inside in zip(r.rejected, held_off) if not inside)
    degraded = r.mode == "DEGRADED"
    assert abs(int(degraded.sum()) - n) <= 1 and np.all(held_off[degraded])
    assert np.all(r.mode[r.tick_ns >= end_ns] == "NORMAL")
    s = r.summary
    assert s["failsafe_events"] == s["plant_failsafe_events"] == 0
    assert s["controller_modes"]["FAILSAFE"] == base.summary["controller_modes"]["FAILSAFE"]


def test_a_gyro_noise_burst_beyond_the_bound_does_not_throw_the_drogue_out(run, base):
    """Without the hold-off the ~2 % of burst samples that fall inside the bound were fused and threw
    the drogue 0.81 m off; with it the law flies the burst on DGPS and attitude as for a lost gyro."""
    r = run(*faults("gyro_noise", gyro_noise_radps=GYRO_BURST_RADPS))
    assert r.radial.max() < config().scenario.capture_radius_m
    assert r.radial.max() < 1.5 * base.radial.max()


# --- fin ring stuck -------------------------------------------------------------------------------
def test_a_stuck_forward_ring_degrades_the_hold_but_the_loop_stays_stable(run, base):
    """The forward ring holds its angle at the fault's start; the aft ring alone cannot make every small
    force (with one ring fixed the reachable forces are a circle through the trim force), so the drogue
    is held less well, but a bounded input on a stable passive drogue stays bounded: within the capture radius,
    and back once the ring is free (the law never stopped commanding: no fail-safe notices). The law keeps
    commanding the stuck ring away from trim, so the latency sweep's fin-activity test does not apply."""
    r = run(*faults("fin_stuck", fin_stuck_ring="forward"))
    assert_the_fault_acted_from_its_start(r, base, "fin_stuck_forward")
    w = r.during()
    held = r.fin[w, 0]
    assert np.all(held == held[0])
    assert np.max(np.abs(_wrap(r.cmd[w, 0] - held[0]))) > math.radians(2.0)  # commanded elsewhere
    assert np.ptp(np.unwrap(base.fin[w, 0])) > math.radians(2.0)  # and the free ring does move
    assert_no_failsafe(r, base)
    assert r.radial[w].max() > 1.1 * base.radial[w].max()  # 22 mm against 18 mm (shipped paper gains)
    assert r.radial.max() < config().scenario.capture_radius_m
    tail = r.t >= DURATION_S - 0.5  # 1 s after the ring is free
    assert r.radial[tail].max() < 0.5 * r.radial[w].max()


# --- fin ring slowed ------------------------------------------------------------------------------
SLOW_FACTOR = 0.25


def test_a_slowed_ring_within_the_delay_margin_keeps_the_hold(run, base):
    """The forward ring at a quarter of its slew limit (100 deg/s): the law asks for faster, so the ring
    lags; the lag is at most (largest command error) / (slowed slew rate), which stays below the design's
    62 ms delay margin, so the loop must stay stable and hold as well as the baseline (within 1.5x)."""
    cfg = config()
    slow_rate = SLOW_FACTOR * math.radians(cfg.fins.servo_rate_max_deg_s)  # rad/s
    dt = 1.0 / cfg.scenario.record_rate_hz
    r = run(*faults("fin_slow", fin_slow_ring="forward", fin_slow_factor=SLOW_FACTOR))
    assert_the_fault_acted_from_its_start(r, base, "fin_slow_forward")
    w = r.during()
    rate = np.abs(_wrap(np.diff(r.fin[:, 0]))) / dt
    assert np.max(rate[w[1:]]) <= slow_rate * (1 + 1e-9)
    assert np.max(np.abs(_wrap(np.diff(base.fin[:, 0])))[w[1:]]) / dt > slow_rate  # the law asks for faster
    lag_s = np.max(np.abs(_wrap(r.cmd[w, 0] - r.fin[w, 0]))) / slow_rate
    assert lag_s < DELAY_MARGIN_S, lag_s
    assert_no_failsafe(r, base)
    assert_stable(r, base)
    assert r.radial.max() < 1.5 * base.radial.max()


# --- extra servo lag ------------------------------------------------------------------------------
SERVO_LAG_S = 0.03


def test_extra_servo_lag_within_the_delay_margin_keeps_the_loop_stable(run, base):
    """30 ms more first-order lag on both servos (20 -> 50 ms): its phase, atan(w tau), is below that of a
    30 ms delay at every frequency, half the design's 58 ms delay margin, so the loop must stay stable
    and the hold bounded; the rings visibly track their commands worse (rms error > 1.5x the baseline's)
    and as well as before once the lag is gone."""
    assert SERVO_LAG_S < DELAY_MARGIN_S
    r = run(*faults("servo_lag", servo_lag_s=SERVO_LAG_S))
    assert_the_fault_acted_from_its_start(r, base, "servo_lag")

    def tracking(x: Run, sel):
        return np.sqrt(np.mean(_wrap(x.cmd[sel] - x.fin[sel]) ** 2, axis=0))

    w, after = r.during(), r.during(T1_S + 0.1, DURATION_S + 1.0)  # 0.1 s: five nominal time constants
    assert np.all(tracking(r, w) > 1.5 * tracking(base, w))
    assert np.all(tracking(r, after) < 1.5 * tracking(base, after))
    assert_no_failsafe(r, base)
    assert_stable(r, base)
    assert r.radial.max() < 1.5 * base.radial.max()
