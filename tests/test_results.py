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


# ----------------------------------------------------------------------------- paper profile
#
# The default profile's force-unit design (configs/profiles/paper.toml, configs/gains/paper.toml):
# README's paper-profile table, 20-seed campaign medians; here five seeds (median) to keep it short.

PAPER_SEEDS = range(1, 6)


@pytest.fixture(scope="module")
def paper_combined():
    from drogue_hil.simulation import load_gains, prepare_run

    cfg = load_config(CONFIG_DIR / "scenarios" / "combined.toml", profile="paper")
    prepared = prepare_run(cfg, gains=load_gains(cfg))
    on = [simulate(cfg, control=True, seed=s, prepared=prepared) for s in PAPER_SEEDS]
    off = [simulate(cfg, control=False, seed=s, prepared=prepared) for s in PAPER_SEEDS]
    return on, off


def test_paper_profile_force_design_takes_most_of_the_combined_disturbances(paper_combined):
    """README (20 seeds): median suppression 76 % (p10-p90 62-80 %), controlled peak 0.163 m; the
    bounds below are the line-tracking design's floor (the exact allocation gave 60 %)."""
    on, off = paper_combined
    s = sorted(suppression(a, b) for a, b in zip(on, off))
    assert s[len(s) // 2] > 0.62
    assert min(s) > 0.5  # no seed made worse
    assert sorted(a["peak_deviation_m"]["radial"] for a in on)[len(on) // 2] < 0.25
    assert all(a["failsafe_events"] == 0 for a in on)


def test_paper_profile_force_design_holds_the_bow_wave_and_the_wake():
    """README: bow wave 75 % (0.145 m, inside Rc); wake held within 17 mm (median of 20 seeds) on
    noisy sensors."""
    bow = load_config(CONFIG_DIR / "scenarios" / "bow_wave.toml", profile="paper")
    on, off = simulate(bow, control=True), simulate(bow, control=False)
    assert suppression(on, off) > 0.68
    assert on["within_capture_radius"] and not off["within_capture_radius"]
    wake = load_config(CONFIG_DIR / "scenarios" / "wake.toml", profile="paper")
    assert simulate(wake, control=True)["peak_deviation_m"]["radial"] < 0.02  # the wake hold; seed 1: 18 mm


@pytest.mark.xfail(strict=True, reason="paper profile, force design at fins.force_scale = 1: median 76 % on combined, "
                                       "controlled peak 0.163 m (README); k = 1.25-1.3 reaches 80 % but not 0.1 m with this "
                                       "design (README, authority map)")
def test_paper_goal_in_the_paper_profile(paper_combined):
    on, off = paper_combined
    s = sorted(suppression(a, b) for a, b in zip(on, off))
    peaks = sorted(a["peak_deviation_m"]["radial"] for a in on)
    assert s[len(s) // 2] >= 0.8 and peaks[len(peaks) // 2] <= 0.1
