"""Line tracking, the polar allocation's ``method = "line"`` (flight_controller.allocation):
the ellipse of the rings' common angle and half-difference, the slew step, the force along the
rings' line met at once and through zero without a flip, the dead band across it, convergence,
saturation that keeps the direction, the integer twin, the gains file, and the law around it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_controller import fixedpoint as fp
from flight_controller.allocation import (LINE_SIN_MAX, POLAR_DU_MAX, FixedAllocation, PolarAllocation,
                                          allocate_polar_bam)
from flight_controller.gains import Gains, from_document, quantize, to_document
from flight_controller.law import FixedCore, FixedLaw, FloatLaw, Mode
from flight_controller.params import LawParams

TURN = 2**32
RHO = 0.942
TRIM = (0.0, math.pi)  # the rings opposed: c = 0, e = 0, the resultant the pairs' difference, upwards
HYST = 1.25 * (1.0 - RHO)
LINE = PolarAllocation(RHO, TRIM, HYST, method="line")
STEP_RAW = round(4.0 / 360.0 * TURN)  # the law's default: 400 deg/s at 100 Hz
STEP = STEP_RAW / TURN * 2 * math.pi
DU_MAX_RAW = round(POLAR_DU_MAX / (2 * math.pi) * TURN)
K = FixedAllocation.from_float(LINE).with_limit(DU_MAX_RAW, STEP_RAW)
E_MAX = math.asin(LINE_SIN_MAX)  # the largest half-difference line tracking uses


def wrap_pi(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def to_raw(x) -> int:
    return int(round(float(x) / (2 * math.pi) * TURN))


def rad(raw) -> np.ndarray:
    return np.asarray(raw, dtype=float) / TURN * 2 * math.pi


def v(d):
    return np.array([-math.sin(d), -math.cos(d)])


def dv(d):
    return np.array([-math.cos(d), math.sin(d)])


def ellipse(c, e, rho=RHO):
    """F = (1 - rho) cos(e) v(c) - (1 + rho) sin(e) v'(c), written out independently of the code."""
    return (1.0 - rho) * math.cos(e) * v(c) - (1.0 + rho) * math.sin(e) * dv(c)


def common_and_half(u):
    """(c, e) of ring angles u: delta_f = c - e, delta_a = c + e + pi, e in [-pi/2, pi/2)."""
    e = float(wrap_pi(u[1] - u[0] - math.pi)) / 2.0
    return float(u[0]) + e, e


def along_and_across(u, t):
    """The request's miss of the force F(u) along the rings' line and across it (signed)."""
    c, _ = common_and_half(u)
    miss = np.asarray(t) - LINE.force(u)
    return float(miss @ dv(c)), float(miss @ v(c))


def run(t, u, ticks, step=STEP):
    """``ticks`` calls of the float line tracking for the fixed request t (normalized force)."""
    us = [np.asarray(u, dtype=float)]
    for _ in range(ticks):
        us.append(LINE.allocate(np.asarray(t) - LINE.trim_force, us[-1], step))
    return np.array(us)


forces = st.floats(-1.9, 1.9)
angles = st.floats(0.0, 2 * math.pi - 1e-9)


# ----------------------------------------------------------------------------- geometry


@settings(max_examples=100, deadline=None)
@given(st.floats(0.1, 1.5), st.floats(-4 * math.pi, 4 * math.pi), st.floats(-math.pi / 2, math.pi / 2 - 1e-9))
def test_ring_force_is_the_ellipse_of_common_angle_and_half_difference(rho, c, e):
    a = PolarAllocation(rho, TRIM, 0.1)
    np.testing.assert_allclose(a.force((c - e, c + e + math.pi)), ellipse(c, e, rho), atol=1e-12)
    if abs(e) < math.pi / 2 - 1e-6:  # the decomposition the tests use recovers e (off its wrap)
        assert common_and_half(np.mod([c - e, c + e + math.pi], 2 * math.pi))[1] == pytest.approx(e, abs=1e-9)


# ----------------------------------------------------------------------------- the slew step


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles, st.floats(1e-4, 0.2))
def test_no_ring_moves_more_than_the_slew_step(d0, d1, u0, u1, step):
    now = np.array([u0, u1])
    got = LINE.allocate(np.array([d0, d1]), now, step)
    # [0, 2 pi], not [0, 2 pi): Python's float modulo rounds a tiny negative angle up to 2 pi
    assert np.all((0.0 <= got) & (got <= 2 * math.pi))
    assert np.max(np.abs(wrap_pi(got - now))) <= step + 1e-12


