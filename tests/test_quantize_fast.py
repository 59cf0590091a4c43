"""The direct :func:`link.messages.quantize` equals the full pymavlink round trip bit for bit.

``quantize`` skips building and parsing a frame for sensor samples, fin commands and truth;
:func:`link.messages.quantize_reference` is the definition (pack a frame, decode it, check it).
For random samples, rich in the values where the two could part (float32 rounding ties and
overflow, underflow to zero, negative zero, times between whole microseconds and milliseconds and
at the field limits, positions on half millimetres, quaternions at the norm tolerance, saturating
truth fields), both give the same sample with the same bits in every float, or raise the same
exception with the same message.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from link import messages
from link.messages import (
    AttitudeSample, DgpsSample, FinCommand, FinMode, Heartbeat, ImuSample, State, StepMarker, TruthSample,
    quantize, quantize_reference,
)

F32_MAX = float(np.finfo(np.float32).max)
F32_TINY = float(np.finfo(np.float32).smallest_subnormal)

# --- values ----------------------------------------------------------------------------------------


def _f32_tie(x: float, side: int) -> float:
    """The double halfway between float32 ``x`` and the next float32 up, or one double ulp off it."""
    x32 = np.float32(x)
    # past FLT_MAX the next step (2**104) is where float32 rounding would reach infinity
    nxt = F32_MAX + 2.0**104 if x32 == F32_MAX else float(np.nextafter(x32, np.float32(np.inf)))
    mid = (float(x32) + nxt) / 2.0  # exact: both are doubles with 24-bit mantissas
    return mid if side == 0 else math.nextafter(mid, side * math.inf)


EDGE_FLOATS = [0.0, -0.0, 1.0, -1.0, F32_MAX, -F32_MAX, math.nextafter(F32_MAX, math.inf),
               _f32_tie(F32_MAX, 0), 1e39, F32_TINY, F32_TINY / 2, F32_TINY * 0.75, -F32_TINY / 2, 1e-300,
               -1e-300, 5e-324, math.pi, -math.pi, math.nextafter(math.pi, 4.0), 1e308, -1e308,
               math.inf, -math.inf, math.nan]
floats = st.one_of(
    st.floats(),
    st.floats(width=32),
    st.builds(_f32_tie, st.floats(width=32, allow_nan=False, allow_infinity=False), st.sampled_from([-1, 0, 1])),
    st.sampled_from(EDGE_FLOATS),
)
# values a sensor really produces, still at float32 ties and with signed zeros and underflow
tame = st.one_of(
    st.floats(-1e3, 1e3),
    st.builds(_f32_tie, st.floats(-1e3, 1e3, width=32), st.sampled_from([-1, 0, 1])),
    st.sampled_from([0.0, -0.0, F32_TINY / 2, -1e-300, 1e-30]),
)

_MS32_END = (1 << 32) * 1_000_000  # first t_ns beyond the uint32 millisecond fields
_US64_END = (1 << 64) * 1000  # first t_ns beyond the uint64 microsecond fields
times = st.one_of(
    st.integers(0, 10**12),
    st.integers(0, 2**72),
    st.sampled_from([0, 1, 999, 1000, 999_999, 1_000_000, 1_000_001, _MS32_END - 1, _MS32_END,
                     _US64_END - 1, _US64_END]),
    st.integers(-3, 3).map(lambda d: _MS32_END + d * 500_000),
)


@st.composite
def quaternions(draw, wild: bool):
    """Near-unit quaternions, scaled across the 1e-3 norm tolerance; when ``wild``, also anything."""
    if wild and draw(st.booleans()):
        return draw(st.tuples(floats, floats, floats, floats))
    d = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 4)))
    n = float(np.linalg.norm(d))
    if n < 1e-6:
        d, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    scale = draw(st.one_of(st.just(1.0), st.floats(0.998, 1.002), st.sampled_from([1.001, 0.999])))
    return tuple((d / n * scale).tolist())


def _half_mm(k: int, side: int) -> float:
    x = (k + 0.5) / 1000.0
    return x if side == 0 else math.nextafter(x, side * math.inf)


# positions on (and next to) half millimetres, near zero and at the int32 mm limits
half_mm = st.builds(_half_mm, st.one_of(st.integers(-10**6, 10**6), st.integers(-(2**31) - 2, -(2**31) + 1),
                                        st.integers(2**31 - 2, 2**31 + 1)), st.sampled_from([-1, 0, 1]))
speed_edges = st.sampled_from([327.67, 327.675, 327.685, -327.68, -327.685, 655.35, 655.355, -0.005, 0.005])


def _samples(x, coord, speed, wild: bool) -> dict:
    v3, c3, s3 = st.tuples(x, x, x), st.tuples(coord, coord, coord), st.tuples(speed, speed, speed)
    return {
        "imu": st.builds(ImuSample, times, v3, v3),
        "attitude": st.builds(AttitudeSample, times, quaternions(wild), v3),
        "dgps": st.builds(DgpsSample, times, c3, st.one_of(coord, st.floats(0.0, 10.0)), st.integers(0, 255)),
        "fins": st.builds(FinCommand, times, st.one_of(x, st.floats(-math.pi, math.pi), st.sampled_from(
            [math.pi, -math.pi, math.nextafter(math.pi, 4.0), float(np.float32(math.pi))])),
            st.one_of(x, st.floats(-math.pi, math.pi)), st.sampled_from(list(FinMode)), st.booleans()),
        "truth": st.builds(TruthSample, times, quaternions(wild), v3, c3, s3, s3, speed, speed),
    }


# each sample either entirely plausible (so most of them get through) or with anything anywhere
_TAME = _samples(tame, st.one_of(tame, half_mm), st.one_of(st.floats(-400.0, 400.0), speed_edges), False)
_WILD = _samples(floats, st.one_of(floats, half_mm), st.one_of(floats, speed_edges), True)
imu, attitude, dgps, fins, truth = (st.one_of(_TAME[k], _WILD[k]) for k in ("imu", "attitude", "dgps", "fins", "truth"))

# --- comparison ------------------------------------------------------------------------------------


def _bits(value):
    """Every leaf of a sample with its type, floats as their IEEE bytes (-0.0 != 0.0, NaN == NaN)."""
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    return (type(value).__name__, value)


def _outcome(fn, sample):
    try:
        out = fn(sample)
    except Exception as e:  # noqa: BLE001 - the exception itself is what is compared
        return ("raises", type(e), str(e))
    fields = tuple(_bits(getattr(out, name)) for name in out.__dataclass_fields__)
    return ("returns", type(out), out, fields)


def _same(sample):
    fast, ref = _outcome(quantize, sample), _outcome(quantize_reference, sample)
    assert fast == ref, sample
    return ref


# --- tests -----------------------------------------------------------------------------------------

_SETTINGS = settings(max_examples=400, deadline=None)


@_SETTINGS
@given(imu)
@example(ImuSample(1_234_567, (1e-300, -0.0, F32_TINY / 2), (_f32_tie(1.0, 0), _f32_tie(3.0, 0), F32_MAX)))
@example(ImuSample(_US64_END, (0.0,) * 3, (0.0,) * 3))
@example(ImuSample(1, (math.nextafter(F32_MAX, math.inf), 0.0, 0.0), (0.0,) * 3))
def test_imu(s):
    _same(s)


@_SETTINGS
@given(attitude)
@example(AttitudeSample(1_500_000, (1.001, 0.0, 0.0, 0.0), (0.0, -0.0, 1e-300)))
@example(AttitudeSample(_MS32_END, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3))
@example(AttitudeSample(_MS32_END - 1, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3))
def test_attitude(s):
    _same(s)


def test_attitude_float32_norm_check_can_reject_what_the_double_check_passed():
    """The receiver checks the norm again on the float32 values: find a quaternion where only
    that second check fails, and both paths must raise the same for it."""
    q = None
    for k in range(1, 10_000):
        w = 1.001 - k * 1e-12  # passes |q| - 1 <= 1e-3 in double
        w32 = float(np.float32(w))
        if messages.quat_norm_ok((w, 0.0, 0.0, 0.0)) and not messages.quat_norm_ok((w32, 0.0, 0.0, 0.0)):
            q = (w, 0.0, 0.0, 0.0)
            break
    assert q is not None
    kind, exc, _ = _same(AttitudeSample(0, q, (0.0, 0.0, 0.0)))
    assert kind == "raises" and exc is messages._Invalid


@_SETTINGS
@given(dgps)
@example(DgpsSample(2_500_000, (0.0005, -0.0005, 0.0015), 0.0025, 7))
@example(DgpsSample(0, (1e308, 0.0, 0.0), 0.0, 0))
@example(DgpsSample(0, (2147483.6475, 0.0, 0.0), 0.0, 0))
@example(DgpsSample(0, (0.0, 0.0, 0.0), -0.0005, 0))
def test_dgps(s):
    _same(s)


@_SETTINGS
@given(fins)
@example(FinCommand(999, math.pi, -math.pi, FinMode.FAILSAFE, True))
@example(FinCommand(0, math.nextafter(math.pi, 4.0), 0.0))
@example(FinCommand(_US64_END, 0.0, -0.0, FinMode.PASSIVE))
def test_fin_command(s):
    _same(s)


@_SETTINGS
@given(truth)
@example(TruthSample(0, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0, 0.0, -2147483.648), (0.0,) * 3, (0.0,) * 3))
@example(TruthSample(0, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (327.675, -400.0, 0.005),
                     (400.0, 0.0, -0.0), 700.0, -1.0))
def test_truth(s):
    _same(s)


def test_every_stream_quantizes_like_the_wire():
    """Heartbeats and step markers take the reference path; the other types all have a direct one."""
    assert set(messages._QUANTIZE_FAST) == set(messages._CODEC_OF_TYPE) - {Heartbeat, StepMarker}
    for s in (Heartbeat(3_000_000, "controller", State.CRITICAL), StepMarker(10_000_000, 42, True)):
        assert _same(s)[0] == "returns"
