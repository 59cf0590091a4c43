"""A campaign whose grid changes the plant designs the controller for each grid point itself
(drogue_hil.redesign, drogue_hil.campaign.engine.with_designs): one gains file per point, named
by a hash of what the design reads, reused by a rerun, and never when a gains file is named."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drogue_hil.campaign import parse_spec, plan, run_campaign
from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.redesign import design_key, needs_design
from flight_controller.gains import Gains

from test_campaign import write_spec


def test_which_grid_keys_need_a_design():
    assert needs_design(["fins.force_scale"]) and needs_design(["flight.mach", "turbulence.intensity"])
    assert needs_design(["design.bryson_force_n"])
    assert not needs_design(["turbulence.intensity", "scenario.ideal_sensors", "bow_wave.closing_speed_mps"])
    assert not needs_design(["fins.force_scale", "design.gains_file"])  # naming a file means using it


def test_design_key_follows_what_the_design_reads():
    cfg = load_config(resolve_scenario_path("turbulence"), profile="paper")
    key = design_key(cfg)
    assert key == design_key(dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, gains_file="x.toml")))
    assert key == design_key(dataclasses.replace(cfg, turbulence=dataclasses.replace(cfg.turbulence,
                                                                                    intensity="light")))
    assert key != design_key(dataclasses.replace(cfg, fins=dataclasses.replace(cfg.fins, force_scale=1.5)))
    assert key != design_key(dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, bryson_force_n=90.0)))
    # the observer's measurement noise comes from the sensor suite
    dgps = dataclasses.replace(cfg.sensors.dgps, sigma_m=0.05)
    assert key != design_key(dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, dgps=dgps)))


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("designs")
    spec = write_spec(tmp / "s.toml", seeds=(1, 1), control=(True,), duration_s=0.2,
                      grid={"design.bryson_force_n": [90.0]})
    out = tmp / "out"
    first = run_campaign(plan(parse_spec(spec)), out, workers=0, quiet=True, plots=False)
    return spec, out, first


def test_each_grid_point_gets_its_own_design(designed):
    spec, out, first = designed
    (d,) = first["designs"]
    assert d["designed_now"] and d["nonlinear_check"]["passed"]
    assert d["point"] == {"design.bryson_force_n": 90.0}
    gains = Gains.load(d["gains_file"])
    shipped = Gains.load(resolve_scenario_path("turbulence").parent.parent / "gains" / "paper.toml")
    # R of the force design is (unit / bryson_force_n)^2: the profile's force shipped, 90 N at this point
    f_shipped = load_config(resolve_scenario_path("turbulence"), profile="paper").design.bryson_force_n
    assert f_shipped != 90.0
    np.testing.assert_allclose(np.diag(gains.lqr_R) / np.diag(shipped.lqr_R), (f_shipped / 90.0) ** 2, rtol=1e-9)
    assert first["completed"] == 1 and first["failed"] == 0


def test_a_rerun_reuses_the_design_and_a_named_gains_file_is_used_as_is(designed, tmp_path):
    spec, out, first = designed
    again = run_campaign(plan(parse_spec(spec)), out, workers=0, quiet=True, plots=False)
    assert again["designs"][0]["gains_file"] == first["designs"][0]["gains_file"]
    assert not again["designs"][0]["designed_now"] and again["executed"] == 0
    named = run_campaign(plan(parse_spec(spec), sets=("design.gains_file='gains/paper.toml'",)), tmp_path / "o",
                         workers=0, quiet=True, plots=False)
    assert named["designs"] == [] and named["completed"] == 1


def test_a_point_whose_design_fails_fails_its_controlled_runs_and_the_rest_go_on(tmp_path, monkeypatch):
    import drogue_hil.redesign as redesign

    shipped = resolve_scenario_path("turbulence").parent.parent / "gains" / "paper.toml"

    def flaky(cfg, cache_dir, progress=None):  # no real design: this is about the bookkeeping
        if cfg.design.bryson_force_n == 80.0:
            raise RuntimeError("the controller destabilizes the full plant (test)")
        return shipped, None, False

    monkeypatch.setattr(redesign, "gains_for", flaky)
    spec = write_spec(tmp_path / "s.toml", seeds=(1, 1), control=(True, False), duration_s=0.2,
                      grid={"design.bryson_force_n": [80.0, 100.0]})
    r = run_campaign(plan(parse_spec(spec)), tmp_path / "out", workers=0, quiet=True, plots=False)
    bad, good = r["designs"]
    assert "destabilizes" in bad["error"] and bad["gains_file"] is None and good["gains_file"]
    assert r["failed"] == 1 and r["completed"] == 3  # the failed point's controlled run only


def test_the_authority_maps_force_axis_is_the_sum_of_the_pair_forces():
    from drogue_hil.campaign.plots import disc_force_n

    # docs/parameters.md: both pairs 133 N (paper table), 211 N (physics table); scaled by k
    paper = load_config(resolve_scenario_path("combined"), profile="paper")
    physics = load_config(resolve_scenario_path("combined"), profile="physics")
    assert disc_force_n(paper) == pytest.approx(133.0, rel=0.02)
    assert disc_force_n(physics) == pytest.approx(211.0, rel=0.02)
    doubled = load_config(resolve_scenario_path("combined"), profile="physics", overrides=("fins.force_scale=2.0",))
    assert disc_force_n(doubled) == pytest.approx(2.0 * disc_force_n(physics), rel=1e-9)
