"""The polar allocation's ``method = "plan"`` (flight_controller.allocation): line tracking, except
that a miss across the rings' line beyond PLAN_BAND_FACTOR dead bands takes one step of the
ring-rate pair whose straight path comes nearest the request within PLAN_HORIZON_TICKS ticks.
Checked: it is line tracking below that miss; above it the step is the best of the nine pairs
(each ring -1, 0 or +1 slew step per tick), computed here on complex forces; from the rings'
opposition a request across their line is met sooner than line tracking meets it; the integer
twin; the gains file."""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_allocation_line import (DU_MAX_RAW, HYST, LINE, RHO, STEP, STEP_RAW, TRIM, TURN, _gains_with,
                                  _near_a_threshold, common_and_half, rad, to_raw, v, wrap_pi)

from flight_controller.allocation import (PLAN_BAND_FACTOR, PLAN_HORIZON_TICKS, PLAN_STEP_QUARTERS, POLAR_DU_MAX,
                                          FixedAllocation, allocate_polar_bam, plan_horizon_ticks)
from flight_controller.gains import from_document, quantize, to_document

PLAN = dataclasses.replace(LINE, method="plan")
K_PLAN = FixedAllocation.from_float(PLAN).with_limit(DU_MAX_RAW, STEP_RAW)

forces = st.floats(-POLAR_DU_MAX, POLAR_DU_MAX)
angles = st.floats(0.0, 2 * math.pi - 1e-9)


def across(t, u) -> float:
    c, e = common_and_half(u)
    return abs(float(t @ v(c)) - (1.0 - RHO) * math.cos(e))


def miss2(t, d) -> float:
    """|F(d) - T|^2 on complex numbers: y + i z = -i (e^{-i d_f} + rho e^{-i d_a}) (the module's
    v(d) = (-sin d, -cos d))."""
    return abs(-1j * (cmath.exp(-1j * d[0]) + RHO * cmath.exp(-1j * d[1])) - complex(t[0], t[1])) ** 2


def path_misses(t, u, step=STEP) -> dict:
    """|F - T|^2 at k = 1..H along each rate pair's straight path (H = plan_horizon_ticks(step))."""
    return {(r0, r1): [miss2(t, (u[0] + r0 * step * k, u[1] + r1 * step * k))
                       for k in range(1, plan_horizon_ticks(step) + 1)]
            for r0 in (-1, 0, 1) for r1 in (-1, 0, 1)}


def path_costs(t, u, step=STEP) -> dict:
    """min over k = 1..H of |F - T|^2 along each rate pair's straight path."""
    return {pair: min(m) for pair, m in path_misses(t, u, step).items()}


def request(d0, d1):
    return PLAN.trim_force + np.clip(np.array([d0, d1]), -POLAR_DU_MAX, POLAR_DU_MAX)


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_below_the_planning_miss_it_is_line_tracking(d0, d1, u0, u1):
    t, u = request(d0, d1), np.array([u0, u1])
    if across(t, u) <= PLAN_BAND_FACTOR * HYST:
        np.testing.assert_array_equal(PLAN.allocate([d0, d1], u, STEP), LINE.allocate([d0, d1], u, STEP))


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_beyond_it_the_step_is_the_rate_pair_whose_path_comes_nearest(d0, d1, u0, u1):
    t, u = request(d0, d1), np.array([u0, u1])
    if across(t, u) <= PLAN_BAND_FACTOR * HYST * (1 + 1e-9):
        return
    got = PLAN.allocate([d0, d1], u, STEP)
    moved = wrap_pi(got - u) / STEP
    pair = tuple(int(np.sign(round(m, 9))) for m in moved)
    cut = max(abs(m) for m in moved)
    assert any(math.isclose(cut, f, abs_tol=1e-9) for f in (1.0, *(q / 4 for q in PLAN_STEP_QUARTERS)))
    np.testing.assert_allclose(moved, np.multiply(pair, cut), atol=1e-9)  # never past the slew limit
    misses = path_misses(t, u)
    costs = {p: min(m) for p, m in misses.items()}
    assert costs[pair] <= min(costs.values()) + 1e-12
    if cut < 1.0 - 1e-9:  # cut only where the chosen path is nearest at its first tick, and nearer for it
        assert misses[pair][0] <= min(misses[pair]) + 1e-12
        assert miss2(t, got) < misses[pair][0]


def test_from_the_opposition_a_request_across_the_line_is_met_sooner_than_by_line_tracking():
    """The rings opposed at trim (their line lateral), a request of 1.2 forward-pair forces
    straight down, across the line: line tracking first turns the line without any force across it,
    the plan opens one ring at once. Both settle within the dead band; the plan halves the miss
    sooner, its miss is smaller over the first quarter second and never larger by more than the
    dead band."""
    t = np.array([0.0, 1.2])
    du = t - PLAN.trim_force
    misses = {}
    for name, a in (("line", LINE), ("plan", PLAN)):
        u, m = np.array(TRIM), []
        for _ in range(60):
            u = a.allocate(du, u, STEP)
            m.append(float(np.hypot(*(a.force(u) - t))))
        misses[name] = np.array(m)
    line, plan = misses["line"], misses["plan"]
    assert np.argmax(plan < 0.5 * plan[0]) < np.argmax(line < 0.5 * line[0])
    assert plan[:25].mean() < 0.9 * line[:25].mean()
    assert np.all(plan <= line + HYST)
    assert line[-1] < HYST and plan[-1] < HYST


