"""The one-call compiled step of the fixed-point law against its numpy oracle, bit for bit.

:meth:`FixedLaw.step` (compiled ingest + compiled integer tick with the watchdog) must give the
same commands as ``tests/law_oracle.py``'s :class:`OracleLaw` (numpy ingest with ``fp.quantize``,
then the tick on the numpy toolkit and the Python watchdog) for any input,
including missing groups, stale, future and non-integer stamps, non-finite, out-of-range and
malformed values. The shipped 24-state gains are used, as in the closed-loop runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flight_controller import fixedpoint as fp
from flight_controller import watchdog as wd_module
from flight_controller.gains import Gains, quantize
from flight_controller.law import FixedCore, FixedLaw, Mode
from law_oracle import OracleCore, OracleLaw
from flight_controller.measurements import quantize_groups
from flight_controller.params import LawParams
from flight_controller.watchdog import Verdict, Watchdog

# the reference ingest saturates huge samples through an inf, as intended
pytestmark = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")

GAINS = Gains.load("configs/gains/stabilization.toml")
FIXED = quantize(GAINS)
TICK_NS = round(GAINS.dt_s * 1e9)
PARAMS = [LawParams(), LawParams(du_max_rad=1.5, slew_rate_dps=3600.0)]


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _assert_same_command(fast, ref):
    assert (fast.t_ns, fast.mode, fast.used, fast.stale, fast.rejected) == \
        (ref.t_ns, ref.mode, ref.used, ref.stale, ref.rejected)
    assert type(fast.mode) is Mode
    for field in ("u_bam", "u_rad", "x_hat") if hasattr(fast, "x_hat") else ("u_bam", "x_raw"):
        assert _same_bits(getattr(fast, field), getattr(ref, field)), field


# ----------------------------------------------------------------------------- strategies


def _stamp(now: int, timeout_ns: int):
    age = st.integers(-3, 2 * timeout_ns).map(lambda a: now - a)
    edge = st.sampled_from([0, 1, timeout_ns - 1, timeout_ns, timeout_ns + 1, TICK_NS]).map(lambda a: now - a)
    odd = st.sampled_from([float(now), True, now + 2**70, now - 2**70, -(2**63), 2**63, "t"])
    return st.one_of(age, age, edge, edge, age.map(np.int64), odd)


def _float_values(g, fg):
    """Values of one element: near trim, anywhere (saturating), exact rounding ties, specials."""
    m = g.y_trim.shape[0]
    lsb, big = fg.y_fmt.lsb, 2.0 * fg.y_fmt.max

    def element(i):
        near = st.floats(-1.2, 1.2).map(lambda f: g.y_trim[i] + f * g.y_dev_max[i])
        tie = st.integers(-(2**20), 2**20).map(lambda k: (k + 0.5) * lsb + float(fg.y_trim[i]) * lsb)
        return st.one_of(near, near, tie, st.floats(-big, big),
                         st.sampled_from([np.nan, np.inf, -np.inf, -0.0, 1e308, -5e-324]))

    vec = st.tuples(*(element(i) for i in range(m))).map(np.array)
    odd = st.sampled_from([None, "y", [0.0] * (m + 1), 0.0, [[0.0] * m]])
    return st.one_of(vec, vec, vec, vec.map(list), odd)


@st.composite
def float_ticks(draw):
    now, ticks = draw(st.integers(0, 3)) * TICK_NS, []
    for _ in range(draw(st.integers(1, 14))):
        now += draw(st.sampled_from([0, TICK_NS, TICK_NS, TICK_NS, 7 * TICK_NS, 40 * TICK_NS]))
        meas = {}
        for g, fg in zip(GAINS.groups, FIXED.groups):
            if draw(st.integers(0, 4)) > 0:
                meas[g.name] = (draw(_stamp(now, fg.timeout_ns)), draw(_float_values(g, fg)))
        ticks.append((now, meas))
    return ticks


# ----------------------------------------------------------------------------- fast vs reference


@settings(max_examples=120, deadline=None)
@given(ticks=float_ticks(), params=st.sampled_from(PARAMS), scale=st.sampled_from([0.0, 0.05, 1.0]),
       seed=st.integers(0, 2**32 - 1))
def test_fast_fixed_law_is_bit_exact_with_the_reference(ticks, params, scale, seed):
    fast, ref = FixedLaw(FIXED, params), OracleLaw(FIXED, params)
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-scale, scale, GAINS.n_states) * GAINS.x_dev_max
    u0 = GAINS.u_trim_rad + rng.uniform(-scale, scale, GAINS.n_inputs)
    fast.set_state(x0, u0)
    ref.set_state(x0, u0)
    for now, meas in ticks:
        _assert_same_command(fast.step(now, meas), ref.step(now, meas))
    assert _same_bits(fast.core.x_raw, ref.core.x_raw) and _same_bits(fast.core.u_bam, ref.core.u_bam)


@st.composite
def raw_ticks(draw):
    now, ticks = 0, []
    for _ in range(draw(st.integers(1, 10))):
        now += draw(st.sampled_from([0, TICK_NS, TICK_NS, 9 * TICK_NS]))
        raw = {}
        for fg in FIXED.groups:
            if draw(st.booleans()):
                lo, hi, m = fg.y_fmt.raw_min, fg.y_fmt.raw_max, fg.y_trim.shape[0]
                dev = st.integers(-int(fg.y_dev_max.max()) - 2, int(fg.y_dev_max.max()) + 2)
                elem = [st.one_of(dev.map(lambda d, t=int(t): t + d), st.integers(lo - 1, hi + 1)) for t in fg.y_trim]
                vec = st.tuples(*elem).map(lambda v: np.array(v, dtype=np.int64))
                odd = st.sampled_from([None, np.zeros(m), np.zeros(m, dtype=np.uint64), np.zeros(m + 1, dtype=np.int64),
                                       np.zeros(m, dtype=np.int32), [0] * m, np.zeros(m, dtype=np.bool_)])
                raw[fg.name] = (draw(_stamp(now, fg.timeout_ns)), draw(st.one_of(vec, vec, vec, odd)))
        ticks.append((now, raw))
    return ticks


@settings(max_examples=80, deadline=None)
@given(ticks=raw_ticks(), params=st.sampled_from(PARAMS))
def test_compiled_core_step_is_bit_exact_on_odd_raw_input(ticks, params):
    fast, ref = FixedCore(FIXED, params), OracleCore(FIXED, params)
    for now, raw in ticks:
        _assert_same_command(fast.step(now, raw), ref.step(now, raw))


def test_fast_path_over_a_realistic_sequence_reaches_every_mode():
    """Non-vacuity: a plain sequence (all groups, then dropouts) goes through all three modes."""
    fast, ref = FixedLaw(FIXED), OracleLaw(FIXED)
    rng, modes = np.random.default_rng(5), set()
    for k in range(160):
        now = k * TICK_NS
        drop = ("dgps",) if 60 <= k < 120 else ("imu",) if 20 <= k < 30 else ()
        meas = {g.name: (now - 1000, g.y_trim + rng.uniform(-0.05, 0.05, g.y_trim.shape) * g.y_dev_max)
                for g in GAINS.groups if g.name not in drop}
        a, b = fast.step(now, meas), ref.step(now, meas)
        _assert_same_command(a, b)
        modes.add(a.mode)
    assert modes == {Mode.NORMAL, Mode.DEGRADED, Mode.FAILSAFE}


def test_fast_path_errors_match_the_reference():
    for make in (FixedLaw, OracleLaw):
        step = make(FIXED).step
        step(5 * TICK_NS, {})
        with pytest.raises(ValueError, match="backwards"):
            step(4 * TICK_NS, {})
        with pytest.raises(ValueError, match="unknown measurement group"):
            step(6 * TICK_NS, {"gps": (0, np.zeros(2))})
        with pytest.raises(TypeError, match="nanoseconds"):
            step(7.0e7, {})
        with pytest.raises(ValueError, match="outside"):
            step(2**63, {})


# ----------------------------------------------------------------------------- ingest kernel


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                 st.integers(-(2**33), 2**33).map(lambda k: k * 0.5),
                                 st.floats(-4.0, 4.0)), min_size=1, max_size=6),
       frac_bits=st.integers(-4, 40))
def test_ingest_kernel_quantizes_like_fixedpoint_quantize(values, frac_bits):
    fmt = fp.QFormat(31 - frac_bits, frac_bits)
    with np.errstate(over="ignore"):
        y = np.array(values) * fmt.lsb  # ties land exactly on half an lsb
    assume(np.isfinite(y).all())
    out = np.zeros(len(values), dtype=np.int64)
    ok = np.array([True])
    quantize_groups(y, np.array([0, len(values)]), ok, np.array([math.ldexp(1.0, frac_bits)]),
                    np.array([fmt.raw_min]), np.array([fmt.raw_max]), out)
    assert ok[0]
    np.testing.assert_array_equal(out, fp.quantize(y, fmt))


def test_ingest_kernel_marks_non_finite_groups_invalid_and_leaves_them_alone():
    y = np.array([0.5, np.inf, 1.5, -2.5, np.nan, 3.0])
    rows, out = np.array([0, 2, 4, 6]), np.full(6, 99, dtype=np.int64)
    ok = np.array([True, True, True])
    ones = np.ones(3)
    quantize_groups(y, rows, ok, ones, np.full(3, -8), np.full(3, 7), out)
    np.testing.assert_array_equal(ok, [False, True, False])
    np.testing.assert_array_equal(out, [99, 99, 2, -3, 99, 99])  # ties away from zero


# ----------------------------------------------------------------------------- watchdog


class ListWatchdog:
    """The watchdog's rules on Python ints and None (its earlier implementation), as an oracle."""

    def __init__(self, timeouts, failsafe_index, failsafe_timeout):
        self.timeouts, self.fs, self.fs_timeout = timeouts, failsafe_index, failsafe_timeout
        self.newest = [None] * len(timeouts)
        self.used = [None] * len(timeouts)
        self.distrusted_until = [None] * len(timeouts)  # the hold-off after an invalid sample

    def offer(self, i, stamp, now, valid):
        stamp = wd_module.as_ns(stamp)
        if not valid or stamp is None:
            self.distrusted_until[i] = now + self.timeouts[i]
            return Verdict.REJECT
        if stamp > now or (self.distrusted_until[i] is not None and now < self.distrusted_until[i]):
            return Verdict.REJECT
        if self.newest[i] is None or stamp > self.newest[i]:
            self.newest[i] = stamp
        if (self.used[i] is not None and stamp <= self.used[i]) or now - stamp > self.timeouts[i]:
            return Verdict.IGNORE
        self.used[i] = stamp
        return Verdict.FUSE

    def status(self, now):
        ages = [None if t is None else now - t for t in self.newest]
        stale = tuple(i for i, (a, lim) in enumerate(zip(ages, self.timeouts)) if a is None or a > lim)
        pa = ages[self.fs]
        if pa is None or pa > self.fs_timeout:
            return Mode.FAILSAFE, stale
        return (Mode.DEGRADED if stale else Mode.NORMAL), stale


