"""The aft pair's couple as an input of the law's model (``design.couple_input``, ``Gains.B_couple``).

The force-unit model takes the resultant of both pairs at the forward pair's station; the aft pair
pushes ``x_a - x_f`` behind it, so its force also brings a couple. With the couple input the law
feeds ``rho (v(delta_a) - v(delta_a,0))`` of the applied angles into its prediction through
``B_couple``, in float and in integers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_controller import allocation as alloc
from flight_controller.allocation import POLAR_DU_MAX, FixedAllocation, PolarAllocation
from flight_controller.gains import GainsError, from_document, quantize, to_document
from flight_controller.law import FixedLaw, FloatLaw, Mode

TURN = 2**32
RHO = 0.942
TRIM = (0.0, math.pi)
LINE = PolarAllocation(RHO, TRIM, 0.248, method="line")
DU_MAX_RAW = round(POLAR_DU_MAX / (2 * math.pi) * TURN)
K = FixedAllocation.from_float(LINE).with_limit(DU_MAX_RAW, round(4.0 / 360.0 * TURN))
angles = st.floats(0.0, 2 * math.pi - 1e-9)


def v(d):
    return np.array([-math.sin(d), -math.cos(d)])


def _gains(b_couple_scale: float = 1.0, b_scale: float = 1.0):
    """The synthetic design of tests/test_controller_law.py with the polar allocation and a couple
    input matrix (a fixed pseudo-random (n, 2), so that every state sees the couple)."""
    from test_controller_law import GAINS
    rng = np.random.default_rng(7)
    Bc = b_couple_scale * 0.05 * rng.standard_normal((GAINS.n_states, 2))
    return dataclasses.replace(GAINS, u_trim_rad=np.array(TRIM), allocation=LINE, B=b_scale * GAINS.B, B_couple=Bc)


@settings(max_examples=200, deadline=None)
@given(u1=angles)
def test_couple_is_the_aft_pairs_force_change(u1):
    # written out independently: rho times the change of the aft pair's unit vector
    np.testing.assert_allclose(LINE.couple((0.3, u1)), RHO * (v(u1) - v(math.pi)), atol=1e-15)
    # and it is the resultant's change less the forward pair's
    u = (0.3, u1)
    np.testing.assert_allclose(LINE.couple(u), LINE.equivalent(u) - (v(0.3) - v(0.0)), atol=1e-14)


@settings(max_examples=300, deadline=None)
@given(u1=angles, t1=angles)
def test_integer_couple_matches_the_float_reference(u1, t1):
    a = PolarAllocation(RHO, (0.0, t1), 0.248, method="line")
    k = FixedAllocation.from_float(a).with_limit(DU_MAX_RAW, 1)
    b1, bt = round(u1 / (2 * math.pi) * TURN) % TURN, round(t1 / (2 * math.pi) * TURN) % TURN
    got = np.array(alloc.couple_bam(b1, bt, k, -(2**31), 2**31 - 1), dtype=float) / TURN * 2 * math.pi
    want = RHO * (v(b1 / TURN * 2 * math.pi) - v(bt / TURN * 2 * math.pi))
    np.testing.assert_allclose(got, want, atol=2e-8)  # Q28 force and CORDIC rounding, ~10 lsb of 2^-32 turn


def test_gains_round_trip_keeps_the_couple_and_quantizes_it_beside_B():
    g = _gains()
    doc = to_document(g)
    assert np.array(doc["float"]["B_couple"]).shape == (g.n_states, 2)
    back = from_document(doc, "round-trip")
    np.testing.assert_array_equal(back.B_couple, g.B_couple)
    q = quantize(back)
    assert q.B.shape == (g.n_states, 4)
    d = q.dequantize()
    np.testing.assert_allclose(d.B_couple, g.B_couple, atol=q.B.fmt.lsb / (2 * math.pi))
    np.testing.assert_allclose(d.B, g.B, atol=q.B.fmt.lsb / (2 * math.pi))
    # without it the file is what it was: no key, B two columns wide
    plain = dataclasses.replace(g, B_couple=None)
    assert "B_couple" not in to_document(plain)["float"] and quantize(plain).B.shape == (g.n_states, 2)


def test_a_hand_edited_couple_is_caught_by_the_fixed_section():
    doc = to_document(_gains())
    doc["float"]["B_couple"][0][0] += 0.01
    with pytest.raises(GainsError, match=r"fixed\.raw\.B"):
        from_document(doc, "edited")


def test_a_couple_input_needs_the_polar_allocation():
    g = _gains()
    with pytest.raises(GainsError, match=r"float\.B_couple.*polar"):
        dataclasses.replace(g, allocation=None)
    with pytest.raises(GainsError, match=r"float\.B_couple"):
        dataclasses.replace(g, B_couple=np.zeros((g.n_states, 3)))


def test_float_law_predicts_with_the_couple_of_the_applied_angles():
    # B = 0: the prediction's input is the couple alone; from the rings at (0.4, 2.5) rad,
    # x+ = A x + B_couple couple(u) exactly
    g = _gains(b_scale=0.0)
    law = FloatLaw(g)
    x0 = np.linspace(-0.01, 0.01, g.n_states)
    u = np.array([0.4, 2.5])
    law.set_state(x0, u)
    law.step(0, {})  # no samples: prediction only (and FAILSAFE: the command goes to trim)
    np.testing.assert_allclose(law.x_hat, g.A @ x0 + g.B_couple @ LINE.couple(u), rtol=0, atol=1e-15)
    # the same law without the couple input predicts A x only
    law0 = FloatLaw(dataclasses.replace(g, B_couple=None))
    law0.set_state(x0, u)
    law0.step(0, {})
    np.testing.assert_allclose(law0.x_hat, g.A @ x0, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_compiled_core_with_the_couple_is_bit_exact_with_the_toolkit_path(data):
    from test_controller_law import assert_compiled_core_matches_toolkit
    assert_compiled_core_matches_toolkit(data, quantize(_gains()))


def test_fixed_law_follows_the_float_law_with_the_couple():
    # the synthetic plant (with the couple the model says) in closed loop, rings driven by the fixed law; the float law fed the same
    # samples and set to the fixed law's state each tick stays within a few lsb of it for 300 ticks
    from test_controller_law import TICK_NS, measurements, synthetic_plant
    g = _gains(b_couple_scale=0.2)
    A, B = synthetic_plant()
    fixed, flt = FixedLaw(quantize(g)), FloatLaw(g)
    x = np.array([0.01, -0.008, 0.004, 0.0, 0.001, -0.0006, 0.0, 0.0])
    worst_x, worst_u = 0.0, 0.0
    for k in range(300):
        now = k * TICK_NS
        m = measurements(g, x, k, now)
        flt.set_state(fixed.core.x_raw * quantize(g).x_fmt.lsb, fixed.core.u_bam / TURN * 2 * math.pi)
        cf, cl = fixed.step(now, m), flt.step(now, m)
        worst_x = max(worst_x, float(np.max(np.abs(cf.x_hat - cl.x_hat))))
        worst_u = max(worst_u, float(np.max(np.abs((cf.u_rad - cl.u_rad + math.pi) % (2 * math.pi) - math.pi))))
        x = A @ x + B @ g.allocation.equivalent(cf.u_rad) + g.B_couple @ g.allocation.couple(cf.u_rad)
    assert cf.mode is Mode.NORMAL
    assert worst_x < 1e-6 and worst_u < 1e-6
