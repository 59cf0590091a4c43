"""Synthetic aerodynamic model of the strake-fin pairs (stand-in for the paper's CFD database).

The paper (section 3.1-3.2) tabulates CFD fin increments against alpha, beta and the relative
shaft angle but publishes neither the data nor how two shaft angles become forces. This module is
the coherent model the project uses instead; it generates the shipped table
(``configs/aero/strake_fins.csv``, see :mod:`plant.fins.generate_table`).

Geometry and kinematics
-----------------------
Each fin pair k (forward ``f``, aft ``a``) is a mirror-symmetric pair of flat strake plates on a ring
that rotates about the drogue axis; the shaft angle ``delta_k`` is the ring's roll position. Plate
sizes follow the paper's Fig. 10 (one 245 mm assembly per side, cut into a forward fin of root chord
68 mm and span 68 mm and an aft fin of root chord 172 mm and span 66 mm; 4 mm thick). The text gives
no tip chords, so each plate is taken as rectangular, S_plate = c_root * b (only the profile drag
depends on that choice: the slender-wing normal force below depends on the span alone). The assembly
lies on the shell from x = -0.08 m to x = -0.325 m (body axes, from the CG, negative aft): the
forward fin starts at the assembly's leading edge, the aft fin ends at its trailing edge, and each
pair's centre of pressure sits at ``cp_chord_fraction`` of its chord (mid-chord by default):
x_f = -0.114 m, x_a = -0.239 m.

Each plate carries a built-in incidence i0 (twist/camber) so that the pair pushes even without
crossflow. The pair's normal force acts along (made perpendicular to the wind below)

    n(delta) = (0, -sin delta, -cos delta)        (body axes X fwd, Y stbd, Z down)

(delta = 0: up, i.e. lift; delta = 90 deg: to port) at (x_k, 0, 0). The crossflow angle seen by the
plates along n is the component of the air velocity relative to the body, per unit speed:

    e = (0, -sin beta, -sin alpha cos beta),   a_k = n . e = sin beta sin delta + sin alpha cos beta cos delta

so positive alpha (air coming from below) raises the upward force at delta = 0, and positive beta
(air from starboard) pushes a port-facing pair (delta = 90 deg) further to port.

Coefficients on the drogue reference (q S, S = 0.25 m^2, c = 0.61 m)
----------------------------------------------------------------------
Slender-wing theory for a plate attached to the body (half of a wing of span 2b, its image in the
body): AR = 2 b^2 / S_plate and CN_alpha = pi AR / 2 per rad on the plate area. With S_k the area of
the pair (2 plates),

    theta_k = i0 + a_k                                       plate angle to the flow, rad
    C_k     = CN_alpha_k (S_k / S) theta_k                   normal force
    CD_k    = cd_plate (S_k / S) + (S / S_k) C_k^2 / (pi AR) profile + induced drag (the induced
                                                             term is c_n^2 / (pi AR) on plate area)

(per plate N = q pi b^2 theta: the normal force depends on the span only; the induced term is the
slender-wing drag due to lift with full leading-edge suction, C_k theta_k / 2, so it depends on the
plate's angle to the flow alone and CD_k >= 0.) With the wind axes in body components
x_w = (ca cb, sb, sa cb), y_w = (-ca sb, cb, -sa sb), z_w = (-sa, 0, ca) (as in
:func:`plant.drogue.aero_loads`), the normal force acts perpendicular to the relative wind in the
plane of n and x_w, along n_perp = (n + a_k x_w) / sqrt(1 - a_k^2) (n . x_w = -a_k; n_perp = n at
alpha = beta = 0): resolving the body-fixed n itself would add C_k a_k to the drag and count the
crossflow part of the drag due to lift twice. The pair's body force is
F / (q S) = f = C_k n_perp - CD_k x_w, and the wind-axis force coefficients and body moments about
the CG are

    CD = CD_k
    CY = f . y_w = C_k (-sin delta cb + cos delta sa sb) / sqrt(1 - a_k^2)
    CL = -f . z_w = C_k cos delta ca / sqrt(1 - a_k^2)
    Cl = 0                                   (mirror-symmetric pair)
    Cm = -x_k f_z / c,   Cn = x_k f_y / c    (M = r x F, r = (x_k, 0, 0))

so for a pair aft of the CG an upward force pitches nose-down and a port force yaws nose-right.
The two pairs superpose (no mutual or body interference, no body carry-over; the forward pair's
wake on the aft pair is ignored).

Consequences (paper Figs. 11-15, forward ring at 0, aft ring at Delta = delta_a - delta_f, small
alpha, beta): CL = C_f + C_a cos Delta (max at 0/360, min at 180, symmetric); CY = -C_a sin Delta
(negative peak at 90, positive at 270); Cn = |x_a| C_a sin Delta / c (positive peak at 90);
Cm = -(|x_f| C_f + |x_a| C_a cos Delta) / c (maximum at 180). The crossflow terms make alpha the
dominant variable for CL/Cm and beta for CY/Cn; alpha raises CL and lowers Cm at every Delta.
At the sweeps' boundary cases (alpha or beta = 6 deg) the crossflow modulates the aft pair's force
by +-40 % around the ring (6 deg against i0 = 15 deg), which skews the curves and moves their
extrema by up to ~30 deg. The paper's secondary pitch-moment peaks near 25 and 335 deg are a CFD
effect this model lacks.

Model layers (all off by default; docs/parameters.md, the physics profile switches them on)
---------------------------------------------------------------------------------------------
The slender-wing normal force above is the first layer. Four more, each a parameter, change the
plate's lift coefficient c (on its own area, perpendicular to the wind; theta = i0 + a_k):

- ``vortex_lift``: Polhamus's leading-edge-suction analogy (NASA TN D-3767, 1966) extended to
  side edges by Lamar (NASA TN D-7921, 1974): c = K_p theta_p cos^2 theta sinc(theta) + K_v
  sin theta |sin theta| cos theta, K_p = pi AR / 2 the slender-wing slope, theta_p = theta (or
  the interference angle below), K_v (``vortex_kv``) the side-edge suction factor (pi in the
  slender limit AR -> 0). With no leading-edge suction left, the drag due to lift is
  c tan|theta| instead of the full-suction c^2 / (pi AR).
- ``body_interference``: slender-body wing-body interference (Pitts, Nielsen & Kaattari, NACA
  Report 1307, 1957) with the shell radius a at the pair and s = a + b. The potential term's
  angle becomes k_W(B) i0 + K_W(B) a_k on the panel, plus k_B(W) i0 + K_B(W) a_k carried over
  onto the body: in all K_W(B) = k_W(B) + k_B(W) times the incidence lift and K_W(B) + K_B(W) =
  (1 + a/s)^2 times the crossflow lift. See :func:`interference_factors`.
- ``cn_max``: stall cap on the plate's own lift, |c_panel| <= cn_max (low-aspect-ratio flat plates
  peak near C_N 1.2-1.4, Hoerner, Fluid-Dynamic Lift, ch. 17), on the local dynamic pressure; the
  carry-over onto the body is not capped.
- ``q_ratio_forward``, ``q_ratio_aft``: local over freestream dynamic pressure at the pair (the
  canopy slows the flow ahead of it), multiplying c last.

Control authority at the paper's condition (q = 9019 Pa, defaults): each pair is a force vector of
fixed magnitude q S C_k (68.6 N forward, 64.6 N aft at alpha = beta = 0) turned by its ring, so the
resultant lies between 4 N and 133 N. At the Delta = 90 deg trim with a vertical resultant
(delta_f = -43.3 deg, delta_a = 46.7 deg; 94.2 N up) the Jacobian of (side force, lift) w.r.t. the
two ring angles has orthogonal columns of 68.6 and 64.6 N/rad (condition number 1.06), but within
+-20 deg of trim the force can be moved by only 21.9 N in the weakest direction, and with unlimited
travel by at most 39 N upwards. See :func:`control_authority`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

FORWARD, AFT = 0, 1
FIN_NAMES = ("forward", "aft")


@dataclass(frozen=True)
class FinModelParams:
    """Parameters of the synthetic strake-fin model (defaults: paper Fig. 10 geometry).

    Attributes
    ----------
    incidence_deg : built-in incidence i0 of every plate (twist/camber), deg.
    s_ref_m2, c_ref_m : drogue reference area (m^2) and length (m) of the coefficients.
    forward_root_chord_m, forward_span_m : forward plate root chord and span, m.
    aft_root_chord_m, aft_span_m : aft plate root chord and span, m.
    assembly_leading_edge_x_m : body x of the assembly's leading edge from the CG, m (negative aft).
    assembly_length_m : axial length of one side's assembly, m (forward fin at its front, aft fin at
        its back, the gap between them the rest).
    cp_chord_fraction : centre of pressure of each pair, fraction of its chord from its leading edge.
    cd_plate : profile drag coefficient of one plate on its planform area (skin friction on both
        faces plus edge bluntness of the 4 mm plate: 2 x 0.0046 turbulent Cf at Re ~ 1e6 plus edges).
    """

    incidence_deg: float = 15.0
    s_ref_m2: float = 0.25
    c_ref_m: float = 0.61
    forward_root_chord_m: float = 0.068
    forward_span_m: float = 0.068
    aft_root_chord_m: float = 0.172
    aft_span_m: float = 0.066
    assembly_leading_edge_x_m: float = -0.08
    assembly_length_m: float = 0.245
    cp_chord_fraction: float = 0.5
    cd_plate: float = 0.012
    vortex_lift: bool = False
    vortex_kv: float = math.pi
    body_interference: bool = False
    body_radius_forward_m: float = 0.1
    body_radius_aft_m: float = 0.1
    q_ratio_forward: float = 1.0
    q_ratio_aft: float = 1.0
    cn_max: float | None = None

    def __post_init__(self):
        for name, value in asdict(self).items():
            if name in _BOOL_FIELDS:
                if not isinstance(value, bool):
                    raise ValueError(f"FinModelParams.{name}: expected true or false, got {value!r}")
                continue
            if name == "cn_max" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"FinModelParams.{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("vortex_kv", "body_radius_forward_m", "body_radius_aft_m"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"FinModelParams.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("q_ratio_forward", "q_ratio_aft", "cn_max"):
            if getattr(self, name) is not None and getattr(self, name) <= 0.0:
                raise ValueError(f"FinModelParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("s_ref_m2", "c_ref_m", "forward_root_chord_m", "forward_span_m",
                     "aft_root_chord_m", "aft_span_m", "assembly_length_m"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"FinModelParams.{name} must be > 0, got {getattr(self, name)}")
        if not -45.0 <= self.incidence_deg <= 45.0:
            raise ValueError(f"FinModelParams.incidence_deg must be in [-45, 45], got {self.incidence_deg}")
        if not 0.0 <= self.cp_chord_fraction <= 1.0:
            raise ValueError("FinModelParams.cp_chord_fraction must be in [0, 1], "
                             f"got {self.cp_chord_fraction}")
        if self.cd_plate < 0.0:
            raise ValueError(f"FinModelParams.cd_plate must be >= 0, got {self.cd_plate}")
        if self.forward_root_chord_m + self.aft_root_chord_m > self.assembly_length_m:
            raise ValueError(
                "FinModelParams: forward_root_chord_m + aft_root_chord_m "
                f"({self.forward_root_chord_m + self.aft_root_chord_m} m) exceeds assembly_length_m "
                f"({self.assembly_length_m} m)")

    def chord_m(self, fin: int) -> float:
        return self.forward_root_chord_m if fin == FORWARD else self.aft_root_chord_m

    def span_m(self, fin: int) -> float:
        return self.forward_span_m if fin == FORWARD else self.aft_span_m

    def plate_area_m2(self, fin: int) -> float:
        """Planform area of one plate (rectangular), m^2."""
        return self.chord_m(fin) * self.span_m(fin)

    def aspect_ratio(self, fin: int) -> float:
        """AR = 2 b^2 / S_plate of a plate on the body (its image doubles the span)."""
        return 2.0 * self.span_m(fin) ** 2 / self.plate_area_m2(fin)

    def cn_alpha_per_rad(self, fin: int) -> float:
        """Slender-wing normal-force slope pi AR / 2 on the plate area, per rad."""
        return 0.5 * math.pi * self.aspect_ratio(fin)

    def x_cp_m(self, fin: int) -> float:
        """Body x of the pair's centre of pressure from the CG, m (negative aft)."""
        frac = self.cp_chord_fraction
        if fin == FORWARD:
            return self.assembly_leading_edge_x_m - frac * self.forward_root_chord_m
        trailing = self.assembly_leading_edge_x_m - self.assembly_length_m
        return trailing + (1.0 - frac) * self.aft_root_chord_m

    @property
    def layered(self) -> bool:
        """True if any layer beyond the slender-wing normal force is on (module docstring)."""
        return (self.vortex_lift or self.body_interference or self.cn_max is not None
                or self.q_ratio_forward != 1.0 or self.q_ratio_aft != 1.0)

    def body_radius_m(self, fin: int) -> float:
        return self.body_radius_forward_m if fin == FORWARD else self.body_radius_aft_m

    def q_ratio(self, fin: int) -> float:
        return self.q_ratio_forward if fin == FORWARD else self.q_ratio_aft

    def normal_coefficient_at_zero_crossflow(self, fin: int) -> float:
        """C_k at alpha = beta = 0, on q S: CN_alpha (S_k / S) i0 for the slender wing alone,
        (S_k / S) times :func:`plate_lift_coefficient` at zero crossflow with the layers."""
        if not self.layered:
            return self.cn_alpha_per_rad(fin) * 2.0 * self.plate_area_m2(fin) / self.s_ref_m2 \
                * math.radians(self.incidence_deg)
        return 2.0 * self.plate_area_m2(fin) / self.s_ref_m2 * float(plate_lift_coefficient(self, fin, 0.0))


