"""The closed-loop results of the README (issue 4, paper section 3.5): the four scenarios,
uncontrolled against controlled, noisy and ideal sensors, 7 s, seed 1, shipped gains.

Each run takes a fraction of a second, so the whole table runs by default. The bounds are the
README's figures with some room; the paper's 80 % under combined disturbances is not reached
(severe MIL-F-8785C turbulence moves the drogue metres, beyond what the Fig. 10 fins can push
against: see the README) and stays here as a strict xfail, so that reaching it is noticed.
"""

from __future__ import annotations

import dataclasses

import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.simulation import simulate


def run(name: str, ideal: bool) -> tuple[dict, dict]:
    cfg = load_config(CONFIG_DIR / "scenarios" / f"{name}.toml")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, ideal_sensors=ideal))
    return simulate(cfg, control=True), simulate(cfg, control=False)


def suppression(on: dict, off: dict) -> float:
    return 1.0 - on["peak_deviation_m"]["radial"] / off["peak_deviation_m"]["radial"]


@pytest.mark.parametrize("ideal", [False, True], ids=["noisy", "ideal"])
def test_wake_equilibrium_is_held(ideal):
    on, off = run("wake", ideal)
    assert off["peak_deviation_m"]["radial"] < 1e-6  # the reference is the wake equilibrium
    assert on["peak_deviation_m"]["radial"] < (0.02 if not ideal else 1e-3)  # 10 mm of sensor noise
    assert on["failsafe_events"] == 0


@pytest.mark.parametrize("ideal, least", [(False, 0.70), (True, 0.62)], ids=["noisy", "ideal"])
def test_bow_wave_is_held_inside_the_capture_radius(ideal, least):
    on, off = run("bow_wave", ideal)
    assert off["peak_deviation_m"]["radial"] > 0.5  # 0.47 m outboard, 0.33 m up by contact
    assert suppression(on, off) > least  # README: 78 % noisy, 70 % ideal
    assert on["within_capture_radius"] and not off["within_capture_radius"]


@pytest.mark.parametrize("name", ["turbulence", "combined"])
@pytest.mark.parametrize("ideal", [False, True], ids=["noisy", "ideal"])
def test_severe_turbulence_is_reduced_a_little(name, ideal):
    """README: 9-13 %; the loop must help and not make things worse."""
    on, off = run(name, ideal)
    assert off["peak_deviation_m"]["radial"] > 2.0
    assert 0.05 < suppression(on, off) < 0.5
    assert on["failsafe_events"] == 0


@pytest.mark.xfail(strict=True, reason="severe MIL-F-8785C turbulence moves the drogue 2.8 m; the whole force disc "
                                       "of the Fig. 10 fins moves it 0.6-0.8 m sideways, 0.4 m down, 0.07 m up (README)")
def test_paper_goal_under_combined_disturbances():
    on, off = run("combined", False)
    assert suppression(on, off) >= 0.8 and on["peak_deviation_m"]["radial"] <= 0.1
