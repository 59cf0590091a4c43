"""Sensor messages to the observer's measurement groups (the controller's only view of the plant).

Groups (names as in the gains file): ``dgps`` (y, z) of the DGPS baseline, m; ``att`` (pitch,
yaw) of the AHRS attitude, rad (3-2-1 Euler angles); ``imu`` (omega_z, omega_y): body yaw and
pitch rates (rad/s). Each group value is
``(sample_ns, vector)``: the time the quantity was measured, not received.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from link.messages import MAX_AHEAD_NS
from link.samples import AttitudeSample, DgpsSample, ImuSample

__all__ = ["LATCH_GROUPS", "MAX_AHEAD_NS", "ArrayLatch", "MeasurementLatch", "euler_pitch_yaw", "quantize_groups",
           "stage_latch"]


def euler_pitch_yaw(q) -> tuple[float, float]:
    """Pitch and yaw (rad) of a unit quaternion (w, x, y, z), 3-2-1 convention."""
    w, x, y, z = q
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return pitch, yaw



class MeasurementLatch:
    """Keeps the newest sample of each group, converted to the group's vector.

    ``latest`` maps a group name to ``(sample_ns, vector)``, the vector a tuple of floats (the
    laws take any sequence and convert it once, in their sensor-driver step). ``now_ns`` is the
    controller's time (its last tick, ns): a sample stamped after ``now_ns + MAX_AHEAD_NS``
    (:data:`link.messages.MAX_AHEAD_NS`, 100 ms) is dropped and counted in ``rejected_future``: no
    sensor measures the future, and a far-future stamp kept as the newest would shadow every
    genuine sample after it. Over the wire the controller's decoders already reject such frames
    (``implausible_timestamp``) before the link's sequence tracking adopts their stamps; this check
    guards every other way samples come in (the in-process run).
    """

    def __init__(self):
        self.latest: dict[str, tuple[int, tuple[float, ...]]] = {}
        self.now_ns = 0
        self.rejected_future = 0

    def add(self, sample) -> None:
        if sample.t_ns > self.now_ns + MAX_AHEAD_NS:
            self.rejected_future += 1
            return
        kind = type(sample)
        if kind is ImuSample:
            self._put("imu", sample.t_ns, (sample.omega_D[2], sample.omega_D[1]))
        elif kind is AttitudeSample:
            self._put("att", sample.t_ns, euler_pitch_yaw(sample.q_TD))
        elif kind is DgpsSample:
            self._put("dgps", sample.t_ns, (sample.p_TD_T[1], sample.p_TD_T[2]))

    def _put(self, group: str, t_ns: int, values: tuple[float, ...]) -> None:
        old = self.latest.get(group)
        if old is None or t_ns >= old[0]:
            self.latest[group] = (t_ns, values)

    def snapshot(self) -> dict[str, tuple[int, tuple[float, ...]]]:
        return dict(self.latest)


# ----------------------------------------------------------------------------- sensor-driver ingest


@numba.njit(cache=True)
def quantize_groups(y, rows, ok, scale, raw_lo, raw_hi, out):
    """Float samples to raw Q-format integers, per group, as :func:`fixedpoint.quantize` does.

    The fixed-point law's sensor-driver boundary (the one place of its tick with floats).

    Parameters
    ----------
    y : ndarray of float64, shape (M,)
        The groups' samples stacked; group ``g`` owns ``y[rows[g]:rows[g+1]]``.
    rows : ndarray of int64, shape (G+1,)
    ok : ndarray of bool, shape (G,)
        In: the group has a sample of the right shape. Out: and every value of it is finite
        (a non-finite sample is invalid, as in ``FixedLaw``'s ingest).
    scale : ndarray of float64, shape (G,)
        ``2**frac_bits`` of each group's format (exact: scaling by it is ``ldexp``).
    raw_lo, raw_hi : ndarray of int64, shape (G,)
        Each format's raw range: values saturate into it.
    out : ndarray of int64, shape (M,)
        Raw samples of the groups left ``ok`` (others untouched).
    """
    for g in range(ok.shape[0]):
        if not ok[g]:
            continue
        for i in range(rows[g], rows[g + 1]):
            if not np.isfinite(y[i]):
                ok[g] = False
        if not ok[g]:
            continue
        lo, hi = np.float64(raw_lo[g]), np.float64(raw_hi[g])
        for i in range(rows[g], rows[g + 1]):
            v = min(max(y[i] * scale[g], lo), hi)  # |v| <= 2**31: exact conversions below
            whole = np.int64(v)  # truncates towards zero
            frac = v - np.float64(whole)  # exact
            if frac >= 0.5:
                whole += 1
            elif frac <= -0.5:
                whole -= 1
            out[i] = whole


# ----------------------------------------------------------------------------- array latch

#: The slots of an :class:`ArrayLatch`, in order; each group's vector has two values.
LATCH_GROUPS = ("dgps", "att", "imu")


class ArrayLatch:
    """:class:`MeasurementLatch` held in arrays, for a producer that writes them directly.

    The in-process run's compiled sensor tick (:mod:`drogue_hil.fused_tick`) latches the samples it
    measures here without building sample objects; the controller side reads the arrays, and
    :meth:`add` latches a sample object as :meth:`MeasurementLatch.add` does. Group
    ``LATCH_GROUPS[g]`` has a sample when ``present[g]`` (1): its stamp ``stamps[g]`` (ns) and its
    vector ``y[2 g: 2 g + 2]`` (the values :class:`MeasurementLatch` keeps for it). ``clock[0]``
    is the controller's time (``now_ns``, its last tick), ``clock[1]`` the count of samples
    dropped as stamped more than :data:`link.messages.MAX_AHEAD_NS` after it
    (``rejected_future``). ``present``, ``stamps`` and ``clock`` are views of one int64 array,
    ``ints`` (what the compiled producers and consumers take).
    """

    def __init__(self):
        g = len(LATCH_GROUPS)
        self.ints = np.zeros(2 * g + 2, np.int64)
        self.present, self.stamps, self.clock = self.ints[:g], self.ints[g:2 * g], self.ints[2 * g:]
        self.y = np.zeros(2 * g, np.float64)

    @property
    def now_ns(self) -> int:
        return int(self.clock[0])

    @now_ns.setter
    def now_ns(self, value: int) -> None:
        self.clock[0] = value

    @property
    def rejected_future(self) -> int:
        return int(self.clock[1])

    @property
    def latest(self) -> dict[str, tuple[int, tuple[float, ...]]]:
        """The groups that have a sample, as :attr:`MeasurementLatch.latest` holds them."""
        stamps, y = self.stamps.tolist(), self.y.tolist()
        return {name: (stamps[g], (y[2 * g], y[2 * g + 1]))
                for g, name in enumerate(LATCH_GROUPS) if self.present[g]}

    def snapshot(self) -> dict[str, tuple[int, tuple[float, ...]]]:
        return self.latest

    def add(self, sample) -> None:
        """Latch one sample as :meth:`MeasurementLatch.add` does (other sample types are ignored)."""
        if sample.t_ns > int(self.clock[0]) + MAX_AHEAD_NS:
            self.clock[1] += 1
            return
        kind = type(sample)
        if kind is ImuSample:
            self._put(2, sample.t_ns, sample.omega_D[2], sample.omega_D[1])
        elif kind is AttitudeSample:
            self._put(1, sample.t_ns, *euler_pitch_yaw(sample.q_TD))
        elif kind is DgpsSample:
            self._put(0, sample.t_ns, sample.p_TD_T[1], sample.p_TD_T[2])

    def _put(self, g: int, t_ns: int, a: float, b: float) -> None:
        if not self.present[g] or t_ns >= self.stamps[g]:
            self.present[g] = 1
            self.stamps[g] = t_ns
            self.y[2 * g], self.y[2 * g + 1] = a, b


@numba.njit(cache=True)
def stage_latch(now, latch_ints, latch_y, slot, present, ok, stamps, y, never_ns, rows, scale, raw_lo, raw_hi, y_raw):
    """An :class:`ArrayLatch`'s groups into the fixed-point law's input buffers, as
    :meth:`flight_controller.law.FixedLaw.step` stages the measurement mapping the latch's
    snapshot would give it (every group's vector has two values and an integer stamp), then its
    sensor driver's :func:`quantize_groups` (``y``, ``rows``, ``ok``, ``scale``, ``raw_lo``,
    ``raw_hi``, ``y_raw`` as there).

    Parameters
    ----------
    now : int
        The tick (ns), checked by the law's watchdog.
    latch_ints, latch_y : ndarray
        The latch (:class:`ArrayLatch`: ``ints``, ``y``).
    slot : ndarray of int64, shape (G,)
        The latch slot of each of the law's groups (-1: none, the group never has a sample).
    present, ok, stamps : ndarray, shape (G,)
        The law's per-group flags and kernel stamps (:func:`flight_controller.watchdog.kernel_stamp`
        of each sample's stamp, with ``never_ns`` its :data:`~flight_controller.watchdog.NEVER_NS`);
        a group without a sample keeps its ``ok`` and ``stamps``.
    y : ndarray of float64, shape (2 G,)
        The law's float sample buffer: group ``g`` in ``y[2 g: 2 g + 2]``.
    """
    n = latch_y.shape[0] // 2
    for g in range(slot.shape[0]):
        j = slot[g]
        if j < 0 or not latch_ints[j]:
            present[g] = False
            continue
        present[g] = True
        y[2 * g] = latch_y[2 * j]
        y[2 * g + 1] = latch_y[2 * j + 1]
        ok[g] = True
        s = latch_ints[n + j]
        stamps[g] = now + 1 if s > now else (s if s > never_ns else never_ns)
    quantize_groups(y, rows, ok, scale, raw_lo, raw_hi, y_raw)
