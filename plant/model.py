"""The hose-drogue model's parameters and state layout, as numba-passable tuples.

State vector ``y`` (float64, length 6n+7): node positions P_1..P_n (3n, m, tanker axes), node
velocities V_1..V_n (3n, m/s), drogue attitude quaternion q_TB (4), drogue body rates w_B (3,
rad/s). Node 0 (the tow point) is fixed and not part of the state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from .drogue import N_COEF
from .hose import lumped_masses, second_moment_of_area


class HoseDrogueModel(NamedTuple):
    """Parameters of the right-hand side (all SI). Build with :func:`build_model`."""

    n: int                      # links
    p0_T: np.ndarray            # (3,) tow point, m
    rest_length: np.ndarray     # (n,) link lengths, m
    m_inv: np.ndarray           # (n+1,) inverse node masses, 1/kg, [0] = 0 (fixed tow point)
    m_node: np.ndarray          # (n+1,) node masses, kg, [0] = 0
    d_outer: float              # m
    ei: float                   # N m^2
    rho: float                  # air density, kg/m^3
    nu: float                   # kinematic viscosity, m^2/s
    g: float                    # gravity, m/s^2, along +Z
    cd_fixed: float             # < 0: Reynolds table
    cf_fixed: float             # < 0: Reynolds table
    drag_on: bool
    bend_on: bool
    bg_omega: float             # rad/s
    bg_zeta: float
    aero_model: int             # drogue.AERO_*
    cds: float                  # m^2
    s_ref: float                # m^2
    c_ref: float                # m
    coef: np.ndarray            # (8,) per rad
    inertia: np.ndarray         # (3,) kg m^2


class Work(NamedTuple):
    """Scratch and diagnostic arrays of one model evaluation (written by the RHS)."""

    P: np.ndarray      # (n+1, 3) node positions incl. tow point
    V: np.ndarray      # (n+1, 3)
    W: np.ndarray      # (n+1, 3) air velocity at the nodes
    r: np.ndarray      # (n, 3)
    length: np.ndarray  # (n,)
    nhat: np.ndarray   # (n, 3)
    D: np.ndarray      # (n, 3) link drag
    F: np.ndarray      # (n+1, 3) external node forces
    A: np.ndarray      # (n+1, 3) node accelerations
    tension: np.ndarray  # (n,)
    sub: np.ndarray
    diag: np.ndarray
    sup: np.ndarray
    rhs: np.ndarray
    C_TB: np.ndarray   # (3, 3)
    F_aero_T: np.ndarray  # (3,) drogue aero force
    M_aero_B: np.ndarray  # (3,) drogue aero moment
    alpha_beta: np.ndarray  # (2,) rad
    v_rel_T: np.ndarray  # (3,) air relative to drogue
    hints: np.ndarray  # (2, n+1) int64, warm-start cells of the wake and bow-wave lookups
    out_of_mesh: np.ndarray  # (1,) int64, lookups that fell outside a mesh (cumulative)


def state_size(n: int) -> int:
    """Length of the state vector for ``n`` links: 6n + 7."""
    return 6 * n + 7


# Where each part of the state vector lives (n links): the first index of each block, callable from
# Python and from compiled kernels (numba compiles them into the caller). Node i (1..n) has its
# position at y[3 (i - 1) + k] and its velocity at y[velocity_offset(n) + 3 (i - 1) + k], k = x, y, z.

@register_jitable
def velocity_offset(n: int) -> int:
    """First index of the node velocities V_1..V_n (3n, m/s, tanker axes): 3n."""
    return 3 * n


@register_jitable
def quaternion_offset(n: int) -> int:
    """First index of the drogue's attitude quaternion q_TB (4): 6n."""
    return 6 * n


@register_jitable
def rate_offset(n: int) -> int:
    """First index of the drogue's body rates w_B (3, rad/s; p, q, r): 6n + 4."""
    return 6 * n + 4


@register_jitable
def drogue_offset(n: int) -> int:
    """First index of the drogue's (node n's) position (3, m, tanker axes): 3n - 3; its velocity
    starts at ``velocity_offset(n) + drogue_offset(n)``."""
    return 3 * n - 3


class StateLayout(NamedTuple):
    """Slices of the state vector y for ``n`` links (the offsets above, as slices)."""

    n: int

    @property
    def size(self) -> int:
        return state_size(self.n)

    @property
    def positions(self) -> slice:
        """P_1..P_n, (3n,) m, tanker axes."""
        return slice(0, velocity_offset(self.n))

    @property
    def velocities(self) -> slice:
        """V_1..V_n, (3n,) m/s, tanker axes."""
        return slice(velocity_offset(self.n), quaternion_offset(self.n))

    @property
    def hose(self) -> slice:
        """Positions and velocities together, (6n,)."""
        return slice(0, quaternion_offset(self.n))

    @property
    def quaternion(self) -> slice:
        """q_TB, (4,)."""
        return slice(quaternion_offset(self.n), rate_offset(self.n))

    @property
    def body_rates(self) -> slice:
        """w_B = (p, q, r), (3,) rad/s."""
        return slice(rate_offset(self.n), state_size(self.n))

    @property
    def drogue_position(self) -> slice:
        """P_n, (3,) m, tanker axes."""
        return slice(drogue_offset(self.n), velocity_offset(self.n))

    @property
    def drogue_velocity(self) -> slice:
        """V_n, (3,) m/s, tanker axes."""
        return slice(velocity_offset(self.n) + drogue_offset(self.n), quaternion_offset(self.n))


