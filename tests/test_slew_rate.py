"""The rings' slew limit travels with the gains: the design writes the plant's
``fins.servo_rate_max_deg_s`` into the gains file (``meta.slew_rate_dps``), and both laws slew at it."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flight_controller import fixedpoint as fp
from flight_controller.gains import Gains, GainsError, dumps, to_document
from flight_controller.law import FixedLaw, FloatLaw
from flight_controller.params import LawParams, law_params_for, slew_rate_range_dps
from flight_controller import toml_writer

from test_gains_file import GAINS

PAPER = Gains.load("configs/gains/paper.toml")


def test_the_slew_limit_round_trips_and_is_optional(tmp_path):
    assert GAINS.slew_rate_dps is None and "slew_rate_dps" not in to_document(GAINS)["meta"]
    g = dataclasses.replace(GAINS, slew_rate_dps=900.0)
    path = tmp_path / "g.toml"
    path.write_text(dumps(g))
    assert tomllib.loads(path.read_text())["meta"]["slew_rate_dps"] == 900.0
    back = Gains.load(path)
    assert back.slew_rate_dps == 900.0 and dumps(back) == path.read_text()
    assert law_params_for(back) == LawParams(slew_rate_dps=900.0)
    assert law_params_for(GAINS) == LawParams()


@pytest.mark.parametrize("bad", [0.0, -400.0, 3600.5, 1e6, "fast", True])
def test_a_bad_slew_limit_names_file_and_key(tmp_path, bad):
    doc = to_document(GAINS)
    doc["meta"]["slew_rate_dps"] = bad
    path = tmp_path / "bad.toml"
    path.write_text(toml_writer.dumps(doc))
    with pytest.raises(GainsError, match=r"key 'meta\.slew_rate_dps'") as info:
        Gains.load(path)
    assert str(path) in str(info.value)
    lo, hi = slew_rate_range_dps()
    assert (lo, hi) == (1.0, 3600.0)


def _largest_step_deg(law, ticks: int = 40) -> float:
    """Largest per-tick ring move (deg) while the DGPS says the drogue is 1 m starboard and 1 m low."""
    g = law.gains if isinstance(law, FloatLaw) else law.fixed.source
    dt_ns = round(g.dt_s * 1e9)
    y = {grp.name: grp.y_trim.copy() for grp in g.groups}
    y["dgps"] = y["dgps"] + np.array([1.0, 1.0])
    prev, largest = None, 0.0
    for k in range(1, ticks + 1):
        now = k * dt_ns
        cmd = law.step(now, {name: (now, v) for name, v in y.items()})
        u = np.asarray(cmd.u_rad, dtype=float)
        if prev is not None:
            d = (u - prev + math.pi) % (2 * math.pi) - math.pi
            largest = max(largest, float(np.max(np.abs(d))))
        prev = u
    return math.degrees(largest)


@pytest.mark.parametrize("rate_dps", [None, 250.0, 800.0])
@pytest.mark.parametrize("make", [FloatLaw, FixedLaw.from_gains], ids=["float", "fixed"])
def test_both_laws_slew_at_the_gains_limit_and_no_faster(rate_dps, make):
    gains = dataclasses.replace(PAPER, slew_rate_dps=rate_dps)
    step_deg = (400.0 if rate_dps is None else rate_dps) * gains.dt_s
    largest = _largest_step_deg(make(gains))
    lsb_deg = 360.0 * 2.0 ** -fp.BAM_BITS
    # a 1 m miss asks for the whole disc: some ring moves at the limit, none beyond it
    assert largest == pytest.approx(step_deg, abs=2 * lsb_deg)


def test_an_explicit_law_parameter_still_wins():
    gains = dataclasses.replace(PAPER, slew_rate_dps=800.0)
    assert _largest_step_deg(FloatLaw(gains, LawParams(slew_rate_dps=400.0))) == pytest.approx(4.0, abs=1e-9)


def test_a_run_whose_plant_slews_otherwise_than_its_law_is_told(tmp_path):
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.simulation import load_controller, slew_mismatch

    cfg = load_config(resolve_scenario_path("wake"), profile="paper")
    gains, _ = load_controller(cfg)  # the shipped gains: designed for the plant's 400 deg/s
    assert gains.slew_rate_dps == cfg.fins.servo_rate_max_deg_s and slew_mismatch(cfg, gains) is None
    fast = load_config(resolve_scenario_path("wake"), profile="paper", overrides=["fins.servo_rate_max_deg_s=900.0"])
    with pytest.warns(UserWarning, match=r"the law slews at 400 deg/s, the plant's rings at "
                                         r"fins.servo_rate_max_deg_s = 900 deg/s"):
        load_controller(fast)
    assert slew_mismatch(fast, dataclasses.replace(gains, slew_rate_dps=900.0)) is None


def test_a_campaign_over_the_slew_limit_draws_suppression_against_it(tmp_path):
    import warnings as _warnings

    from drogue_hil.campaign.engine import run_campaign
    from drogue_hil.campaign.spec import parse_spec, plan

    spec = tmp_path / "rate.toml"
    spec.write_text('[campaign]\nname = "rate"\nscenario = "turbulence"\nseeds = [1, 1]\ncontrol = [true, false]\n'
                    'mode = "simulate"\nduration_s = 0.5\nprofile = "paper"\n[grid]\n'
                    '"fins.servo_rate_max_deg_s" = [400.0, 800.0]\n')
    # the shipped gains for both points (no design): the 800 deg/s point warns of the mismatch
    p = plan(parse_spec(spec), sets=["design.gains_file=gains/paper.toml"])
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", UserWarning)
        s = run_campaign(p, tmp_path / "out", workers=0, quiet=True)
    assert s["completed"] == 4
    drawn = {Path(f).name: Path(f) for f in s["plots"]}
    assert "servo_rate.png" in drawn and "authority.png" not in drawn
    assert drawn["servo_rate.png"].stat().st_size > 10_000