def _near_a_plan_tie(t, u, margin, step=STEP) -> bool:
    """Where float and integer may choose differently: the planning miss's edge, two rate pairs'
    costs within ``margin``, or (below the edge) the line tracker's own thresholds."""
    a = across(t, u)
    if abs(a - PLAN_BAND_FACTOR * HYST) < margin:
        return True
    if a <= PLAN_BAND_FACTOR * HYST:
        return _near_a_threshold(t, u, margin)
    misses = path_misses(t, u, step)
    c = sorted(min(m) for m in misses.values())
    if c[1] - c[0] < margin:
        return True
    pair = min(misses, key=lambda p: min(misses[p]))
    m = misses[pair]
    if abs(m[0] - min(m[1:], default=math.inf)) < margin:  # nearest at the first tick or later
        return True
    cuts = sorted([m[0]] + [miss2(t, (u[0] + pair[0] * step * q / 4, u[1] + pair[1] * step * q / 4))
                            for q in PLAN_STEP_QUARTERS])
    return cuts[1] - cuts[0] < margin


FAST = math.radians(27.0)  # 2700 deg/s at 100 Hz
STEPS = {"400 deg/s": (STEP_RAW, K_PLAN),
         "2700 deg/s": (to_raw(FAST), FixedAllocation.from_float(PLAN).with_limit(DU_MAX_RAW, to_raw(FAST)))}
K_FAST = STEPS["2700 deg/s"][1]


@pytest.mark.parametrize("servo", sorted(STEPS))
@settings(max_examples=100, deadline=None)
@given(d0=forces, d1=forces, u0=angles, u1=angles)
def test_integer_plan_matches_the_float_reference(servo, d0, d1, u0, u1):
    step_raw, k = STEPS[servo]
    raw = (to_raw(d0), to_raw(d1))
    now_raw = (to_raw(u0) % TURN, to_raw(u1) % TURN)
    got = np.array(allocate_polar_bam(*raw, *now_raw, k))
    assert np.all((0 <= got) & (got < TURN))
    t = PLAN.trim_force + np.clip(rad(raw), -POLAR_DU_MAX, POLAR_DU_MAX)
    if not _near_a_plan_tie(t, rad(now_raw), 1e-6, rad(step_raw)):
        want = PLAN.allocate(rad(raw), rad(now_raw), rad(step_raw))
        assert np.max(np.abs(wrap_pi(rad(got) - want))) < 2e-6


def test_integer_and_float_plans_stay_together_from_the_opposition():
    """A request across the trim line, 60 ticks: every tick the same angles (to 1e-6 rad)."""
    raw = (to_raw(0.1), to_raw(1.1))
    ui = (to_raw(TRIM[0]) % TURN, to_raw(TRIM[1]) % TURN)
    uf = rad(ui)
    for _ in range(60):
        ui = allocate_polar_bam(*raw, int(ui[0]), int(ui[1]), K_PLAN)
        uf = PLAN.allocate(rad(raw), uf, STEP)
        assert np.max(np.abs(wrap_pi(rad(ui) - uf))) < 1e-6


def test_gains_file_round_trip_keeps_the_plan():
    g = _gains_with(PLAN)
    doc = to_document(g)
    assert doc["allocation"]["method"] == "plan"
    back = from_document(doc, "round-trip")
    assert back.allocation.method == "plan"
    plan_k = quantize(back).allocation.constants
    assert not np.array_equal(plan_k, quantize(_gains_with(LINE)).allocation.constants)


def test_a_fast_servo_plans_over_half_a_turn_at_most():
    assert plan_horizon_ticks(STEP) == PLAN_HORIZON_TICKS == 10  # 4 deg per tick: 40 deg ahead
    assert plan_horizon_ticks(math.radians(15.0)) == 10
    assert plan_horizon_ticks(math.radians(20.0)) == 9
    assert plan_horizon_ticks(math.radians(36.0)) == 5  # 3600 deg/s: 180 deg ahead, not a whole turn


def test_a_fast_servo_cuts_its_step_instead_of_jumping_past_the_request():
    """A large force whose request has turned 0.55 of a fast step (both rings together, across
    the rings' line): the whole step overshoots by 0.45 and is still the best whole step; the plan
    takes half of it, which lands nine times nearer."""
    u = np.array([0.0, 2.0])
    t = PLAN.force(u + 0.55 * FAST)
    assert across(t, u) > 2 * PLAN_BAND_FACTOR * HYST
    got = PLAN.allocate(t - PLAN.trim_force, u, FAST)
    whole = {(r0, r1): miss2(t, (u[0] + r0 * FAST, u[1] + r1 * FAST)) for r0 in (-1, 0, 1) for r1 in (-1, 0, 1)}
    assert min(whole, key=whole.get) == (1, 1)
    np.testing.assert_allclose(wrap_pi(got - u), [0.5 * FAST, 0.5 * FAST], atol=1e-12)
    assert miss2(t, got) < 0.02 * whole[(1, 1)]
    raw = allocate_polar_bam(*(to_raw(x) for x in t - PLAN.trim_force), *(to_raw(x) % TURN for x in u), K_FAST)
    assert np.max(np.abs(wrap_pi(rad(np.array(raw)) - got))) < 2e-6  # the integer twin cuts it too