@settings(max_examples=150, deadline=None)
@given(data=st.data(), start=st.sampled_from([wd_module.NOW_MIN_NS, -5, 0, 10**18, wd_module.NOW_MAX_NS - 10**9]))
def test_watchdog_keeps_the_rules_of_the_list_implementation(data, start):
    timeouts = [30, 250, 7]
    names = ("a", "b", "c")
    wd, oracle = Watchdog(names, timeouts, 1, 400), ListWatchdog(timeouts, 1, 400)
    now = start
    for _ in range(data.draw(st.integers(1, 25))):
        now = min(now + data.draw(st.sampled_from([0, 1, 5, 40, 300, 2**61])), wd_module.NOW_MAX_NS)
        assert wd.begin_tick(now) == now
        for i in range(3):
            if data.draw(st.booleans()):
                stamp = data.draw(st.one_of(st.integers(now - 600, now + 3), st.sampled_from(
                    [now - 2**62, now - 2**64, -(2**63), wd_module.NEVER_NS, 2**70, float(now), False])))
                valid = data.draw(st.booleans())
                expected = oracle.offer(i, stamp, now, valid)
                assert wd.offer(i, stamp, now, valid) is expected
        mode, stale = oracle.status(now)
        assert wd.status(now) == (mode, tuple(names[i] for i in stale))


