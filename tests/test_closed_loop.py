"""Design and closed loop in process (issue 4 groundwork): the linear model against the nonlinear
plant, a stable design, and the loop holding and correcting the drogue."""

import dataclasses

import control
import numpy as np
import pytest

from drogue_hil.config import CONFIG_DIR, load_config
from drogue_hil.assembly import trim
from drogue_hil.design import design, linearize, reduce_to_physical_state, write_gains
from drogue_hil.simulation import simulate
from plant.fins.actuators import make_actuators
from plant.plant import Plant


def scenario(name, tmp_path=None, **scen):
    cfg = load_config(CONFIG_DIR / "scenarios" / f"{name}.toml")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, **scen))
    if tmp_path is not None:
        cfg = dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, gains_file=str(tmp_path / "gains.toml")))
    return cfg


def test_linear_model_matches_nonlinear_fin_step():
    """A 3 deg forward-fin step: nonlinear plant, full linearization and 8-state reduction agree on y, z."""
    cfg = scenario("wake")
    model, env, tab, u0, eq = trim(cfg)
    lin = linearize(model, env, tab, u0, eq)
    red = reduce_to_physical_state(lin, 8)
    du = np.radians([3.0, 0.0])
    act = make_actuators(tab, u0 + du, 1e-4, 1e3, 0.0)
    pl = Plant(model, env, eq.state(), 1_000_000, actuators=act)
    T = np.arange(0, 2.0, 0.01)
    ys = []
    for _ in T:
        ys.append(pl.y[3 * (model.n - 1): 3 * model.n][1:] - eq.P_T[-1][1:])
        pl.advance(10)
    ys = np.array(ys)
    yl = control.forced_response(red, T, np.tile(du[:, None], (1, T.size))).outputs[:2].T
    assert np.abs(ys).max() > 0.01  # the step really moves the drogue
    assert np.abs(yl - ys).max() < 0.05 * np.abs(ys).max()


def test_design_is_stable_with_margins(tmp_path):
    cfg = scenario("combined", tmp_path)
    r = design(cfg)
    assert np.max(np.abs(r.closed_loop_eigenvalues)) < 1.0
    for m in r.margins:
        assert m["gain_margin_db"] > 6.0 and m["phase_margin_deg"] > 30.0
        assert m["stability_margin"] > 0.3 and 20.0 < m["delay_margin_ms"] < 1e4
    assert r.checks["reduced_dc_gain_error"] < 1e-6
    # the reduced-order controller on the full linear plant with servos: stable
    assert r.checks["full_order_closed_loop_radius"] < 1.0
    path = write_gains(r, cfg)
    assert path.exists()


def test_design_refuses_a_controller_that_destabilizes_the_full_plant(tmp_path):
    """The 16-state design shipped earlier held the reduced model but excited a 1.8 Hz hose mode
    the reduction had dropped (full-order closed-loop radius 1.049): design must refuse it."""
    cfg = scenario("combined", tmp_path)
    cfg = dataclasses.replace(cfg, design=dataclasses.replace(
        cfg.design, reduced_order=16, q_position=100.0, observer_state_noise=1e-8, observer_input_noise_rad=0.05))
    with pytest.raises(RuntimeError, match="destabilizes the full"):
        design(cfg)


@pytest.fixture(scope="module")
def gains_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("gains")
    write_gains(design(scenario("combined", d)), scenario("combined", d))
    return d


def test_loop_holds_the_equilibrium_with_ideal_sensors(gains_dir):
    # 6 s: the spillover instability of the old design took 2.5 s to show
    r = simulate(scenario("wake", gains_dir, ideal_sensors=True, duration_s=6.0), control=True)
    assert r["peak_deviation_m"]["radial"] < 1e-3
    assert r["controller_modes"].get("FAILSAFE", 0) == 0


