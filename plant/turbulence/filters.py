"""Dryden shaping filters as a linear stochastic system, discretized exactly, and the series generator.

Continuous model (one block per component, unit sigma, the output matrix scaled by sigma):
``dx = A x dt + B dW`` with W a standard 3-dimensional Wiener process (unit-intensity white noise),
``g = C x``. The blocks come from the transfer functions (a = V / L)::

    H_u = sigma sqrt(2 a) / (s + a)
    H_v = sigma sqrt(3 a) (s + a / sqrt(3)) / (s + a)^2      (H_w alike)

Exact discretization: ``x_{k+1} = Phi x_k + w_k`` with ``Phi = expm(A dt)`` and
``w_k ~ N(0, Qd)``, ``Qd = integral_0^dt expm(A s) B B^T expm(A s)^T ds`` by Van Loan's method.
Starting from the stationary covariance P (``A P + P A^T + B B^T = 0``), the samples have exactly
the continuous process's variance and autocovariance at the sample instants, for any dt.
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.linalg import block_diag, cholesky, expm, solve, solve_continuous_lyapunov
from scipy.signal import tf2ss

from plant.turbulence.milspec import DrydenParams

N_STATES = 5  # u: 1, v: 2, w: 2

# Van Loan's block exponential grows like exp(|a| dt); beyond this the identity
# Qd = P - Phi P Phi^T (accurate once Phi is small) is used instead.
_VAN_LOAN_MAX_NORM_DT = 20.0


class ShapingModel(NamedTuple):
    """Continuous Dryden shaping filters: dx = A x dt + B dW, g = C x.

    A : (5, 5) 1/s; B : (5, 3) 1/sqrt(s); C : (3, 5) m/s per unit state; P : (5, 5) stationary
    state covariance (unit sigma, so C P C^T = diag(series_sigma^2), ``DrydenParams.series_sigma_mps``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P: np.ndarray


class DiscreteModel(NamedTuple):
    """Exact sampled model: x_{k+1} = phi x_k + chol_q e_k, g_k = c x_k, e_k ~ N(0, I).

    phi, chol_q, chol_p : (5, 5); c : (3, 5); dt_s : sample interval, s. ``chol_p`` is the
    Cholesky factor of the stationary covariance, used to draw the initial state.
    """

    phi: np.ndarray
    chol_q: np.ndarray
    c: np.ndarray
    chol_p: np.ndarray
    dt_s: float


def _unit_filter(component: int, a: float):
    """State space of the unit-sigma shaping filter of one component (0: u, 1: v, 2: w)."""
    if component == 0:
        num, den = [math.sqrt(2.0 * a)], [1.0, a]
    else:
        num = math.sqrt(3.0 * a) * np.array([1.0, a / math.sqrt(3.0)])
        den = [1.0, 2.0 * a, a * a]
    a_c, b_c, c_c, _ = tf2ss(num, den)  # strictly proper: D = 0
    return a_c, b_c, c_c


def shaping_model(params: DrydenParams) -> ShapingModel:
    """Continuous state-space model of the three shaping filters.

    Parameters
    ----------
    params : DrydenParams

    Returns
    -------
    ShapingModel
    """
    rates = params.V_mps / params.L_spectral_m  # a = V / L, 1/s
    blocks = [_unit_filter(i, rates[i]) for i in range(3)]
    a_m = block_diag(*(b[0] for b in blocks))
    b_m = block_diag(*(b[1] for b in blocks))
    c_unit = block_diag(*(b[2] for b in blocks))
    p_m = solve_continuous_lyapunov(a_m, -b_m @ b_m.T)
    p_m = 0.5 * (p_m + p_m.T)
    c_m = params.series_sigma_mps[:, None] * c_unit  # sigma (times 1/sqrt(pi) for "paper_eq25")
    return ShapingModel(A=a_m, B=b_m, C=c_m, P=p_m)


def discretize(a_m: np.ndarray, q_c: np.ndarray, dt_s: float, p_m: np.ndarray | None = None):
    """Exact discretization of dx = A x dt + dw, E[dw dw^T] = q_c dt (Van Loan's method).

    Parameters
    ----------
    a_m : (n, n) ndarray
        State matrix, 1/s.
    q_c : (n, n) ndarray
        Noise intensity (B B^T), per s.
    dt_s : float
        Sample interval, s, > 0.
    p_m : (n, n) ndarray, optional
        Stationary covariance, used only when ``||A|| dt`` is too large for Van Loan's block
        exponential (then ``Qd = P - Phi P Phi^T``).

    Returns
    -------
    phi : (n, n) ndarray
        expm(A dt).
    q_d : (n, n) ndarray
        Covariance of the noise accumulated over one step (symmetric).
    """
    n = a_m.shape[0]
    if p_m is not None and np.linalg.norm(a_m, 1) * dt_s > _VAN_LOAN_MAX_NORM_DT:
        phi = expm(a_m * dt_s)
        q_d = p_m - phi @ p_m @ phi.T
    else:
        block = np.zeros((2 * n, 2 * n))
        block[:n, :n] = -a_m
        block[:n, n:] = q_c
        block[n:, n:] = a_m.T
        exp_block = expm(block * dt_s)
        phi = exp_block[n:, n:].T
        q_d = phi @ exp_block[:n, n:]
    return phi, 0.5 * (q_d + q_d.T)


def _check_dt(dt_s: float) -> float:
    dt_s = float(dt_s)
    if not math.isfinite(dt_s) or dt_s <= 0.0:
        raise ValueError(f"turbulence dt_s must be a finite positive number, got {dt_s!r}")
    return dt_s


def discrete_model(params: DrydenParams, dt_s: float, reverse: bool = False) -> DiscreteModel:
    """Exact sampled model of the shaping filters, forward or backward in time.

    Parameters
    ----------
    params : DrydenParams
    dt_s : float
        Sample interval, s.
    reverse : bool
        If True, the backward-time Markov model of the same stationary process
        (``x_{k-1} = phi x_k + noise``): its generator is ``P A^T P^-1`` with the same noise
        intensity, so extending a sample path into the past keeps the process law.

    Returns
    -------
    DiscreteModel
    """
    dt_s = _check_dt(dt_s)
    model = shaping_model(params)
    a_m = solve(model.P, model.A @ model.P, assume_a="pos").T if reverse else model.A
    q_c = model.B @ model.B.T
    phi, q_d = discretize(a_m, q_c, dt_s, p_m=model.P)
    return DiscreteModel(
        phi=np.ascontiguousarray(phi),
        chol_q=np.ascontiguousarray(cholesky(q_d, lower=True)),
        c=np.ascontiguousarray(model.C),
        chol_p=np.ascontiguousarray(cholesky(model.P, lower=True)),
        dt_s=dt_s,
    )


@njit(cache=True)
def _markov_output(x0, phi, chol_q, c, e, g_out):
    """g_out[k] = c x_k for x_0 = x0, x_{k+1} = phi x_k + chol_q e[k]; len(g_out) = len(e) + 1."""
    n = x0.shape[0]
    x = x0.copy()
    x_next = np.empty(n)
    for k in range(g_out.shape[0]):
        if k > 0:
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += phi[i, j] * x[j] + chol_q[i, j] * e[k - 1, j]
                x_next[i] = acc
            x, x_next = x_next, x
        for r in range(c.shape[0]):
            acc = 0.0
            for j in range(n):
                acc += c[r, j] * x[j]
            g_out[k, r] = acc


def _run(model: DiscreteModel, x0: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    e = rng.standard_normal((n_samples - 1, N_STATES))
    g = np.empty((n_samples, 3))
    _markov_output(x0, model.phi, model.chol_q, model.c, e, g)
    return g


def check_seed(seed) -> int:
    """Seed as a non-negative int, or ValueError naming the bad value."""
    try:
        value = operator.index(seed)
    except TypeError:
        raise ValueError(f"turbulence seed must be a non-negative integer, got {seed!r}") from None
    if isinstance(seed, bool) or value < 0:
        raise ValueError(f"turbulence seed must be a non-negative integer, got {seed!r}")
    return value


def sample_count(duration_s: float, dt_s: float) -> int:
    """Samples on the grid t_k = k dt, k = 0 .. N-1, with t_{N-1} <= duration (to 1e-9 dt)."""
    dt_s = _check_dt(dt_s)
    duration_s = float(duration_s)
    if not math.isfinite(duration_s) or duration_s < 0.0:
        raise ValueError(f"turbulence duration_s must be finite and >= 0, got {duration_s!r}")
    return int(math.floor(duration_s / dt_s + 1e-9)) + 1


def reference_series(params: DrydenParams, n_samples: int, dt_s: float, seed: int):
    """Forward series and its initial state; the random stream is ``Generator(PCG64(seed))``.

    Draw order (part of the reproducibility contract): 5 normals for the stationary initial
    state, then (n_samples - 1, 5) normals row by row, so a shorter series is a bit-exact prefix
    of a longer one with the same seed.
    """
    model = discrete_model(params, dt_s)
    rng = np.random.Generator(np.random.PCG64(check_seed(seed)))
    x0 = model.chol_p @ rng.standard_normal(N_STATES)
    return _run(model, x0, n_samples, rng), x0


def past_series(params: DrydenParams, x0: np.ndarray, n_samples: int, dt_s: float, seed: int):
    """Extension of a reference series into the past: rows at t = 0, -dt, ..., -(n_samples-1) dt.

    Uses the backward-time model from the state x0 at t = 0 and its own stream,
    ``PCG64(SeedSequence(seed, spawn_key=(0,)))``, independent of the forward one.
    """
    model = discrete_model(params, dt_s, reverse=True)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(check_seed(seed), spawn_key=(0,))))
    return _run(model, x0, n_samples, rng)


def generate(params: DrydenParams, duration_s: float, dt_s: float, seed: int):
    """Seeded Dryden gust series at one station.

    Parameters
    ----------
    params : DrydenParams
    duration_s : float
        Length of the series, s, >= 0.
    dt_s : float
        Sample interval, s, > 0.
    seed : int
        Non-negative seed of ``numpy.random.Generator(PCG64(seed))``.

    Returns
    -------
    t_s : (N,) ndarray
        Sample times k dt, s, N = floor(duration / dt) + 1.
    uvw_mps : (N, 3) ndarray
        Gust velocity (u, v, w), m/s, in tanker axes (see the package docstring), stationary from
        the first sample.
    """
    n_samples = sample_count(duration_s, dt_s)
    g, _ = reference_series(params, n_samples, dt_s, seed)
    return np.arange(n_samples) * float(dt_s), g
