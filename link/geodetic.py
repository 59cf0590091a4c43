"""Tanker axes to geodetic coordinates, for the tools that want latitude and longitude.

The bench works in tanker axes (X forward, Y right, Z down), which it reports as NED: the tanker
flies level, heading north (:mod:`link.messages`). Ground stations and log tools want WGS-84
latitude, longitude and altitude instead. The bench pins the tanker CG at a geodetic *origin* and
converts tanker-axes positions on the local tangent plane there (the tanker's own flight over
the ground is not added: the picture is the drogue's motion relative to the tanker).

Conversion (flat earth on the WGS-84 ellipsoid): with the meridian radius of curvature
``M = a (1 - e^2) / (1 - e^2 sin^2 lat0)^1.5`` and the prime-vertical radius
``N = a / sqrt(1 - e^2 sin^2 lat0)`` at the origin, and the point's altitude ``h = h0 - z``,

    lat = lat0 + x / (M + h),   lon = lon0 + y / ((N + h) cos((lat0 + lat) / 2)),   alt = h

(the parallel halfway up). Against the exact ellipsoidal answer, the horizontal error is the
parting of the lat/lon grid from the tangent plane, below ``d^2 tan(lat0) / (2 R)`` at a distance
``d`` (0.4 mm at 50 m and 47 deg), and the altitude ignores the curvature drop ``d^2 / (2 R)``
(0.2 mm at 50 m): far below the 1.1 cm step of MAVLink's degE7 latitude (``tests/test_gcs.py``
checks these bounds against an exact ECEF round trip).

Default origin (:data:`DEFAULT_LAT_DEG`, :data:`DEFAULT_LON_DEG`): PX4 SITL's default home
(47.397742 N, 8.545594 E, Zurich), so a ground station set up for SITL finds the vehicle where it
expects it; the altitude defaults to the scenario's flight altitude (``flight.altitude_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: WGS-84 semi-major axis, m, and flattening.
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)

DEFAULT_LAT_DEG = 47.397742
DEFAULT_LON_DEG = 8.545594


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where the tanker CG sits: WGS-84 latitude and longitude (deg) and altitude above MSL (m).

    The altitude is taken as height above the ellipsoid for the conversion (the geoid offset
    is the same at origin and drogue, so it changes nothing but the label).
    """

    lat_deg: float = DEFAULT_LAT_DEG
    lon_deg: float = DEFAULT_LON_DEG
    alt_m: float = 0.0

    def __post_init__(self):
        for name, lo, hi in (("lat_deg", -89.0, 89.0), ("lon_deg", -180.0, 180.0), ("alt_m", -1000.0, 50_000.0)):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"geodetic origin {name} = {v}: must be within [{lo:g}, {hi:g}]")
            object.__setattr__(self, name, v)

    @classmethod
    def parse(cls, text: str, default_alt_m: float = 0.0) -> GeodeticOrigin:
        """``"LAT,LON"`` or ``"LAT,LON,ALT_M"`` (degrees, metres); raises ValueError naming the text."""
        parts = [p.strip() for p in str(text).split(",")]
        try:
            if len(parts) not in (2, 3):
                raise ValueError("expected LAT,LON or LAT,LON,ALT_M")
            vals = [float(p) for p in parts]
        except ValueError as e:
            raise ValueError(f"geodetic origin {text!r}: {e}") from None
        return cls(vals[0], vals[1], vals[2] if len(vals) == 3 else default_alt_m)

    def as_list(self) -> list[float]:
        """``[lat_deg, lon_deg, alt_m]`` (what a run's ``run_info`` carries as ``geodetic_origin``)."""
        return [self.lat_deg, self.lon_deg, self.alt_m]

    @classmethod
    def from_list(cls, v) -> GeodeticOrigin:
        lat, lon, alt = (float(x) for x in v)
        return cls(lat, lon, alt)

    def radii_m(self) -> tuple[float, float]:
        """``(M, N)``: the meridian and prime-vertical radii of curvature at the origin, m."""
        s = math.sin(math.radians(self.lat_deg))
        w = 1.0 - _E2 * s * s
        return WGS84_A_M * (1.0 - _E2) / w ** 1.5, WGS84_A_M / math.sqrt(w)

    def to_geodetic(self, p_T) -> np.ndarray:
        """Tanker-axes positions (..., 3) m -> (..., 3) ``[lat_deg, lon_deg, alt_m]``."""
        p = np.asarray(p_T, dtype=np.float64)
        m, n = self.radii_m()
        alt = self.alt_m - p[..., 2]
        lat = self.lat_deg + np.degrees(p[..., 0] / (m + alt))
        lat_mid = np.radians(0.5 * (self.lat_deg + lat))
        out = np.empty(p.shape, dtype=np.float64)
        out[..., 0] = lat
        out[..., 1] = self.lon_deg + np.degrees(p[..., 1] / ((n + alt) * np.cos(lat_mid)))
        out[..., 2] = alt
        return out

    def to_mavlink(self, p_T) -> tuple[int, int, int]:
        """One tanker-axes position (3,) m -> MAVLink ``(lat degE7, lon degE7, alt mm)``, rounded."""
        lat, lon, alt = self.to_geodetic(p_T).tolist()
        return round(lat * 1e7), round(lon * 1e7), round(alt * 1e3)