@settings(max_examples=100, deadline=None)
@given(st.integers(-DU_MAX_RAW, DU_MAX_RAW), st.integers(-DU_MAX_RAW, DU_MAX_RAW), st.integers(0, TURN - 1),
       st.integers(0, TURN - 1), st.integers(1, 2**26))
def test_integer_rings_move_at_most_the_slew_step(d0, d1, u0, u1, step):
    k = FixedAllocation.from_float(LINE).with_limit(DU_MAX_RAW, step)
    got = np.array(allocate_polar_bam(d0, d1, u0, u1, k))
    assert np.all((0 <= got) & (got < TURN))
    moved = np.max(np.abs(fp.bam_diff(got, np.array([u0, u1]))))
    # the rings move from the applied angles, so an odd difference costs nothing (see below)
    assert moved <= step


def test_integer_rings_from_an_odd_difference_move_at_most_the_slew_step():
    # c turns at the full step (across-miss 3x the band), from rings whose difference is odd
    d = (to_raw(-0.02), to_raw(-3 * HYST))
    now = np.array([0, 2**31 + 1])
    got = np.array(allocate_polar_bam(*d, *now, K))
    assert np.max(np.abs(fp.bam_diff(got, now))) <= STEP_RAW


# ----------------------------------------------------------------------------- along the line


@pytest.mark.parametrize("e_star", [0.3, -0.7, 1.2, -1.5, 0.05])
def test_along_the_line_a_request_is_met_exactly_at_the_full_step(e_star):
    # the request on the trim line's ellipse: only the half-difference must move; its across-miss
    # on the way, (1 - rho)(cos e* - cos e), stays below the band (> 1 - rho), so c holds
    t = ellipse(0.0, e_star)
    n = math.ceil(abs(e_star) / STEP)
    us = run(t, TRIM, n + 3)
    ce = np.array([common_and_half(u) for u in us])
    assert np.max(np.abs(wrap_pi(ce[:, 0]))) < 1e-12
    # immediate: every tick moves the half-difference by the full step until it arrives
    np.testing.assert_allclose(np.abs(np.diff(ce[:n, 1])), STEP, atol=1e-12)
    errors = [np.hypot(*(LINE.force(u) - t)) for u in us]
    assert errors[n - 1] > 1e-3
    assert max(errors[n:]) < 1e-9


def test_a_request_sweeping_through_zero_along_the_line_turns_the_rings_oppositely_without_a_flip():
    # +0.5 along v'(0) held, ramped to -0.5 slower than the slew, held again
    s = np.concatenate([np.full(10, 0.5), np.linspace(0.5, -0.5, 101), np.full(10, -0.5)])
    us = [np.array(TRIM)]
    for sk in s:
        us.append(LINE.allocate(sk * dv(0.0), us[-1], STEP))
    us = np.array(us)
    moved = wrap_pi(np.diff(us, axis=0))
    assert np.max(np.abs(moved)) <= STEP + 1e-12
    np.testing.assert_allclose(moved[:, 0], -moved[:, 1], atol=1e-12)  # one ring each way, equal amounts
    c, e = np.array([common_and_half(u) for u in us]).T
    assert np.max(np.abs(wrap_pi(c))) < 1e-12
    assert e[10] < -0.2 and e[-1] > 0.2  # through zero: the half-difference changed sign
    # exact along the line on every tick of the ramp, through zero
    along = np.array([LINE.force(u) @ dv(0.0) for u in us[11:]])
    np.testing.assert_allclose(along, s[10:], atol=1e-9)


# ----------------------------------------------------------------------------- the dead band


def test_noise_below_the_dead_band_never_turns_the_common_angle():
    rng = np.random.default_rng(20240611)
    u = np.array(TRIM)
    for _ in range(500):
        a = rng.uniform(0.0, 2 * math.pi)
        du = 0.3 * HYST * np.array([math.cos(a), math.sin(a)])
        u = LINE.allocate(du, u, STEP)
        c, _ = common_and_half(u)
        assert abs(float(wrap_pi(c))) < 1e-12
        # not frozen: the noise's component along the line is followed exactly
        assert abs(along_and_across(u, LINE.trim_force + du)[0]) < 1e-9


