"""Air velocity seen by the hose and drogue: freestream plus the disturbance terms (paper eq. 26-28).

    W(p, t) = W_inf + (W_wake(p) - W_inf,wake) + (W_bow(p - p_R(t)) - W_inf,bow) + g(t, x)

W_wake is the tanker's steady CFD field (tanker axes), W_bow the receiver's (receiver axes: origin
at the probe tip, axes parallel to the tanker's, the receiver flying the tanker's heading), each
minus its own freestream so only the perturbation is added; p_R(t) is the receiver's prescribed
approach; g is the Dryden gust of a frozen field convected past the hose. ``air_velocity`` is the
single place where the sources meet; the right-hand side calls it for all nodes at once.

Two ways to evaluate the steady fields, one code path:
- per stage (default): every right-hand-side evaluation walks the meshes; used by the equilibrium
  solver, the linearization and the validation tests;
- held per step (``hold_steady_fields``): the integrator samples the steady perturbations once
  per step, at the nodes' predicted positions halfway through it (``sample_steady_fields``), and
  the four RK stages reuse them (``plant.stepping``: the midpoint rule keeps the scheme second
  order). The mesh walks cost four times less; over the 7 s combined run at a 2.5 ms step the
  drogue path differs from the per-stage one by 9 micrometres (``tests/test_plant_convergence.py``).
  The gust is evaluated per stage in both modes.

Gust scope (``make_environment(gust_scope=...)``): "hose_and_drogue" adds the gust at every node
(the default); "drogue" adds it to the drogue's aerodynamics only (:func:`drogue_air_velocity`),
the hose nodes then see the mean flow (freestream plus steady fields). The two readings of the
paper's "superimposed on the freestream flow experienced by the drogue and hose" (docs/parameters.md).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .flowfield.walk import FieldArrays, no_field_arrays, sample_batch
from .jit import inline_kernel, kernel
from .turbulence import GustTrack, gust_at, gust_batch, no_turbulence_track

# Receiver path layout: p0 (3), velocity (3), start time s, stop time s.
RX_P0, RX_V, RX_T_START, RX_T_STOP = 0, 3, 6, 7

# Switches in ``Environment.on``: wake, bow wave, turbulence, steady fields held per step, and the
# gust acting on the drogue alone (the hose then sees the mean flow).
ON_WAKE, ON_BOW, ON_GUST, ON_HELD, ON_GUST_DROGUE_ONLY = 0, 1, 2, 3, 4
N_SWITCHES = 5
GUST_SCOPES = ("hose_and_drogue", "drogue")


class FlowSources(NamedTuple):
    """The flow's parameters, all velocities in m/s (constant over a run).

    w_inf_T : (3,) freestream air velocity relative to the tanker ((-V, 0, 0) in level flight).
    wake : FieldArrays in tanker axes; wake_w_inf_T : (3,) its freestream.
    bow : FieldArrays in receiver axes; bow_w_inf : (3,) its freestream.
    receiver : (8,) approach: p_R(t) = p0 + v * clamp(t - t_start, 0, t_stop - t_start), m, tanker
        axes; the bow wave acts from t_start on.
    gust : GustTrack.
    on : (5,) int64 switches (``ON_*``): wake, bow wave, turbulence, steady fields held per step,
        gust on the drogue only.
    """

    w_inf_T: np.ndarray
    wake: FieldArrays
    wake_w_inf_T: np.ndarray
    bow: FieldArrays
    bow_w_inf: np.ndarray
    receiver: np.ndarray
    gust: GustTrack
    on: np.ndarray


class FlowScratch(NamedTuple):
    """Work space of the lookups, meaningless between calls.

    rows : (2, K, 3) work rows for K points (receiver-frame queries, one source's samples).
    p_R_T : (3,) the receiver position, m.
    """

    rows: np.ndarray
    p_R_T: np.ndarray


class Environment(NamedTuple):
    """The air around the hose (numba-passable): parameters, state, scratch.

    params : FlowSources, the flow's parameters.
    held : (K, 3) state of the held mode: the steady perturbation (wake + bow wave) sampled for the
        current step, m/s.
    scratch : FlowScratch.
    """

    params: FlowSources
    held: np.ndarray
    scratch: FlowScratch


def make_environment(
    w_inf_T,
    n_points: int,
    *,
    wake: FieldArrays | None = None,
    wake_w_inf_T=None,
    bow: FieldArrays | None = None,
    bow_w_inf=None,
    receiver=None,
    gust: GustTrack | None = None,
    gust_scope: str = "hose_and_drogue",
) -> Environment:
    """Assemble an :class:`Environment` for ``n_points`` lookup points (hose nodes incl. the tow point).

    ``gust_scope``: "hose_and_drogue" (the gust at every node) or "drogue" (on the drogue's
    aerodynamics only; the hose sees the mean flow), see the module notes.
    """
    if gust_scope not in GUST_SCOPES:
        raise ValueError(f"gust_scope must be one of {', '.join(GUST_SCOPES)}, got {gust_scope!r}")
    w_inf_T = np.asarray(w_inf_T, dtype=float).reshape(3).copy()
    on = np.zeros(N_SWITCHES, dtype=np.int64)
    on[ON_WAKE], on[ON_BOW], on[ON_GUST] = wake is not None, bow is not None, gust is not None
    on[ON_GUST_DROGUE_ONLY] = gust_scope == "drogue"
    rx = np.zeros(8) if receiver is None else np.asarray(receiver, dtype=float).reshape(8).copy()
    return Environment(
        params=FlowSources(
            w_inf_T=w_inf_T,
            wake=wake if wake is not None else no_field_arrays(tuple(w_inf_T)),
            wake_w_inf_T=np.asarray(w_inf_T if wake_w_inf_T is None else wake_w_inf_T, float).reshape(3).copy(),
            bow=bow if bow is not None else no_field_arrays(tuple(w_inf_T)),
            bow_w_inf=np.asarray(w_inf_T if bow_w_inf is None else bow_w_inf, float).reshape(3).copy(),
            receiver=rx,
            gust=gust if gust is not None else no_turbulence_track(),
            on=on,
        ),
        held=np.zeros((n_points, 3)),
        scratch=FlowScratch(rows=np.zeros((2, n_points, 3)), p_R_T=np.zeros(3)),
    )


def hold_steady_fields(env: Environment) -> Environment:
    """A copy of ``env`` whose steady fields are sampled once per step (module notes)."""
    on = env.params.on.copy()
    on[ON_HELD] = 1
    return Environment(params=env.params._replace(on=on), held=env.held.copy(),
                       scratch=FlowScratch(env.scratch.rows.copy(), env.scratch.p_R_T.copy()))


def freestream(airspeed_mps: float, n_points: int = 1) -> Environment:
    """Uniform freestream at true airspeed V: air moves aft, (-V, 0, 0) in tanker axes."""
    return make_environment((-float(airspeed_mps), 0.0, 0.0), n_points)


@inline_kernel
def receiver_position(rx, t_s, out):
    """Receiver probe-tip position p_R(t) in tanker axes, m, written to ``out`` (3,)."""
    tau = t_s - rx[RX_T_START]
    if tau < 0.0:
        tau = 0.0
    span = rx[RX_T_STOP] - rx[RX_T_START]
    if tau > span:
        tau = span
    for k in range(3):
        out[k] = rx[RX_P0 + k] + rx[RX_V + k] * tau


@inline_kernel
def steady_perturbation(env, t_s, P, hints, W):
    """Add the wake and bow-wave perturbations at points P (K, 3), m, time t_s, to W (K, 3), m/s.

    ``hints`` (2, K) int64 holds the warm-start cells of the two walks (-1: cold). Returns the
    number of lookups that fell outside a mesh (they add nothing: the freestream).
    """
    K = P.shape[0]
    outside = 0
    S = env.scratch.rows[1, :K]
    if env.params.on[ON_WAKE] != 0:
        outside += sample_batch(env.params.wake, P, hints[0], S)
        for i in range(K):
            for k in range(3):
                W[i, k] += S[i, k] - env.params.wake_w_inf_T[k]
    if env.params.on[ON_BOW] != 0 and t_s >= env.params.receiver[RX_T_START]:
        Q = env.scratch.rows[0, :K]
        p_R = env.scratch.p_R_T
        receiver_position(env.params.receiver, t_s, p_R)
        for i in range(K):
            for k in range(3):
                Q[i, k] = P[i, k] - p_R[k]
        outside += sample_batch(env.params.bow, Q, hints[1], S)
        for i in range(K):
            for k in range(3):
                W[i, k] += S[i, k] - env.params.bow_w_inf[k]
    return outside


@kernel
def sample_steady_fields(env, t_s, P, hints):
    """Refresh ``env.held`` at points P (K, 3), m, time t_s (held mode); returns out-of-mesh lookups."""
    K = P.shape[0]
    H = env.held[:K]
    for i in range(K):
        for k in range(3):
            H[i, k] = 0.0
    return steady_perturbation(env, t_s, P, hints, H)


@inline_kernel
def air_velocity(env, t_s, P, hints, W):
    """Air velocity W (K, 3), m/s, at points P (K, 3), m (tanker axes), at time t_s.

    ``hints`` (2, K) int64 holds the warm-start cells of the wake and bow-wave walks (-1: cold).
    Returns the number of lookups that fell outside a mesh (they get the freestream). With the
    drogue-only gust scope W carries no gust: the drogue's own air is :func:`drogue_air_velocity`.
    """
    K = P.shape[0]
    for i in range(K):
        for k in range(3):
            W[i, k] = env.params.w_inf_T[k]
    outside = 0
    if env.params.on[ON_HELD] != 0:
        for i in range(K):
            for k in range(3):
                W[i, k] += env.held[i, k]
    else:
        outside += steady_perturbation(env, t_s, P, hints, W)
    S = env.scratch.rows[1, :K]
    if env.params.on[ON_GUST] != 0 and env.params.on[ON_GUST_DROGUE_ONLY] == 0:
        gust_batch(env.params.gust, t_s, P[:, 0], S)
        for i in range(K):
            for k in range(3):
                W[i, k] += S[i, k]
    return outside


@inline_kernel
def drogue_air_velocity(env, t_s, P, W, out):
    """Air velocity at the drogue (the last point of P), m/s, into ``out`` (3,).

    ``W`` is what :func:`air_velocity` gave for P; its last row, plus the gust there when the gust
    acts on the drogue alone (one lookup instead of one per node).
    """
    n = P.shape[0] - 1
    for k in range(3):
        out[k] = W[n, k]
    if env.params.on[ON_GUST] != 0 and env.params.on[ON_GUST_DROGUE_ONLY] != 0:
        u, v, w = gust_at(env.params.gust, t_s, P[n, 0])
        out[0] += u
        out[1] += v
        out[2] += w
