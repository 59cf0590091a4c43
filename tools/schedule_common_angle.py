"""Prototype (docs/status.md issue 16 item 14): the force design scheduled on the rings' common angle.

The rings' common angle c (``u_f = c - e``, ``u_a = c + e + pi``) turns the opposed plates'
crossflow stiffness and the pairs' couple; the shipped design linearizes at c0 only. Here:

1. The full model is linearized with the rings opposed at ``c0 + dc`` for a grid of ``dc``, each
   about its own equilibrium (the shipped design's code, :func:`drogue_hil.design.design_force`,
   with its trim, reduction and force input patched).
2. One common reduced basis: the singular perturbation approximation (balanced, DC-matched; what
   ``control.balred(method="matchdc")`` computes, equal to it at c0 to 1e-11) of the c0 model, as
   the projection ``x1 = W1^T z`` with the discarded directions ``V2``, ``W2`` spanning
   null(W1^T), null(V1^T); every other c's full model is residualized over the *same* subspaces,
   so that the estimate means the same at every c.
3. LQR and Kalman gains per grid point; the float law (:class:`ScheduledFloatLaw`) interpolates
   A, B, B_couple, K and each group's C and L linearly in the common angle of its own last
   command. With ``offsets`` each grid point's model also carries the affine terms that make it
   settle, under the input its opposed rings make, where the c0 model does, and predict the c0
   model's measurements there (a model linearized about its own equilibrium would otherwise
   count the rings' static effect twice: bow wave at k = 2 86 -> 75 % without them).

Variants (``--variants``): ``base`` (``design()`` as shipped), ``own0`` (this basis, c0 only),
``sched`` (all scheduled), ``sched_off`` (with the offsets), ``sched_K``, ``sched_obs``
(A, B, C, L), ``sched_obs_off``, ``sched_model``, ``sched_L``, ``sched_e`` (the c-dependent part
scaled by cos 2e). The first variant is the paired reference.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/schedule_common_angle.py --case turbulence
--k 1 2 --seeds 1-8 [--period 180] [--step 30] --variants base sched_off``; prints one JSON line
per (case, k, variant): suppression of the peak radial deviation against the uncontrolled arm on
the same seeds (the wake hold: the controlled peak), median [p10, p90], and the paired difference
to the first variant.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import control  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

import drogue_hil.design as dz  # noqa: E402
from drogue_hil.assembly import OperatingPoint, fin_function  # noqa: E402
from drogue_hil.commands.simulate import suppression_ratio  # noqa: E402
from drogue_hil.config import load_config  # noqa: E402
from drogue_hil.simulation import prepare_run, simulate  # noqa: E402
from flight_controller import allocation as alloc  # noqa: E402
from flight_controller import fixedpoint as fp  # noqa: E402
from flight_controller.law.common import Command, unknown_groups  # noqa: E402
from flight_controller.law.float_law import FloatLaw, wrap_angle  # noqa: E402
from flight_controller.watchdog import Mode, Verdict  # noqa: E402
from plant.equilibrium import solve_equilibrium  # noqa: E402


# ------------------------------------------------------------------ one reduced basis for every c

def _psd_sqrt(W: np.ndarray) -> np.ndarray:
    """A factor S with S S^T = W for a symmetric positive semidefinite W (negative round-off clipped)."""
    lam, U = np.linalg.eigh(0.5 * (W + W.T))
    return U * np.sqrt(np.maximum(lam, 0.0))


def spa_projection(A, B, C, order: int):
    """(V1, W1, V2, W2): balanced right/left bases of the kept states (W1^T V1 = I) and bases of
    the discarded subspaces (W1^T V2 = 0, W2^T V1 = 0, W2^T V2 = I), square-root method."""
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    Lc, Lo = _psd_sqrt(Wc), _psd_sqrt(Wo)
    U, s, Zt = np.linalg.svd(Lo.T @ Lc)
    s1 = s[:order] ** -0.5
    V1 = Lc @ Zt[:order].T * s1
    W1 = Lo @ U[:, :order] * s1
    V2 = sla.null_space(W1.T)
    N = sla.null_space(V1.T)
    W2 = N @ np.linalg.inv(N.T @ V2).T
    return V1, W1, V2, W2


def spa_apply(A, B, C, D, proj):
    """The residualized model of (A, B, C, D) over ``proj``'s kept and discarded subspaces."""
    V1, W1, V2, W2 = proj
    A11, A12, A21, A22 = W1.T @ A @ V1, W1.T @ A @ V2, W2.T @ A @ V1, W2.T @ A @ V2
    B1, B2 = W1.T @ B, W2.T @ B
    C1, C2 = C @ V1, C @ V2
    X = np.linalg.solve(A22, np.hstack([A21, B2]))
    Xa, Xb = X[:, :A21.shape[1]], X[:, A21.shape[1]:]
    return control.ss(A11 - A12 @ Xa, B1 - A12 @ Xb, C1 - C2 @ Xa, D - C2 @ Xb)