@pytest.mark.parametrize("k_band, c_rate", [(0.9, 0.0), (1.5, 0.5), (1.8, 0.8), (3.0, 1.0), (10.0, 1.0)])
def test_the_common_angle_turns_at_a_rate_rising_from_the_band_to_twice_it(k_band, c_rate):
    # from trim, a request missing across the line by k_band * hysteresis (plus a little lateral,
    # off the branch tie); the exact solution's common angle is far (> 1 rad) from 0
    t = LINE.trim_force + np.array([0.02, -k_band * HYST])
    assert abs(along_and_across(np.array(TRIM), t)[1]) == pytest.approx(k_band * HYST, abs=1e-12)
    got = LINE.allocate(t - LINE.trim_force, np.array(TRIM), STEP)
    c, e = common_and_half(got)
    assert abs(float(wrap_pi(c))) == pytest.approx(c_rate * STEP, abs=1e-12)
    if c_rate == 1.0:
        assert e == 0.0  # the whole step went to the common angle
    else:
        # the half-difference takes the along-line component of the request on the new line, with
        # what is left of the step
        room = (1.0 - c_rate) * STEP
        e_target = math.asin(-float(t @ dv(c)) / (1.0 + RHO))
        assert e == pytest.approx(min(max(e_target, -room), room), abs=1e-12)


# ----------------------------------------------------------------------------- convergence, saturation


@settings(max_examples=50, deadline=None)
@given(st.floats((1.0 - RHO) + 0.3, 1.0 + RHO - 0.05), st.floats(0.0, 2 * math.pi), angles, angles)
def test_a_reachable_request_is_met_along_the_line_and_within_the_band_across(size, direction, u0, u1):
    t = size * np.array([math.cos(direction), math.sin(direction)])
    us = run(t, (u0, u1), 400)
    along, across = along_and_across(us[-1], t)
    assert abs(along) < 1e-9
    assert abs(across) <= HYST + 1e-9
    if abs(along_and_across(us[0], t)[1]) > 3 * HYST:  # from far outside the band: within it in force
        assert np.hypot(*(LINE.force(us[-1]) - t)) <= HYST + 1e-9


def test_a_request_across_the_trim_line_turns_the_line_and_is_met_within_the_band():
    t = np.array([0.0, 1.2])  # downwards: the trim line (along Y) misses it by 1.26 across
    us = run(t, TRIM, 400)
    assert abs(along_and_across(us[0], t)[1]) > 10 * HYST
    c, _ = common_and_half(us[-1])
    assert abs(float(wrap_pi(c))) > 1.0  # the line turned (by about 90 deg)
    assert np.hypot(*(LINE.force(us[-1]) - t)) <= HYST + 1e-9


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 2 * math.pi), angles, angles)
def test_beyond_the_disc_the_force_saturates_in_the_request_direction(direction, u0, u1):
    t = 3.0 * np.array([math.cos(direction), math.sin(direction)])
    request = np.clip(t - LINE.trim_force, -POLAR_DU_MAX, POLAR_DU_MAX) + LINE.trim_force  # what is asked
    got = LINE.force(run(t, (u0, u1), 400)[-1])
    size = float(np.hypot(*got))
    assert size >= (1.0 + RHO) * LINE_SIN_MAX - HYST
    # the request misses the line by at most the band across; the force's own across part
    # (1 - rho) cos(e_max) turns it by at most that much more
    bound = math.asin(HYST / size) + 2 * (1.0 - RHO) * math.cos(E_MAX) / size
    assert abs(float(wrap_pi(math.atan2(got[1], got[0]) - math.atan2(request[1], request[0])))) <= bound + 1e-9


# ----------------------------------------------------------------------------- integer twin


