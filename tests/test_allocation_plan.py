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
from hypothesis import given, settings
from hypothesis import strategies as st
from test_allocation_line import (DU_MAX_RAW, HYST, LINE, RHO, STEP, STEP_RAW, TRIM, TURN, _gains_with,
                                  _near_a_threshold, common_and_half, rad, to_raw, v, wrap_pi)

from flight_controller.allocation import (PLAN_BAND_FACTOR, PLAN_HORIZON_TICKS, POLAR_DU_MAX, FixedAllocation,
                                          allocate_polar_bam)
from flight_controller.gains import from_document, quantize, to_document

PLAN = dataclasses.replace(LINE, method="plan")
K_PLAN = FixedAllocation.from_float(PLAN).with_limit(DU_MAX_RAW, STEP_RAW)

forces = st.floats(-POLAR_DU_MAX, POLAR_DU_MAX)
angles = st.floats(0.0, 2 * math.pi - 1e-9)


def across(t, u) -> float:
    c, e = common_and_half(u)
    return abs(float(t @ v(c)) - (1.0 - RHO) * math.cos(e))


def path_costs(t, u, step=STEP) -> dict:
    """min over k = 1..H of |F - T|^2 along each rate pair's straight path, F on complex numbers:
    y + i z = -i (e^{-i d_f} + rho e^{-i d_a}) (the module's v(d) = (-sin d, -cos d))."""
    target = complex(t[0], t[1])
    costs = {}
    for r0 in (-1, 0, 1):
        for r1 in (-1, 0, 1):
            costs[(r0, r1)] = min(
                abs(-1j * (cmath.exp(-1j * (u[0] + r0 * step * k)) + RHO * cmath.exp(-1j * (u[1] + r1 * step * k)))
                    - target) ** 2
                for k in range(1, PLAN_HORIZON_TICKS + 1))
    return costs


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
    pair = tuple(int(round(m)) for m in moved)
    np.testing.assert_allclose(moved, pair, atol=1e-9)  # each ring -1, 0 or +1 step: never past the slew limit
    costs = path_costs(t, u)
    assert costs[pair] <= min(costs.values()) + 1e-12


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


def _near_a_plan_tie(t, u, margin) -> bool:
    """Where float and integer may choose differently: the planning miss's edge, two rate pairs'
    costs within ``margin``, or (below the edge) the line tracker's own thresholds."""
    a = across(t, u)
    if abs(a - PLAN_BAND_FACTOR * HYST) < margin:
        return True
    if a <= PLAN_BAND_FACTOR * HYST:
        return _near_a_threshold(t, u, margin)
    c = sorted(path_costs(t, u).values())
    return c[1] - c[0] < margin


@settings(max_examples=100, deadline=None)
@given(forces, forces, angles, angles)
def test_integer_plan_matches_the_float_reference(d0, d1, u0, u1):
    raw = (to_raw(d0), to_raw(d1))
    now_raw = (to_raw(u0) % TURN, to_raw(u1) % TURN)
    got = np.array(allocate_polar_bam(*raw, *now_raw, K_PLAN))
    assert np.all((0 <= got) & (got < TURN))
    t = PLAN.trim_force + np.clip(rad(raw), -POLAR_DU_MAX, POLAR_DU_MAX)
    if not _near_a_plan_tie(t, rad(now_raw), 1e-6):
        want = PLAN.allocate(rad(raw), rad(now_raw), STEP)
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
