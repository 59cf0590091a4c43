"""Statistics over a campaign's runs: per grid point and arm, distributions over the seeds.

Quantiles are numpy's (linear interpolation between order statistics); the capture rate's
interval is Wilson's score interval (:func:`scipy.stats.binomtest`), which keeps its coverage at
the 0 % and 100 % a 20-seed group often shows, where the normal approximation collapses to a point.
"""

from __future__ import annotations

import math

import numpy as np

from ..commands.simulate import suppression_ratio


def spread(values) -> dict | None:
    """``{median, p10, p90}`` of the finite values, or None if there are none."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return None
    p10, p50, p90 = np.percentile(a, [10, 50, 90])
    return {"median": float(p50), "p10": float(p10), "p90": float(p90)}


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion ``k / n``; None when ``n`` is 0."""
    from scipy.stats import binomtest  # here: workers import this package and never need scipy.stats

    if n <= 0:
        return None
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def groups(rows: list[dict], points: list[dict], arms) -> list[dict]:
    """One group per grid point and arm (grid points in order, arms in ``arms`` order).

    ``rows``: run rows (:mod:`drogue_hil.campaign.store`) with ``point`` (index into ``points``),
    ``seed``, ``control``, ``status`` and the metrics; only ``ok`` rows enter the statistics.
    Controlled groups carry ``suppression``: per seed, 1 - peak radial with control / without on
    the same grid point and seed (undefined when that twin moves less than 1 mm), as
    ``{median, p10, p90}``, and ``suppression_n``, the number of seeds it is defined for.
    """
    ok = [r for r in rows if r["status"] == "ok"]
    twins = {(r["point"], r["seed"]): r for r in ok if not r["control"]}
    out = []
    for i, point in enumerate(points):
        for arm in arms:
            sel = [r for r in ok if r["point"] == i and bool(r["control"]) == arm]
            known = [bool(r["captured"]) for r in sel if r["captured"] is not None]
            k = sum(known)
            ci = wilson_interval(k, len(known))
            g = {
                "params": {**point, "control": bool(arm)},
                "n": len(sel),
                "failed": sum(1 for r in rows if r["status"] != "ok" and r["point"] == i and bool(r["control"]) == arm),
                "peak_radial_m": spread(r["peak_radial_m"] for r in sel),
                "peak_y_m": spread(r["peak_y_m"] for r in sel),
                "peak_z_m": spread(r["peak_z_m"] for r in sel),
                "capture_rate": k / len(known) if known else None,
                "capture_rate_ci95": list(ci) if ci else None,
                "capture_known": len(known),
            }
            if arm:
                ratios = []
                for r in sel:
                    twin = twins.get((i, r["seed"]))
                    if twin is not None:
                        ratio = suppression_ratio(r["peak_radial_m"], twin["peak_radial_m"])
                        if math.isfinite(ratio):
                            ratios.append(ratio)
                g["suppression"] = spread(ratios)
                g["suppression_n"] = len(ratios)
            out.append(g)
    return out


def marginal_capture(rows: list[dict], points: list[dict], key: str, arms) -> list[dict]:
    """Capture rate and interval per value of one grid key and arm, pooled over the other keys."""
    ok = [r for r in rows if r["status"] == "ok" and r["captured"] is not None]
    values = []
    for point in points:
        if point[key] not in values:
            values.append(point[key])
    out = []
    for v in values:
        for arm in arms:
            known = [bool(r["captured"]) for r in ok if points[r["point"]][key] == v and bool(r["control"]) == arm]
            k = sum(known)
            ci = wilson_interval(k, len(known))
            out.append({"value": v, "control": bool(arm), "n": len(known),
                        "capture_rate": k / len(known) if known else None,
                        "capture_rate_ci95": list(ci) if ci else None})
    return out
