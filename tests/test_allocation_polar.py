"""The polar allocation of the force-unit design (flight_controller.allocation.PolarAllocation):
force request -> rings by the law of cosines, both branches, least travel, the hold rule near
zero force, saturation that keeps the direction, the coordinated slew, and its integer twin."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_controller import fixedpoint as fp
from flight_controller.allocation import (POLAR_DU_MAX, FixedAllocation, PolarAllocation, allocate_polar_bam,
                                          coordinated_step, coordinated_step_bam, equivalent_bam)
from flight_controller.gains import Gains, from_document, quantize, to_document
from flight_controller.law import FixedCore, FixedLaw, FloatLaw, Mode
from flight_controller.params import LawParams

TURN = 2**32
RHO = 0.942
TRIM = (0.0, math.pi)  # the rings opposed: the resultant is the pairs' difference, upwards
HYST = 1.25 * (1.0 - RHO)
POLAR = PolarAllocation(RHO, TRIM, HYST)
K = FixedAllocation.from_float(POLAR).with_limit(round(POLAR_DU_MAX / (2 * math.pi) * TURN))


def wrap_pi(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def to_raw(x) -> int:
    return int(round(float(x) / (2 * math.pi) * TURN))


def rad(raw) -> np.ndarray:
    return np.asarray(raw, dtype=float) / TURN * 2 * math.pi


forces = st.floats(-1.9, 1.9)
angles = st.floats(0.0, 2 * math.pi - 1e-9)


def test_trim_force_is_the_pairs_difference_upwards():
    np.testing.assert_allclose(POLAR.trim_force, [0.0, -(1.0 - RHO)], atol=1e-12)
    np.testing.assert_allclose(POLAR.allocate(np.zeros(2), np.array(TRIM)), np.mod(TRIM, 2 * math.pi), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_every_reachable_request_is_met_exactly_on_the_branch_of_least_travel(ty, tz, u0, u1):
    t = np.array([ty, tz])
    r = math.hypot(ty, tz)
    if not (HYST + 1e-6 <= r <= 1.0 + RHO - 1e-6):
        return
    now = np.array([u0, u1])
    got = POLAR.allocate(t - POLAR.trim_force, now)
    np.testing.assert_allclose(POLAR.force(got), t, atol=1e-9)
    # the other branch (relative angle mirrored about the request) makes the same force; the
    # allocation took the one whose farther ring has less to travel
    rel = wrap_pi(got[1] - got[0])
    mirror = _mirror(got, t)
    np.testing.assert_allclose(POLAR.force(mirror), t, atol=1e-9)
    assert abs(wrap_pi(mirror[1] - mirror[0]) + rel) < 1e-9
    travel = lambda u: np.max(np.abs(wrap_pi(u - now)))  # noqa: E731
    assert travel(got) <= travel(mirror) + 1e-12


def _mirror(u, t):
    """The configuration mirrored about the direction of ``t``: same resultant, relative angle negated."""
    # in the (Y, Z) plane each ring's force direction v(d) = (-sin d, -cos d) has the angle
    # theta = -pi/2 - d (measured from +Y); mirroring about the request's direction psi sends
    # theta -> 2 psi - theta, i.e. d -> -pi - 2 psi - d
    psi = math.atan2(t[1], t[0])
    return np.mod(-math.pi - 2 * psi - np.asarray(u), 2 * math.pi)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 2 * math.pi), st.floats(2.0, 50.0), angles)
def test_beyond_the_disc_the_largest_force_in_the_request_direction(direction, size, u0):
    t = size * np.array([math.cos(direction), math.sin(direction)])
    got = POLAR.force(POLAR.allocate(t - POLAR.trim_force, np.array([u0, u0 + 1.0])))
    request = np.clip(t - POLAR.trim_force, -POLAR_DU_MAX, POLAR_DU_MAX) + POLAR.trim_force
    assert np.hypot(*got) == pytest.approx(1.0 + RHO, abs=1e-9)
    assert abs(math.atan2(got[1], got[0]) - math.atan2(request[1], request[0])) < 1e-9


def test_near_zero_force_the_forward_ring_holds_and_the_aft_ring_adds_the_nearest_force():
    now = np.array(TRIM) + np.array([0.3, 0.2])
    for t in ([0.02, -0.01], [-0.03, 0.0], [0.0, 0.05]):
        t = np.array(t)
        got = POLAR.allocate(t - POLAR.trim_force, now)
        assert got[0] == pytest.approx(now[0] % (2 * math.pi), abs=1e-12)
        w_f = np.array([-math.sin(got[0]), -math.cos(got[0])])
        w_a = POLAR.force(got) - w_f
        e = t - w_f
        np.testing.assert_allclose(w_a, RHO * e / np.hypot(*e), atol=1e-12)
    # across the forward pair's axis at trim (the common small-signal case) the hold rule is exact
    lateral = np.array([0.04, -(1.0 - RHO) + 0.5 * 0.04**2])
    got = POLAR.allocate(lateral - POLAR.trim_force, np.array(TRIM))
    assert np.hypot(*(POLAR.force(got) - lateral)) < 2e-3


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_integer_polar_allocation_matches_the_float_reference(d0, d1, u0, u1):
    raw = (to_raw(d0), to_raw(d1))
    now_raw = (to_raw(u0) % TURN, to_raw(u1) % TURN)
    got = np.array(allocate_polar_bam(*raw, *now_raw, K))
    assert np.all((0 <= got) & (got < TURN))
    want = POLAR.allocate(rad(raw), rad(now_raw))
    t = POLAR.trim_force + np.clip(rad(raw), -POLAR_DU_MAX, POLAR_DU_MAX)
    r = np.hypot(*t)
    # away from the thresholds where float and integer may take different sides (the hold rule's
    # edge, the branch tie, the origin), they agree to the Q28 request's rounding
    if abs(r - HYST) > 1e-6 and r > 1e-3:
        mirror = _mirror(want, t) if r > HYST else want
        travel = lambda u: np.max(np.abs(wrap_pi(u - rad(now_raw))))  # noqa: E731
        if abs(travel(want) - travel(mirror)) > 1e-6 or r <= HYST:
            gap = wrap_pi(rad(got) - want)
            assert np.max(np.abs(gap)) < 2e-6
    eq = rad(equivalent_bam(int(got[0]), int(got[1]), K, -(2**31), 2**31 - 1))
    np.testing.assert_allclose(eq, POLAR.equivalent(rad(got)), atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, TURN - 1), st.integers(0, TURN - 1), st.integers(0, TURN - 1), st.integers(0, TURN - 1),
       st.integers(1, 2**26))
def test_coordinated_step_moves_both_rings_along_one_line(u0, u1, t0, t1, step):
    n0, n1 = coordinated_step_bam(u0, u1, t0, t1, step)
    d = fp.bam_diff(np.array([t0, t1]), np.array([u0, u1]))
    moved = fp.bam_diff(np.array([n0, n1]), np.array([u0, u1]))
    assert np.max(np.abs(moved)) <= step
    if np.max(np.abs(d)) <= step:
        assert (n0, n1) == (t0, t1)
    else:
        assert np.max(np.abs(moved)) == step
        # same direction and proportion as the full move, to the rounding of the shorter one
        assert np.all(np.sign(moved) * np.sign(d) >= 0)
        assert abs(moved[0] * int(d[1]) - moved[1] * int(d[0])) <= np.max(np.abs(d))
    want = coordinated_step(rad([u0, u1]), rad([t0, t1]), step / TURN * 2 * math.pi)
    np.testing.assert_allclose(wrap_pi(rad([n0, n1]) - want), 0.0, atol=2e-9)


# ----------------------------------------------------------------------------- in the law


def _gains_with_polar() -> Gains:
    from test_controller_law import GAINS  # the synthetic two-chain design
    return dataclasses.replace(GAINS, u_trim_rad=np.array(TRIM), allocation=POLAR)


def test_gains_file_round_trip_keeps_the_polar_allocation():
    g = _gains_with_polar()
    doc = to_document(g)
    assert doc["allocation"]["kind"] == "polar"
    back = from_document(doc, "round-trip")
    assert back.allocation == g.allocation
    np.testing.assert_array_equal(quantize(back).allocation.constants, quantize(g).allocation.constants)
    assert quantize(back).allocation.polar
    doc["allocation"]["hysteresis"] = 5.0
    with pytest.raises(ValueError, match="hysteresis"):
        from_document(doc, "bad")


def _closed_loop(law, g: Gains, x0, ticks: int):
    """The synthetic plant driven by the fins' force (as the allocation models it)."""
    from test_controller_law import TICK_NS, measurements, synthetic_plant
    A, B = synthetic_plant()
    x, cmds = np.array(x0, dtype=float), []
    for k in range(ticks):
        now = k * TICK_NS
        cmd = law.step(now, measurements(g, x, k, now))
        cmds.append(cmd)
        x = A @ x + B @ POLAR.equivalent(cmd.u_rad)
    return x, cmds


