"""Fault injection (the ``[faults]`` table, plant.faults): each fault does what it says, in sim time,
the fail-safes that should catch it do, and with every fault off a run is the run without the table.

Sample-level checks drive the plant side open loop (no controller: the truth is then the same with
and without a sensor fault, so the samples differ by the fault alone); the fail-safe checks are
closed-loop ``simulate`` runs of the wake scenario with the paper profile, 1-2 s each.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.plant_side import PlantSide
from drogue_hil.schema import ConfigError
from drogue_hil.simulation import load_gains, prepare_run, setup_run, simulate
from link.samples import AttitudeSample, DgpsSample, FinCommand, ImuSample

WAKE = CONFIG_DIR / "scenarios" / "wake.toml"
S = 1_000_000_000  # ns per s
DURATION_S = 1.5  # closed-loop runs
OPEN_LOOP_NS = 1 * S


def config(*overrides):
    return load_config(WAKE, profile="paper", overrides=overrides)


def faults(name, start_s, duration_s, **size):
    """``--set`` overrides of one fault."""
    out = [f"faults.{name}_start_s={start_s}", f"faults.{name}_duration_s={duration_s}"]
    return out + [f"faults.{k}={v!r}".replace("'", '"') for k, v in size.items()]


@pytest.fixture(scope="module")
def prepared():
    cfg = config()
    return prepare_run(cfg, gains=load_gains(cfg))


@pytest.fixture(scope="module")
def run(prepared):
    """``run(*overrides)``: a closed-loop ``simulate`` summary, cached per set of overrides."""
    cache = {}

    def go(*overrides):
        if overrides not in cache:
            cache[overrides] = simulate(config(*overrides), duration_s=DURATION_S, prepared=prepared)
        return cache[overrides]

    return go


def open_loop(prepared, *overrides, t_end_ns=OPEN_LOOP_NS):
    """The plant side alone to ``t_end_ns``: (its samples by type, the plant side)."""
    cfg = config(*overrides)
    ps = PlantSide(cfg, setup_run(cfg, prepared=prepared))
    samples = ps.advance_to(t_end_ns)
    by_type = {tp: [s for s in samples if isinstance(s, tp)] for tp in (ImuSample, AttitudeSample, DgpsSample)}
    return by_type, ps


@pytest.fixture(scope="module")
def clean(prepared):
    return open_loop(prepared)[0]


def _in(t_ns, start_s, end_s):
    return round(start_s * S) <= t_ns < round(end_s * S)


# --- configuration --------------------------------------------------------------------------------
@pytest.mark.parametrize("key, value, problem", [
    ("dgps_dropout_duration_s", "-0.5", "must be >= 0"),
    ("fin_slow_factor", "0", "must be > 0"),
    ("fin_slow_factor", "1.5", "must be <= 1"),
    ("fin_stuck_ring", "middle", "is not one of ['forward', 'aft']"),
])
def test_bad_values_name_the_file_key_and_value(tmp_path, key, value, problem):
    with pytest.raises(ConfigError) as e:
        config(f"faults.{key}={value}")
    assert str(e.value).startswith(f"--set: faults.{key}: ") and value in str(e.value) and problem in str(e.value)
    path = tmp_path / "bad.toml"
    literal = value if value[0] in "-0123456789" else f'"{value}"'
    path.write_text(f'base = "{WAKE}"\n\n[faults]\n{key} = {literal}\n')
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value).startswith(f"{path}: faults.{key}: ") and value in str(e.value)


def test_windows_are_rounded_up_to_the_step_and_last_at_least_one():
    from plant.faults import window

    assert window("x", 0.3, 0.0, 2_500_000) is None
    w = window("x", 0.3001, 0.2, 2_500_000)
    assert (w.start_ns, w.end_ns) == (302_500_000, 502_500_000)
    assert (w.active(302_500_000), w.active(502_500_000)) == (True, False)
    w = window("x", 1.0, 1e-6, 2_500_000)
    assert (w.start_ns, w.end_ns) == (1_000_000_000, 1_002_500_000)


def test_all_faults_off_is_bit_identical_to_no_faults_table(run):
    plain = run()
    # sizes set, durations 0: off
    off = run("faults.imu_bias_gyro_radps=[0.1, 0.1, 0.1]", "faults.gyro_noise_radps=1.0",
              "faults.dgps_jump_m=[3.0, 3.0]", "faults.fin_slow_factor=0.1", "faults.servo_lag_s=0.5",
              "faults.fin_stuck_start_s=0.5")
    assert off["trajectory_digest"] == plain["trajectory_digest"]
    assert off["faults"] == plain["faults"] == []
    # every fault on, but scheduled after the end: the fault paths run and change nothing
    late = sum((faults(n, 5.0, 1.0) for n in ("imu_bias", "gyro_noise", "dgps_dropout", "dgps_jump", "fin_stuck",
                                               "fin_slow", "servo_lag", "controller_pause")), [])
    late += ["faults.imu_bias_gyro_radps=[0.1, 0.1, 0.1]", "faults.gyro_noise_radps=1.0", "faults.dgps_jump_m=[3.0, 3.0]"]
    assert run(*late)["trajectory_digest"] == plain["trajectory_digest"]
    assert run(*late)["faults"] == []


def test_a_campaign_grid_sweeps_a_fault_and_names_a_bad_value(tmp_path):
    from drogue_hil.campaign.spec import parse_spec, plan

    spec = tmp_path / "c.toml"
    head = '[campaign]\nname = "f"\nscenario = "wake"\nseeds = [1, 1]\nprofile = "paper"\n\n[grid]\n'
    spec.write_text(head + '"faults.dgps_dropout_duration_s" = [0.0, 0.8]\n')
    p = plan(parse_spec(spec))
    assert [c.faults.dgps_dropout_duration_s for c in p.configs] == [0.0, 0.8]
    spec.write_text(head + '"faults.fin_slow_factor" = [0.5, 0.0]\n')
    with pytest.raises(ConfigError) as e:
        plan(parse_spec(spec))
    assert str(e.value).startswith(f"{spec}: grid.faults.fin_slow_factor: ") and "0.0" in str(e.value)


# --- sensors --------------------------------------------------------------------------------------
def test_imu_bias_step_is_added_to_the_samples_in_its_window(prepared, clean):
    gyro, accel = [0.01, -0.02, 0.03], [0.05, -0.1, 0.2]
    got, ps = open_loop(prepared, *faults("imu_bias", 0.3, 0.4, imu_bias_gyro_radps=gyro, imu_bias_accel_mps2=accel))
    imu = ps.sensor_params.imu
    lsb = np.array([imu.accel_lsb_mps2] * 3 + [imu.gyro_lsb_radps] * 3)
    bias = np.array(accel + gyro)
    inside = 0
    for a, b in zip(got[ImuSample], clean[ImuSample], strict=True):
        d = np.array(a.f_D + a.omega_D) - np.array(b.f_D + b.omega_D)
        if _in(a.t_ns, 0.3, 0.7):
            inside += 1
            assert np.all(np.abs(d - bias) <= lsb * (1 + 1e-9))  # each side rounded to its LSB
        else:
            assert np.all(d == 0.0)
    assert inside == 80  # 0.4 s at 200 Hz
    assert got[AttitudeSample] == clean[AttitudeSample] and got[DgpsSample] == clean[DgpsSample]
    # start and end as events (the plant's telemetry event stream) and in the summary
    events = [(e.t_ns, e.level, e.text) for e in ps.take_outputs()[2] if e.text.startswith("fault")]
    assert events == [(300_000_000, "warning", "fault: imu_bias starts (0.4 s)"),
                      (700_000_000, "info", "fault: imu_bias ends")]
    assert ps.summary()["faults"] == [{"name": "imu_bias", "start_s": 0.3, "end_s": 0.7}]


def test_gyro_noise_burst_has_its_rms_and_touches_nothing_else(prepared, clean):
    sigma = 0.05
    got, ps = open_loop(prepared, *faults("gyro_noise", 0.2, 0.5, gyro_noise_radps=sigma))
    d_in, n_in = [], 0
    for a, b in zip(got[ImuSample], clean[ImuSample], strict=True):
        assert a.f_D == b.f_D
        d = np.array(a.omega_D) - np.array(b.omega_D)
        if _in(a.t_ns, 0.2, 0.7):
            d_in.append(d)
        else:
            assert np.all(d == 0.0)
    d_in = np.array(d_in)
    assert d_in.shape == (100, 3)
    # 300 draws: the rms within 15 % (3.5 of its standard errors), the mean within 4 standard errors
    assert abs(np.sqrt(np.mean(d_in ** 2)) / sigma - 1.0) < 0.15
    assert np.all(np.abs(d_in.mean(axis=0)) < 4 * sigma / 10)
    # its own random stream: every other sample is the clean run's
    assert got[AttitudeSample] == clean[AttitudeSample] and got[DgpsSample] == clean[DgpsSample]


def test_dgps_dropout_removes_exactly_the_samples_in_its_window(prepared, clean):
    got, _ = open_loop(prepared, *faults("dgps_dropout", 0.3, 0.3))
    kept = [s for s in clean[DgpsSample] if not _in(s.t_ns, 0.3, 0.6)]
    assert len(clean[DgpsSample]) - len(kept) == 6  # 0.3 s at 20 Hz
    assert got[DgpsSample] == kept  # the error process went on underneath: the later samples are unchanged
    assert got[ImuSample] == clean[ImuSample]


def test_dgps_dropout_longer_than_the_failsafe_timeout_engages_the_controller_failsafe(run):
    plain = run()
    assert plain["failsafe_events"] == 0
    short, long = run(*faults("dgps_dropout", 0.5, 0.3)), run(*faults("dgps_dropout", 0.5, 0.8))
    assert short["failsafe_events"] == 0 and short["controller_modes"]["FAILSAFE"] == plain["controller_modes"]["FAILSAFE"]
    assert short["controller_modes"].get("DEGRADED", 0) > 0  # the DGPS group timed out, no more
    assert long["failsafe_events"] == 1 and long["plant_failsafe_events"] == 0
    # from 0.5 s (failsafe timeout) after the last sample delivered to its first sample back
    assert long["controller_modes"]["FAILSAFE"] - plain["controller_modes"]["FAILSAFE"] >= 25
    assert long["faults"] == [{"name": "dgps_dropout", "start_s": 0.5, "end_s": 1.3}]


def test_dgps_jump_offsets_the_samples_in_its_window(prepared, clean):
    jump = [0.4, -1.5]
    got, _ = open_loop(prepared, *faults("dgps_jump", 0.3, 0.4, dgps_jump_m=jump))
    offset = np.array([0.0, *jump])
    for a, b in zip(got[DgpsSample], clean[DgpsSample], strict=True):
        want = np.array(b.p_TD_T) + offset if _in(a.t_ns, 0.3, 0.7) else np.array(b.p_TD_T)
        assert np.array_equal(np.array(a.p_TD_T), want)


def test_a_dgps_jump_beyond_the_plausibility_bound_engages_the_failsafe(run):
    small, large = run(*faults("dgps_jump", 0.5, 0.8, dgps_jump_m=[0.0, 1.0])), \
        run(*faults("dgps_jump", 0.5, 0.8, dgps_jump_m=[0.0, 8.0]))  # y_dev_max of the paper gains: 5 m
    assert small["failsafe_events"] == 0
    assert large["failsafe_events"] == 1


# --- servos ---------------------------------------------------------------------------------------
def _series(summary, start_s, end_s):
    se = summary["_series"]
    sel = (se["t_s"] >= start_s - 1e-9) & (se["t_s"] <= end_s + 1e-9)
    return se["fin_rad"][sel], se["cmd_rad"][sel]


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def test_a_stuck_ring_holds_its_angle_while_commanded_elsewhere(run):
    plain, stuck = run(), run(*faults("fin_stuck", 0.3, 0.7, fin_stuck_ring="aft"))
    fin, cmd = _series(stuck, 0.3, 1.0)
    assert np.all(fin[:, 1] == fin[0, 1])  # held, to the bit
    assert np.max(np.abs(_wrap(cmd[:, 1] - fin[0, 1]))) > math.radians(2.0)  # while the law asks for more
    plain_fin, _ = _series(plain, 0.3, 1.0)
    assert np.ptp(np.unwrap(plain_fin[:, 1])) > math.radians(2.0)  # and without the fault it moves
    after, _ = _series(stuck, 1.0, DURATION_S)
    assert np.ptp(np.unwrap(after[:, 1])) > 0.0
    assert stuck["plant_failsafe_events"] == 0  # no fail-safe notices a stuck ring: commands keep arriving
    assert stuck["faults"] == [{"name": "fin_stuck_aft", "start_s": 0.3, "end_s": 1.0}]


def test_a_slowed_ring_never_exceeds_factor_times_its_slew_limit(run, prepared):
    factor = 0.2
    cfg = config()
    bound = factor * math.radians(cfg.fins.servo_rate_max_deg_s) * 1 / cfg.scenario.record_rate_hz
    plain, slow = run(), run(*faults("fin_slow", 0.0, 1.2, fin_slow_ring="forward", fin_slow_factor=factor))
    fin, _ = _series(slow, 0.0, 1.2)
    assert np.max(np.abs(_wrap(np.diff(fin[:, 0])))) <= bound * (1 + 1e-9)
    assert np.max(np.abs(_wrap(np.diff(fin[:, 0])))) > 0.5 * bound  # it does move, at up to its new limit
    plain_fin, _ = _series(plain, 0.0, 1.2)
    assert np.max(np.abs(_wrap(np.diff(plain_fin[:, 0])))) > bound  # the law asks for faster than that


def test_extra_servo_lag_is_a_first_order_lag_of_the_summed_time_constant(prepared):
    """A 2 deg forward step in the lag window: the exact step response of 1/((tau + extra) s + 1)
    (well below the slew limit); after the window the nominal lag again."""
    cfg = config(*faults("servo_lag", 0.2, 0.3, servo_lag_s=0.2), "link.plant_command_timeout_s=10")
    ps = PlantSide(cfg, setup_run(cfg, prepared=prepared))
    ps.advance_to(200_000_000)
    u0, du = ps.u_trim_rad, math.radians(2.0)
    assert ps.apply_command(FinCommand(200_000_000, u0[0] + du, u0[1]))
    ps.advance_to(700_000_000)
    t, fin = np.asarray(ps.series.t_s), np.asarray(ps.series.fin_rad)
    err = _wrap(u0[0] + du - fin[:, 0])
    tau, tau_total = cfg.fins.servo_tau_s, cfg.fins.servo_tau_s + 0.2
    lag = (t >= 0.2 - 1e-9) & (t <= 0.5 + 1e-9)
    assert np.allclose(err[lag], du * np.exp(-(t[lag] - 0.2) / tau_total), rtol=0, atol=1e-9)
    after = t >= 0.5 - 1e-9
    e_end = du * math.exp(-0.3 / tau_total)
    assert np.allclose(err[after], e_end * np.exp(-(t[after] - 0.5) / tau), rtol=0, atol=1e-9)


# --- controller -----------------------------------------------------------------------------------
def test_a_controller_pause_longer_than_the_command_timeout_trips_the_plant_failsafe(run):
    plain = run()
    short, long = run(*faults("controller_pause", 0.4, 0.05)), run(*faults("controller_pause", 0.4, 0.3))
    # one command a tick (100 Hz) never arrives
    assert plain["commands"]["received"] - short["commands"]["received"] == 5
    assert plain["commands"]["received"] - long["commands"]["received"] == 30
    assert plain["plant_failsafe_events"] == short["plant_failsafe_events"] == 0  # timeout: 0.1 s
    assert long["plant_failsafe_events"] == 1 and long["failsafe_events"] == 1
    assert long["faults"] == [{"name": "controller_pause", "start_s": 0.4, "end_s": 0.7}]
    # fail-safe (trim) from 0.1 s after the last command to the first command back
    _, cmd = _series(long, 0.5 + 0.02, 0.69)
    trim = long["_series"]["cmd_rad"][0]  # the run starts at trim
    assert np.all(cmd == trim)


# --- the processes --------------------------------------------------------------------------------
def _cli_run(tmp_path, *args) -> dict:
    p = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "run", "wake", "--profile", "paper",
                        "--out", str(tmp_path), "--json", *args], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


MIXED = (*faults("imu_bias", 0.1, 0.5, imu_bias_gyro_radps=[0.002, 0.0, -0.002]),
         *faults("dgps_dropout", 0.2, 0.6), *faults("fin_stuck", 0.3, 0.3),
         *faults("controller_pause", 0.5, 0.2), *faults("servo_lag", 0.6, 0.2, servo_lag_s=0.05))


@pytest.mark.slow  # three processes: ~30 s wall, ~13 s of CPU
def test_lockstep_applies_the_faults_as_simulate_does(tmp_path, prepared):
    from telemetry.rrdread import read_recording

    run = _cli_run(tmp_path, "--mode", "lockstep", "--duration", "1.0", *(a for o in MIXED for a in ("--set", o)))
    ref = simulate(config(*MIXED), duration_s=1.0, prepared=prepared)
    assert run["trajectory_digest"] == ref["trajectory_digest"]
    assert run["faults"] == ref["faults"] and len(ref["faults"]) == 5
    assert run["failsafe_events"] == ref["failsafe_events"] == 2  # the DGPS dropout and the pause
    # each start and end is an event of the recording, at its sim time
    ev = read_recording(run["recording"]["rrd"], ["/events"]).entities["/events"]
    at = {x[0]: int(t) for x, t in zip(ev.components["TextLog:text"], ev.t_ns)}
    for f in ref["faults"]:
        start = [t for text, t in at.items() if text.startswith(f"[plant] fault: {f['name']} starts")]
        assert start == [round(f["start_s"] * S)], at
        assert at[f"[plant] fault: {f['name']} ends"] == round(f["end_s"] * S)


@pytest.mark.realtime
def test_a_realtime_run_stops_the_controller_process(tmp_path):
    """SIGSTOP for 0.3 s, 0.5 s into a realtime run: the plant's watchdog trips (wall-clock timing)."""
    run = _cli_run(tmp_path, "--mode", "realtime", "--duration", "2.0", "--no-record",
                   *(a for o in faults("controller_pause", 0.5, 0.3) for a in ("--set", o)))
    assert any("paused (SIGSTOP)" in e for e in run["events"]) and any("resumed (SIGCONT)" in e for e in run["events"])
    assert run["failsafe"]["plant_events"] >= 1
    assert run["faults"] == [{"name": "controller_pause", "start_s": 0.5, "end_s": 0.8}]