def _near_a_threshold(t, u_now, margin=1e-6) -> bool:
    """Where float and integer may take different sides: the half-difference's wrap (rings
    aligned), the inner hole |T| = |1 - rho|, the band's edge, the branch tie, the common angle's
    target half a turn away."""
    omr = 1.0 - RHO
    c, e = common_and_half(u_now)
    r = float(np.hypot(*t))
    across = abs(float(t @ v(c)) - omr * math.cos(e))
    if abs(abs(e) - math.pi / 2) < margin or abs(r - abs(omr)) < margin or abs(across - HYST) < margin:
        return True
    if r > abs(omr) and across > HYST:
        s2 = min(max((r * r - omr * omr) / (4.0 * RHO), 0.0), LINE_SIN_MAX**2)
        e_star = math.asin(math.sqrt(s2))
        gamma = math.atan2(-t[0], -t[1])
        beta = math.atan2(-(1.0 + RHO) * math.sqrt(s2), omr * math.sqrt(1.0 - s2))
        branches = ((gamma - beta, e_star), (gamma + beta, -e_star))
        travel = [abs(float(wrap_pi(cs - c))) + abs(es - e) for cs, es in branches]
        if abs(travel[0] - travel[1]) < margin:
            return True
        if any(abs(abs(float(wrap_pi(cs - c))) - math.pi) < margin for cs, _ in branches):
            return True
    return False


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_integer_line_tracking_matches_the_float_reference(d0, d1, u0, u1):
    raw = (to_raw(d0), to_raw(d1))
    now_raw = (to_raw(u0) % TURN, to_raw(u1) % TURN)
    got = np.array(allocate_polar_bam(*raw, *now_raw, K))
    assert np.all((0 <= got) & (got < TURN))
    want = LINE.allocate(rad(raw), rad(now_raw), STEP)
    t = LINE.trim_force + np.clip(rad(raw), -POLAR_DU_MAX, POLAR_DU_MAX)
    if not _near_a_threshold(t, rad(now_raw)):
        assert np.max(np.abs(wrap_pi(rad(got) - want))) < 2e-6


@settings(max_examples=25, deadline=None)
@given(forces, forces, angles, angles)
def test_integer_and_float_line_tracking_stay_together_over_200_ticks(d0, d1, u0, u1):
    raw = (to_raw(d0), to_raw(d1))
    t = LINE.trim_force + rad(raw)
    ui = (to_raw(u0) % TURN, to_raw(u1) % TURN)
    uf = rad(ui)
    for _ in range(200):
        if _near_a_threshold(t, uf, margin=1e-5):
            break  # either side is right there; the single-tick test covers the rest
        ui = allocate_polar_bam(*raw, int(ui[0]), int(ui[1]), K)
        uf = LINE.allocate(rad(raw), uf, STEP)
        assert np.max(np.abs(wrap_pi(rad(ui) - uf))) < 1e-6


# ----------------------------------------------------------------------------- gains file


def _gains_with(allocation) -> Gains:
    from test_controller_law import GAINS  # the synthetic two-chain design
    return dataclasses.replace(GAINS, u_trim_rad=np.array(TRIM), allocation=allocation)


def test_gains_file_round_trip_keeps_line_tracking():
    g = _gains_with(LINE)
    doc = to_document(g)
    assert doc["allocation"]["kind"] == "polar" and doc["allocation"]["method"] == "line"
    back = from_document(doc, "round-trip")
    assert back.allocation == g.allocation and back.allocation.method == "line"
    np.testing.assert_array_equal(quantize(back).allocation.constants, quantize(g).allocation.constants)
    exact = quantize(_gains_with(dataclasses.replace(LINE, method="exact"))).allocation.constants
    assert not np.array_equal(exact, quantize(back).allocation.constants)  # the method is in the constants


def test_gains_file_method_is_checked_and_defaults_to_exact():
    doc = to_document(_gains_with(LINE))
    doc["allocation"]["method"] = "bogus"
    with pytest.raises(ValueError, match=r"allocation\.method.*bogus"):
        from_document(doc, "bad")
    # without the method the file means the exact method, whose constants the [fixed] section of
    # a line-tracking file does not match
    del doc["allocation"]["method"]
    with pytest.raises(ValueError, match=r"fixed\.raw\.allocation"):
        from_document(doc, "edited")
    old = to_document(_gains_with(dataclasses.replace(LINE, method="exact")))
    assert "method" not in old["allocation"]  # files written before line tracking
    assert from_document(old, "old").allocation.method == "exact"
    del doc["fixed"]
    assert from_document(doc, "no fixed").allocation.method == "exact"


@pytest.mark.parametrize("rho, hysteresis", [(RHO, 0.0), (1.0, HYST)])
def test_line_tracking_refuses_no_dead_band_or_equal_pairs(rho, hysteresis):
    with pytest.raises(ValueError, match="line tracking"):
        PolarAllocation(rho, TRIM, hysteresis, method="line")
    PolarAllocation(rho, TRIM, hysteresis)  # the exact method takes both


