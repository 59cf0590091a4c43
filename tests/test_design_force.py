"""The force-unit design (``design.input = "force"``, drogue_hil.design.design_force): a zero-bias
trim at the rings' opposition, the fin force at the drogue as the LQR's input, the polar allocation
in the gains, and the full-plant check."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from drogue_hil import assembly as A
from drogue_hil import design as D
from drogue_hil.config import CONFIG_DIR, load_config
from flight_controller.allocation import PolarAllocation
from plant.dynamics import rhs
from plant.model import make_work

SETS = ["design.input=force", "design.bryson_position_m=0.25", "design.bryson_force_n=50",
        "design.disturbance_states=false"]


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR / "scenarios" / "bow_wave.toml", overrides=SETS)


@pytest.fixture(scope="module")
def trimmed(cfg):
    return A.trim(cfg)


def test_trim_opposes_the_rings_and_leaves_only_the_pairs_difference(cfg, trimmed):
    model, env, tab, u0, eq = trimmed
    assert abs((u0[1] - u0[0]) % (2 * math.pi) - math.pi) < 1e-9
    f_f, f_a = (D.drogue_qs_n(model, env, eq) * c for c in D.pair_force_coefficients(tab))
    qs = D.drogue_qs_n(model, env, eq)
    c = A.fin_function(tab)(0.0, 0.0, u0[0], u0[1])
    # without crossflow the net fin force is the pairs' difference (4 N), not their sum (133 N)
    assert qs * math.hypot(c[1], c[2]) == pytest.approx(abs(f_f - f_a), abs=0.5)
    # at the trim's own angle of attack (the opposed pairs' couple tilts the drogue ~1 deg) the
    # plates' crossflow adds some: still a tenth of the sum
    c = A.fin_function(tab)(eq.alpha_rad, eq.beta_rad, u0[0], u0[1])
    assert qs * math.hypot(c[1], c[2]) < 0.12 * (f_f + f_a)


def test_force_input_puts_one_newton_on_the_drogue(cfg, trimmed):
    model, env, tab, u0, eq = trimmed
    fi = D.force_input(cfg, model, env, tab, eq, u0)
    work = make_work(model.n)
    y = eq.state()
    ydot = np.zeros_like(y)
    base = A.fin_function(tab)(eq.alpha_rad, eq.beta_rad, u0[0], u0[1])
    rhs(0.0, y, ydot, model, env, base, work)
    f0 = work.F_aero_T.copy()
    for j, axis in ((0, 1), (1, 2)):  # F_y starboard -> tanker Y, F_z down -> tanker Z (drogue ~ level)
        rhs(0.0, y, ydot, model, env, base + fi.coefficients_per_n[:, j], work)
        df = work.F_aero_T - f0
        assert df[axis] == pytest.approx(1.0, abs=0.05)
        assert np.hypot(*np.delete(df, axis)) < 0.05
    # the aft pair counts with its quasi-static equivalent at the forward station: weaker there
    # (its couple tilts the drogue against it), by the ratio of the two stations' DC compliances
    raw = D.pair_force_coefficients(tab)
    assert 0.5 * raw[1] / raw[0] < fi.force_ratio < raw[1] / raw[0]


def test_force_design_is_stable_on_the_full_plant_and_ships_a_polar_allocation(cfg):
    r = D.design(cfg)
    g = r.gains
    assert isinstance(g.allocation, PolarAllocation)
    assert g.input_names == ("f_y", "f_z")
    assert r.checks["full_order_closed_loop_radius"] < 1.0
    assert min(m["delay_margin_ms"] for m in r.margins) >= 40.0
    np.testing.assert_allclose(g.u_trim_rad, r.u_trim)
    # Bryson's rule in the law's unit (the forward pair's force): R = (unit / F_max)^2
    assert g.lqr_R[0, 0] == pytest.approx((r.checks["force_unit_n"] / 50.0) ** 2)
    assert g.slew_rate_dps == cfg.fins.servo_rate_max_deg_s == 400.0  # the gains carry the rings' slew limit
    with_d = D.design(dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, disturbance_states=True),
                                          fins=dataclasses.replace(cfg.fins, servo_rate_max_deg_s=600.0)))
    gd = with_d.gains
    assert gd.slew_rate_dps == 600.0
    assert gd.n_states == g.n_states + 2 and gd.state_names[-2:] == ("gust_v", "gust_w")
    assert with_d.checks["full_order_closed_loop_radius"] < 1.0
    # the gust states answer the gust: a steady gust to starboard (down) pushes the drogue to
    # starboard (down), so the law's response to an estimated +1 m/s, u = -K d, pushes back
    ff = -gd.K[:, -2:]
    assert ff[0, 0] < 0.0 and ff[1, 1] < 0.0
    assert abs(ff[0, 1]) < 0.2 * abs(ff[0, 0]) and abs(ff[1, 0]) < 0.2 * abs(ff[1, 1])


def test_balancing_in_sensor_units_keeps_what_the_gyros_see_of_a_gust(cfg, trimmed):
    """With the outputs in SI units the truncation keeps metres and drops the yaw rate a gust at
    the drogue makes; in units of the sensors' noise the 24-state model keeps both."""
    model, env, tab, u0, eq = trimmed
    env_g, track = D._gust_environment(env)
    ring = A.fin_function(tab)

    def set_gust(u):
        track[:, 1], track[:, 2] = u[0], u[1]

    lin = D.linearize(model, env_g, tab, u0, eq, fin_fn=lambda a, b, u: ring(a, b, u0[0], u0[1]),
                      u_nominal=np.zeros(2), du_eps=1e-3, pre_fn=set_gust)
    t = np.arange(0.0, 4.0, 0.01)
    u = np.vstack([np.sin(1.3 * t) + 0.5 * np.sin(4.1 * t), np.cos(0.7 * t)])  # m/s
    rows = [D.OUTPUT_NAMES.index(k) for k in ("y", "yaw", "omega_z")]
    full = control.forced_response(control.ss(lin.A, lin.B, lin.C[rows], lin.D[rows]), T=t, U=u).outputs

    def error(scale):
        red = D.reduce_to_physical_state(lin, 24, scale)
        y = control.forced_response(control.ss(red.A, red.B, red.C[rows], red.D[rows]), T=t, U=u).outputs
        return np.std(y - full, axis=1) / np.std(full, axis=1)

    assert np.all(error(D.BALANCE_SCALE) < 0.05)
    assert error(None)[2] > 0.15  # yaw rate, SI units (25 % here, 75 % on a Dryden gust)
    # a steady gust at the drogue: its static displacement (0.035 m per m/s sideways)
    dc = np.asarray(control.dcgain(control.ss(lin.A, lin.B, lin.C[:2], lin.D[:2])))
    assert dc[0, 0] == pytest.approx(0.0346, rel=0.1) and dc[1, 1] == pytest.approx(0.0144, rel=0.1)


