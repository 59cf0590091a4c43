"""Validation runs of the paper's section 3.5 scenarios, controlled vs uncontrolled.

The full 7 s runs of all four scenarios are slow-marked (``make test-slow``); a CI-sized run of
the bow-wave case with noisy sensors stays in the default suite.
"""

import dataclasses

import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.simulation import simulate


def cfg_for(name, **scen):
    cfg = load_config(CONFIG_DIR / "scenarios" / f"{name}.toml")
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, **scen))


def test_ci_sized_bow_wave_with_noisy_sensors():
    cfg = cfg_for("bow_wave", duration_s=7.0)
    on, off = simulate(cfg, control=True), simulate(cfg, control=False)
    # measured with the shipped design (seed 1): 10 %; the aft fin ends at its limit (authority bound)
    assert on["peak_deviation_m"]["radial"] < 0.95 * off["peak_deviation_m"]["radial"]
    assert on["failsafe_events"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bow_wave", "turbulence", "combined"])
@pytest.mark.parametrize("ideal", [True, False])
def test_control_reduces_the_peak_deviation(name, ideal):
    """Measured (seed 1): bow wave 8-10 %, turbulence 6 %, combined 5-6 % (fin authority bound)."""
    cfg = cfg_for(name, ideal_sensors=ideal)
    on, off = simulate(cfg, control=True), simulate(cfg, control=False)
    ratio = 1 - on["peak_deviation_m"]["radial"] / off["peak_deviation_m"]["radial"]
    assert ratio > {"bow_wave": 0.05, "turbulence": 0.03, "combined": 0.03}[name]
    assert on["out_of_mesh_lookups"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4])
def test_combined_suppression_over_seeds(seed):
    cfg = cfg_for("combined")
    on, off = simulate(cfg, control=True, seed=seed), simulate(cfg, control=False, seed=seed)
    assert on["peak_deviation_m"]["radial"] < off["peak_deviation_m"]["radial"]


@pytest.mark.slow
def test_wake_held_with_noisy_sensors():
    r = simulate(cfg_for("wake"), control=True)
    assert r["peak_deviation_m"]["radial"] < 0.1
