"""Run metrics (docs/design.md, Run summary JSON): deviation of the drogue from its reference, capture check, digest.

The plant side computes them for a run's summary (:class:`drogue_hil.plant_side.PlantSide`), the
review recomputes them from a recording (:mod:`telemetry.review`): one definition for both.
"""

from __future__ import annotations

import hashlib

import numpy as np


def trajectory_digest(p_D_T: np.ndarray) -> str:
    """SHA-256 (first 16 hex digits) of the drogue position samples as little-endian float64.

    Equal for equal trajectories, bit for bit.
    """
    a = np.ascontiguousarray(np.asarray(p_D_T, dtype="<f8"))
    return hashlib.sha256(a.tobytes()).hexdigest()[:16]


def deviation_metrics(t_s: np.ndarray, p_D_T: np.ndarray, p_ref_T: np.ndarray, settling_s: float,
                      capture_radius_m: float) -> dict:
    """Peak, RMS and final deviation (y, z, radial) after ``settling_s``.

    Parameters
    ----------
    t_s : (N,) sample times, s. p_D_T : (N, 3) drogue positions, m. p_ref_T : (3,) reference, m.
    settling_s : statistics use samples with t >= settling_s. capture_radius_m : Rc, m.
    """
    t_s = np.asarray(t_s, dtype=float)
    d = np.asarray(p_D_T, dtype=float) - np.asarray(p_ref_T, dtype=float)
    sel = t_s >= settling_s - 1e-12
    if not np.any(sel):
        raise ValueError(f"no samples after the settling time {settling_s} s")
    dy, dz = d[sel, 1], d[sel, 2]
    radial = np.hypot(dy, dz)
    return {
        "peak_deviation_m": {"y": float(np.max(np.abs(dy))), "z": float(np.max(np.abs(dz))),
                             "radial": float(np.max(radial))},
        "rms_deviation_m": {"y": float(np.sqrt(np.mean(dy**2))), "z": float(np.sqrt(np.mean(dz**2)))},
        "final_deviation_m": {"y": float(dy[-1]), "z": float(dz[-1])},
        "within_capture_radius": bool(np.max(radial) <= capture_radius_m),
        "capture_radius_m": float(capture_radius_m),
    }
