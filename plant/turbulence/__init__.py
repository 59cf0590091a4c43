"""Dryden atmospheric turbulence per MIL-F-8785C (paper section 2.5), seeded and reproducible.

Pipeline: :func:`dryden_params` (intensity table, scale lengths) -> :func:`generate` (exactly
discretized shaping filters driven by white noise) -> :func:`make_gust_track` (a frozen field
convected past the hose) -> :func:`gust_at` / :func:`gust_batch` (numba kernels for the plant).

Conventions
-----------
PSD normalisation
    ``dryden_psd`` returns the paper's spectra (eq. 22-24), e.g.
    ``phi_u(omega) = 2 sigma_u^2 L_u / (pi V) / (1 + (L_u omega / V)^2)``. They are **one-sided
    over circular frequency** omega in [0, inf) rad/s: ``sigma^2 = integral_0^inf phi(omega)
    d omega``. The variance and PSD checks rely on this. Welch's one-sided estimate per hertz
    compares to ``2 pi phi(2 pi f)``.
White noise and filter gains
    The shaping filters are driven by unit-intensity white noise n(t), ``E[n(t) n(t + tau)] =
    delta(tau)`` (two-sided PSD 1 in the ``S(omega) = int R(tau) exp(-i omega tau) d tau``
    convention), i.e. the continuous system ``dx = A x dt + B dW`` with a standard Wiener process
    W. The output variance is then ``(1/pi) int_0^inf |H(i omega)|^2 d omega``, so the gains are
    those of docs/physics.md, ``H_u = sigma_u sqrt(2 V / L_u) / (s + V / L_u)``: the paper's
    eq. 25-26 (which carry sqrt(1/pi)) times sqrt(pi). The paper's form is the same filter fed
    with noise of one-sided PSD 1 per rad/s (``R = pi delta``); both give ``sigma^2``. Driven by
    the unit-intensity noise instead, the printed filter gives ``sigma^2 / pi``: that reading is
    ``filter="paper_eq25"`` (:class:`DrydenParams`), kept for comparison.
Axes and sign of the gust
    ``u, v, w`` are the Dryden longitudinal, lateral and vertical components, aligned with the
    tanker axes as MIL-F-8785C aligns them with the aircraft axes: u along +X_T (forward, against
    the freestream), v along +Y_T (right), w along +Z_T (down). The gust vector in tanker axes is
    therefore ``g_T = (u, v, w)``, to be **added** to the air velocity: the local air velocity is
    ``(-V + u, v, w)``, so positive u is a tail-wind gust that lowers the relative airspeed to
    V - u. Each component is a zero-mean Gaussian process, so this choice changes no statistic;
    it only fixes the meaning of the signed CSV columns and of ``gust_at``.
Variation along the hose (Taylor's frozen field)
    The reference-station series is carried aft with the freestream: a station at tanker X
    coordinate x sees at time t what reaches the reference station x_ref at ``t + (x - x_ref) /
    V``. Spanwise and vertical variation is neglected: the hose and drogue span a few metres
    laterally and vertically, far below the scale length (L ~ 533 m), so the two-point
    correlation across them is ``1 - O(d / L)``, above 0.99.
"""

from plant.turbulence.milspec import (
    FILTERS,
    INTENSITIES,
    SCALE_LENGTH_SPECS,
    DrydenParams,
    dryden_params,
    turbulence_intensity_mps,
)
from plant.turbulence.spectra import dryden_autocovariance, dryden_psd
from plant.turbulence.filters import (
    DiscreteModel,
    ShapingModel,
    discretize,
    discrete_model,
    generate,
    shaping_model,
)
from plant.turbulence.track import (
    GustTrack,
    gust_at,
    gust_batch,
    make_gust_track,
    no_turbulence_track,
)
from plant.turbulence.cli import main, write_turbulence_csv

__all__ = [
    "FILTERS",
    "INTENSITIES",
    "SCALE_LENGTH_SPECS",
    "DrydenParams",
    "dryden_params",
    "turbulence_intensity_mps",
    "dryden_psd",
    "dryden_autocovariance",
    "ShapingModel",
    "DiscreteModel",
    "shaping_model",
    "discretize",
    "discrete_model",
    "generate",
    "GustTrack",
    "make_gust_track",
    "no_turbulence_track",
    "gust_at",
    "gust_batch",
    "write_turbulence_csv",
    "main",
]
