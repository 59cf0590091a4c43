"""Fin force allocation (flight_controller.allocation): the exact inverse of the two-ring force
map in float, its integer twin (CORDIC, integer square root), and the law running with it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_controller import fixedpoint as fp
from flight_controller.allocation import (Allocation, FixedAllocation, allocate_bam, atan2_bam, equivalent_bam,
                                          isqrt, sincos_bam)
from flight_controller.gains import Gains, from_document, quantize, to_document
from flight_controller.law import FixedCore, FixedLaw, FloatLaw, Mode
from flight_controller.params import LawParams

TURN = 2**32
TRIM = (math.radians(-43.3), math.radians(46.7))  # the shipped design's trim: resultant vertical
ALLOC = Allocation(0.942, TRIM, math.radians(10.0), math.radians(170.0))
LIMIT = LawParams().allocation_du_max_rad
K = FixedAllocation.from_float(ALLOC).with_limit(round(LIMIT / (2 * math.pi) * TURN))


def wrap_pi(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def reachable(a: Allocation, t: np.ndarray, margin: float = 0.0) -> bool:
    """|T| inside the ring of resultants the clamped relative angle allows."""
    rho = a.force_ratio
    r_max = math.sqrt(1 + rho**2 + 2 * rho * math.cos(a.relative_min_rad))
    r_min = math.sqrt(1 + rho**2 + 2 * rho * math.cos(a.relative_max_rad))
    return r_min + margin <= np.hypot(*t) <= r_max - margin


def to_turn_raw(du_rad) -> tuple[int, int]:
    return tuple(int(round(float(x) / (2 * math.pi) * TURN)) for x in du_rad)


# ----------------------------------------------------------------------------- float reference


def test_trim_force_and_jacobian_follow_the_ring_geometry():
    # the design's trim (resultant vertical, rings 90 deg apart): the side forces cancel, and the
    # resultant is the hypotenuse of the two pair forces, upwards (z down)
    assert abs(ALLOC.trim_force[0]) < 1e-3
    assert ALLOC.trim_force[1] == pytest.approx(-math.hypot(1.0, 0.942), rel=1e-3)
    eps = 1e-7
    for j in range(2):
        du = np.zeros(2)
        du[j] = eps
        fd = (ALLOC.force(np.array(TRIM) + du) - ALLOC.force(np.array(TRIM) - du)) / (2 * eps)
        np.testing.assert_allclose(ALLOC.jacobian[:, j], fd, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(st.floats(-LIMIT, LIMIT), st.floats(-LIMIT, LIMIT))
def test_allocation_meets_every_reachable_force_request_exactly(d0, d1):
    du = np.array([d0, d1])
    t = ALLOC.trim_force + ALLOC.jacobian @ du
    u = ALLOC.allocate(du)
    rel = wrap_pi(u[1] - u[0])
    assert math.radians(10.0) - 1e-12 <= rel <= math.radians(170.0) + 1e-12  # the trim's side, clamped
    f = ALLOC.force(u)
    if reachable(ALLOC, t):
        np.testing.assert_allclose(f, t, atol=1e-12)
        np.testing.assert_allclose(ALLOC.equivalent(u), du, atol=1e-9)
    elif np.hypot(*t) > 1e-9:
        # beyond the ring: the nearest resultant in the requested direction
        assert f[0] * t[1] - f[1] * t[0] == pytest.approx(0.0, abs=1e-9 * np.hypot(*t)) and f @ t > 0


def test_allocation_is_the_identity_to_first_order_at_trim():
    np.testing.assert_allclose(wrap_pi(ALLOC.allocate([0.0, 0.0]) - np.array(TRIM)), 0.0, atol=1e-12)
    direction = np.array([0.6, -0.8])
    errors = [np.max(np.abs(wrap_pi(ALLOC.allocate(h * direction) - np.array(TRIM) - h * direction)))
              for h in (0.04, 0.02, 0.01)]
    # second-order remainder: halving the step quarters it
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.1)
    assert errors[1] / errors[2] == pytest.approx(4.0, rel=0.1)


def test_beyond_the_ring_the_largest_and_smallest_resultants():
    up = np.array([0.0, -1.0])  # requests straight up (z down), far outside and just inside
    out = ALLOC.allocate(np.linalg.solve(ALLOC.jacobian, 5.0 * up - ALLOC.trim_force))
    rho = 0.942
    assert np.hypot(*ALLOC.force(out)) == pytest.approx(math.sqrt(1 + rho**2 + 2 * rho * math.cos(math.radians(10))))
    tiny = ALLOC.allocate(np.linalg.solve(ALLOC.jacobian, 0.01 * up - ALLOC.trim_force))
    assert np.hypot(*ALLOC.force(tiny)) == pytest.approx(math.sqrt(1 + rho**2 + 2 * rho * math.cos(math.radians(170))))


def test_allocation_validation_names_the_problem():
    with pytest.raises(ValueError, match="force_ratio"):
        Allocation(3.0, TRIM, 0.2, 2.9)
    with pytest.raises(ValueError, match="0 < min < max < pi"):
        Allocation(0.9, TRIM, 2.0, 1.0)
    with pytest.raises(ValueError, match="trim relative ring angle"):
        Allocation(0.9, (0.0, math.radians(5.0)), math.radians(10.0), math.radians(170.0))
    with pytest.raises(ValueError, match="too close to 0 or 180"):
        FixedAllocation.from_float(Allocation(1.0, (0.0, math.radians(179.0)), 0.1, math.radians(179.5)))
    with pytest.raises(ValueError, match="overflows"):
        FixedAllocation.from_float(ALLOC).with_limit(1 << 40)


# ----------------------------------------------------------------------------- integer kernels


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**62))
def test_isqrt_is_the_integer_floor(n):
    assert isqrt(n) == math.isqrt(n)


@settings(max_examples=300, deadline=None)
@given(st.integers(-(2**60), 2**60), st.integers(-(2**60), 2**60))
def test_cordic_atan2_within_8_lsb(y, x):
    got = atan2_bam(y, x)
    assert 0 <= got < TURN
    if x == 0 and y == 0:
        assert got == 0
        return
    want = math.atan2(y, x) / (2 * math.pi) * TURN
    assert abs((got - want + TURN / 2) % TURN - TURN / 2) <= 8


@settings(max_examples=300, deadline=None)
@given(st.integers(0, TURN - 1))
def test_cordic_sincos_within_10_lsb_of_q30(a):
    c, s = sincos_bam(a)
    ang = a / TURN * 2 * math.pi
    assert abs(c - math.cos(ang) * 2**30) <= 10 and abs(s - math.sin(ang) * 2**30) <= 10


@settings(max_examples=200, deadline=None)
@given(st.floats(-LIMIT, LIMIT), st.floats(-LIMIT, LIMIT))
def test_integer_allocation_matches_the_float_reference(d0, d1):
    raw = to_turn_raw((d0, d1))
    du = np.array(raw) / TURN * 2 * math.pi  # the float law sees the same quantized command
    t = ALLOC.trim_force + ALLOC.jacobian @ du
    got = np.array(allocate_bam(*raw, K))
    assert np.all((0 <= got) & (got < TURN))
    want = ALLOC.allocate(du)
    if np.hypot(*t) >= 0.05:  # away from the origin, where the direction of the request is undefined
        # rounding of the Q28 request amplified by 1/|T|: a few hundred LSB at worst, 1e-6 rad
        gap = wrap_pi(got / TURN * 2 * math.pi - want)
        assert np.max(np.abs(gap)) < 1e-6
    eq = np.array(equivalent_bam(int(got[0]), int(got[1]), K, -(2**31), 2**31 - 1)) / TURN * 2 * math.pi
    np.testing.assert_allclose(eq, ALLOC.equivalent(got / TURN * 2 * math.pi), atol=1e-7)


def test_integer_allocation_limits_the_command():
    big = to_turn_raw((10.0, -10.0))
    at_limit = to_turn_raw((LIMIT, -LIMIT))
    assert allocate_bam(*big, K) == allocate_bam(*at_limit, K)


# ----------------------------------------------------------------------------- in the law


def _gains_with_allocation() -> Gains:
    from test_controller_law import GAINS  # the synthetic two-chain design
    return dataclasses.replace(GAINS, u_trim_rad=np.array(TRIM), allocation=ALLOC)


def test_gains_file_round_trip_keeps_the_allocation():
    g = _gains_with_allocation()
    doc = to_document(g)
    back = from_document(doc, "round-trip")
    assert back.allocation == g.allocation
    np.testing.assert_array_equal(quantize(back).allocation.constants, quantize(g).allocation.constants)
    doc["allocation"]["spin"] = 1.0
    with pytest.raises(ValueError, match=r"allocation\.spin"):
        from_document(doc, "bad")
    doc = to_document(g)
    doc["allocation"]["force_ratio"] = 9.0
    with pytest.raises(ValueError, match="force_ratio"):
        from_document(doc, "bad")


def _closed_loop(law, g: Gains, x0, ticks: int):
    """The synthetic plant driven by the fins' force (as the allocation models it), not their angles."""
    from test_controller_law import TICK_NS, measurements, synthetic_plant
    A, B = synthetic_plant()
    x, cmds = np.array(x0, dtype=float), []
    for k in range(ticks):
        now = k * TICK_NS
        cmd = law.step(now, measurements(g, x, k, now))
        cmds.append(cmd)
        x = A @ x + B @ ALLOC.equivalent(cmd.u_rad)
    return x, cmds


