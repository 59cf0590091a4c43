"""``drogue-hil equilibrium``: the static hose-drogue configuration, one condition or the sweep of
the paper's section 2.6 (170-310 kt at 7500 ft and 25,000 ft)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from plant.atmosphere import FT_TO_M, KT_TO_MPS
from plant.equilibrium import Equilibrium, solve_equilibrium

from ..assembly import (
    build_environment,
    environment_from_config,
    fin_function,
    load_fin_table,
    model_from_config,
    trim_angles,
)
from ..config import (
    Config,
    Flight,
    Hose,
    load_config,
    resolve_config_path,
    resolve_scenario_path,
)
from ..flight import flight_condition
from ..output import Progress
from ..schema import checked

SWEEP_SPEEDS_KT = tuple(range(170, 311, 20))
SWEEP_ALTITUDES_FT = (7500.0, 25000.0)


def add_parser(sub) -> None:
    p = sub.add_parser("equilibrium", help="static equilibrium of the hose and drogue",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--config", default=None, help="config file or name under configs/ (default validation_ro2010)")
    src.add_argument("--scenario", help="a scenario (name under configs/scenarios/ or path): the equilibrium in its "
                     "tanker wake, and with a bow wave also in wake plus bow wave with the receiver held still")
    p.add_argument("--receiver-gap-m", type=float,
                   help="with --scenario: probe tip this far aft of the wake-only drogue position "
                        "(default: the scenario's bow_wave.stop_behind_drogue_m)")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed-kt", type=float, help="true airspeed, kt")
    speed.add_argument("--speed-mps", type=float, help="true airspeed, m/s")
    speed.add_argument("--mach", type=float, help="Mach number")
    alt = p.add_mutually_exclusive_group()
    alt.add_argument("--altitude-ft", type=float, help="altitude, ft")
    alt.add_argument("--altitude-m", type=float, help="altitude, m")
    p.add_argument("--segments", type=int, help="override the number of hose links")
    p.add_argument("--sweep", action="store_true", help="170-310 kt in 20 kt steps at 7500 and 25,000 ft")
    p.add_argument("--plot", type=Path, help="draw the hose shapes (side view) to this PNG")
    p.add_argument("--shape", action="store_true", help="include the node positions in the JSON")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run, human=human)


def with_condition(cfg: Config, *, altitude_m=None, speed_kt=None, speed_mps=None, mach=None, segments=None) -> Config:
    """A copy of ``cfg`` at another flight condition (one airspeed form replaces the others)."""
    flight = cfg.flight
    if altitude_m is not None:
        flight = dataclasses.replace(flight, altitude_m=checked(Flight, "altitude_m", float(altitude_m),
                                                                key="altitude"))
    if speed_kt is not None or speed_mps is not None or mach is not None:
        flight = dataclasses.replace(
            flight,
            airspeed_kt=None if speed_kt is None else checked(Flight, "airspeed_kt", float(speed_kt), key="--speed-kt"),
            airspeed_mps=None if speed_mps is None else checked(Flight, "airspeed_mps", float(speed_mps),
                                                                key="--speed-mps"),
            mach=None if mach is None else checked(Flight, "mach", float(mach), key="--mach"))
    flight.validate()
    hose = cfg.hose if segments is None else dataclasses.replace(
        cfg.hose, segments=checked(Hose, "segments", int(segments), key="--segments"))
    return dataclasses.replace(cfg, flight=flight, hose=hose)


def summarize(cfg: Config, eq: Equilibrium, shape: bool = False) -> dict:
    fc = flight_condition(cfg)
    p = eq.p_drogue_rel_T
    out = {
        "config": cfg.meta.name,
        "altitude_m": cfg.flight.altitude_m,
        "altitude_ft": cfg.flight.altitude_m / FT_TO_M,
        "airspeed_mps": fc.airspeed_mps,
        "airspeed_kt": fc.airspeed_mps / KT_TO_MPS,
        "density_kg_m3": fc.atmosphere.density_kg_m3,
        "segments": cfg.hose.segments,
        "drogue_position_m": p,
        "sinkage_m": p[2],
        "trail_m": -p[0],
        "ddvp": p[2] / float(np.linalg.norm(p)),
        "root_tension_n": eq.tension_n[0],
        "drogue_alpha_deg": np.degrees(eq.alpha_rad),
        "drogue_beta_deg": np.degrees(eq.beta_rad),
        "converged": eq.converged,
        "residual": eq.residual_mps2,
        "residual_unit": "m/s^2 (largest node acceleration at rest)",
        "iterations": eq.iterations,
    }
    if shape:
        out["hose_shape_m"] = eq.P_T - eq.P_T[0]
    return out


def solve(cfg: Config) -> Equilibrium:
    return solve_equilibrium(model_from_config(cfg), environment_from_config(cfg))


def run(args) -> dict:
    if args.scenario:
        return run_scenario(args)
    cfg = load_config(resolve_config_path(args.config or "validation_ro2010"))
    alt_m = args.altitude_m if args.altitude_m is not None else (
        args.altitude_ft * FT_TO_M if args.altitude_ft is not None else None)
    if not args.sweep:
        c = with_condition(cfg, altitude_m=alt_m, speed_kt=args.speed_kt, speed_mps=args.speed_mps,
                           mach=args.mach, segments=args.segments)
        eq = solve(c)
        result = summarize(c, eq, shape=args.shape or bool(args.plot))
        if args.plot:
            plot_shapes(args.plot, [result])
            result["plot"] = str(args.plot)
        if not args.shape:
            result.pop("hose_shape_m", None)
        return result
    rows = []
    progress = Progress(len(SWEEP_SPEEDS_KT) * len(SWEEP_ALTITUDES_FT), "equilibrium sweep", quiet=args.quiet)
    for alt_ft in SWEEP_ALTITUDES_FT:
        for kt in SWEEP_SPEEDS_KT:
            c = with_condition(cfg, altitude_m=alt_ft * FT_TO_M, speed_kt=float(kt), segments=args.segments)
            rows.append(summarize(c, solve(c), shape=True))
            progress.step(f"{alt_ft:.0f} ft {kt} kt")
    result = {"config": cfg.meta.name, "sweep": rows}
    if args.plot:
        plot_shapes(args.plot, rows)
        result["plot"] = str(args.plot)
    if not args.shape:
        for r in rows:
            r.pop("hose_shape_m", None)
    return result


def run_scenario(args) -> dict:
    """Static bow-wave displacement (paper section 2.7, Fig. 8)."""
    cfg = load_config(resolve_scenario_path(args.scenario))
    cfg = dataclasses.replace(cfg, turbulence=dataclasses.replace(cfg.turbulence, enabled=False))
    fc = flight_condition(cfg)
    model = model_from_config(cfg, fc)
    fins = None
    if cfg.drogue.aero_model == "coefficients":  # the strake-fin drogue, fins at the design trim
        lookup, u0 = fin_function(load_fin_table(cfg)), trim_angles(cfg)

        def fins(a, b):
            return lookup(a, b, u0[0], u0[1])
    kw = {} if fins is None else {"fin_coef_fn": fins}
    wake_cfg = dataclasses.replace(cfg, bow_wave=dataclasses.replace(cfg.bow_wave, enabled=False))
    env0 = build_environment(wake_cfg, fc, model.n + 1, np.zeros(3), 0, 0.0)
    eq0 = solve_equilibrium(model, env0, **kw)
    result = {"scenario": cfg.meta.name, "wake": cfg.wake.enabled,
              "wake_only": summarize(cfg, eq0), "converged": eq0.converged}
    if cfg.bow_wave.enabled:
        gap = cfg.bow_wave.stop_behind_drogue_m if args.receiver_gap_m is None else args.receiver_gap_m
        held = dataclasses.replace(cfg, bow_wave=dataclasses.replace(
            cfg.bow_wave, start_behind_drogue_m=gap, stop_behind_drogue_m=gap, closing_speed_mps=0.0, start_s=0.0))
        env1 = build_environment(held, fc, model.n + 1, eq0.P_T[-1], 0, 0.0)
        eq1 = solve_equilibrium(model, env1, initial_P_T=eq0.P_T, **kw)
        d = eq1.P_T[-1] - eq0.P_T[-1]
        outboard = np.sign(cfg.tanker.tow_point_m[1]) or 1.0
        result.update({
            "receiver_gap_m": gap,
            "receiver_probe_m": eq0.P_T[-1] + np.asarray(cfg.bow_wave.offset_m) - np.array([gap, 0.0, 0.0]),
            "with_bow_wave": summarize(cfg, eq1),
            "displacement_m": d,
            "displacement_up_m": -d[2],
            "displacement_outboard_m": outboard * d[1],
            "converged": eq0.converged and eq1.converged,
        })
    result["failed"] = not result["converged"]
    return result


def plot_shapes(path: Path, rows: list[dict]) -> None:
    """Side view of the hose shapes, one panel per altitude (paper Fig. 6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    alts = sorted({round(r["altitude_ft"]) for r in rows})
    fig, axes = plt.subplots(1, len(alts), figsize=(6.5 * len(alts), 4.2), squeeze=False)
    for ax, alt in zip(axes[0], alts):
        for r in (r for r in rows if round(r["altitude_ft"]) == alt):
            s = np.asarray(r["hose_shape_m"])
            ax.plot(s[:, 0], -s[:, 2], lw=1.6, label=f"{r['airspeed_kt']:.0f} kt")
            ax.plot(s[-1, 0], -s[-1, 2], "o", ms=4, color=ax.lines[-1].get_color())
        ax.set_title(f"{r['config']}: {alt:,} ft")
        ax.set_xlabel("x, forward of tow point (m)")
        ax.set_ylabel("height above tow point (m)")
        ax.grid(True, alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def human(result: dict) -> str:
    if "wake_only" in result:
        w = result["wake_only"]["drogue_position_m"]
        lines = [f"scenario {result['scenario']}: drogue relative to the tow point (m, tanker axes)",
                 f"  wake only:       x {w[0]:8.3f}  y {w[1]:7.3f}  z {w[2]:7.3f}"]
        if "with_bow_wave" in result:
            b = result["with_bow_wave"]["drogue_position_m"]
            d = result["displacement_m"]
            lines += [f"  wake + bow wave: x {b[0]:8.3f}  y {b[1]:7.3f}  z {b[2]:7.3f}  (probe {result['receiver_gap_m']:.2f} m aft)",
                      f"  displacement:    x {d[0]:+8.3f}  y {d[1]:+7.3f}  z {d[2]:+7.3f}  "
                      f"(up {result['displacement_up_m']:.3f} m, outboard {result['displacement_outboard_m']:.3f} m)"]
        return "\n".join(lines)
    rows = result.get("sweep", [result])
    lines = [f"{'alt ft':>8} {'TAS kt':>7} {'sinkage m':>10} {'trail m':>8} {'DDVP':>7} {'root T N':>9} {'conv':>5} {'residual':>9}"]
    for r in rows:
        lines.append(f"{r['altitude_ft']:8.0f} {r['airspeed_kt']:7.1f} {r['sinkage_m']:10.3f} {r['trail_m']:8.3f} "
                     f"{r['ddvp']:7.4f} {r['root_tension_n']:9.1f} {str(r['converged']):>5} {r['residual']:9.1e}")
    if "plot" in result:
        lines.append(f"plot: {result['plot']}")
    return "\n".join(lines)
