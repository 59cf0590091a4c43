"""The plant's stepping entry points: one call sampling the drogue's motion on the way equals
stopping there (bit for bit), and a state that goes non-finite stops the run with a clear error.

The plant side relies on the first (``drogue_hil.plant_side.PlantSide.advance_to`` makes one kernel
call a controller tick and runs the 200 Hz IMU on the motion sampled halfway), so a difference here
would break the promise that in-process, lockstep and realtime runs see the same samples.
"""

import dataclasses

import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.simulation import setup_run
from plant.fins.actuators import make_actuators
from plant.stepping import MOTION_COLUMNS
from plant.environment import hold_steady_fields
from plant.plant import Plant

DT_NS = 2_500_000
EVERY_NS = 5_000_000


@pytest.fixture(scope="module")
def setup():
    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml")
    bw = dataclasses.replace(cfg.bow_wave, start_behind_drogue_m=3.0)  # the bow wave acts at once
    return setup_run(dataclasses.replace(cfg, bow_wave=bw), duration_s=0.5)


def make_plant(s) -> Plant:
    act = make_actuators(s.table, s.u_trim, 0.02, np.radians(400.0), 0.0)
    return Plant(s.model, hold_steady_fields(s.env), s.reference.state(), DT_NS, actuators=act)


def command(plant: Plant, s, t_ns: int) -> None:
    t = t_ns * 1e-9
    plant.command_fins(s.u_trim + 0.4 * np.array([np.sin(2 * np.pi * 1.3 * t), np.sin(2 * np.pi * 0.7 * t + 1.0)]))


def test_sampled_call_equals_stopping_at_every_sample(setup):
    stopping, sampled = make_plant(setup), make_plant(setup)
    tick_ns = 10_000_000
    rows_seen = 0
    for t_ns in range(0, 300_000_000, tick_ns):
        command(stopping, setup, t_ns)
        command(sampled, setup, t_ns)
        expected = []
        for _ in range(tick_ns // EVERY_NS):
            stopping.advance(EVERY_NS // DT_NS)
            expected.append(np.concatenate(stopping.drogue_motion()))
        rows = sampled.advance_sampled(tick_ns // DT_NS, EVERY_NS)
        assert rows.shape == (tick_ns // EVERY_NS - 1, MOTION_COLUMNS)
        np.testing.assert_array_equal(rows, np.array(expected[:-1]))
        np.testing.assert_array_equal(np.concatenate(sampled.drogue_motion()), expected[-1])
        rows_seen += len(rows)
    assert sampled.t_ns == stopping.t_ns == 300_000_000
    np.testing.assert_array_equal(sampled.y, stopping.y)
    np.testing.assert_array_equal(sampled.actuators.state.angle_rad, stopping.actuators.state.angle_rad)
    np.testing.assert_array_equal(sampled.work.tension, stopping.work.tension)
    assert rows_seen == 30
    assert np.ptp(np.array(expected)[:, 3:6], axis=0).max() > 0.1  # the drogue accelerates: rows differ


def test_sampling_off_grid_and_over_many_points(setup):
    """Starting between grid points, and more grid points than the buffer first had."""
    a, b = make_plant(setup), make_plant(setup)
    a.advance(1)
    b.advance(1)  # t = 2.5 ms: the grid points passed are 5, 10, ..., 45 ms
    rows = b.advance_sampled(19, EVERY_NS)  # to 50 ms
    expected = []
    while a.t_ns < 50_000_000:
        a.advance(1)
        if a.t_ns % EVERY_NS == 0 and a.t_ns < 50_000_000:
            expected.append(np.concatenate(a.drogue_motion()))
    assert rows.shape == (9, MOTION_COLUMNS)
    np.testing.assert_array_equal(rows, np.array(expected))
    np.testing.assert_array_equal(a.y, b.y)


def test_bad_sampling_period_is_refused(setup):
    with pytest.raises(ValueError, match="every_ns"):
        make_plant(setup).advance_sampled(4, 0)


@pytest.mark.parametrize("sampled", [False, True], ids=["advance", "advance_sampled"])
def test_non_finite_state_stops_with_the_time(setup, sampled):
    plant = make_plant(setup)
    plant.advance(4)
    plant.y[5] = np.nan  # a hose node's position: the kernels propagate it
    with pytest.raises(FloatingPointError, match="non-finite at t = 0.020 s"):
        plant.advance_sampled(4, EVERY_NS) if sampled else plant.advance(4)
