"""``drogue-hil simulate``: a scenario in process (plant and controller called directly, no transport)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..simulation import simulate
from ._process_args import add_config_args, scenario_config

DEFAULT_SCENARIO = "combined"


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="run a scenario in process", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help="name under configs/scenarios/ (wake, bow_wave, turbulence, combined) or a TOML path")
    p.add_argument("--no-control", action="store_true", help="fins held at trim, no controller")
    p.add_argument("--duration", type=float, help="simulated time, s (default: the scenario's)")
    p.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    add_config_args(p)
    p.add_argument("--compare", action="store_true",
                   help="also run the uncontrolled twin (same seed) and report suppression_ratio")
    p.add_argument("--plot", type=Path, help="draw y and z deviation against time to this PNG (paper Figs. 17-19)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run, human=human)


def run(args) -> dict:
    from ..output import Progress

    cfg = scenario_config(args)
    runs = 2 if args.compare else 1
    with Progress(runs * cfg.scenario.duration_s, f"simulate {cfg.meta.name}", unit="s sim", quiet=args.quiet) as bar:
        def progress(msg: str) -> None:
            # set-up stages as text (equilibrium, meshes, compilation on a cold cache); each
            # simulated second moves the bar
            if msg.startswith("t = "):
                bar.advance(1.0)
            bar.message(msg)

        bar.message("setting up (equilibrium, meshes; kernels compile on first use)")
        result = simulate(cfg, control=not args.no_control, seed=args.seed, progress=progress)
        twin = None
        if args.compare:
            bar.message("the uncontrolled twin")
            twin = simulate(cfg, control=False, seed=args.seed, progress=progress)
            result["uncontrolled"] = {k: twin[k] for k in ("peak_deviation_m", "rms_deviation_m", "final_deviation_m",
                                                           "within_capture_radius", "trajectory_digest")}
            result["suppression_ratio"] = suppression_ratio(result["peak_deviation_m"]["radial"],
                                                            twin["peak_deviation_m"]["radial"])
    if args.plot:
        plot_deviation(args.plot, result, twin)
        result["plot"] = str(args.plot)
    result.pop("_series", None)
    if twin is not None:
        twin.pop("_series", None)
    return result


def plot_deviation(path: Path, run: dict, twin: dict | None = None) -> None:
    """y and z deviation from the reference against time (Z down: positive z is below)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    runs = [(run, "with control" if run["control"] else "no control")]
    if twin is not None:
        runs.append((twin, "no control"))
    for r, label in runs:
        t, p = r["_series"]["t_s"], r["_series"]["p_D_T"] - np.asarray(r["reference_position_m"])
        for ax, k, name in ((axes[0], 2, "z"), (axes[1], 1, "y")):
            ax.plot(t, p[:, k], lw=1.4, label=label)
            ax.set_ylabel(f"{name} deviation (m)")
    rc = run["capture_radius_m"]
    for ax in axes:
        ax.axhline(rc, color="0.6", lw=0.8, ls="--")
        ax.axhline(-rc, color="0.6", lw=0.8, ls="--")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(f"{run['scenario']} (seed {run['seed']}): drogue deviation, dashed: Rc = {rc} m")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def suppression_ratio(peak_controlled_m: float, peak_uncontrolled_m: float) -> float:
    """1 - peak radial deviation with control / without (the paper's 'reduction in peak displacement').

    Undefined (NaN, null in JSON) when the uncontrolled drogue moves less than a millimetre.
    """
    if peak_uncontrolled_m < 1e-3:
        return float("nan")
    return 1.0 - peak_controlled_m / peak_uncontrolled_m


def human(r: dict) -> str:
    pk, rms, fin = r["peak_deviation_m"], r["rms_deviation_m"], r["final_deviation_m"]
    return "\n".join([
        f"scenario {r['scenario']} (seed {r['seed']}, control {'on' if r['control'] else 'off'}, "
        f"{r['duration_s']:.1f} s, {r['segments']} links)",
        f"  peak deviation   y {pk['y']:.3f} m   z {pk['z']:.3f} m   radial {pk['radial']:.3f} m",
        f"  rms deviation    y {rms['y']:.3f} m   z {rms['z']:.3f} m",
        f"  final deviation  y {fin['y']:+.3f} m   z {fin['z']:+.3f} m",
        f"  within Rc = {r['capture_radius_m']:.2f} m: {'yes' if r['within_capture_radius'] else 'NO'}",
        *([f"  suppression of the peak radial deviation vs the uncontrolled twin: {r['suppression_ratio']:.1%}"]
          if r.get("suppression_ratio") == r.get("suppression_ratio") and "suppression_ratio" in r else []),
        f"  wall {r['wall_s']:.2f} s, {r['realtime_factor']:.0f}x real time, "
        f"out-of-mesh lookups {r['out_of_mesh_lookups']}, digest {r['trajectory_digest']}",
    ])
