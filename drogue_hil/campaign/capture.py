"""Docking success: did the drogue sit within the capture radius when it mattered?

With a receiver (bow wave enabled) it matters once, at the probe's contact time: the instant the
probe tip reaches the drogue, ``bow_wave.start_s + (start_behind_drogue_m - stop_behind_drogue_m)
/ closing_speed_mps``, clipped to the run. Without one, it matters over the whole last second: the
run captures when the largest radial deviation over ``[t_end - 1 s, t_end]`` is at most Rc.
Radial deviation is ``hypot(y, z)`` of the drogue's position minus its reference, tanker axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import Config

#: the window of the no-receiver criterion, s
LAST_WINDOW_S = 1.0


@dataclass(frozen=True)
class Capture:
    """``captured`` (None: cannot be told from what the run reports), the radial deviation the
    verdict rests on (m), the instant or window start it was taken at (s), and how it was found."""

    captured: bool | None
    radial_m: float | None
    t_s: float | None
    basis: str


def contact_time_s(cfg: Config, duration_s: float) -> float | None:
    """The probe's contact time, s, clipped to ``[0, duration_s]``; None without a receiver.

    A probe that never closes (``closing_speed_mps`` 0 with some way to go) is clipped to the end.
    """
    b = cfg.bow_wave
    if not b.enabled:
        return None
    travel = b.start_behind_drogue_m - b.stop_behind_drogue_m
    if travel <= 0:
        t = b.start_s
    elif b.closing_speed_mps > 0:
        t = b.start_s + travel / b.closing_speed_mps
    else:
        t = math.inf
    return float(min(max(t, 0.0), duration_s))


def capture_from_series(t_s: np.ndarray, p_D_T: np.ndarray, p_ref_T: np.ndarray, capture_radius_m: float,
                        t_contact_s: float | None = None, window_s: float = LAST_WINDOW_S) -> Capture:
    """The capture verdict of one recorded run.

    Parameters
    ----------
    t_s : (N,) sample times, s, increasing.
    p_D_T : (N, 3) drogue positions, tanker axes, m.
    p_ref_T : (3,) the reference position, m.
    capture_radius_m : Rc, m.
    t_contact_s : the probe's contact time, s (:func:`contact_time_s`), or None without a receiver.
        The deviation at contact is interpolated linearly between the samples around it
        (clipped to the recorded span).
    window_s : the length of the last-second window, s.
    """
    t = np.asarray(t_s, dtype=float)
    d = np.asarray(p_D_T, dtype=float) - np.asarray(p_ref_T, dtype=float)
    if t.ndim != 1 or d.shape != (t.size, 3) or t.size == 0:
        raise ValueError(f"expected t_s (N,) and p_D_T (N, 3), got {t.shape} and {d.shape}")
    if t_contact_s is not None:
        tc = float(np.clip(t_contact_s, t[0], t[-1]))
        radial = math.hypot(np.interp(tc, t, d[:, 1]), np.interp(tc, t, d[:, 2]))
        return Capture(bool(radial <= capture_radius_m), float(radial), tc, "series: at contact")
    t0 = t[-1] - window_s
    sel = t >= t0 - 1e-9
    radial = float(np.max(np.hypot(d[sel, 1], d[sel, 2])))
    return Capture(bool(radial <= capture_radius_m), radial, float(max(t0, t[0])), "series: last second")


def capture_from_summary(summary: dict, capture_radius_m: float, settling_s: float,
                         t_contact_s: float | None = None, window_s: float = LAST_WINDOW_S) -> Capture:
    """A bound on the verdict from a summary without the series (lockstep runs).

    The summary's peak radial deviation covers ``t >= settling_s``: if it is at most Rc and that
    span contains the instant (or window) that matters, the run captured. Without a receiver, a
    final radial deviation above Rc (the last sample lies in the last second) means it did not.
    Anything else cannot be told: ``captured`` is None.
    """
    peak = summary["peak_deviation_m"]["radial"]
    fin = summary["final_deviation_m"]
    final = math.hypot(fin["y"], fin["z"])
    end = summary["duration_s"]
    start = t_contact_s if t_contact_s is not None else max(end - window_s, 0.0)  # a short run: all of it
    if peak <= capture_radius_m and settling_s <= start + 1e-9:
        return Capture(True, None, start, "bound: peak radial <= Rc")
    if t_contact_s is None and final > capture_radius_m:
        return Capture(False, None, start, "bound: final radial > Rc")
    return Capture(None, None, start, "unknown: peak radial > Rc >= final radial")