def test_force_allocation_holds_the_bow_wave_the_clipped_law_cannot(gains_dir, tmp_path):
    """The bow wave pushes the drogue 0.57 m up and outboard; holding it takes about 100 N, more
    than the +-45 deg linear law can ask of the rings (it ends pinned at that clip). Read as a
    force request and allocated exactly, the same gains use the whole force disc: measured 70 %
    less peak deviation with ideal sensors (77 % noisy), the clipped law about 10 %."""
    from flight_controller.gains import Gains

    cfg = scenario("bow_wave", gains_dir, ideal_sensors=True)
    on, off = simulate(cfg, control=True), simulate(cfg, control=False)
    suppression = 1.0 - on["peak_deviation_m"]["radial"] / off["peak_deviation_m"]["radial"]
    assert suppression > 0.6
    assert on["peak_deviation_m"]["radial"] < cfg.scenario.capture_radius_m
    s = on["_series"]
    travel = np.abs(np.angle(np.exp(1j * (s["cmd_rad"] - s["cmd_rad"][0])))).max()
    assert travel > np.radians(60.0)  # beyond the clip of the linear law
    # the same gains without the allocation: pinned at the clip, a small fraction of the effect
    clipped = dataclasses.replace(Gains.load(gains_dir / "gains.toml"), allocation=None)
    (tmp_path / "gains.toml").write_text(clipped.dumps())
    lin = simulate(scenario("bow_wave", tmp_path, ideal_sensors=True), control=True)
    assert 1.0 - lin["peak_deviation_m"]["radial"] / off["peak_deviation_m"]["radial"] < 0.25
    du = np.abs(np.angle(np.exp(1j * (lin["_series"]["cmd_rad"] - lin["_series"]["cmd_rad"][0]))))
    assert np.max(du) == pytest.approx(np.pi / 4, abs=1e-6)


def test_shipped_gains_file_is_current(tmp_path):
    """configs/gains/stabilization.toml is what `drogue-hil design combined` writes today."""
    from flight_controller.gains import Gains

    shipped = Gains.load(CONFIG_DIR / "gains" / "stabilization.toml")
    fresh = design(scenario("combined", tmp_path)).gains
    np.testing.assert_allclose(shipped.u_trim_rad, fresh.u_trim_rad, rtol=1e-9)
    # balanced states are defined up to their signs, which may differ between runs: compare what
    # is invariant under x -> S x: closed-loop poles and the loop K (zI - A)^-1 B
    for g in (shipped, fresh):
        assert g.K.shape == (2, 24)

    def invariants(g):
        poles = np.sort_complex(np.linalg.eigvals(g.A - g.B @ g.K))
        z = np.exp(1j * np.array([0.01, 0.1, 1.0]))
        loop = [g.K @ np.linalg.solve(zk * np.eye(g.A.shape[0]) - g.A, g.B) for zk in z]
        return poles, np.array(loop)

    assert shipped.allocation is not None and fresh.allocation is not None
    assert shipped.allocation.force_ratio == pytest.approx(fresh.allocation.force_ratio, rel=1e-12)
    (p1, l1), (p2, l2) = invariants(shipped), invariants(fresh)
    np.testing.assert_allclose(p1, p2, atol=1e-6)
    np.testing.assert_allclose(l1, l2, rtol=1e-5, atol=1e-8)


def test_missing_gains_file_is_a_clear_error(tmp_path):
    import subprocess
    import sys

    cfg = tmp_path / "s.toml"
    cfg.write_text(f'base = "{CONFIG_DIR / "scenarios" / "wake.toml"}"\n[design]\ngains_file = "{tmp_path / "none.toml"}"\n')
    # the profile's keys win over the file's: name the missing file on the command line too
    out = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "simulate", str(cfg), "--duration", "0.1", "--json",
                          "--set", f"design.gains_file={tmp_path / 'none.toml'}"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert "design.gains_file" in out.stderr and "drogue-hil design" in out.stderr


def test_simulate_compare_json_and_plot(tmp_path):
    import json
    import subprocess
    import sys

    png = tmp_path / "dev.png"
    out = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "simulate", "bow_wave", "--duration", "0.5",
                          "--compare", "--plot", str(png), "--json"], capture_output=True, text=True, timeout=300,
                         check=True)
    r = json.loads(out.stdout)
    assert r["control"] is True and "uncontrolled" in r and r["plot"] == str(png)
    # the bow wave has barely started at 0.5 s: the ratio is defined only above 1 mm of motion
    peak_off = r["uncontrolled"]["peak_deviation_m"]["radial"]
    if peak_off >= 1e-3:
        assert r["suppression_ratio"] == 1 - r["peak_deviation_m"]["radial"] / peak_off
    else:
        assert r["suppression_ratio"] is None
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
