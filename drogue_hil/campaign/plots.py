"""A campaign's figures: peak deviations per group (both arms side by side, Rc marked) and the
capture rate with its Wilson interval against each grid parameter."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import stats
from .spec import Plan

ARM_STYLE = {True: ("with control", "C0"), False: ("no control", "C1")}


def _short_keys(keys: list[str]) -> dict[str, str]:
    """The last part of each dotted key where that is unambiguous."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def point_label(point: dict, short: dict[str, str], default: str) -> str:
    return "\n".join(f"{short[k]}={v}" for k, v in point.items()) or default


def draw(out_dir: Path, plan: Plan, rows: list[dict]) -> list[Path]:
    """Write ``peaks.png`` and ``capture.png`` into ``out_dir``; the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = [peaks(out_dir / "peaks.png", plan, rows, plt), capture(out_dir / "capture.png", plan, rows, plt)]
    if True in plan.spec.control and False in plan.spec.control:
        for key, (name, x_of, x_label, title) in SWEEPS.items():
            if key in plan.grid_keys:
                out.append(sweep(out_dir / name, plan, rows, plt, key, x_of, x_label, title))
    return out


FORCE_KEY = "fins.force_scale"
RATE_KEY = "fins.servo_rate_max_deg_s"


def disc_force_n(cfg) -> float:
    """The sum of the two pairs' forces, N: each pair's resultant coefficient at alpha = beta = 0
    (averaged over its ring angle) times the freestream q S of the flight condition."""
    from ..assembly import load_fin_table
    from ..design import pair_force_coefficients
    from ..flight import flight_condition

    q = flight_condition(cfg).dynamic_pressure_pa
    return float(sum(pair_force_coefficients(load_fin_table(cfg))) * q * cfg.drogue.reference_area_m2)


def sweep(path: Path, plan: Plan, rows: list[dict], plt, key: str, x_of, x_label: str, title: str) -> Path:
    """Median suppression (p10-p90 bars) and the controlled capture rate against ``x_of(config)``
    of the grid key ``key`` (e.g. the fins' force in N), one line per combination of the other
    grid keys; a dotted line where that grid point has no suppression (no controller)."""
    points = plan.spec.grid_points()
    groups = stats.groups(rows, points, list(plan.spec.control))
    others = [k for k in plan.grid_keys if k != key]
    short = _short_keys(plan.grid_keys)
    x_at = {i: x_of(c) for i, c in enumerate(plan.configs)}
    lines: dict[tuple, list] = {}
    for g in groups:
        p = g["params"]
        if not p["control"]:
            continue
        i = next(j for j, pt in enumerate(points) if all(pt[k] == p[k] for k in pt))
        lines.setdefault(tuple(p[k] for k in others), []).append((x_at[i], g))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for n, (key, entries) in enumerate(sorted(lines.items(), key=lambda kv: str(kv[0]))):
        entries.sort(key=lambda e: e[0])
        label = ", ".join(f"{short[k]}={v}" for k, v in zip(others, key)) or "all"
        ok = [(f, g) for f, g in entries if g.get("suppression")]
        if ok:
            f = np.array([e[0] for e in ok])
            med = np.array([100 * e[1]["suppression"]["median"] for e in ok])
            lo = np.array([100 * e[1]["suppression"]["p10"] for e in ok])
            hi = np.array([100 * e[1]["suppression"]["p90"] for e in ok])
            a1.errorbar(f, med, yerr=[med - lo, hi - med], fmt="o-", color=f"C{n}", capsize=3, label=label)
            a2.plot(f, [100 * e[1]["capture_rate"] for e in ok], "o-", color=f"C{n}", label=label)
        for x_failed, g in entries:
            if not g.get("suppression"):
                a1.axvline(x_failed, color=f"C{n}", ls=":", lw=1)
    a1.axhline(0.0, color="k", lw=0.8)
    a1.set_xlabel(x_label)
    a1.set_ylabel("suppression of the peak radial deviation (%)")
    a1.set_title("median, p10-p90 (dotted: no controller there)", fontsize=9)
    a2.set_xlabel(x_label)
    a2.set_ylabel("capture rate with control (%)")
    a2.set_ylim(-5, 105)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle(f"{plan.spec.name}: {title} ({plan.profile} profile, {plan.configs[0].meta.name}, "
                 f"seeds {plan.spec.seeds[0]}-{plan.spec.seeds[1]})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: grid keys drawn as a sweep: file, the x value of a grid point's config, x label, title
SWEEPS = {
    FORCE_KEY: ("authority.png", disc_force_n, "fin force, sum of both pairs (N)", "authority map"),
    RATE_KEY: ("servo_rate.png", lambda cfg: cfg.fins.servo_rate_max_deg_s, "rings' slew limit (deg/s)",
               "servo rate"),
}


def peaks(path: Path, plan: Plan, rows: list[dict], plt) -> Path:
    """Box plots of peak |y| and |z| per grid point, the arms side by side; Rc dashed."""
    points, arms = plan.spec.grid_points(), list(plan.spec.control)
    short = _short_keys(plan.grid_keys)
    ok = [r for r in rows if r["status"] == "ok"]
    rc = sorted({c.scenario.capture_radius_m for c in plan.configs})
    width = 0.8 / len(arms)
    fig, axes = plt.subplots(1, 2, figsize=(max(7.0, 1.6 * len(points) * len(arms) + 3.0), 4.6), squeeze=False)
    for ax, col, name in ((axes[0, 0], "peak_y_m", "lateral |y|"), (axes[0, 1], "peak_z_m", "vertical |z|")):
        for j, arm in enumerate(arms):
            label, color = ARM_STYLE[arm]
            data, pos = [], []
            for i in range(len(points)):
                v = [r[col] for r in ok if r["point"] == i and r["control"] == arm]
                if v:
                    data.append(v)
                    pos.append(i + (j - (len(arms) - 1) / 2) * width)
            if data:
                ns = sorted({len(d) for d in data})
                n = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"
                ax.boxplot(data, positions=pos, widths=width * 0.85, patch_artist=True, whis=(10, 90),
                           boxprops={"facecolor": color, "alpha": 0.45, "edgecolor": color},
                           medianprops={"color": color, "lw": 2}, whiskerprops={"color": color},
                           capprops={"color": color}, flierprops={"markeredgecolor": color, "markersize": 4})
                ax.plot([], [], "s", color=color, alpha=0.6, label=f"{label} (n = {n} per box)")
        for k, r_c in enumerate(rc):
            ax.axhline(r_c, color="C3", ls="--", lw=1.0, label=f"Rc = {r_c:g} m" if k == 0 else None)
        ax.set_xticks(range(len(points)))
        ax.set_xticklabels([point_label(p, short, plan.configs[0].meta.name) for p in points], fontsize=8)
        ax.set_xlim(-0.6, len(points) - 0.4)
        ax.set_ylabel(f"peak {name} deviation (m)")
        ax.set_xlabel(", ".join(plan.grid_keys) or "scenario")
        ax.set_ylim(bottom=0.0)
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    n_seeds = len(plan.spec.seed_list)
    fig.suptitle(f"{plan.spec.name}: peak deviation from the reference ({plan.configs[0].meta.name}, "
                 f"seeds {plan.spec.seeds[0]}-{plan.spec.seeds[1]}: {n_seeds})\n"
                 f"box p25-p75, line median, whiskers p10-p90, circles beyond", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def capture(path: Path, plan: Plan, rows: list[dict], plt) -> Path:
    """Capture rate per value of each grid parameter (pooled over the others), Wilson 95 % bars."""
    keys = plan.grid_keys
    arms = list(plan.spec.control)
    points = plan.spec.grid_points()

    panels = keys or [None]
    fig, axes = plt.subplots(1, len(panels), figsize=(max(4.8, 3.6 * len(panels)), 4.0), squeeze=False)
    for ax, key in zip(axes[0], panels):
        if key is None:
            pts = [{"_": plan.configs[0].meta.name}] * len(points)
            entries = stats.marginal_capture(rows, pts, "_", arms)
        else:
            entries = stats.marginal_capture(rows, points, key, arms)
        values = []
        for e in entries:
            if e["value"] not in values:
                values.append(e["value"])
        for j, arm in enumerate(arms):
            label, color = ARM_STYLE[arm]
            es = [e for e in entries if e["control"] == arm and e["n"]]
            if not es:
                continue
            x = np.array([values.index(e["value"]) for e in es]) + (j - (len(arms) - 1) / 2) * 0.15
            rate = np.array([e["capture_rate"] for e in es])
            lo = np.array([e["capture_rate_ci95"][0] for e in es])
            hi = np.array([e["capture_rate_ci95"][1] for e in es])
            ax.errorbar(x, rate, yerr=[rate - lo, hi - rate], fmt="o", color=color, capsize=4, lw=1.4,
                        label=f"{label} (n = {es[0]['n']}{'' if len({e['n'] for e in es}) == 1 else ', ...'})")
        ax.set_xticks(range(len(values)))
        ax.set_xticklabels([str(v) for v in values], fontsize=8)
        ax.set_xlim(-0.5, len(values) - 0.5)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(key or "scenario")
        ax.set_ylabel("capture rate (-)")
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(len(labels), 1), fontsize=8, frameon=False)
    rc = ", ".join(f"{r:g}" for r in sorted({c.scenario.capture_radius_m for c in plan.configs}))
    when = sorted({"at the probe contact" if c.bow_wave.enabled else "over the last second" for c in plan.configs})
    fig.suptitle(f"{plan.spec.name}: capture rate (Rc = {rc} m), Wilson 95 % interval\n{' / '.join(when)}",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