class _Patched:
    """design_force with the rings opposed at c0 + dc, the reduction over one stored projection and
    the force input (q S, pair forces) of c0. ``full_check``: also the margins (c0 only)."""

    def __init__(self):
        self.proj = None
        self.fi = None

    @contextlib.contextmanager
    def at(self, dc: float, full_check: bool):
        orig = dz.trim, dz.reduce_to_physical_state, dz.force_input, dz.loop_margins

        def trim(cfg, *a, **kw):
            op = orig[0](cfg, *a, **kw)
            if dc == 0.0:
                return op
            u = np.asarray(op.u_trim) + dc
            ring = fin_function(op.table)
            eq = solve_equilibrium(op.model, op.env, fin_coef_fn=lambda al, be: ring(al, be, u[0], u[1]))
            if not eq.converged:
                raise RuntimeError(f"equilibrium at dc = {math.degrees(dc):.0f} deg did not converge")
            return OperatingPoint(op.model, op.env, op.table, u, eq)

        def reduce(lin, order=8, output_scale=None):
            w = np.ones(lin.C.shape[0]) if output_scale is None else 1.0 / np.asarray(output_scale, dtype=float)
            if self.proj is None:
                self.proj = spa_projection(lin.A, lin.B, w[:, None] * lin.C, order)
            return spa_apply(lin.A, lin.B, lin.C, lin.D, self.proj)

        def force_input(*a, **kw):
            if self.fi is None:
                self.fi = orig[2](*a, **kw)
            return self.fi

        dz.trim, dz.reduce_to_physical_state, dz.force_input = trim, reduce, force_input
        if not full_check:
            dz.loop_margins = lambda *a, **kw: []
        try:
            yield
        finally:
            dz.trim, dz.reduce_to_physical_state, dz.force_input, dz.loop_margins = orig


def scheduled_designs(cfg, dcs, progress=print):
    """[(dc, DesignResult)] over one reduced basis (that of dc = 0, which must come first)."""
    p = _Patched()
    out = []
    for dc in dcs:
        with p.at(dc, full_check=dc == 0.0):
            r = dz.design_force(cfg)
        progress(f"dc = {math.degrees(dc):6.1f} deg: full-order radius {r.checks['full_order_closed_loop_radius']:.5f}")
        out.append((dc, r))
    return out


# ------------------------------------------------------------------ the scheduled float law

