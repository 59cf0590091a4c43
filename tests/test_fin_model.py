"""Synthetic strake-fin model: slender-wing values, frames and signs, the paper's trends
(Figs. 11-15 as described in section 3.2) and the control authority at the paper's condition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.drogue import AERO_COEFFICIENTS, aero_loads
from plant.fins.model import (AFT, FORWARD, FinModelParams, control_authority, fin_coefficients_model,
                              pair_coefficients, vertical_trim)

P = FinModelParams()
CD, CL, CY, CLL, CM, CN = range(6)
DELTA_DEG = np.arange(0.0, 360.0, 1.0)
Q_PA = 9019.0  # paper Table 6: 6000 m, Mach 0.5223
# the four boundary cases of the paper's sweeps, (alpha, beta) deg
CASES = [(0.0, 0.0), (6.0, 0.0), (0.0, 6.0), (6.0, 6.0)]


def sweep(alpha_deg=0.0, beta_deg=0.0):
    """Forward ring at 0, aft ring at Delta = 0..359 deg: (360, 6)."""
    return fin_coefficients_model(P, math.radians(alpha_deg), math.radians(beta_deg), 0.0,
                                  np.radians(DELTA_DEG))


def near(deg, target, tol):
    return abs((deg - target + 180.0) % 360.0 - 180.0) <= tol


def test_slender_wing_values():
    # AR = 2 b^2 / (c b); CN_alpha = pi AR / 2; pair normal force per q = 2 pi b^2 theta
    assert P.aspect_ratio(FORWARD) == pytest.approx(2.0)
    assert P.aspect_ratio(AFT) == pytest.approx(2 * 0.066 / 0.172)
    assert P.x_cp_m(FORWARD) == pytest.approx(-0.114) and P.x_cp_m(AFT) == pytest.approx(-0.239)
    i0 = math.radians(15.0)
    for fin, b in ((FORWARD, 0.068), (AFT, 0.066)):
        c = pair_coefficients(P, fin, 0.0, 0.0, 0.0)
        assert c[CL] == pytest.approx(2 * math.pi * b**2 * i0 / 0.25, rel=1e-12)
        # profile + induced drag with full suction (C theta / 2)
        area = 2 * P.plate_area_m2(fin) / 0.25
        assert c[CD] == pytest.approx(0.012 * area + c[CL] * i0 / 2, rel=1e-12)
    # d CL / d alpha at Delta = 0 is the sum of both pairs' slopes 2 pi b^2 / S
    h = 1e-6
    dcl = (fin_coefficients_model(P, h, 0, 0, 0)[CL] - fin_coefficients_model(P, -h, 0, 0, 0)[CL]) / (2 * h)
    assert dcl == pytest.approx(2 * math.pi * (0.068**2 + 0.066**2) / 0.25, rel=1e-6)


def test_forces_and_moments_agree_with_the_drogue_load_kernel():
    """Coefficients fed through plant.drogue.aero_loads (zero baseline) give back the model's
    body force C n_perp - CD x_w of each pair and the moment r x F about the CG."""
    rho, V, s, c = 0.66, 165.0, 0.25, 0.61
    qs = 0.5 * rho * V * V * s
    rng = np.random.default_rng(1)
    for _ in range(20):
        alpha, beta = np.radians(rng.uniform(-8, 8, 2))
        deltas = rng.uniform(0, 2 * np.pi, 2)
        x_w = np.array([math.cos(alpha) * math.cos(beta), math.sin(beta), math.sin(alpha) * math.cos(beta)])
        F_want, M_want = np.zeros(3), np.zeros(3)
        for fin, d in zip((FORWARD, AFT), deltas):
            n = np.array([0.0, -math.sin(d), -math.cos(d)])
            a = -n @ x_w  # crossflow angle along n
            theta = math.radians(P.incidence_deg) + a
            area = 2 * P.plate_area_m2(fin) / s
            c_n = P.cn_alpha_per_rad(fin) * area * theta
            c_d = P.cd_plate * area + c_n * theta / 2
            n_perp = (n - (n @ x_w) * x_w) / np.linalg.norm(n - (n @ x_w) * x_w)
            F = qs * (c_n * n_perp - c_d * x_w)
            F_want += F
            M_want += np.cross([P.x_cp_m(fin), 0.0, 0.0], F)
        fin_coef = fin_coefficients_model(P, alpha, beta, deltas[0], deltas[1])
        F_T, M_B, ab = np.zeros(3), np.zeros(3), np.zeros(2)
        v_rel = -V * x_w  # body = tanker axes here
        aero_loads(np.eye(3), v_rel, np.zeros(3), rho, AERO_COEFFICIENTS, 0.0, s, c, np.zeros(8),
                   fin_coef, F_T, M_B, ab)
        np.testing.assert_allclose(ab, [alpha, beta], atol=1e-12)
        np.testing.assert_allclose(F_T, F_want, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(M_B, M_want, rtol=1e-10, atol=1e-9)
        assert fin_coef[CLL] == 0.0


def test_signs_for_a_pair_aft_of_the_cg():
    up = pair_coefficients(P, AFT, 0.0, 0.0, 0.0)
    port = pair_coefficients(P, AFT, 0.0, 0.0, math.pi / 2)
    assert up[CL] > 0 and up[CM] < 0 and abs(up[CY]) < 1e-15   # upward force: nose down
    assert port[CY] < 0 and port[CN] > 0 and abs(port[CL]) < 1e-15  # port force: nose right
    assert up[CM] == pytest.approx(P.x_cp_m(AFT) * up[CL] / P.c_ref_m)
    # positive alpha loads an up-facing pair, positive beta a port-facing one
    assert pair_coefficients(P, AFT, 0.05, 0.0, 0.0)[CL] > up[CL]
    assert pair_coefficients(P, AFT, 0.0, 0.05, math.pi / 2)[CY] < port[CY]
    # drag is never negative (the plates never thrust), anywhere in and around the table
    g = np.radians(np.arange(-10, 11, 1.0))
    A, B, D = np.meshgrid(g, g, np.radians(DELTA_DEG), indexing="ij")
    for fin in (FORWARD, AFT):
        assert pair_coefficients(P, fin, A, B, D)[..., CD].min() > 0


def test_delta_extrema_without_crossflow():
    c = sweep()
    assert DELTA_DEG[np.argmax(c[:, CL])] == 0 and DELTA_DEG[np.argmin(c[:, CL])] == 180
    assert DELTA_DEG[np.argmin(c[:, CY])] == 90 and DELTA_DEG[np.argmax(c[:, CY])] == 270
    assert DELTA_DEG[np.argmax(c[:, CN])] == 90 and DELTA_DEG[np.argmin(c[:, CN])] == 270
    assert DELTA_DEG[np.argmax(c[:, CM])] == 180
    # CL = C_f + C_a cos Delta, CY = -C_a sin Delta: amplitudes are the pairs' normal forces
    c_f, c_a = (P.normal_coefficient_at_zero_crossflow(k) for k in (FORWARD, AFT))
    np.testing.assert_allclose(c[:, CL], c_f + c_a * np.cos(np.radians(DELTA_DEG)), rtol=1e-12)
    np.testing.assert_allclose(c[:, CY], -c_a * np.sin(np.radians(DELTA_DEG)), atol=1e-15)


@pytest.mark.parametrize("alpha_deg,beta_deg", CASES)
def test_delta_trends_of_figs_11_to_15(alpha_deg, beta_deg):
    """The described shapes hold at the sweeps' boundary cases. Crossflow of 6 deg against the
    15 deg built-in incidence modulates the aft pair's force by +-40 % around the ring, which moves
    the extrema by up to 32 deg (at alpha = beta = 6 deg): 'near' here is within 35 deg."""
    c = sweep(alpha_deg, beta_deg)
    at = lambda deg: c[int(deg) % 360]
    assert near(DELTA_DEG[np.argmax(c[:, CL])], 0.0, 35) and near(DELTA_DEG[np.argmin(c[:, CL])], 180.0, 35)
    assert near(DELTA_DEG[np.argmin(c[:, CY])], 90.0, 35) and near(DELTA_DEG[np.argmax(c[:, CY])], 270.0, 35)
    assert near(DELTA_DEG[np.argmax(c[:, CN])], 90.0, 35) and near(DELTA_DEG[np.argmin(c[:, CN])], 270.0, 35)
    assert near(DELTA_DEG[np.argmax(c[:, CM])], 180.0, 35)
    assert at(0)[CL] > at(90)[CL] > at(180)[CL] and at(0)[CL] > at(270)[CL] > at(180)[CL]
    assert at(90)[CY] < 0 < at(270)[CY] and at(90)[CN] > 0 > at(270)[CN]
    amp_y = np.ptp(c[:, CY]) / 2
    assert abs(at(180)[CY]) < 0.05 * amp_y and abs(at(0)[CY]) < 0.05 * amp_y
    # Cn opposite in sign to CY wherever the side force is substantial
    big = np.abs(c[:, CY]) > 0.3 * amp_y
    assert np.all(np.sign(c[big, CN]) == -np.sign(c[big, CY]))
    assert np.all(c[:, CLL] == 0.0)


@pytest.mark.parametrize("alpha_deg", [0.0, 3.0, 6.0])
def test_delta_symmetry_without_sideslip(alpha_deg):
    c = sweep(alpha_deg, 0.0)
    mirror = c[(-np.arange(360)) % 360]  # value at 360 - Delta
    for k in (CD, CL, CM):
        np.testing.assert_allclose(c[:, k], mirror[:, k], rtol=1e-12, atol=1e-15)
    for k in (CY, CN):
        np.testing.assert_allclose(c[:, k], -mirror[:, k], rtol=1e-12, atol=1e-15)


def test_alpha_shifts_lift_up_and_pitch_down():
    lo, mid, hi = sweep(-3.0), sweep(0.0), sweep(3.0)
    assert lo[0, CL] < mid[0, CL] < hi[0, CL]
    assert np.all(hi[:, CL] > mid[:, CL]) and np.all(hi[:, CM] < mid[:, CM])


def _mean_abs_derivative(k, wrt):
    h = 1e-5
    a, b = (h, 0.0) if wrt == "alpha" else (0.0, h)
    return np.mean(np.abs(sweep(math.degrees(a), math.degrees(b))[:, k]
                          - sweep(-math.degrees(a), -math.degrees(b))[:, k])) / (2 * h)


def test_alpha_dominates_lift_and_pitch_beta_dominates_side_force_and_yaw():
    # averaged over Delta: pairs facing up feel alpha, pairs facing sideways feel beta
    for k in (CL, CM):
        assert _mean_abs_derivative(k, "alpha") > 3.0 * _mean_abs_derivative(k, "beta")
    # the aft pair alone turns with Delta: mean(sin^2) / mean(|sin cos|) = pi / 2 for CY; the yaw
    # moment adds the weathercock moment of both pairs' drag
    ratio = _mean_abs_derivative(CY, "beta") / _mean_abs_derivative(CY, "alpha")
    assert ratio == pytest.approx(math.pi / 2, rel=1e-3)
    assert _mean_abs_derivative(CN, "beta") > math.pi / 2 * _mean_abs_derivative(CN, "alpha")


def _arc_support(F, delta0, phi, h):
    """max over |s| <= h of u(phi) . F (p(delta0 + s) - p(delta0)), p(d) = (-sin d, cos d):
    u . p(d) = sin(phi - d), largest at d = phi - pi / 2 when that lies on the arc."""
    peak = (phi - math.pi / 2 - delta0 + math.pi) % (2 * math.pi) - math.pi
    best = np.where(np.abs(peak) <= h, 1.0,
                    np.maximum(np.sin(phi - delta0 - h), np.sin(phi - delta0 + h)))
    return F * (best - np.sin(phi - delta0))


def test_authority_at_delta_90_trim():
    """Paper condition q = 9019 Pa: each pair is a force of fixed size q S C_k turned by its ring."""
    df, da = vertical_trim(P, math.pi / 2)
    F = [Q_PA * 0.25 * 2 * math.pi * b**2 * math.radians(15.0) / 0.25 for b in (0.068, 0.066)]
    auth = control_authority(P, Q_PA, df, da, math.radians(20.0))
    # trim force purely upward, |F| = hypot(F_f, F_a) at Delta = 90
    assert auth.trim_force_n[0] == pytest.approx(0.0, abs=1e-9)
    assert auth.trim_force_n[1] == pytest.approx(math.hypot(*F), rel=1e-9)
    # columns are each pair's force turned by 90 deg: orthogonal, |col| = F_k, cond = F_f / F_a
    want = np.array([[-F[0] * math.cos(df), -F[1] * math.cos(da)],
                     [-F[0] * math.sin(df), -F[1] * math.sin(da)]])
    np.testing.assert_allclose(auth.jacobian_n_per_rad, want, rtol=1e-6)
    assert auth.condition_number == pytest.approx(F[0] / F[1], rel=1e-6)
    assert auth.condition_number < 1.1  # 1.06: full rank, well conditioned
    # force change reachable within +-20 deg: the sum of the two arcs' support functions
    phi = np.linspace(0, 2 * math.pi, 7200, endpoint=False)
    h = math.radians(20.0)
    support = _arc_support(F[0], df, phi, h) + _arc_support(F[1], da, phi, h)
    assert auth.min_support_n == pytest.approx(support.min(), rel=2e-3)
    assert auth.min_radius_n == pytest.approx(support.min(), rel=2e-3)  # 21.9 N
    # with unlimited ring travel the resultant cannot exceed F_f + F_a: upward headroom 39 N
    assert F[0] + F[1] - auth.trim_force_n[1] == pytest.approx(38.98, abs=0.01)


@pytest.mark.xfail(strict=True, reason="paper Fig. 10 geometry, i0 = 15 deg: 21.9 N within +-20 deg of the "
                                       "Delta = 90 trim, short of the 60 N the controller was to have; the law's "
                                       "force allocation uses the whole 133 N disc instead, 39 N of it upwards")
def test_authority_meets_60_newton_requirement():
    df, da = vertical_trim(P, math.pi / 2)
    assert control_authority(P, Q_PA, df, da, math.radians(20.0)).min_support_n >= 60.0


def test_params_validation():
    with pytest.raises(ValueError, match="aft_span_m must be > 0"):
        FinModelParams(aft_span_m=0.0)
    with pytest.raises(ValueError, match="incidence_deg"):
        FinModelParams(incidence_deg=float("nan"))
    with pytest.raises(ValueError, match="exceeds assembly_length_m"):
        FinModelParams(aft_root_chord_m=0.2)
    with pytest.raises(ValueError, match="fin must be"):
        pair_coefficients(P, 2, 0.0, 0.0, 0.0)


# --- model layers (issue 15): each against its formula --------------------------------------------

from plant.fins.model import interference_factors, plate_lift_coefficient  # noqa: E402

I0 = math.radians(15.0)


def _lift0(p, fin):
    """Pair lift coefficient at alpha = beta = 0 with the ring at 0 (the force points up)."""
    return pair_coefficients(p, fin, 0.0, 0.0, 0.0)[CL]


def _area_ratio(fin):
    return 2.0 * P.plate_area_m2(fin) / P.s_ref_m2


def test_layers_off_is_the_slender_wing_bit_for_bit():
    p = FinModelParams(vortex_lift=False, body_interference=False, q_ratio_forward=1.0, q_ratio_aft=1.0)
    assert not p.layered
    a, b, d = np.radians([3.0, -2.0, 40.0])
    for fin in (FORWARD, AFT):
        np.testing.assert_array_equal(pair_coefficients(p, fin, a, b, d), pair_coefficients(P, fin, a, b, d))


def test_vortex_lift_is_the_polhamus_lamar_form():
    p = FinModelParams(vortex_lift=True)
    for fin in (FORWARD, AFT):
        k_p = P.cn_alpha_per_rad(fin)
        want = k_p * math.sin(I0) * math.cos(I0) ** 2 + math.pi * math.sin(I0) ** 2 * math.cos(I0)
        assert _lift0(p, fin) == pytest.approx(_area_ratio(fin) * want, rel=1e-12)
        # no suction left: the drag due to lift is the lift times tan(theta)
        cd = pair_coefficients(p, fin, 0.0, 0.0, 0.0)[CD]
        assert cd == pytest.approx(p.cd_plate * _area_ratio(fin) + _area_ratio(fin) * want * math.tan(I0), rel=1e-12)
    # the low-aspect-ratio aft plate gains relatively more (K_v / K_p is larger)
    gain = [_lift0(p, f) / _lift0(P, f) for f in (FORWARD, AFT)]
    assert 1.1 < gain[FORWARD] < gain[AFT] < 1.7


def test_interference_factors_of_slender_body_theory():
    assert interference_factors(0.0, 0.1) == (1.0, 1.0, 0.0, 0.0)
    K, k, KB, kB = interference_factors(0.05, 0.05)  # a/s = 0.5
    assert K == pytest.approx(1.4503, abs=5e-4)  # NACA Report 1307 (tabulated in Nielsen, Missile Aerodynamics)
    assert K + KB == pytest.approx(1.5**2, rel=1e-12) and k + kB == pytest.approx(K, rel=1e-12)
    K1, k1, _, _ = interference_factors(0.999, 0.001)  # a/s -> 1: the body wall is a reflection plane
    assert K1 == pytest.approx(2.0, abs=2e-3) and k1 == pytest.approx(1.0, abs=2e-3)
    K0, k0, _, _ = interference_factors(1e-4, 1.0)  # a/s -> 0: the wing alone
    assert K0 == pytest.approx(1.0, abs=1e-3) and k0 == pytest.approx(1.0, abs=1e-3)
    ks = [interference_factors(r, 1.0 - r)[1] for r in np.linspace(0.05, 0.95, 19)]
    assert 0.93 < min(ks) < 0.94  # the incidence factor dips below 1 in between


def test_interference_scales_incidence_and_crossflow_lift():
    p = FinModelParams(body_interference=True)
    for fin in (FORWARD, AFT):
        K, _, KB, _ = interference_factors(p.body_radius_m(fin), p.span_m(fin))
        assert _lift0(p, fin) == pytest.approx(K * _lift0(P, fin), rel=1e-12)
        h = 1e-4
        slope = (plate_lift_coefficient(p, fin, h) - plate_lift_coefficient(p, fin, -h)) / (2 * h)
        assert slope == pytest.approx((K + KB) * P.cn_alpha_per_rad(fin), rel=1e-9)


def test_stall_cap_and_local_dynamic_pressure():
    capped = FinModelParams(incidence_deg=40.0, cn_max=0.5, q_ratio_forward=0.9, q_ratio_aft=0.8)
    for fin, q in ((FORWARD, 0.9), (AFT, 0.8)):
        assert P.cn_alpha_per_rad(fin) * math.radians(40.0) > 0.5  # above the cap uncapped
        assert float(plate_lift_coefficient(capped, fin, 0.0)) == pytest.approx(0.5 * q, rel=1e-15)
        assert float(plate_lift_coefficient(capped, fin, -1.3)) == pytest.approx(-0.5 * q, rel=1e-15)
        p = FinModelParams(q_ratio_forward=0.9, q_ratio_aft=0.8)
        assert _lift0(p, fin) == pytest.approx(q * _lift0(P, fin), rel=1e-12)


def test_authority_of_the_layered_model_at_the_paper_condition():
    """Both pairs together at alpha = beta = 0: 133 N for the slender wing, 150-330 N for the
    textbook estimate (the physics profile's layers)."""
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.fins_config import fin_model_params

    def total(p):
        return Q_PA * p.s_ref_m2 * sum(abs(p.normal_coefficient_at_zero_crossflow(f)) for f in (FORWARD, AFT))

    assert total(P) == pytest.approx(133.2, abs=0.2)
    physics = fin_model_params(load_config(resolve_scenario_path("wake"), profile="physics"))
    assert 150.0 < total(physics) < 330.0
    # the trim of the layered model still has no side force
    df, da = vertical_trim(physics, math.pi / 2)
    c = fin_coefficients_model(physics, 0.0, 0.0, df, da)
    assert abs(c[CY]) < 1e-12 and c[CL] > 0.0
