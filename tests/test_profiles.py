"""Profiles `paper` and `physics` (issue 15): what they set, the gust scope in the kernel path,
the quasi-static gust response, the fin table's force scale and model check, and that the
base configurations (no profile) still give today's trajectories bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.fins_config import check_table_model, fin_model_params, load_config_fin_table
from drogue_hil.schema import ConfigError
from drogue_hil.validate import frequency_responses, quasi_static_offset
from plant.dynamics import rhs
from plant.environment import ON_GUST_DROGUE_ONLY, make_environment
from plant.fins.model import AFT, FORWARD, FinModelParams
from plant.fins.table import FinTable, scale_control_increments
from plant.model import make_work
from plant.turbulence import GustTrack

V = 165.3


def cfg(scenario="turbulence", profile=None, overrides=()):
    return load_config(resolve_scenario_path(scenario), profile=profile, overrides=overrides)


def test_profiles_set_the_two_readings():
    paper, physics, base = cfg(profile="paper"), cfg(profile="physics"), cfg()
    assert (base.turbulence.scope, base.turbulence.filter) == ("hose_and_drogue", "dryden")
    assert (paper.turbulence.scope, paper.turbulence.filter) == ("drogue", "dryden")
    assert (physics.turbulence.scope, physics.turbulence.filter) == ("hose_and_drogue", "dryden")
    assert paper.fins.table == base.fins.table and paper.fins.force_scale == 1.0
    assert physics.fins.table == "aero/strake_fins_physics.csv" and physics.fins.force_scale == 1.0
    assert fin_model_params(base) == FinModelParams() == fin_model_params(paper)
    assert fin_model_params(physics).layered and not fin_model_params(base).layered
    assert paper.profile == "paper" and base.profile == ""


def test_physics_table_agrees_with_its_model_and_a_mismatch_is_refused():
    physics = cfg(profile="physics")
    check_table_model(physics)  # the shipped physics table is what its keys generate
    with pytest.raises(ConfigError, match="fins.table.*vortex_lift"):
        check_table_model(cfg(profile="physics", overrides=["fins.vortex_lift=false"]))
    with pytest.raises(ConfigError, match="incidence_deg"):
        check_table_model(cfg(overrides=["fins.incidence_deg=20"]))


def _constant_track(g):
    return GustTrack(t0_s=0.0, dt_s=1.0, gust_T_mps=np.tile(np.asarray(g, float), (2, 1)), V_mps=1.0, x_ref_m=0.0)


@pytest.fixture(scope="module")
def chain():
    """A straight 10-link chain trailing aft and the rhs inputs, no fins."""
    from drogue_hil.assembly import model_from_config
    from drogue_hil.flight import flight_condition

    c = dataclasses.replace(cfg(), hose=dataclasses.replace(cfg().hose, segments=10))
    fc = flight_condition(c)
    model = model_from_config(c, fc)
    n = model.n
    P = model.p0_T + np.outer(np.arange(1, n + 1) * 0.5, [-1.0, 0.0, 0.1])
    y = np.zeros(6 * n + 7)
    y[: 3 * n] = P.ravel()
    y[6 * n] = 1.0
    return model, y, fc.airspeed_mps


@pytest.mark.parametrize("scope", ["hose_and_drogue", "drogue"])
def test_gust_scope_decides_which_nodes_see_the_gust(chain, scope):
    model, y, airspeed = chain
    n = model.n
    g = np.array([0.3, 2.0, -1.0])
    env = make_environment((-airspeed, 0.0, 0.0), n + 1, gust=_constant_track(g), gust_scope=scope)
    assert env.params.on[ON_GUST_DROGUE_ONLY] == (scope == "drogue")
    work = make_work(n)
    rhs(0.0, y, np.zeros_like(y), model, env, np.zeros(6), work)
    mean = np.array([-airspeed, 0.0, 0.0])
    hose_air = np.tile(mean + (g if scope == "hose_and_drogue" else 0.0), (n, 1))
    np.testing.assert_array_equal(work.W[:n], hose_air)  # the drogue-only scope: hose in the mean flow
    np.testing.assert_allclose(work.v_rel_T, mean + g, rtol=0, atol=1e-12)  # the drogue sees the gust either way


def test_unknown_scope_is_refused():
    with pytest.raises(ValueError, match="gust_scope"):
        make_environment((-V, 0.0, 0.0), 3, gust_scope="hose")


def test_quasi_static_lateral_offset_slope_is_the_trail_hose_wide():
    """A uniform lateral gust turns the relative wind by v/V about the vertical, which gravity does
    not see: the whole equilibrium turns with it, so d y / d(v/V) = trail (closed form)."""
    physics = cfg(profile="physics", overrides=["wake.enabled=false"])
    r = quasi_static_offset(physics, [-1.0, 1.0], "hose_and_drogue")
    assert 19.0 < r["trail_m"] < 20.0  # a 20 m hose trailing nearly straight aft
    assert r["slope_m"] == pytest.approx(r["trail_m"], rel=0.05)
    # at the drogue alone the hose resists: a fraction of it
    d = quasi_static_offset(physics, [-1.0, 1.0], "drogue")
    assert 0.1 * r["trail_m"] < d["slope_m"] < 0.6 * r["trail_m"]
    # the linear model of the validation figures has the same static gains (m per m/s)
    fr = frequency_responses(physics, [1e-4])["H"]
    assert abs(fr["gust_v_hose_and_drogue"]["y"][0]) == pytest.approx(r["slope_m"] / r["airspeed_mps"], rel=0.02)
    assert abs(fr["gust_v_drogue"]["y"][0]) == pytest.approx(d["slope_m"] / d["airspeed_mps"], rel=0.02)


def test_force_scale_scales_the_ring_dependent_part_only():
    tab = FinTable.load(resolve_scenario_path("turbulence").parent.parent / "aero" / "strake_fins.csv")
    assert scale_control_increments(tab, 1.0) is tab
    k = 2.5
    scaled = scale_control_increments(tab, k)
    mean = tab.data.mean(axis=3, keepdims=True)
    np.testing.assert_allclose(scaled.data.mean(axis=3, keepdims=True), mean, rtol=0, atol=1e-15)
    np.testing.assert_allclose(scaled.data - mean, k * (tab.data - mean), rtol=1e-12, atol=1e-15)
    # at alpha = beta = 0 the increments are each pair's rotating force: its magnitude scales by k
    ia, ib = tab.n_alpha // 2, tab.n_beta // 2
    for fin in (FORWARD, AFT):
        f0 = np.hypot(tab.data[fin, ia, ib, :, 1], tab.data[fin, ia, ib, :, 2])
        f1 = np.hypot(scaled.data[fin, ia, ib, :, 1], scaled.data[fin, ia, ib, :, 2])
        np.testing.assert_allclose(f1, k * f0, rtol=1e-6)
    via_config = load_config_fin_table(cfg(overrides=["fins.force_scale=2.5"]))
    np.testing.assert_array_equal(via_config.data, scaled.data)


# Recorded on the code before issue 15 (7 s, seed 1, no profile, fins at trim): the drogue's
# position (tanker axes, m) at t = 1, 2, ..., 7 s. Compiled numpy/numba kernels round differently
# on different CPUs (SIMD transcendental functions), so the cross-machine check is to 1 um; the
# bit-for-bit promise is checked on one machine below (the profile machinery at its defaults).
BEFORE_P_D_T = {"combined": [
    [-39.680530962666055, 13.071229175373714, 5.259216532129604],
    [-39.643972838395605, 13.773779075360903, 5.251258108698252],
    [-38.8884754409416, 13.345816198468945, 8.33037221054183],
    [-39.539290672509765, 12.998724260946293, 5.648819491634305],
    [-39.39224886876864, 12.719011314353484, 6.706951916354556],
    [-39.48855806454952, 12.253975954239678, 6.2743137782027265],
    [-39.60777884266379, 13.082897293488696, 5.708580033185824]]}


@pytest.mark.parametrize("scenario", ["combined"])
def test_default_path_is_the_one_before_profiles(scenario):
    from drogue_hil.simulation import simulate

    base = simulate(cfg(scenario), control=False)
    s = base["_series"]
    idx = [int(np.searchsorted(s["t_s"], t - 1e-9)) for t in range(1, 8)]
    np.testing.assert_allclose(s["p_D_T"][idx], BEFORE_P_D_T[scenario], rtol=0, atol=1e-6)
    # the profile keys at their base values take the very same path, bit for bit
    explicit = simulate(cfg(scenario, overrides=["turbulence.scope='hose_and_drogue'", "turbulence.filter='dryden'",
                                                 "fins.force_scale=1.0"]), control=False)
    assert explicit["trajectory_digest"] == base["trajectory_digest"]


def test_validate_command_and_fin_layer_figure(tmp_path):
    from drogue_hil.cli import build_parser
    from drogue_hil.validate import LAYERS, figure_fin_layers

    args = build_parser().parse_args(["validate", "--out", str(tmp_path), "--seeds", "3"])
    assert args.seeds == 3 and args.out == tmp_path
    physics = cfg(profile="physics")
    forces = figure_fin_layers(tmp_path / "fin_layers.png", physics)
    assert (tmp_path / "fin_layers.png").stat().st_size > 10_000
    assert list(forces) == [name for name, _ in LAYERS]
    assert forces["slender wing"] == pytest.approx(133.1, abs=0.3)  # the shipped table's 68.6 + 64.6 N
    p = fin_model_params(physics)
    full = sum(abs(p.normal_coefficient_at_zero_crossflow(f)) for f in (FORWARD, AFT))
    assert forces["+ local q"] / forces["slender wing"] == pytest.approx(
        full / sum(abs(FinModelParams().normal_coefficient_at_zero_crossflow(f)) for f in (FORWARD, AFT)), rel=1e-12)
