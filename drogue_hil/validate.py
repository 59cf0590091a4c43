"""Validation of the two readings of the paper (profiles ``paper`` and ``physics``): seeded
statistics, closed-form checks and the figures of ``drogue-hil validate`` (README, Validation).

- :func:`seed_sweep`: peak |y|, |z| and radial deviation of one scenario over many seeds, in
  process (:func:`drogue_hil.simulation.simulate`), uncontrolled or controlled on the same seeds;
- :func:`quasi_static_offset`: the drogue's static offset in a uniform steady lateral gust. With
  the gust along the whole hose the relative wind is the freestream turned by v/V about the
  vertical, which leaves gravity alone: the whole equilibrium turns with it, so the lateral offset
  is trail * v / V to first order (the closed form the physics profile must meet);
- :func:`frequency_responses`: drogue position per unit gust (hose-wide and drogue-only) and per
  newton of fin force, from central-difference Jacobians of the plant's right-hand side at trim;
- :func:`fin_force_layers`: each fin pair's force at alpha = beta = 0 against incidence, one curve
  per model layer (``plant.fins.model``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import Config, load_config, resolve_scenario_path

_L_DRYDEN_M = 1750 * 0.3048  # MIL-F-8785C scale length above 2000 ft, m

PAPER_UNCONTROLLED = {  # paper section 3.5, peak deviations without control, m
    "turbulence": {"y": 0.5, "z": 0.4},     # "exceeding 0.4 m vertical and 0.5 m lateral" (Fig. 18)
    "combined": {"y": 0.4, "z": 0.7},       # "approximately 0.7 m vertical, 0.4 m lateral" (Fig. 19)
    "bow_wave": {"y": 0.45, "z": 0.3},      # "about 0.3 m vertically and 0.45 m laterally"
}


def scenario_config(scenario: str, profile: str | None = None, overrides=()) -> Config:
    """A scenario (name or path) with a profile overlay and ``section.key=value`` overrides."""
    return load_config(resolve_scenario_path(scenario), profile=profile, overrides=tuple(overrides))


def percentiles(values) -> dict:
    """Median and 10th/90th percentiles of ``values`` (numpy's linear interpolation)."""
    v = np.asarray(values, dtype=float)
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return {"median": float(p50), "p10": float(p10), "p90": float(p90)}


@dataclass
class SweepResult:
    """Peak deviations of one configuration over seeds, m; ``diverged`` counts non-finite runs."""

    seeds: np.ndarray
    peak_y_m: np.ndarray
    peak_z_m: np.ndarray
    peak_radial_m: np.ndarray
    diverged: int

    def stats(self) -> dict:
        return {"seeds": len(self.seeds), "diverged": self.diverged,
                **{k: percentiles(getattr(self, f"peak_{k}_m")) for k in ("y", "z", "radial")}}


def seed_sweep(cfg: Config, seeds, *, control: bool = False, progress=None) -> SweepResult:
    """Peak deviations of ``cfg`` for each seed (uncontrolled: fins held at the gains file's trim).

    A run whose state stops being finite counts as diverged and is left out of the peaks.
    """
    from .simulation import simulate

    seeds = np.asarray(list(seeds), dtype=int)
    ys, zs, rs, bad = [], [], [], 0
    for seed in seeds:
        try:
            r = simulate(cfg, control=control, seed=int(seed))
        except FloatingPointError:
            bad += 1
            continue
        p = r["peak_deviation_m"]
        ys.append(p["y"])
        zs.append(p["z"])
        rs.append(p["radial"])
        if progress:
            progress(f"{cfg.meta.name} seed {seed}: radial {p['radial']:.3f} m")
    return SweepResult(seeds, np.array(ys), np.array(zs), np.array(rs), bad)


# --- quasi-static gust response -----------------------------------------------------------------


def _constant_gust_track(gust_T_mps):
    from plant.turbulence import GustTrack

    g = np.ascontiguousarray(np.tile(np.asarray(gust_T_mps, dtype=float), (2, 1)))
    return GustTrack(t0_s=0.0, dt_s=1.0, gust_T_mps=g, V_mps=1.0, x_ref_m=0.0)


def steady_gust_equilibrium(cfg: Config, gust_T_mps, scope: str):
    """Static equilibrium in the freestream plus a uniform steady gust (tanker axes, m/s) acting
    with ``scope`` ("hose_and_drogue" or "drogue"); fins at the configuration's trim, no wake."""
    from plant.environment import make_environment
    from plant.equilibrium import solve_equilibrium

    from .assembly import fin_function, load_fin_table, model_from_config, trim_angles
    from .flight import flight_condition

    fc = flight_condition(cfg)
    model = model_from_config(cfg, fc)
    env = make_environment((-fc.airspeed_mps, 0.0, 0.0), model.n + 1, gust=_constant_gust_track(gust_T_mps),
                           gust_scope=scope)
    fins = fin_function(load_fin_table(cfg))
    u0 = trim_angles(cfg)
    eq = solve_equilibrium(model, env, fin_coef_fn=lambda a, b: fins(a, b, u0[0], u0[1]))
    if not eq.converged:
        raise RuntimeError(f"{cfg.source}: equilibrium in a steady gust {gust_T_mps} did not converge")
    return eq, fc


def quasi_static_offset(cfg: Config, gusts_mps, scope: str = "hose_and_drogue") -> dict:
    """Lateral drogue offset against a uniform steady lateral gust v.

    Returns the gusts, the offsets y(v) - y(0), m, the fitted slope d y / d(v/V), m, and the trail
    (aft distance of the drogue from the tow point at v = 0), m: for the hose-wide scope the slope
    equals the trail (module docstring).
    """
    base, fc = steady_gust_equilibrium(cfg, (0.0, 0.0, 0.0), scope)
    p0 = base.P_T[-1]
    trail = float(base.P_T[0, 0] - p0[0])
    v = np.asarray(gusts_mps, dtype=float)
    dy = np.array([steady_gust_equilibrium(cfg, (0.0, vi, 0.0), scope)[0].P_T[-1, 1] - p0[1] for vi in v])
    slope = float(np.polyfit(v / fc.airspeed_mps, dy, 1)[0])
    return {"gust_mps": v, "offset_m": dy, "slope_m": slope, "trail_m": trail, "airspeed_mps": fc.airspeed_mps}


# --- frequency responses ------------------------------------------------------------------------


def _rhs_column(evaluate, eps):
    """Central difference of the state derivative with respect to one input, ``evaluate(d)`` -> ydot."""
    return (evaluate(eps) - evaluate(-eps)) / (2 * eps)


def frequency_responses(cfg: Config, omega_rad_s) -> dict:
    """Drogue lateral and vertical position per unit input at trim in the wake-free freestream.

    Inputs: a uniform gust (v, w) hose-wide and at the drogue alone, m/s, and a fin side force and
    lift (N, applied as CY, CL increments on q S). Linear model from the design's linearization
    (``drogue_hil.design.linearize``) with extra input columns by central differences; the fin
    increments follow alpha and beta as in that linearization (at the drogue-only gust's sideslip
    the fins' crossflow force is part of the response). Fins at ``trim_angles(cfg)``.

    Returns
    -------
    dict with ``omega_rad_s``, ``V_over_L`` (rad/s), ``modes_rad_s`` ({"lateral", "vertical"}:
    |lambda| of the pendulum modes, the resonances under a fin force), and ``H``: input name ->
    {"y", "z"} -> complex (M,) response (m per m/s, or m per N).
    """
    from plant.dynamics import rhs
    from plant.environment import make_environment
    from plant.equilibrium import solve_equilibrium
    from plant.model import StateLayout, drogue_offset, make_work

    from .assembly import fin_function, load_fin_table, model_from_config, trim_angles
    from .design import linearize
    from .flight import flight_condition

    fc = flight_condition(cfg)
    model = model_from_config(cfg, fc)
    n = model.n
    tab = load_fin_table(cfg)
    u0 = np.array(trim_angles(cfg))
    env0 = make_environment((-fc.airspeed_mps, 0.0, 0.0), n + 1)
    fins = fin_function(tab)
    eq = solve_equilibrium(model, env0, fin_coef_fn=lambda a, b: fins(a, b, u0[0], u0[1]))
    lin = linearize(model, env0, tab, u0, eq)
    y_eq = eq.state()
    qs = 0.5 * model.rho * fc.airspeed_mps ** 2 * model.s_ref
    nz = lin.A.shape[0]
    w = make_work(n)

    def ydot_of(env, extra_fin=None):
        """State derivative at the trim state, the fin increments at that state's alpha and beta
        (as ``linearize`` evaluates them), plus ``extra_fin`` (6,)."""
        ydot = np.zeros_like(y_eq)
        rhs(0.0, y_eq, ydot, model, env, np.zeros(6), w)
        fin = fins(w.alpha_beta[0], w.alpha_beta[1], u0[0], u0[1])
        if extra_fin is not None:
            fin = fin + extra_fin
        rhs(0.0, y_eq, ydot, model, env, fin, w)
        return ydot

    lay = StateLayout(n)

    def to_z(ydot):
        """ydot in linearize's coordinates (hose, pitch and yaw rotation, their rates), at rest."""
        h = lay.hose.stop
        z = np.empty(nz)
        z[:h] = ydot[lay.hose]
        z[h], z[h + 1] = 0.0, 0.0
        z[h + 2], z[h + 3] = ydot[lay.body_rates][1:]
        return z

    cols = {}
    for axis, name in ((1, "v"), (2, "w")):
        for scope in ("hose_and_drogue", "drogue"):
            def gust(d, axis=axis, scope=scope):
                g = np.zeros(3)
                g[axis] = d
                return ydot_of(make_environment(env0.params.w_inf_T, n + 1, gust=_constant_gust_track(g), gust_scope=scope))
            cols[f"gust_{name}_{scope}"] = to_z(_rhs_column(gust, 1e-4))
    for idx, name in ((2, "side"), (1, "lift")):
        def force(d, idx=idx):
            f = np.zeros(6)
            f[idx] = d / qs
            return ydot_of(env0, f)
        cols[f"fin_{name}"] = to_z(_rhs_column(force, 1.0))
    omega = np.asarray(omega_rad_s, dtype=float)
    A = lin.A
    iy, iz = drogue_offset(n) + 1, drogue_offset(n) + 2  # the drogue's y and z in z (positions come first)
    H = {}
    eye = np.eye(nz)
    for name, b in cols.items():
        resp = np.array([np.linalg.solve(1j * wk * eye - A, b) for wk in omega])
        H[name] = {"y": resp[:, iy], "z": resp[:, iz]}
    # the pendulum modes: the resonances of the drogue's position under a fin force, sideways and
    # vertically, refined to the nearest eigenvalue of A
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    modes = {}
    for comp, key in (("lateral", ("fin_side", "y")), ("vertical", ("fin_lift", "z"))):
        w_peak = omega[int(np.argmax(np.abs(H[key[0]][key[1]])))]
        modes[comp] = float(np.abs(lam[np.argmin(np.abs(lam.imag - w_peak))]))
    return {"omega_rad_s": omega, "V_over_L": fc.airspeed_mps / _L_DRYDEN_M, "modes_rad_s": modes, "H": H}


# --- fin force per model layer ------------------------------------------------------------------

#: cumulative layers of plant.fins.model, in the order the docs list them
LAYERS = (
    ("slender wing", {}),
    ("+ vortex lift", {"vortex_lift": True}),
    ("+ body interference", {"body_interference": True}),
    ("+ stall cap", {"cn_max": None}),       # value from the physics profile
    ("+ local q", {"q_ratio_forward": None, "q_ratio_aft": None}),
)


def fin_force_layers(physics: Config, incidence_deg) -> dict:
    """Both pairs' force magnitudes summed at alpha = beta = 0, N, against incidence, per cumulative
    layer with the physics profile's values (dynamic pressure of its flight condition)."""
    from plant.fins.model import FORWARD, AFT, FinModelParams

    from .assembly import model_from_config
    from .fins_config import fin_model_params
    from .flight import flight_condition

    fc = flight_condition(physics)
    q = 0.5 * model_from_config(physics, fc).rho * fc.airspeed_mps ** 2
    full = fin_model_params(physics)
    out = {}
    kw = {"vortex_kv": full.vortex_kv, "body_radius_forward_m": full.body_radius_forward_m,
          "body_radius_aft_m": full.body_radius_aft_m}
    for name, layer in LAYERS:
        kw.update({k: (getattr(full, k) if v is None else v) for k, v in layer.items()})
        forces = []
        for i0 in incidence_deg:
            p = FinModelParams(**{**kw, "incidence_deg": float(i0)})
            qs = q * p.s_ref_m2
            forces.append(qs * (abs(p.normal_coefficient_at_zero_crossflow(FORWARD))
                                + abs(p.normal_coefficient_at_zero_crossflow(AFT))))
        out[name] = np.array(forces)
    return {"incidence_deg": np.asarray(incidence_deg, dtype=float), "force_n": out, "q_pa": q}


# --- the figures of ``drogue-hil validate`` -----------------------------------------------------

#: the readings compared in the box plots: label -> (profile, overrides)
READINGS = {
    "paper\n(drogue, Dryden)": ("paper", ()),
    "drogue,\neq. 25 (1/sqrt(pi))": ("paper", ("turbulence.filter=paper_eq25",)),
    "physics\n(hose-wide, Dryden)": ("physics", ()),
    "hose-wide,\neq. 25 (1/sqrt(pi))": ("physics", ("turbulence.filter=paper_eq25",)),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_dryden_psd(path, duration_s: float = 20_000.0, dt_s: float = 0.1, seed: int = 20240) -> dict:
    """Welch PSD of generated series (both filters) against eq. 22-24 and eq. 22-24 / pi; returns
    the variances (sample and closed form), (m/s)^2."""
    from scipy.signal import welch

    from plant.turbulence import dryden_params, dryden_psd, generate

    plt = _pyplot()
    V = 165.3
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    result = {}
    for filt, colour in (("dryden", "C0"), ("paper_eq25", "C3")):
        params = dryden_params(6000.0, V, "severe", filter=filt)
        _, g = generate(params, duration_s, dt_s, seed)
        f, s = welch(g, fs=1.0 / dt_s, nperseg=2048, axis=0)
        band = f > 0
        omega = 2 * np.pi * f[band]
        target = dryden_psd(params, omega) * params.filter_gain ** 2
        result[filt] = {"sample_variance": g.var(axis=0).tolist(),
                        "closed_form_variance": (params.series_sigma_mps ** 2).tolist()}
        for i, ax in enumerate(axes):
            ax.loglog(omega, s[band, i] / (2 * np.pi), colour, alpha=0.6, lw=1,
                      label=f"{filt}: Welch, var {g[:, i].var():.2f}")
            ax.loglog(omega, target[:, i], colour + "--", lw=1.5,
                      label=("eq. 22-24" if filt == "dryden" else "eq. 22-24 / pi")
                      + f", var {params.series_sigma_mps[i] ** 2:.2f}")
    for ax, name in zip(axes, "uvw"):
        ax.axvline(V / 533.4, color="k", lw=0.8, ls=":")
        ax.set_title(f"{name} (severe, 6000 m, V = {V} m/s)")
        ax.set_xlabel("omega (rad/s)")
        ax.set_xlim(2 * np.pi * 1e-3, 2 * np.pi * 2)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("one-sided PSD ((m/s)^2 per rad/s)")
    fig.suptitle("Dryden turbulence: generated spectra against the paper's eq. 22-24 (dotted: V/L)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return result


def figure_quasi_static(path, physics: Config) -> dict:
    """Lateral drogue offset against a uniform steady lateral gust, hose-wide and drogue-only,
    with the closed form trail * v / V."""
    plt = _pyplot()
    cfg = dataclasses.replace(physics, wake=dataclasses.replace(physics.wake, enabled=False))
    gusts = np.linspace(-3.0, 3.0, 7)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    out = {}
    for scope, marker in (("hose_and_drogue", "o"), ("drogue", "s")):
        r = quasi_static_offset(cfg, gusts, scope)
        x = r["gust_mps"] / r["airspeed_mps"]
        ax.plot(x, r["offset_m"], marker, label=f"{scope}: slope {r['slope_m']:.2f} m")
        out[scope] = {"slope_m": r["slope_m"], "trail_m": r["trail_m"]}
    trail = out["hose_and_drogue"]["trail_m"]
    ax.plot(x, trail * x, "k--", lw=1, label=f"closed form: trail = {trail:.2f} m")
    ax.set_xlabel("lateral gust v / V")
    ax.set_ylabel("drogue lateral offset (m)")
    ax.set_title("Quasi-static response to a uniform steady lateral gust\n(physics profile, no wake)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return out


def figure_frequency_response(path, cfg: Config) -> dict:
    """|y| and |z| of the drogue per unit gust (hose-wide, drogue-only) and per newton of fin force."""
    plt = _pyplot()
    omega = np.logspace(-2, 1.5, 300)
    fr = frequency_responses(cfg, omega)
    H = fr["H"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.5))
    for key, label, style in (("gust_v_hose_and_drogue", "y / v, hose-wide gust", "C0-"),
                              ("gust_v_drogue", "y / v, gust at the drogue", "C0--"),
                              ("gust_w_hose_and_drogue", "z / w, hose-wide gust", "C3-"),
                              ("gust_w_drogue", "z / w, gust at the drogue", "C3--")):
        comp = "y" if "_v_" in key else "z"
        a1.loglog(omega, np.abs(H[key][comp]), style, label=label)
    a1.set_ylabel("drogue position per gust (m per m/s)")
    for key, comp, label, style in (("fin_side", "y", "y / side force", "C0-"), ("fin_lift", "z", "z / lift (z down)", "C3-")):
        a2.loglog(omega, np.abs(H[key][comp]), style, label=label)
    a2.set_ylabel("drogue position per fin force (m/N)")
    for ax in (a1, a2):
        ax.axvline(fr["V_over_L"], color="k", ls=":", lw=1)
        for name, m in fr["modes_rad_s"].items():
            ax.axvline(m, color="0.5", ls="-.", lw=0.8)
            ax.text(m, ax.get_ylim()[1] / 3, f" {name}", fontsize=8, rotation=90, va="top")
        ax.set_xlabel("omega (rad/s)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    modes = ", ".join(f"{k} {m:.2f}" for k, m in fr["modes_rad_s"].items())
    fig.suptitle(f"Drogue frequency responses at trim, no wake ({cfg.profile or 'base'} profile); "
                 f"dotted: V/L = {fr['V_over_L']:.2f} rad/s; dash-dot: pendulum modes {modes} rad/s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    static = {k: {c: float(abs(v[c][0])) for c in ("y", "z")} for k, v in H.items()}
    return {"V_over_L_rad_s": fr["V_over_L"], "modes_rad_s": fr["modes_rad_s"],
            "low_frequency_gain": static}


def figure_fin_layers(path, physics: Config) -> dict:
    """Both pairs' force at alpha = beta = 0 against incidence, one curve per cumulative layer."""
    plt = _pyplot()
    inc = np.linspace(0.0, 30.0, 61)
    r = fin_force_layers(physics, inc)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, f in r["force_n"].items():
        ax.plot(inc, f, label=name)
    i0 = physics.fins.incidence_deg
    ax.axvline(i0, color="k", ls=":", lw=1)
    ax.axhspan(150, 330, color="0.85", zorder=0, label="textbook estimate 150-330 N")
    ax.set_xlabel("plate incidence i0 (deg)")
    ax.set_ylabel("|F_forward| + |F_aft| at alpha = beta = 0 (N)")
    ax.set_title(f"Fin force per model layer (q = {r['q_pa']:.0f} Pa; dotted: i0 = {i0:g} deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    k = int(np.argmin(np.abs(inc - i0)))
    return {name: float(f[k]) for name, f in r["force_n"].items()}


def figure_readings(path, seeds, progress=None) -> dict:
    """Box plots of the uncontrolled peak |y| and |z| over ``seeds`` per reading, turbulence and
    combined scenarios, the paper's values marked."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    stats = {}
    labels = list(READINGS)
    for col, scenario in enumerate(("turbulence", "combined")):
        data = {"y": [], "z": []}
        for label in labels:
            profile, overrides = READINGS[label]
            r = seed_sweep(scenario_config(scenario, profile, overrides), seeds, progress=progress)
            data["y"].append(r.peak_y_m)
            data["z"].append(r.peak_z_m)
            stats[f"{scenario}/{label.replace(chr(10), ' ')}"] = r.stats()
        for row, comp in enumerate(("y", "z")):
            ax = axes[row, col]
            ax.boxplot(data[comp], whis=(10, 90), showfliers=True)
            ax.set_yscale("log")
            paper = PAPER_UNCONTROLLED[scenario][comp]
            ax.axhline(paper, color="C3", ls="--", lw=1.2, label=f"paper: {paper} m")
            ax.set_ylabel(f"peak |{comp}| (m)")
            ax.set_title(f"{scenario}, uncontrolled, {len(seeds)} seeds (whiskers p10-p90)")
            ax.grid(alpha=0.3, axis="y")
            ax.legend(fontsize=8)
            ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stats


def run_validation(out_dir, seeds=range(1, 21), progress=None) -> dict:
    """Write every figure to ``out_dir`` and return their numbers (JSON-ready)."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    physics = scenario_config("turbulence", "physics")
    say = progress or (lambda msg: None)
    result = {"out": str(out), "seeds": [int(s) for s in seeds]}
    say("Dryden spectra")
    result["dryden"] = figure_dryden_psd(out / "dryden_psd.png")
    say("quasi-static gust response")
    result["quasi_static"] = figure_quasi_static(out / "quasi_static.png", physics)
    qs = result["quasi_static"]["hose_and_drogue"]
    result["quasi_static"]["slope_over_trail"] = qs["slope_m"] / qs["trail_m"]
    say("frequency responses")
    result["frequency_response"] = {p: figure_frequency_response(out / f"frequency_response_{p}.png",
                                                                 scenario_config("turbulence", p))
                                    for p in ("paper", "physics")}
    say("fin force per layer")
    result["fin_force_n"] = figure_fin_layers(out / "fin_layers.png", physics)
    say("readings over seeds")
    result["readings"] = figure_readings(out / "readings.png", list(seeds), progress=progress)
    result["figures"] = sorted(p.name for p in out.glob("*.png"))
    return result
