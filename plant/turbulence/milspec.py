"""MIL-F-8785C turbulence intensities and scale lengths for the medium/high-altitude model.

Only the form valid above 2000 ft is implemented: there the turbulence is isotropic,
``sigma_u = sigma_v = sigma_w`` from the probability-of-exceedance curves (MIL-F-8785C Fig. 7)
and the scale lengths are constant. Below 2000 ft the specification switches to a boundary-layer
model driven by the wind speed at 20 ft, which this module does not provide: such altitudes raise
``ValueError``, as do altitudes above the figure's 80,000 ft.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FT_M = 0.3048  # exact, by definition of the international foot

MIN_ALTITUDE_FT = 2000.0
MAX_ALTITUDE_FT = 80000.0

# MIL-F-8785C Fig. 7 read at these altitudes (the same break points JSBSim tabulates). The rows
# at 7,500-35,000 ft are the table in docs/physics.md. The 1,750 ft point only serves interpolation
# between 2,000 and 3,750 ft.
_TABLE_ALTITUDE_FT = np.array(
    [1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0, 75000.0, 80000.0]
)
_TABLE_SIGMA_FTPS = {
    # name: (probability of exceedance, sigma in ft/s at _TABLE_ALTITUDE_FT)
    "light": (1e-2, (6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0)),
    "moderate": (1e-3, (9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0)),
    "severe": (1e-5, (17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1)),
}
INTENSITIES: tuple[str, ...] = tuple(_TABLE_SIGMA_FTPS)

# Above 2000 ft. MIL-HDBK-1797 halves L_v and L_w but writes its transverse spectra with 2 L_v,
# so at these altitudes both give the same spectra (see DrydenParams.L_spectral_m).
_SCALE_LENGTHS_FT = {
    "mil-f-8785c": (1750.0, 1750.0, 1750.0),
    "mil-hdbk-1797": (1750.0, 875.0, 875.0),
}
SCALE_LENGTH_SPECS: tuple[str, ...] = tuple(_SCALE_LENGTHS_FT)

# Shaping-filter normalisation, both driven by unit-intensity white noise (package docstring):
# "dryden" has the gains that give the spectra of eq. 22-24 (variance sigma^2); "paper_eq25" is the
# paper's printed filter (eq. 25-26), whose extra sqrt(1/pi) gives variance sigma^2 / pi.
_FILTER_GAINS = {"dryden": 1.0, "paper_eq25": 1.0 / math.sqrt(math.pi)}
FILTERS: tuple[str, ...] = tuple(_FILTER_GAINS)


def _check_choice(what: str, value: str, choices: tuple[str, ...]) -> str:
    key = value.strip().lower() if isinstance(value, str) else value
    if key not in choices:
        raise ValueError(f"unknown turbulence {what} {value!r}; expected one of {', '.join(choices)}")
    return key


def _check_positive(what: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{what} must be a finite positive number, got {value!r}")
    return value


def turbulence_intensity_mps(altitude_m: float, intensity: str) -> float:
    """RMS gust velocity sigma_u = sigma_v = sigma_w of MIL-F-8785C above 2000 ft.

    Parameters
    ----------
    altitude_m : float
        Altitude, m; must lie in [2000 ft, 80000 ft] = [609.6 m, 24384 m].
    intensity : {"light", "moderate", "severe"}
        Probability of exceedance 1e-2, 1e-3 and 1e-5.

    Returns
    -------
    float
        sigma, m/s, linearly interpolated in altitude between the table points.

    Raises
    ------
    ValueError
        For an unknown intensity name or an altitude outside the supported range.
    """
    key = _check_choice("intensity", intensity, INTENSITIES)
    altitude_m = float(altitude_m)
    altitude_ft = altitude_m / FT_M
    if not (MIN_ALTITUDE_FT <= altitude_ft <= MAX_ALTITUDE_FT):
        raise ValueError(
            f"turbulence altitude {altitude_m!r} m ({altitude_ft:.0f} ft) is outside the "
            f"MIL-F-8785C medium/high-altitude model range [{MIN_ALTITUDE_FT * FT_M:.1f} m, "
            f"{MAX_ALTITUDE_FT * FT_M:.1f} m] ([{MIN_ALTITUDE_FT:.0f} ft, {MAX_ALTITUDE_FT:.0f} ft]); "
            "the low-altitude model (needs the 20 ft wind speed) is not implemented"
        )
    sigma_ftps = np.interp(altitude_ft, _TABLE_ALTITUDE_FT, _TABLE_SIGMA_FTPS[key][1])
    return float(sigma_ftps) * FT_M


def _frozen_vector(values, what: str) -> np.ndarray:
    array = np.array(values, dtype=np.float64).reshape(-1)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(f"DrydenParams.{what} must be 3 finite numbers (u, v, w), got {values!r}")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class DrydenParams:
    """Parameters of the Dryden spectra for one flight condition.

    Attributes
    ----------
    sigma_mps : (3,) ndarray
        RMS gust velocities (sigma_u, sigma_v, sigma_w), m/s, >= 0.
    L_m : (3,) ndarray
        Scale lengths (L_u, L_v, L_w), m, > 0, as the chosen specification states them.
    V_mps : float
        True airspeed, m/s, > 0 (converts spatial to temporal frequency, omega = V Omega).
    spec : {"mil-f-8785c", "mil-hdbk-1797"}
        Which specification's spectra ``L_m`` belongs to.
    filter : {"dryden", "paper_eq25"}
        Shaping-filter normalisation: "dryden" gives a series with the spectra of eq. 22-24
        (variance sigma^2); "paper_eq25" is the paper's printed eq. 25-26 driven by the same
        unit-intensity noise, ``filter_gain`` = 1/sqrt(pi) times that series (variance sigma^2/pi).
        ``dryden_psd`` and ``dryden_autocovariance`` always give eq. 22-24 for ``sigma_mps``.
    """

    sigma_mps: np.ndarray
    L_m: np.ndarray
    V_mps: float
    spec: str = "mil-f-8785c"
    filter: str = "dryden"
    L_spectral_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        sigma = _frozen_vector(self.sigma_mps, "sigma_mps")
        if np.any(sigma < 0.0):
            raise ValueError(f"DrydenParams.sigma_mps must be >= 0, got {sigma.tolist()}")
        length = _frozen_vector(self.L_m, "L_m")
        if np.any(length <= 0.0):
            raise ValueError(f"DrydenParams.L_m must be > 0, got {length.tolist()}")
        spec = _check_choice("scale-length specification", self.spec, SCALE_LENGTH_SPECS)
        # MIL-HDBK-1797 writes the lateral/vertical spectra with 2 L_v, 2 L_w in the places where
        # MIL-F-8785C has L_v, L_w; the spectral formulas below use this single length.
        factor = np.array([1.0, 2.0, 2.0]) if spec == "mil-hdbk-1797" else np.ones(3)
        spectral = length * factor
        spectral.flags.writeable = False
        object.__setattr__(self, "sigma_mps", sigma)
        object.__setattr__(self, "L_m", length)
        object.__setattr__(self, "V_mps", _check_positive("DrydenParams.V_mps", self.V_mps))
        object.__setattr__(self, "spec", spec)
        object.__setattr__(self, "L_spectral_m", spectral)
        object.__setattr__(self, "filter", _check_choice("shaping filter", self.filter, FILTERS))

    @property
    def filter_gain(self) -> float:
        """Output gain of the shaping filter relative to "dryden" (1, or 1/sqrt(pi) for "paper_eq25")."""
        return _FILTER_GAINS[self.filter]

    @property
    def series_sigma_mps(self) -> np.ndarray:
        """RMS of the generated series, m/s: ``sigma_mps * filter_gain``."""
        return self.sigma_mps * self.filter_gain

    def __repr__(self) -> str:
        return (
            f"DrydenParams(sigma_mps={self.sigma_mps.tolist()}, L_m={self.L_m.tolist()}, "
            f"V_mps={self.V_mps}, spec={self.spec!r}, filter={self.filter!r})"
        )


def dryden_params(
    altitude_m: float,
    airspeed_mps: float,
    intensity: str,
    scale_lengths: str = "mil-f-8785c",
    filter: str = "dryden",
) -> DrydenParams:
    """Dryden parameters for a flight condition above 2000 ft.

    Parameters
    ----------
    altitude_m : float
        Altitude, m, in [609.6, 24384].
    airspeed_mps : float
        True airspeed, m/s, > 0.
    intensity : {"light", "moderate", "severe"}
    scale_lengths : {"mil-f-8785c", "mil-hdbk-1797"}
        MIL-F-8785C: L_u = L_v = L_w = 1750 ft. MIL-HDBK-1797: L_u = 2 L_v = 2 L_w = 1750 ft,
        with that handbook's transverse spectra (identical to MIL-F-8785C's at these altitudes).
    filter : {"dryden", "paper_eq25"}
        Shaping-filter normalisation (see :class:`DrydenParams`).

    Returns
    -------
    DrydenParams
    """
    sigma = turbulence_intensity_mps(altitude_m, intensity)
    spec = _check_choice("scale-length specification", scale_lengths, SCALE_LENGTH_SPECS)
    return DrydenParams(
        sigma_mps=np.full(3, sigma),
        L_m=np.array(_SCALE_LENGTHS_FT[spec]) * FT_M,
        V_mps=_check_positive("airspeed_mps", airspeed_mps),
        spec=spec,
        filter=filter,
    )