_BOOL_FIELDS = ("vortex_lift", "body_interference")


def interference_factors(radius_m: float, span_m: float) -> tuple[float, float, float, float]:
    """Slender-body wing-body interference factors (NACA Report 1307, eq. for K_W(B) and k_W(B)).

    Parameters
    ----------
    radius_m : body radius a at the panels, m (>= 0).
    span_m : exposed panel span b, m (> 0); the semispan from the axis is s = a + b.

    Returns
    -------
    (K_WB, k_WB, K_BW, k_BW) : the panels' lift in presence of the body over the lift of the two
        panels joined, with the body at angle of attack (K_W(B)) or the panels at incidence on a
        body at zero angle (k_W(B)), and the lift carried over onto the body in each case,
        K_B(W) = (1 + a/s)^2 - K_W(B), k_B(W) = K_W(B) - k_W(B) (slender-body identities).
        All 1, 1, 0, 0 at a = 0; K_W(B) -> 2, k_W(B) -> 1 as a/s -> 1.
    """
    s = radius_m + span_m
    r = radius_m / s
    if r <= 0.0:
        return 1.0, 1.0, 0.0, 0.0
    t = 1.0 / r - r
    K_WB = (2.0 / math.pi) * ((1.0 + r**4) * (0.5 * math.atan(0.5 * t) + 0.25 * math.pi)
                              - r**2 * (t + 2.0 * math.atan(r))) / (1.0 - r) ** 2
    lam = 1.0 / r  # s / a
    asn = math.asin((lam**2 - 1.0) / (lam**2 + 1.0))
    b_ = (lam**2 + 1.0) ** 2 / (lam**2 * (lam - 1.0) ** 2)
    c_ = (lam + 1.0) / (lam * (lam - 1.0))
    k_WB = (0.25 * math.pi**2 * (lam + 1.0) ** 2 / lam**2 + math.pi * b_ * asn - 2.0 * math.pi * c_
            + b_ * asn**2 - 4.0 * c_ * asn + 8.0 / (lam - 1.0) ** 2 * math.log((lam**2 + 1.0) / (2.0 * lam))) / math.pi**2
    return K_WB, k_WB, (1.0 + r) ** 2 - K_WB, K_WB - k_WB