class ScheduledFloatLaw(FloatLaw):
    """:class:`FloatLaw` whose A, B, B_couple, K and per-group C, L are interpolated (linearly,
    periodic with ``period_rad``) in the common angle of its last command, from the designs
    ``table`` at ``c0 + i period_rad / len(table)`` (``table[0]`` = ``gains``, the c0 design).
    ``parts``: which of "K", "model" (A, B, B_couple, C), "L" are scheduled (the rest stay c0's);
    ``half_difference``: the c-dependent part scaled by cos 2e; ``offsets``: the affine terms (module
    docstring, item 3)."""

    def __init__(self, gains, table, period_rad: float, parts=("K", "model", "L"), half_difference: bool = False,
                 offsets: bool = False):
        super().__init__(gains)
        self._half = half_difference
        self._period = period_rad
        self._n = len(table)
        self._c0 = float(gains.u_trim_rad[0])
        self._h = period_rad / self._n

        def pick(part):
            return table if part in parts else [gains] * len(table)

        def split(T):  # (mean over the grid, deviations from it)
            T = np.asarray(T)
            m = T.mean(axis=0)
            return m, T - m

        self._A = split([g.A for g in pick("model")])
        self._Bs = split([np.hstack([g.B, g.B_couple]) for g in pick("model")])
        self._C = [split([g.groups[i].C for g in pick("model")]) for i in range(len(gains.groups))]
        self._K = split([g.K for g in pick("K")])
        self._L = [split([g.groups[i].L for g in pick("L")]) for i in range(len(gains.groups))]
        # offsets: each grid point's model, fed the input its opposed rings make, settles where the c0
        # model does (x_ss0), and predicts the c0 model's measurements there; without them a model
        # linearized about its own equilibrium reads the rings' static effect a second time
        n = gains.n_states
        ng = len(gains.groups)
        d, o = [], [[] for _ in range(ng)]
        A0 = gains.A
        B0 = self._B
        for i, g in enumerate(pick("model")):
            dc = i * self._h
            u = wrap_angle(np.asarray(gains.u_trim_rad) + dc)
            du = self._equivalent(u)
            if not offsets:
                d.append(np.zeros(n))
                for m in range(ng):
                    o[m].append(np.zeros(len(gains.groups[m].y_trim)))
                continue
            x0 = np.linalg.solve(np.eye(n) - A0, B0 @ du)
            Bi = np.hstack([g.B, g.B_couple])
            d.append((np.eye(n) - g.A) @ x0 - Bi @ du)
            for m in range(ng):
                o[m].append((gains.groups[m].C - g.groups[m].C) @ x0)
        self._d = split(d)
        self._o = [split(x) for x in o]

    def _weights(self):
        u = self._u
        e = alloc._wrap_pi(float(u[1]) - float(u[0]) - math.pi) / 2.0
        dc = (float(u[0]) + e - self._c0) % self._period
        s = dc / self._h
        i = int(s) % self._n
        f = s - math.floor(s)
        # each pair's plates lie in the plane of its own ring (period pi): the forward pair's at c - e, the
        # aft pair's at c + e, so the c-periodic part of the plant scales with cos 2e (reversed when aligned)
        return i, (i + 1) % self._n, f, (math.cos(2.0 * e) if self._half else 1.0)

    def step(self, now_ns, measurements):
        i, j, f, w = self._weights()

        def mix(T):
            m, d = T
            return m + w * ((1.0 - f) * d[i] + f * d[j])

        A, B, K = mix(self._A), mix(self._Bs), mix(self._K)
        g_all, wd = self.gains, self._watchdog
        now = wd.begin_tick(now_ns)
        unknown_groups(measurements, g_all.group_names)
        x = A @ self._x + B @ self._du + mix(self._d)
        used, rejected = [], []
        for n, g in enumerate(g_all.groups):
            if g.name not in measurements:
                continue
            sample_ns, y = measurements[g.name]
            dev = self._deviation(g, y)
            verdict = wd.offer(n, sample_ns, now, dev is not None)
            if verdict is Verdict.FUSE:
                x = x + mix(self._L[n]) @ (dev - mix(self._C[n]) @ x - mix(self._o[n]))
                used.append(g.name)
            elif verdict is Verdict.REJECT:
                rejected.append(g.name)
        mode, stale = wd.status(now)
        a = g_all.allocation
        target = wrap_angle(g_all.u_trim_rad) if mode is Mode.FAILSAFE else a.allocate(-(K @ x), self._u, self._step_rad)
        self._u = alloc.coordinated_step(self._u, target, self._step_rad)
        self._du = self._equivalent(self._u)
        self._x = x
        return Command(now, self._u.copy(), fp.rad_to_bam(self._u), mode, x.copy(), tuple(used), stale, tuple(rejected))


# ------------------------------------------------------------------ harness

SCENARIOS = {"turbulence": "configs/scenarios/turbulence.toml", "combined": "configs/scenarios/combined.toml",
             "wake": "configs/scenarios/wake.toml", "bow_wave": "configs/scenarios/bow_wave.toml"}


def _stats(v):
    a = np.asarray([x for x in v if np.isfinite(x)])
    if a.size == 0:
        return None
    p10, p50, p90 = np.percentile(a, [10, 50, 90])
    return {"median": round(float(p50), 4), "p10": round(float(p10), 4), "p90": round(float(p90), 4)}