def test_watchdog_refuses_tick_times_and_timeouts_it_cannot_represent():
    wd = Watchdog(("a",), [10], 0, 10)
    for bad in (wd_module.NOW_MAX_NS + 1, wd_module.NOW_MIN_NS - 1):
        with pytest.raises(ValueError, match="outside"):
            wd.begin_tick(bad)
    with pytest.raises(ValueError, match="exceeds"):
        Watchdog(("a",), [2**61], 0, 10)


def test_warming_the_law_changes_nothing():
    """FixedLaw.warm runs the compiled tick on scratch copies (a realtime loop calls it ahead of
    each deadline): a run with it between every tick is bit-identical to one without, and the
    law's arrays are untouched by it."""
    plain, warmed = FixedLaw(FIXED), FixedLaw(FIXED)
    rng = np.random.default_rng(11)
    for k in range(1, 120):
        now = k * 10_000_000
        meas = {g.name: (now - int(rng.integers(0, 2)) * 5_000_000,
                         g.y_trim + rng.normal(0.0, 0.05, g.y_trim.shape) * g.y_dev_max)
                for g in GAINS.groups if k % 5 == 0 or g.name != "dgps"}
        if k == 60:
            meas = {}  # a gap: stale groups, then recovery
        core = warmed.core
        before = [a.copy() for a in (*core.state, core.samples.y, core.samples.stamps,
                                     core._watchdog.newest_valid_ns, core._watchdog.last_used_ns)]
        warmed.warm()
        after = (*core.state, core.samples.y, core.samples.stamps,
                 core._watchdog.newest_valid_ns, core._watchdog.last_used_ns)
        assert all(np.array_equal(b, a) for b, a in zip(before, after))
        a, b = plain.step(now, meas), warmed.step(now, meas)
        assert np.array_equal(a.u_bam, b.u_bam) and _same_bits(a.x_hat, b.x_hat)
        assert (a.mode, a.used, a.stale, a.rejected) == (b.mode, b.used, b.stale, b.rejected)
    assert a.mode is Mode.NORMAL  # the sequence ends flying on fresh data


def test_a_sample_stamped_far_ahead_is_dropped_and_counted_not_adopted():
    """One DGPS fix stamped an hour ahead must not shadow the genuine fixes that follow it (the
    latch keeps the newest by stamp): it is rejected against the controller's clock and counted."""
    from flight_controller.measurements import MAX_AHEAD_NS, MeasurementLatch
    from link.samples import DgpsSample

    latch = MeasurementLatch()
    latch.now_ns = 1_000_000_000
    forged = DgpsSample(latch.now_ns + 3600 * 10**9, (-19.0, 0.5, 5.0), 0.02)
    latch.add(forged)
    assert latch.rejected_future == 1 and "dgps" not in latch.latest
    genuine = DgpsSample(latch.now_ns - 10_000_000, (-19.0, 0.01, 5.0), 0.02)
    latch.add(genuine)
    assert latch.latest["dgps"] == (genuine.t_ns, (0.01, 5.0))
    edge = DgpsSample(latch.now_ns + MAX_AHEAD_NS, (-19.0, 0.02, 5.0), 0.02)  # at the bound: plausible
    latch.add(edge)
    assert latch.latest["dgps"][0] == edge.t_ns and latch.rejected_future == 1