def plate_lift_coefficient(params: FinModelParams, fin: int, crossflow) -> np.ndarray:
    """Lift coefficient of one plate on its own area and the freestream q, with the model layers.

    ``crossflow`` is a_k (broadcastable array); theta = i0 + a_k. Without layers: the slender-wing
    CN_alpha theta. With them (module docstring): the plate's own lift (Polhamus/Lamar form, the
    interference factors of the panel) capped at ``cn_max``, plus the lift carried over onto the
    body, times the local dynamic-pressure ratio.
    """
    a_k = np.asarray(crossflow, dtype=float)
    i0 = math.radians(params.incidence_deg)
    k_p = params.cn_alpha_per_rad(fin)
    theta = i0 + a_k
    if params.body_interference:  # panel part (k_W(B), K_W(B)) and carry-over onto the body
        K_WB, k_WB, K_BW, k_BW = interference_factors(params.body_radius_m(fin), params.span_m(fin))
    else:
        K_WB, k_WB, K_BW, k_BW = 1.0, 1.0, 0.0, 0.0
    shape = np.cos(theta) ** 2 * np.sinc(theta / math.pi) if params.vortex_lift else 1.0  # sin cos^2 / theta
    panel = k_p * (k_WB * i0 + K_WB * a_k) * shape
    if params.vortex_lift:
        s_t = np.sin(theta)
        panel = panel + params.vortex_kv * s_t * np.abs(s_t) * np.cos(theta)
    if params.cn_max is not None:  # the plate stalls, the lift it carries over onto the body does not
        panel = np.clip(panel, -params.cn_max, params.cn_max)
    c = panel
    if params.body_interference:
        c = panel + k_p * (k_BW * i0 + K_BW * a_k) * shape
    return c * params.q_ratio(fin)