def run_variant(cfg, gains, law_factory, seeds, uncontrolled):
    """Per seed peak radial (m) with the law, and suppression against ``uncontrolled`` {seed: peak}."""
    import drogue_hil.simulation as sim

    p = prepare_run(cfg, gains=gains)
    make = sim.make_law
    sim.make_law = lambda c, g: law_factory()
    try:
        peaks = {s: simulate(cfg, control=True, seed=s, prepared=p)["peak_deviation_m"]["radial"] for s in seeds}
    finally:
        sim.make_law = make
    return peaks, {s: suppression_ratio(peaks[s], uncontrolled[s]) for s in seeds}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs="+", default=["turbulence"], choices=sorted(SCENARIOS))
    ap.add_argument("--k", nargs="+", type=float, default=[1.0, 2.0])
    ap.add_argument("--seeds", default="1-8")
    ap.add_argument("--period", type=float, default=360.0, help="schedule period in c, deg (180: c ~ c + 180)")
    ap.add_argument("--step", type=float, default=30.0, help="grid step in c, deg")
    ap.add_argument("--variants", nargs="+", default=["base", "own0", "sched"],
                    help="base: design() as shipped; own0: this basis, c0 only; sched: scheduled; "
                         "sched_K / sched_obs / sched_model / sched_L: only K / the observer (A, B, C, L) / its model "
                         "(A, B, C) / its gain L scheduled")
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    for k in args.k:
        ov = ["scenario.controller_law=float", f"fins.force_scale={k}"]
        cfg0 = load_config(SCENARIOS[args.case[0]], profile="paper", overrides=ov)
        n = int(round(args.period / args.step))
        dcs = [math.radians(args.step * i) for i in range(n)]
        designs = scheduled_designs(cfg0, dcs, progress=say) if set(args.variants) - {"base"} else None
        base = dz.design(cfg0).gains if "base" in args.variants else None
        for case in args.case:
            cfg = load_config(SCENARIOS[case], profile="paper", overrides=ov)
            g0 = designs[0][1].gains if designs else base
            p = prepare_run(cfg, gains=g0)
            unc = {s: simulate(cfg, control=False, seed=s, prepared=p)["peak_deviation_m"]["radial"] for s in seeds}
            for var in args.variants:
                if var == "base":
                    g, fac = base, (lambda: FloatLaw(base))
                elif var == "own0":
                    g = designs[0][1].gains
                    fac = (lambda g=g: FloatLaw(g))
                else:
                    g = designs[0][1].gains
                    table = [r.gains for _, r in designs]
                    parts = {"sched": ("K", "model", "L"), "sched_e": ("K", "model", "L"),
                             "sched_off": ("K", "model", "L"), "sched_obs_off": ("model", "L"), "sched_K": ("K",),
                             "sched_obs": ("model", "L"), "sched_model": ("model",), "sched_L": ("L",)}[var]
                    fac = (lambda g=g, t=table, parts=parts, h=var == "sched_e", off=var.endswith("_off"):
                           ScheduledFloatLaw(g, t, math.radians(args.period), parts, h, off))
                peaks, sup = run_variant(cfg, g, fac, seeds, unc)
                if var == args.variants[0]:
                    ref, ref_pk = sup, peaks
                # the wake hold has no uncontrolled deviation to suppress: compare the controlled peaks
                diff = ([ref_pk[s] - peaks[s] for s in seeds] if case == "wake" else [sup[s] - ref[s] for s in seeds])
                print(json.dumps({"paired_vs_first": {"mean": round(float(np.mean(diff)), 4),
                                                      "better": int(sum(d > 0 for d in diff)),
                                                      "worse": int(sum(d < 0 for d in diff))},"case": case, "k": k, "variant": var, "period": args.period, "step": args.step,
                                  "seeds": args.seeds, "suppression": _stats(list(sup.values())),
                                  "peak_radial_m": _stats(list(peaks.values())),
                                  "uncontrolled_m": _stats(list(unc.values())),
                                  "per_seed": {s: round(peaks[s] if case == "wake" else sup[s], 4) for s in seeds}}), flush=True)


if __name__ == "__main__":
    main()