def test_fixed_and_float_laws_with_allocation_stay_close_over_a_closed_loop():
    g = _gains_with_allocation()
    # big enough to use the allocation (the synthetic plant is open-loop unstable: much bigger and
    # no bounded force brings it back)
    x0 = np.array([0.1, -0.08, 0.04, 0.0, 0.01, -0.006, 0.0, 0.0])
    x_end, fixed = _closed_loop(FixedLaw(quantize(g)), g, x0, ticks=600)
    _, flt = _closed_loop(FloatLaw(g), g, x0, ticks=600)
    assert np.max(np.abs(x_end)) < 1e-2 * np.max(np.abs(x0))  # regulated back to trim
    u_fixed = np.array([c.u_bam for c in fixed])
    gap = np.abs(fp.bam_diff(u_fixed, np.array([c.u_bam for c in flt])))
    assert 0 < gap.max() < 1e-5 / (2 * math.pi) * TURN
    travel = np.abs(fp.bam_diff(u_fixed, quantize(g).u_trim_bam)).max() / TURN * 360
    assert travel > 45.0  # the rings went beyond what the clipped linear law allows


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_compiled_core_with_allocation_is_bit_exact_with_the_toolkit_path(data):
    from test_controller_law import assert_compiled_core_matches_toolkit
    assert_compiled_core_matches_toolkit(data, quantize(_gains_with_allocation()))


def test_failsafe_with_allocation_drives_to_trim_exactly():
    fixed = quantize(_gains_with_allocation())
    core = FixedCore(fixed, LawParams())
    core.set_state(np.zeros(8, dtype=np.int64), fixed.u_trim_bam + 12345)
    for k in range(1, 5):
        rc = core.step(k * 10_000_000, {})  # no samples at all: FAILSAFE
        assert rc.mode is Mode.FAILSAFE
    np.testing.assert_array_equal(rc.u_bam, fixed.u_trim_bam)