def pair_coefficients(params: FinModelParams, fin: int, alpha_rad, beta_rad, delta_rad) -> np.ndarray:
    """Increments [CD, CL, CY, Cl, Cm, Cn] of one fin pair (module docstring equations).

    Parameters
    ----------
    params : model parameters.
    fin : FORWARD (0) or AFT (1).
    alpha_rad, beta_rad : angle of attack and sideslip, rad (broadcastable arrays).
    delta_rad : the pair's ring roll position, rad.

    Returns
    -------
    (..., 6) float64 array on the drogue reference area and length.
    """
    if fin not in (FORWARD, AFT):
        raise ValueError(f"fin must be FORWARD (0) or AFT (1), got {fin!r}")
    a_, b_, d_ = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha_rad, beta_rad, delta_rad)))
    sa, ca, sb, cb = np.sin(a_), np.cos(a_), np.sin(b_), np.cos(b_)
    sd, cd = np.sin(d_), np.cos(d_)
    area_ratio = 2.0 * params.plate_area_m2(fin) / params.s_ref_m2
    ar = params.aspect_ratio(fin)
    crossflow = sb * sd + sa * cb * cd
    if not params.layered:
        c_n = params.cn_alpha_per_rad(fin) * area_ratio * (math.radians(params.incidence_deg) + crossflow)
        c_d = params.cd_plate * area_ratio + c_n * c_n / (area_ratio * math.pi * ar)
    else:
        c_n = area_ratio * plate_lift_coefficient(params, fin, crossflow)
        if params.vortex_lift:  # no leading-edge suction: the force leans back by theta
            drag_due_to_lift = np.abs(c_n * np.tan(math.radians(params.incidence_deg) + crossflow))
        else:
            drag_due_to_lift = c_n * c_n / (area_ratio * math.pi * ar)
        c_d = params.cd_plate * area_ratio + drag_due_to_lift
    # normal force along n_perp = (n + a x_w) / sqrt(1 - a^2) (n . x_w = -a), drag along -x_w
    inv = 1.0 / np.sqrt(1.0 - crossflow * crossflow)
    ny = (-sd + crossflow * sb) * inv
    nz = (-cd + crossflow * sa * cb) * inv
    f_y = c_n * ny - c_d * sb
    f_z = c_n * nz - c_d * sa * cb
    x_k = params.x_cp_m(fin)
    out = np.empty(a_.shape + (6,))
    out[..., 0] = c_d
    out[..., 1] = c_n * cd * ca * inv
    out[..., 2] = c_n * (-sd * cb + cd * sa * sb) * inv
    out[..., 3] = 0.0
    out[..., 4] = -x_k * f_z / params.c_ref_m
    out[..., 5] = x_k * f_y / params.c_ref_m
    return out