def make_work(n: int) -> Work:
    z = np.zeros
    return Work(
        P=z((n + 1, 3)), V=z((n + 1, 3)), W=z((n + 1, 3)), r=z((n, 3)), length=z(n), nhat=z((n, 3)),
        D=z((n, 3)), F=z((n + 1, 3)), A=z((n + 1, 3)), tension=z(n), sub=z(n), diag=z(n), sup=z(n),
        rhs=z(n), C_TB=z((3, 3)), F_aero_T=z(3), M_aero_B=z(3), alpha_beta=z(2), v_rel_T=z(3),
        hints=np.full((2, n + 1), -1, dtype=np.int64), out_of_mesh=np.zeros(1, dtype=np.int64),
    )


def build_model(
    *,
    segments: int,
    length_m: float,
    linear_density_kg_per_m: float,
    outer_diameter_m: float,
    inner_diameter_m: float,
    youngs_modulus_pa: float,
    drogue_mass_kg: float,
    tow_point_T_m,
    density_kg_m3: float,
    kinematic_viscosity_m2_s: float,
    gravity_mps2: float = 9.80665,
    cd_normal: float | None = None,
    cf_tangential: float | None = None,
    drag: bool = True,
    bending: bool = True,
    baumgarte_omega_rad_s: float = 40.0,
    baumgarte_zeta: float = 1.0,
    aero_model: int = 1,
    drag_area_m2: float = 0.0,
    reference_area_m2: float = 0.25,
    reference_length_m: float = 0.61,
    coefficients_per_rad=None,
    inertia_kg_m2=(0.5, 2.0, 2.0),
) -> HoseDrogueModel:
    """Assemble a :class:`HoseDrogueModel` from physical parameters (SI), equal links."""
    n = int(segments)
    if n < 2:
        raise ValueError(f"segments={n}: need at least 2 links")
    rest = np.full(n, length_m / n)
    m = lumped_masses(rest, linear_density_kg_per_m, drogue_mass_kg)
    m_node = np.concatenate(([0.0], m))
    m_inv = np.concatenate(([0.0], 1.0 / m))
    coef = np.zeros(N_COEF) if coefficients_per_rad is None else np.asarray(coefficients_per_rad, float)
    if coef.shape != (N_COEF,):
        raise ValueError(f"coefficients_per_rad must have {N_COEF} entries, got {coef.shape}")
    return HoseDrogueModel(
        n=n,
        p0_T=np.asarray(tow_point_T_m, dtype=float).reshape(3).copy(),
        rest_length=rest,
        m_inv=m_inv,
        m_node=m_node,
        d_outer=float(outer_diameter_m),
        ei=float(youngs_modulus_pa * second_moment_of_area(outer_diameter_m, inner_diameter_m)),
        rho=float(density_kg_m3),
        nu=float(kinematic_viscosity_m2_s),
        g=float(gravity_mps2),
        cd_fixed=-1.0 if cd_normal is None else float(cd_normal),
        cf_fixed=-1.0 if cf_tangential is None else float(cf_tangential),
        drag_on=bool(drag),
        bend_on=bool(bending),
        bg_omega=float(baumgarte_omega_rad_s),
        bg_zeta=float(baumgarte_zeta),
        aero_model=int(aero_model),
        cds=float(drag_area_m2),
        s_ref=float(reference_area_m2),
        c_ref=float(reference_length_m),
        coef=coef,
        inertia=np.asarray(inertia_kg_m2, dtype=float).reshape(3).copy(),
    )


def pack_state(P_T: np.ndarray, V_T: np.ndarray, q_TB: np.ndarray, w_B: np.ndarray) -> np.ndarray:
    """State vector from node positions/velocities (n, 3) of nodes 1..n, q_TB (4,), w_B (3,)."""
    return np.concatenate([np.ravel(P_T), np.ravel(V_T), np.ravel(q_TB), np.ravel(w_B)]).astype(float)


def unpack_state(y: np.ndarray, n: int):
    """Views (P (n,3), V (n,3), q_TB (4,), w_B (3,)) into a state vector."""
    s = StateLayout(n)
    return y[s.positions].reshape(n, 3), y[s.velocities].reshape(n, 3), y[s.quaternion], y[s.body_rates]
