"""The per-step shortcuts of the plant and controller sides build exactly what the checked
constructors build, and send anything they cannot vouch for through those constructors.

Covered: :meth:`plant.sensors.SensorTruth.borrowed` (no copies, one compiled check),
:func:`link.samples.from_normal` as used by the sensor channels and the controller side.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from flight_controller.runner import ControllerSide, wrap_pi
from flight_controller.watchdog import Mode
from link.samples import AttitudeSample, DgpsSample, FinCommand, FinMode, ImuSample
from plant.sensors import SensorParams, SensorSuite, SensorTruth
from plant.sensors.kernels import truth_ok
from plant.sensors.suite import _QUAT_NORM_TOL

G0 = 9.80665
MS = 1_000_000


def state(q=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """A state-like vector: p (0:3), a (3:6), q (6:10), w (10:13)."""
    y = np.zeros(13)
    y[0:3] = (-20.0, 1.0, 8.0)
    y[3:6] = (0.5, -0.2, 0.1)
    y[6:10] = q
    y[10:13] = (0.01, -0.02, 0.03)
    return y


def views(y):
    return y[0:3], y[3:6], y[6:10], y[10:13]


def test_borrowed_truth_holds_the_callers_arrays_and_the_constructors_values():
    y = state(q=np.array([1.0, 0.2, -0.1, 0.05]) / math.sqrt(1.0525))
    v_all = views(y)
    tr = SensorTruth.borrowed(*v_all, G0)
    ref = SensorTruth(*v_all, G0)
    for name, v in zip(("p_TD_T", "a_TD_T", "q_TD", "omega_D"), v_all):
        assert getattr(tr, name) is v  # no copy
        assert getattr(ref, name) is not v and np.array_equal(getattr(ref, name), v)
    assert tr.g_mps2 == ref.g_mps2 == G0


def test_suites_fed_borrowed_and_copied_truths_emit_equal_samples():
    """The plant side's way (views of a state it goes on mutating) against fresh copies."""
    a, b = SensorSuite(SensorParams(), 3, step_ns=MS), SensorSuite(SensorParams(), 3, step_ns=MS)
    y = state()
    got_a, got_b = [], []
    for k in range(1, 400):
        angle = 0.002 * k  # a slow pitch, moving position, changing rates
        y[:] = state(q=(math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0))
        y[0:3] += 0.01 * k
        y[10:13] *= 1.0 + 0.001 * k
        got_a += a.step(k * MS, SensorTruth.borrowed(*views(y), G0))
        got_b += b.step(k * MS, SensorTruth(*(v.copy() for v in views(y)), G0))
    assert len(got_a) > 120 and got_a == got_b  # 80 IMU, 40 AHRS and 7 DGPS samples


@pytest.mark.parametrize("change", [
    lambda v: (v[0].astype(np.float32), *v[1:]),   # another dtype
    lambda v: (np.zeros(6)[::2], *v[1:]),          # not contiguous
    lambda v: ([-20.0, 1.0, 8.0], *v[1:]),         # not an array
])
def test_borrowed_takes_the_constructor_for_other_arguments(change):
    args = change(views(state()))
    tr = SensorTruth.borrowed(*args, G0)
    assert tr.p_TD_T is not args[0] and tr.p_TD_T.dtype == np.float64
    assert np.array_equal(tr.p_TD_T, np.asarray(args[0], dtype=float))
    assert type(SensorTruth.borrowed(*views(state()), 9).g_mps2) is float  # an int g is converted


@pytest.mark.parametrize("bad, match", [
    (lambda y: y.__setitem__(1, math.nan), r"SensorTruth\.p_TD_T must be finite, got \[-20\.0, nan, 8\.0\]"),
    (lambda y: y.__setitem__(4, math.inf), r"SensorTruth\.a_TD_T must be finite"),
    (lambda y: y.__setitem__(6, 2.0), r"SensorTruth\.q_TD must be a unit quaternion, got norm 2\.0"),
    (lambda y: y.__setitem__(12, -math.inf), r"SensorTruth\.omega_D must be finite"),
])
def test_borrowed_rejects_what_the_constructor_rejects_with_its_message(bad, match):
    y = state()
    bad(y)
    for make in (SensorTruth, SensorTruth.borrowed):
        with pytest.raises(ValueError, match=match):
            make(*views(y), G0)