def fin_coefficients_model(params: FinModelParams, alpha_rad, beta_rad, delta_f_rad,
                           delta_a_rad) -> np.ndarray:
    """Sum of both pairs' increments (..., 6) straight from the model (no table)."""
    return (pair_coefficients(params, FORWARD, alpha_rad, beta_rad, delta_f_rad)
            + pair_coefficients(params, AFT, alpha_rad, beta_rad, delta_a_rad))


def vertical_trim(params: FinModelParams, relative_rad: float) -> tuple[float, float]:
    """Ring angles (delta_f, delta_a), rad, with delta_a - delta_f = relative_rad whose resultant
    force at alpha = beta = 0 is purely upward (no side force)."""
    c_f = params.normal_coefficient_at_zero_crossflow(FORWARD)
    c_a = params.normal_coefficient_at_zero_crossflow(AFT)
    # CY = -(C_f sin df + C_a sin(df + D)) = 0, CL = C_f cos df + C_a cos(df + D) > 0
    delta_f = math.atan2(-c_a * math.sin(relative_rad), c_f + c_a * math.cos(relative_rad))
    return delta_f, delta_f + relative_rad


@dataclass(frozen=True)
class Authority:
    """Force authority of the rings around a trim at alpha = beta = 0.

    Forces are (side force, starboard positive; lift, up positive) = q S (CY, CL), N.

    Attributes
    ----------
    trim_force_n : (2,) resultant fin force at the trim, N.
    jacobian_n_per_rad : (2, 2) d(side, lift) / d(delta_f, delta_a), N/rad.
    condition_number : of the Jacobian (2-norm).
    min_support_n : over all directions u of the y-z plane, the smallest max of u . dF over the box
        |delta_k - trim_k| <= half_range, N (how far the force can be pushed in the weakest direction).
    min_radius_n : radius of the largest disc about the trim force inside the reachable set
        (distance to the image of the box boundary), N.
    """

    trim_force_n: np.ndarray
    jacobian_n_per_rad: np.ndarray
    condition_number: float
    min_support_n: float
    min_radius_n: float