def test_bryson_weights_take_the_vertical_position_apart_when_set(cfg):
    d = dataclasses.replace(cfg.design, bryson_position_m=0.2, bryson_position_z_m=0.0)
    assert np.diag(D.bryson_state_weights(d))[:2] == pytest.approx([25.0, 25.0])
    d = dataclasses.replace(d, bryson_position_z_m=0.1)
    q = np.diag(D.bryson_state_weights(d))
    assert q[:2] == pytest.approx([25.0, 100.0])
    assert q[2:] == pytest.approx([d.q_velocity] * 2 + [d.q_angle] * 2 + [d.q_rate] * 2)


def test_observer_input_noise_in_newtons_is_the_same_design_as_in_force_units(cfg):
    """0.8 forward-pair forces and 0.8 x that force in N give the same observer to the last bit;
    in N the noise does not grow with fins.force_scale (twice the fins: half in force units)."""
    a = D.design(dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, observer_input_noise_rad=0.8)))
    unit = a.checks["force_unit_n"]
    assert D.observer_input_noise(cfg.design, unit) == cfg.design.observer_input_noise_rad
    by_n = dataclasses.replace(cfg.design, observer_input_noise_rad=5.0, observer_input_noise_n=0.8 * unit)
    assert D.observer_input_noise(by_n, unit) == pytest.approx(0.8, rel=1e-15)
    assert D.observer_input_noise(by_n, 2.0 * unit) == pytest.approx(0.4, rel=1e-15)
    b = D.design(dataclasses.replace(cfg, design=by_n))
    for ga, gb in zip(a.gains.groups, b.gains.groups):
        np.testing.assert_allclose(gb.L, ga.L, rtol=1e-9, atol=1e-12)
    # and it matters: a fifth of the noise is another observer
    c = D.design(dataclasses.replace(cfg, design=dataclasses.replace(by_n, observer_input_noise_n=0.16 * unit)))
    assert max(float(np.max(np.abs(gc.L - ga.L))) for gc, ga in zip(c.gains.groups, a.gains.groups)) > 1e-3


