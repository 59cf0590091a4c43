"""Order of the plant's time stepping with moving fins and steady fields held per step.

RK4 is fourth order, but the plant holds three slow inputs over each step: the mesh fields, the
servo angle and the fin increments' alpha/beta (``plant.stepping``). Held at the step's start
they make the whole scheme first order; held at the step's midpoint (what the plant does) the
scheme is second order. Here the fins sweep open loop through the wake, bow wave and turbulence of
the combined scenario and the step is halved twice: the error must fall about fourfold each time
(Richardson), and the held fields must agree with fields evaluated at every stage.
"""

import dataclasses

import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.simulation import setup_run
from plant.fins.actuators import make_actuators
from plant.environment import hold_steady_fields
from plant.plant import Plant

DURATION_NS = 1_500_000_000
SAMPLE_NS = 10_000_000
AMPLITUDE_RAD = 0.4  # the servo follows it below its 400 deg/s slew limit at these frequencies


@pytest.fixture(scope="module")
def setup():
    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml")
    # the receiver closes from 3 m at once: the bow wave's gradients act during the short run
    bw = dataclasses.replace(cfg.bow_wave, start_behind_drogue_m=3.0)
    return setup_run(dataclasses.replace(cfg, bow_wave=bw), duration_s=DURATION_NS * 1e-9)


def drogue_path(s, dt_ns: int, held: bool, amplitude_rad: float = AMPLITUDE_RAD) -> np.ndarray:
    """Drogue position (K, 3), m, every 10 ms, with both fins swept sinusoidally about trim."""
    env = hold_steady_fields(s.env) if held else s.env
    act = make_actuators(s.table, s.u_trim, 0.02, np.radians(400.0), 0.0)
    plant = Plant(s.model, env, s.reference.state(), dt_ns, actuators=act)
    n = s.model.n
    out = []
    for t_ns in range(0, DURATION_NS, SAMPLE_NS):
        t = t_ns * 1e-9
        plant.command_fins(s.u_trim + amplitude_rad * np.array([np.sin(2 * np.pi * 1.3 * t),
                                                                np.sin(2 * np.pi * 0.7 * t + 1.0)]))
        plant.advance(SAMPLE_NS // dt_ns)
        out.append(plant.y[3 * n - 3: 3 * n].copy())
    return np.array(out)


@pytest.fixture(scope="module")
def paths(setup):
    return {dt: drogue_path(setup, dt, held=True) for dt in (5_000_000, 2_500_000, 1_250_000)}


def test_the_sweep_really_moves_the_drogue(setup, paths):
    """The fin path matters here: the fins alone move the drogue by centimetres."""
    still = drogue_path(setup, 5_000_000, held=True, amplitude_rad=0.0)
    assert np.abs(paths[5_000_000] - still).max() > 0.02


def test_held_inputs_converge_at_second_order(paths):
    e_coarse = np.abs(paths[5_000_000] - paths[2_500_000]).max()
    e_fine = np.abs(paths[2_500_000] - paths[1_250_000]).max()
    assert e_fine > 0.0
    # first order would give 2, second order 4; the gust (piecewise linear in time) and the mesh
    # fields (piecewise linear in space) keep it from a clean 4
    assert e_coarse / e_fine > 3.0, (e_coarse, e_fine)
    # Richardson estimate of the error at the shipped 2.5 ms step: a few micrometres
    assert e_fine / 3.0 < 5e-5


def test_held_fields_match_per_stage_fields(setup, paths):
    per_stage = drogue_path(setup, 2_500_000, held=False)
    assert np.abs(per_stage - paths[2_500_000]).max() < 5e-5