def _side_lift_n(params, q_pa, delta_f, delta_a):
    c = fin_coefficients_model(params, 0.0, 0.0, delta_f, delta_a)
    qs = q_pa * params.s_ref_m2
    return np.stack([qs * c[..., 2], qs * c[..., 1]], axis=-1)


def control_authority(params: FinModelParams, q_pa: float, delta_f_rad: float, delta_a_rad: float,
                      half_range_rad: float, n_grid: int = 201, n_dir: int = 720) -> Authority:
    """Jacobian and reachable force change of (side force, lift) about a ring trim.

    The reachable set is sampled on an ``n_grid`` x ``n_grid`` grid of the box of ring angles and
    its support function evaluated in ``n_dir`` directions; the disc radius is the smallest distance
    from the trim force to the image of the box boundary (the map is one-to-one on the box when the
    Jacobian stays regular there, as it does for |Delta - 90 deg| + 2 half_range < 90 deg).
    """
    f0 = _side_lift_n(params, q_pa, delta_f_rad, delta_a_rad)
    h = 1e-6
    jac = np.empty((2, 2))
    jac[:, 0] = (_side_lift_n(params, q_pa, delta_f_rad + h, delta_a_rad)
                 - _side_lift_n(params, q_pa, delta_f_rad - h, delta_a_rad)) / (2 * h)
    jac[:, 1] = (_side_lift_n(params, q_pa, delta_f_rad, delta_a_rad + h)
                 - _side_lift_n(params, q_pa, delta_f_rad, delta_a_rad - h)) / (2 * h)
    s = np.linspace(-half_range_rad, half_range_rad, n_grid)
    sf, sa = np.meshgrid(s, s, indexing="ij")
    dF = _side_lift_n(params, q_pa, delta_f_rad + sf, delta_a_rad + sa) - f0
    phi = np.linspace(0.0, 2 * np.pi, n_dir, endpoint=False)
    u = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    support = (dF.reshape(-1, 2) @ u.T).max(axis=0)
    edge = np.concatenate([dF[0, :], dF[-1, :], dF[:, 0], dF[:, -1]])
    return Authority(
        trim_force_n=f0,
        jacobian_n_per_rad=jac,
        condition_number=float(np.linalg.cond(jac)),
        min_support_n=float(support.min()),
        min_radius_n=float(np.hypot(edge[:, 0], edge[:, 1]).min()),
    )
