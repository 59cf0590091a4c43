"""The paper's disturbance scenarios (section 3.5) in process, without control.

Short runs of the real scenario files: the summary contract, reproducibility, the wake reference
being an equilibrium of the dynamics, the bow wave's push (up and outboard), out-of-mesh handling.
"""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config, resolve_scenario_path
from drogue_hil.simulation import simulate

SCEN = CONFIG_DIR / "scenarios"
SUMMARY_KEYS = ("scenario", "seed", "control", "peak_deviation_m", "rms_deviation_m", "final_deviation_m",
                "within_capture_radius", "duration_s", "wall_s", "realtime_factor", "trajectory_digest",
                "out_of_mesh_lookups")


def scenario(name, **changes):
    cfg = load_config(resolve_scenario_path(name))
    for section, values in changes.items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **values)})
    return cfg


@pytest.mark.parametrize("name", ["wake", "bow_wave", "turbulence", "combined"])
def test_scenario_files_load(name):
    cfg = load_config(SCEN / f"{name}.toml")
    assert cfg.meta.name == name
    assert cfg.wake.enabled
    assert cfg.bow_wave.enabled == (name in ("bow_wave", "combined"))
    assert cfg.turbulence.enabled == (name in ("turbulence", "combined"))
    assert cfg.hose.segments == 40 and cfg.flight.mach == 0.5223


def test_cli_simulate_contract():
    out = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "simulate", "turbulence", "--no-control",
                          "--duration", "0.5", "--seed", "3", "--json"],
                         capture_output=True, text=True, timeout=300, check=True)
    r = json.loads(out.stdout)
    for k in SUMMARY_KEYS:
        assert k in r
    assert r["scenario"] == "turbulence" and r["seed"] == 3 and r["control"] is False
    assert r["duration_s"] == 0.5 and r["out_of_mesh_lookups"] == 0
    assert set(r["peak_deviation_m"]) == {"y", "z", "radial"}


def test_wake_reference_is_held_without_other_disturbances():
    """Started at the equilibrium found through the mesh walk, the dynamics stay there."""
    r = simulate(scenario("wake", scenario={"duration_s": 2.0}), control=False)
    assert r["peak_deviation_m"]["radial"] < 1e-4
    assert r["out_of_mesh_lookups"] == 0
    # the wake's downwash and sidewash move the drogue from its freestream position
    assert r["reference_position_m"][2] - 2.0 > 4.3  # sinkage below the pod, beyond the 4.01 m in freestream


def test_turbulence_seeded_and_reproducible():
    cfg = scenario("turbulence", scenario={"duration_s": 1.0})
    a, b, c = (simulate(cfg, seed=s_, control=False) for s_ in (5, 5, 6))
    assert a["trajectory_digest"] == b["trajectory_digest"]
    assert a["trajectory_digest"] != c["trajectory_digest"]
    assert a["peak_deviation_m"]["radial"] > 0.01


def test_bow_wave_pushes_the_drogue_up_and_outboard():
    """Paper Fig. 17: the approaching receiver pushes the drogue up (-Z) and outward (+Y, right pod)."""
    r = simulate(scenario("bow_wave"), control=False)
    fin = r["final_deviation_m"]
    assert fin["z"] < -0.1  # up
    assert fin["y"] > 0.2   # outboard
    assert r["out_of_mesh_lookups"] == 0
    # before the receiver is close the drogue has barely moved
    t, p = r["_series"]["t_s"], r["_series"]["p_D_T"]
    early = np.abs(p[t < 2.0] - r["reference_position_m"]).max()
    assert early < 0.25 * max(abs(fin["z"]), abs(fin["y"]))


def test_static_bow_wave_displacement_cli():
    out = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "equilibrium", "--scenario", "bow_wave", "--json"],
                         capture_output=True, text=True, timeout=300, check=True)
    r = json.loads(out.stdout)
    assert r["converged"] is True
    assert r["displacement_up_m"] > 0.1 and r["displacement_outboard_m"] > 0.2
    d = np.array(r["displacement_m"])
    wake = np.array(r["wake_only"]["drogue_position_m"])
    both = np.array(r["with_bow_wave"]["drogue_position_m"])
    np.testing.assert_allclose(both - wake, d, atol=1e-12)


def test_static_bow_wave_on_the_paradrogue_case():
    """Paper section 2.7: the Table 2 hose and paradrogue at 7620 m, Mach 0.63, move up and outward."""
    out = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "equilibrium", "--scenario", "bow_wave_static",
                          "--json"], capture_output=True, text=True, timeout=300, check=True)
    r = json.loads(out.stdout)
    assert r["converged"] is True
    assert r["displacement_up_m"] > 0.1 and r["displacement_outboard_m"] > 0.1
    assert r["wake_only"]["airspeed_mps"] == pytest.approx(0.63 * 309.669, rel=1e-4)


def test_points_outside_the_mesh_get_freestream_and_are_counted():
    """A wake mesh that ends 15 m aft of the pod: the drogue end of the hose is outside it."""
    cfg = scenario("wake", scenario={"duration_s": 0.2},
                   wake={"cells": 20_000, "model": {"domain_lo": [-15.0, -8.0, -5.0]}})
    r = simulate(cfg, control=False)
    assert r["out_of_mesh_lookups"] > 0
    assert np.isfinite(r["peak_deviation_m"]["radial"])


def test_steady_fields_held_per_step_match_per_stage_lookups():
    """Sampling the meshes once per step (at its midpoint) instead of at every RK stage changes the
    bow-wave drift by micrometres (plant.environment notes; held at the step's start it was 0.19 mm)."""
    held = simulate(scenario("bow_wave", scenario={"duration_s": 7.0}), control=False)
    stage = simulate(scenario("bow_wave", scenario={"duration_s": 7.0}, integration={"steady_fields": "per_stage"}),
                     control=False)
    d = np.abs(held["_series"]["p_D_T"] - stage["_series"]["p_D_T"]).max()
    assert d < 1e-5, d  # measured 0.2 um on a 0.57 m drift
    assert held["trajectory_digest"] != stage["trajectory_digest"]  # the two modes really differ