def test_borrowed_rejects_wrong_shapes_and_gravity_as_the_constructor_does():
    y = state()
    with pytest.raises(ValueError, match=r"SensorTruth\.a_TD_T must have shape \(3,\), got \(4,\)"):
        SensorTruth.borrowed(y[0:3], y[3:7], y[6:10], y[10:13], G0)
    with pytest.raises(ValueError, match="SensorTruth.g_mps2"):
        SensorTruth.borrowed(*views(y), math.nan)


def _constructor_accepts(p, a, q, w, g=G0) -> bool:
    try:
        SensorTruth(p, a, q, w, g)
    except ValueError:
        return False
    return True


def test_compiled_check_accepts_exactly_what_the_constructor_accepts():
    # quaternion norms walked across both edges of the tolerance one ulp at a time
    cases = []
    for edge in (1.0 - _QUAT_NORM_TOL, 1.0 + _QUAT_NORM_TOL):
        x = edge
        for _ in range(8):
            x = np.nextafter(x, -np.inf)
        for _ in range(16):
            cases.append((np.zeros(3), np.zeros(3), np.array([x, 0.0, 0.0, 0.0]), np.zeros(3)))
            cases.append((np.zeros(3), np.zeros(3), np.array([x, 1e-9, 0.0, 0.0]), np.zeros(3)))
            x = np.nextafter(x, np.inf)
    # finite values whose sum overflows: the constructor's sum test rejects them, so must the kernel
    cases.append((np.array([1e308, 1e308, 0.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3)))
    cases.append((np.array([1e308, -1e308, 1e308]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3)))
    verdicts = set()
    for p, a, q, w in cases:
        fast = truth_ok(p, a, q, w, G0, _QUAT_NORM_TOL)
        assert fast == _constructor_accepts(p, a, q, w), (p, q)
        verdicts.add(fast)
    assert verdicts == {True, False}  # the walk crossed the edges


def _reconstructed(sample):
    """The sample built again by its checked constructor, from its own field values."""
    return type(sample)(**{f.name: getattr(sample, f.name) for f in dataclasses.fields(sample)})


def _assert_normal(sample):
    again = _reconstructed(sample)
    assert again == sample
    for f in dataclasses.fields(sample):
        v, w = getattr(sample, f.name), getattr(again, f.name)
        assert type(v) is type(w), f.name
        if isinstance(v, tuple):
            assert all(type(c) is float for c in v), f.name


def test_sensor_channels_emit_samples_in_normal_form():
    s = SensorSuite(SensorParams(), 11, step_ns=MS)
    tr = SensorTruth(*views(state()), G0)
    seen = set()
    for k in range(1, 120):
        for sample in s.step(k * MS, tr):
            _assert_normal(sample)
            seen.add(type(sample))
    assert seen == {ImuSample, AttitudeSample, DgpsSample}


class _FakeLaw:
    """A law whose angles and mode the test sets (the controller side only reads these)."""

    def __init__(self, u_rad, mode):
        self.u_rad, self.mode = np.asarray(u_rad, dtype=float), mode

    def step(self, now_ns, measurements):
        return SimpleNamespace(u_rad=self.u_rad, mode=self.mode, rejected=())


@pytest.mark.parametrize("law, mode", [
    (None, FinMode.PASSIVE),
    (_FakeLaw([0.25, 6.0], Mode.NORMAL), FinMode.ACTIVE),
    (_FakeLaw([3.5, 1.0], Mode.FAILSAFE), FinMode.FAILSAFE),
])
def test_controller_commands_equal_the_checked_constructors(law, mode):
    trim = (0.3, 5.9)
    side = ControllerSide(law, trim, lockstep=True)
    u = trim if law is None else law.u_rad
    cmd = side.tick(20 * MS)
    assert cmd == FinCommand(20 * MS, wrap_pi(u[0]), wrap_pi(u[1]), mode, True)
    _assert_normal(cmd)
    # stamps it cannot vouch for go through the constructor: converted, or rejected by name
    cmd = ControllerSide(law, trim).tick(np.int64(30 * MS))
    assert type(cmd.t_ns) is int and cmd.t_ns == 30 * MS
    with pytest.raises(ValueError, match="t_ns must be >= 0 ns, got -1"):
        ControllerSide(law, trim).tick(-1)