# ----------------------------------------------------------------------------- in the law


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_compiled_core_with_line_tracking_is_bit_exact_with_the_toolkit_path(data):
    from test_controller_law import assert_compiled_core_matches_toolkit
    assert_compiled_core_matches_toolkit(data, quantize(_gains_with(LINE)))


def _closed_loop(law, g: Gains, x0, ticks: int):
    """The synthetic plant driven by the fins' force (as the allocation models it)."""
    from test_controller_law import TICK_NS, measurements, synthetic_plant
    A, B = synthetic_plant()
    x, xs, cmds = np.array(x0, dtype=float), [], []
    for k in range(ticks):
        now = k * TICK_NS
        cmd = law.step(now, measurements(g, x, k, now))
        cmds.append(cmd)
        x = A @ x + B @ g.allocation.equivalent(cmd.u_rad)
        xs.append(x)
    return np.array(xs), cmds


X0 = np.array([0.1, -0.08, 0.04, 0.0, 0.01, -0.006, 0.0, 0.0])  # the polar template's start
#: the paper gains file's pairs and band (configs/gains/paper.toml, rounded)
LAW_LINE = PolarAllocation(0.733, TRIM, 0.248, method="line")


def test_fixed_and_float_laws_with_line_tracking_hold_the_synthetic_plant_and_stay_close():
    # The synthetic design is not a force-unit design, so only small starts are held: with the
    # paper's pairs and band, X0 / 10 (X0 * 0.03 to X0 * 0.1 measured held, X0 * 0.15 and up lost).
    # Measured (1200 ticks): max |x| peaks at 0.095 and ends at 0.0364 (3.6x the start: it settles
    # within the dead band, moving < 6e-5 over the last 200 ticks), fixed vs float x <= 7.5e-7,
    # rings <= 2.3e-7 rad, largest ring step 0.82 deg; the bounds below leave 1.6x to 17x margin.
    # Without control the plant grows to 3.5e7 from this start.
    g = _gains_with(LAW_LINE)
    x0 = X0 / 10
    from test_controller_law import synthetic_plant
    A, _ = synthetic_plant()
    assert np.max(np.abs(np.linalg.matrix_power(A, 1200) @ x0)) > 1e6  # what holding it means
    xs, fixed = _closed_loop(FixedLaw(quantize(g)), g, x0, ticks=1200)
    xs_flt, flt = _closed_loop(FloatLaw(g), g, x0, ticks=1200)
    assert all(c.mode is Mode.NORMAL for c in fixed + flt)
    assert np.max(np.abs(xs)) < 0.15
    assert np.max(np.abs(xs[-1])) < 0.06
    assert np.max(np.abs(xs[-200:] - xs[-1])) < 1e-3  # settled, not drifting away
    np.testing.assert_allclose(xs, xs_flt, atol=1e-5)
    u_fixed = np.array([c.u_bam for c in fixed])
    gap = np.abs(fp.bam_diff(u_fixed, np.array([c.u_bam for c in flt])))
    assert gap.max() < 3e-6 / (2 * math.pi) * TURN
    steps = np.abs(fp.bam_diff(u_fixed[1:], u_fixed[:-1])).max() / TURN * 360
    assert 0.1 < steps <= LawParams().slew_rate_dps * g.dt_s + 1e-6  # the rings moved, within the slew


@pytest.mark.xfail(strict=True, reason="known: with the polar template's pairs, band and start, line tracking "
                                       "loses the synthetic plant (the exact method holds it)")
def test_float_law_with_line_tracking_holds_the_synthetic_plant_from_the_polar_template_start():
    g = _gains_with(LINE)
    xs, cmds = _closed_loop(FloatLaw(g), g, X0, ticks=1200)
    assert all(c.mode is Mode.NORMAL for c in cmds)
    assert np.max(np.abs(xs[-1])) < 0.5 * np.max(np.abs(X0))


def test_failsafe_with_line_tracking_drives_to_trim_exactly():
    fixed = quantize(_gains_with(LINE))
    core = FixedCore(fixed, LawParams())
    core.set_state(np.zeros(8, dtype=np.int64), fixed.u_trim_bam + 12345)
    for k in range(1, 5):
        rc = core.step(k * 10_000_000, {})
        assert rc.mode is Mode.FAILSAFE
    np.testing.assert_array_equal(rc.u_bam, fixed.u_trim_bam)