def test_a_spillover_is_retried_with_a_larger_reduction_up_to_the_limit(cfg, monkeypatch):
    """design() raises the balanced reduction by 4 states per spillover (the full-order check's
    SpilloverError), reports the order it used, and gives up past design.reduced_order_max."""
    tried = []

    class Result:
        checks: dict

    def fake(c, progress=None):
        tried.append(c.design.reduced_order)
        if c.design.reduced_order < 32:
            raise D.SpilloverError("spectral radius 1.01 >= 1")
        r = Result()
        r.checks = {}
        return r

    monkeypatch.setattr(D, "design_force", fake)
    d = dataclasses.replace(cfg.design, input="force", reduced_order=24, reduced_order_max=40)
    r = D.design(dataclasses.replace(cfg, design=d))
    assert tried == [24, 28, 32] and r.checks["reduced_order"] == 32
    tried.clear()
    with pytest.raises(D.SpilloverError):
        D.design(dataclasses.replace(cfg, design=dataclasses.replace(d, reduced_order_max=30)))
    assert tried == [24, 28]
    tried.clear()
    with pytest.raises(D.SpilloverError):  # reduced_order_max <= reduced_order: no retry
        D.design(dataclasses.replace(cfg, design=dataclasses.replace(d, reduced_order_max=24)))
    assert tried == [24]


def test_the_observer_takes_its_measurement_noise_from_the_sensor_suite(cfg):
    s = cfg.sensors
    sig = D.measurement_sigma(s)
    # DGPS 2 cm, attitude 0.1 deg, gyro 0.005 deg/s/sqrt(Hz) at 200 Hz (0.05 deg/s) with its
    # 0.1 deg/s turn-on bias in quadrature: 0.1118 deg/s
    assert sig == pytest.approx([0.02, 0.02, math.radians(0.1), math.radians(0.1),
                                 math.radians(0.1118034), math.radians(0.1118034)], rel=1e-6)
    noisier = dataclasses.replace(s, dgps=dataclasses.replace(s.dgps, sigma_m=0.05),
                                  imu=dataclasses.replace(s.imu, gyro_bias_sigma_dps=0.0))
    assert D.measurement_sigma(noisier)[:2] == pytest.approx([0.05, 0.05])
    assert D.measurement_sigma(noisier)[4] == pytest.approx(math.radians(0.05), rel=1e-9)
    perfect = dataclasses.replace(s, dgps=dataclasses.replace(s.dgps, sigma_m=0.0))
    assert D.measurement_sigma(perfect)[:2] == pytest.approx([1e-4, 1e-4])  # the Kalman floor
    # a noisier DGPS is trusted less: the position rows of the DGPS gain shrink
    a = D.design(cfg)
    b = D.design(dataclasses.replace(cfg, sensors=noisier))
    la, lb = (next(g.L for g in r.gains.groups if g.name == "dgps") for r in (a, b))
    assert np.linalg.norm(lb) < 0.8 * np.linalg.norm(la)
