"""Fin shaft angles as an engineer reads them: degrees, continuous, one convention.

The plant reports the achieved shaft angle in [0, 2 pi) and the controller commands in (-pi, pi]
(a fin is a ring that may turn all the way round), so a plot of the raw values jumps by 360 deg
whenever a fin passes the seam, and commanded and achieved sit a turn apart. Both the recorder (its
``fins/*`` entities) and the review draw them through :func:`fin_pair_deg`: each series unwrapped
along time (``numpy.unwrap``), the command starting in (-180, 180], the achieved angle on the
command's turn.
"""

from __future__ import annotations

import numpy as np


def wrap180(deg):
    """Angles in degrees mapped into (-180, 180]."""
    d = np.asarray(deg, dtype=np.float64)
    return 180.0 - np.mod(180.0 - d, 360.0)


def continuous_deg(rad, start_near_deg=None) -> np.ndarray:
    """(N, k) angles in rad -> degrees, each column continuous along axis 0 (no 360 deg jumps),
    its first row on the turn nearest ``start_near_deg`` ((k,) deg; None: in (-180, 180])."""
    deg = np.degrees(np.unwrap(np.asarray(rad, dtype=np.float64), axis=0))
    if not len(deg):
        return deg
    ref = wrap180(deg[0]) if start_near_deg is None else np.asarray(start_near_deg, dtype=np.float64)
    return deg + 360.0 * np.round((ref - deg[0]) / 360.0)


def fin_pair_deg(cmd_rad, achieved_rad, last_deg=None) -> tuple[np.ndarray, np.ndarray]:
    """Commanded and achieved fin angles (N, k) rad, sampled together, on one convention.

    Parameters
    ----------
    cmd_rad, achieved_rad : (N, k) array
    last_deg : (commanded (k,), achieved (k,)) deg, optional
        The last rows drawn before these (a recording arriving in batches): both series go on
        continuously from there.

    Returns
    -------
    (commanded_deg, achieved_deg), each (N, k).
    """
    if last_deg is not None:
        return continuous_deg(cmd_rad, last_deg[0]), continuous_deg(achieved_rad, last_deg[1])
    cmd = continuous_deg(cmd_rad)
    ach = continuous_deg(achieved_rad)
    if len(cmd):  # the servo follows its command the short way: put the two on the same turn
        ach = ach + 360.0 * np.round(np.median(cmd - ach, axis=0) / 360.0)
    return cmd, ach