def test_fixed_and_float_laws_with_polar_allocation_regulate_and_stay_close():
    g = _gains_with_polar()
    x0 = np.array([0.1, -0.08, 0.04, 0.0, 0.01, -0.006, 0.0, 0.0])
    x_end, fixed = _closed_loop(FixedLaw(quantize(g)), g, x0, ticks=1200)
    x_flt, flt = _closed_loop(FloatLaw(g), g, x0, ticks=1200)
    # the synthetic plant is open-loop unstable (it doubles in ~1 s): held, not diverging; it
    # wanders within the hold rule's dead zone about zero force, both laws alike
    assert np.max(np.abs(x_end)) < 0.5 * np.max(np.abs(x0))
    np.testing.assert_allclose(x_end, x_flt, atol=1e-4)
    u_fixed = np.array([c.u_bam for c in fixed])
    gap = np.abs(fp.bam_diff(u_fixed, np.array([c.u_bam for c in flt])))
    assert gap.max() < 1e-4 / (2 * math.pi) * TURN
    # the rings slewed together: never more than the slew limit per tick
    steps = np.abs(fp.bam_diff(u_fixed[1:], u_fixed[:-1])).max() / TURN * 360
    assert steps <= LawParams().slew_rate_dps * g.dt_s + 1e-6


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_compiled_core_with_polar_allocation_is_bit_exact_with_the_toolkit_path(data):
    from test_controller_law import assert_compiled_core_matches_toolkit
    assert_compiled_core_matches_toolkit(data, quantize(_gains_with_polar()))


def test_failsafe_with_polar_allocation_drives_to_trim_exactly():
    fixed = quantize(_gains_with_polar())
    core = FixedCore(fixed, LawParams())
    core.set_state(np.zeros(8, dtype=np.int64), fixed.u_trim_bam + 12345)
    for k in range(1, 5):
        rc = core.step(k * 10_000_000, {})
        assert rc.mode is Mode.FAILSAFE
    np.testing.assert_array_equal(rc.u_bam, fixed.u_trim_bam)
