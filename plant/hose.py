"""Hose terms: link geometry, Hoerner drag, bending restoring forces and the link-tension solve.

Every function is a pure numba kernel over plain arrays: nodes 0..n in rows of ``(n+1, 3)`` arrays
(node 0 the tow point), links 1..n in rows 0..n-1 of ``(n, 3)`` arrays (link i joins nodes i-1 and
i). Vectors are in tanker axes (X forward, Y right, Z down), SI units.

The right-hand side calls these kernels about 30,000 times per simulated second, so they are
written for speed as well: loops the compiler can vectorize are kept free of branches and libm
calls, divisions and square roots (the slowest arithmetic) are not repeated, and every loop that
waits on its previous iteration does as little as possible per step.
"""

from __future__ import annotations

import math

import numpy as np
from .jit import inline_kernel

# Hoerner-type coefficients as tabulated by RflySimAAR (docs/physics.md), with nu = mu / rho.


@inline_kernel
def pressure_drag_coefficient(re_d):
    """Normal (pressure) drag coefficient of a circular cylinder, C_d(Re_d), dimensionless.

    Notes
    -----
    Piecewise power laws: 10 Re^-0.801 (Re < 1), 10 Re^-0.4083 (< 180), 1.2 (< 4e5),
    0.002128 Re^0.3522 (< 4e6), 0.45 above.
    """
    if re_d < 1e-2:
        re_d = 1e-2
    if re_d < 1.0:
        return 10.0 * re_d ** -0.801
    if re_d < 180.0:
        return 10.0 * re_d ** -0.4083
    if re_d < 4e5:
        return 1.2
    if re_d < 4e6:
        return 0.002128 * re_d ** 0.3522
    return 0.45


# Skin-friction law: C_f = k Re^a, laminar below Re 1e4, turbulent up to 1e10, constant above.
_CF_K_LAMINAR, _CF_A_LAMINAR = 4.6409, -0.6667
_CF_K_TURBULENT, _CF_A_TURBULENT = 0.0464, -0.1667
# 2^(a e) for both exponents a and binary exponents e = 0..63 (libm pow of exact powers of two).
_POW2_TIMES_A = np.array([[(2.0**e) ** a for e in range(64)] for a in (_CF_A_LAMINAR, _CF_A_TURBULENT)])
_SQRT2 = math.sqrt(2.0)
# ln m = 2 atanh(s) = 2 sum s^(2k+1) / (2k+1), s = (m - 1) / (m + 1), |s| <= 0.172: the terms up
# to k = 10 leave 7e-19 relative. exp(t) = sum t^k / k!, |t| <= 0.24: terms up to k = 13 leave 1e-20.
_INV_ODD = tuple(1.0 / (2 * k + 1) for k in range(11))
_INV_FACTORIAL = tuple(1.0 / math.factorial(k) for k in range(14))


@inline_kernel
def friction_coefficient(re_f):
    """Skin-friction coefficient C_f(Re_f), dimensionless.

    Notes
    -----
    4.6409 Re^-0.6667 below 1e4, 0.0464 Re^-0.1667 up to 1e10, 0.001 above (Re clamped at 1).

    The power is evaluated without a libm call and without branches, so that a loop over the links
    vectorizes (a scalar ``pow`` per link was the largest single cost of the right-hand side):
    with Re = 2^e m, m in [1/sqrt(2), sqrt(2)], Re^a = 2^(a e) m^a, where 2^(a e) comes from a
    table and m^a = exp(2 a atanh((m - 1) / (m + 1))) from the series above. Scaling by powers of
    two is exact: the result is within 3 ulp (5e-16 relative) of ``k * Re ** a``.
    """
    laminar = re_f < 1e4
    x = min(max(re_f, 1.0), 1e10)
    # binary exponent by exact halvings (numba has no float bit casts)
    e = 0
    for step in (32, 16, 8, 4, 2, 1):
        big = x >= 2.0**step
        x = x * 2.0**-step if big else x
        e = e + step if big else e
    big = x > _SQRT2
    x = x * 0.5 if big else x
    e = e + 1 if big else e
    s = (x - 1.0) / (x + 1.0)
    s2 = s * s
    p = _INV_ODD[10]
    for k in range(9, -1, -1):
        p = _INV_ODD[k] + s2 * p
    a = _CF_A_LAMINAR if laminar else _CF_A_TURBULENT
    t = a * 2.0 * s * p  # a ln m
    q = _INV_FACTORIAL[13]
    for k in range(12, -1, -1):
        q = _INV_FACTORIAL[k] + t * q
    k_cf = _CF_K_LAMINAR if laminar else _CF_K_TURBULENT
    cf = k_cf * _POW2_TIMES_A[0 if laminar else 1, e] * q
    return 0.001 if re_f >= 1e10 else cf


@inline_kernel
def friction_reynolds(vn, vmag, d, nu):
    """Re_f = pi (d / 2) |v| / (nu sin(alpha)), sin(alpha) = |v_n| / |v| kept above 1e-3; v in m/s."""
    sin_a = vn / vmag if vmag > 0.0 else 1.0
    if sin_a < 1e-3:
        sin_a = 1e-3
    return math.pi * 0.5 * d * vmag / (nu * sin_a)


@inline_kernel
def drag_factors(vn, vdotn, length, d, rho, cd, cf):
    """(k_n, k_t) of one link's drag D = k_n v_n + k_t n, with |v_n| = vn (m/s), v.n = vdotn.

    k_n = 1/2 rho C_d d l |v_n| and k_t = 1/2 rho C_f pi d l |v.n| (v.n), both in kg/s and N.
    """
    kn = 0.5 * rho * cd * d * length * vn
    kt = 0.5 * rho * cf * math.pi * d * length * abs(vdotn) * vdotn
    return kn, kt


@inline_kernel
def link_drag(V, W, length, nhat, d, rho, nu, cd_fixed, cf_fixed, D):
    """Hoerner pressure and skin-friction drag on every link, N.

    Parameters
    ----------
    V : (n+1, 3) node velocities, m/s. W : (n+1, 3) air velocity at the nodes, m/s.
    length : (n,) link lengths, m. nhat : (n, 3) link unit vectors.
    d : outer diameter, m. rho : air density, kg/m^3. nu : kinematic viscosity, m^2/s.
    cd_fixed, cf_fixed : coefficients; a negative value selects the Reynolds-number tables
        (not NaN: fastmath assumes finite values).
    D : (n, 3) output, drag force on each link.

    Notes
    -----
    With v the air velocity relative to the link (mean of its end nodes) and v_t = (v.n) n,
    v_n = v - v_t: D = 1/2 rho C_f (pi d l) |v_t| v_t + 1/2 rho C_d (d l) |v_n| v_n.
    """
    for i in range(D.shape[0]):
        nx, ny, nz = nhat[i, 0], nhat[i, 1], nhat[i, 2]
        vx = 0.5 * (W[i, 0] + W[i + 1, 0] - V[i, 0] - V[i + 1, 0])
        vy = 0.5 * (W[i, 1] + W[i + 1, 1] - V[i, 1] - V[i + 1, 1])
        vz = 0.5 * (W[i, 2] + W[i + 1, 2] - V[i, 2] - V[i + 1, 2])
        vdotn = vx * nx + vy * ny + vz * nz
        qx = vx - vdotn * nx
        qy = vy - vdotn * ny
        qz = vz - vdotn * nz
        q2 = qx * qx + qy * qy + qz * qz
        vn = math.sqrt(q2)
        vmag = math.sqrt(q2 + vdotn * vdotn)
        cd = cd_fixed if cd_fixed >= 0.0 else pressure_drag_coefficient(vmag * d / nu)
        cf = cf_fixed if cf_fixed >= 0.0 else friction_coefficient(friction_reynolds(vn, vmag, d, nu))
        kn, kt = drag_factors(vn, vdotn, length[i], d, rho, cd, cf)
        D[i, 0] = kn * qx + kt * nx
        D[i, 1] = kn * qy + kt * ny
        D[i, 2] = kn * qz + kt * nz


@inline_kernel
def link_geometry_and_drag(P, V, W, drag_on, d, rho, nu, cd_fixed, cf_fixed, r, length, nhat, D, s1, s2, s3, s4):
    """Link vectors r_i = P_i - P_(i-1), lengths |r_i| and unit vectors n_i, and the drag of
    :func:`link_drag` (zero unless ``drag_on``), the same values.

    Parameters
    ----------
    P, V, W : (n+1, 3) node positions (m), velocities and air velocities (m/s).
    drag_on : bool. d, rho, nu, cd_fixed, cf_fixed : as in :func:`link_drag`.
    r, nhat, D : (n, 3) outputs; length : (n,) output, m. s1, s2, s3, s4 : (n,) scratch.

    Notes
    -----
    In stages, so that the square roots, divisions and the friction law, the slow part, run in
    loops over plain (n,) arrays, which vectorize; the (n, 3) rows are only gathered and
    scattered in loops of plain multiply-adds.
    """
    n = r.shape[0]
    for i in range(n):
        s = 0.0
        for k in range(3):
            r[i, k] = P[i + 1, k] - P[i, k]
            s += r[i, k] * r[i, k]
        length[i] = s
    inv_length = s1
    for i in range(n):
        length[i] = math.sqrt(length[i])
        inv_length[i] = 1.0 / length[i]
    for i in range(n):
        for k in range(3):
            nhat[i, k] = r[i, k] * inv_length[i]
    if not drag_on:
        D[:, :] = 0.0
        return
    # relative air velocity v: along the link v.n, across it v_n (into D)
    q2, vdotn = s2, s3
    for i in range(n):
        vx = 0.5 * (W[i, 0] + W[i + 1, 0] - V[i, 0] - V[i + 1, 0])
        vy = 0.5 * (W[i, 1] + W[i + 1, 1] - V[i, 1] - V[i + 1, 1])
        vz = 0.5 * (W[i, 2] + W[i + 1, 2] - V[i, 2] - V[i + 1, 2])
        vd = vx * nhat[i, 0] + vy * nhat[i, 1] + vz * nhat[i, 2]
        qx = vx - vd * nhat[i, 0]
        qy = vy - vd * nhat[i, 1]
        qz = vz - vd * nhat[i, 2]
        D[i, 0] = qx
        D[i, 1] = qy
        D[i, 2] = qz
        q2[i] = qx * qx + qy * qy + qz * qz
        vdotn[i] = vd
    cf, cd = s1, s4
    if cf_fixed >= 0.0:
        cf[:] = cf_fixed
    else:
        for i in range(n):
            vn = math.sqrt(q2[i])
            cf[i] = friction_coefficient(friction_reynolds(vn, math.sqrt(q2[i] + vdotn[i] * vdotn[i]), d, nu))
    if cd_fixed >= 0.0:
        cd[:] = cd_fixed
    else:
        for i in range(n):
            cd[i] = pressure_drag_coefficient(math.sqrt(q2[i] + vdotn[i] * vdotn[i]) * d / nu)
    kn, kt = s2, s3
    for i in range(n):
        kn[i], kt[i] = drag_factors(math.sqrt(q2[i]), vdotn[i], length[i], d, rho, cd[i], cf[i])
    for i in range(n):
        for k in range(3):
            D[i, k] = kn[i] * D[i, k] + kt[i] * nhat[i, k]


# Taylor coefficients of asin(s) / s = sum_k c_k s^(2k), c_k = (2k)! / (4^k (k!)^2 (2k + 1)).
_ASIN_C = (1.0, 1.0 / 6.0, 3.0 / 40.0, 5.0 / 112.0, 35.0 / 1152.0, 63.0 / 2816.0, 231.0 / 13312.0,
           143.0 / 10240.0, 6435.0 / 557056.0, 12155.0 / 1245184.0)
# Below this s^2 (s = 0.15, kinks under 0.30 rad) the series above is exact to 3e-19.
_ASIN_SERIES_MAX_S2 = 0.0225


@inline_kernel
def kink_angle_over_chord_series(s2):
    """:func:`kink_angle_over_chord` for s2 < _ASIN_SERIES_MAX_S2: a polynomial, no branch."""
    c = _ASIN_C
    return c[0] + s2 * (c[1] + s2 * (c[2] + s2 * (c[3] + s2 * (c[4] + s2 * (
        c[5] + s2 * (c[6] + s2 * (c[7] + s2 * (c[8] + s2 * c[9]))))))))


@inline_kernel
def kink_angle_over_chord(s2):
    """phi / |n_(i+1) - n_i| of a kink between unit vectors, from s2 = |n_(i+1) - n_i|^2 / 4.

    Notes
    -----
    The chord is 2 sin(phi / 2), so phi / chord = asin(s) / s with s = sin(phi / 2). This is the
    angle acos(n_i . n_(i+1)), but well conditioned at small kinks, and for the small kinks of a
    taut hose a polynomial instead of a libm call.
    """
    if s2 < _ASIN_SERIES_MAX_S2:
        return kink_angle_over_chord_series(s2)
    s = min(math.sqrt(s2), 1.0)
    return math.asin(s) / s


@inline_kernel
def kink_force(length, nhat, c8ei, i):
    """Bending force (N) at node i+1, from the kink between links i and i+1; returns (fx, fy, fz).

    Parameters
    ----------
    length : (n,) link lengths, m. nhat : (n, 3) link unit vectors. c8ei : 8 E I, N m^2.
    i : link index, 0 <= i < n - 1.

    Notes
    -----
    |F_e| = 8 E I / (l_i + l_(i+1))^2 * phi, phi the kink angle, along n_(i+1) - n_i: from the
    node towards the mid-point of its neighbours, i.e. towards straightening (paper eq. 10-13).
    """
    bx = nhat[i + 1, 0] - nhat[i, 0]
    by = nhat[i + 1, 1] - nhat[i, 1]
    bz = nhat[i + 1, 2] - nhat[i, 2]
    ll = length[i] + length[i + 1]
    mag = c8ei / (ll * ll) * kink_angle_over_chord(0.25 * (bx * bx + by * by + bz * bz))
    return mag * bx, mag * by, mag * bz


@inline_kernel
def bending_forces(length, nhat, ei, F):
    """Add the bending restoring forces (paper eq. 10-13) to the node forces ``F``.

    Parameters
    ----------
    length : (n,) link lengths, m. nhat : (n, 3) link unit vectors.
    ei : bending stiffness E I, N m^2.
    F : (n+1, 3) node forces, N, accumulated in place (row 0 is the tow point).

    Notes
    -----
    At interior node i the kink angle phi between links i and i+1 gives
    |F_e| = 8 E I / (l_i + l_(i+1))^2 * phi, along the bisector of the neighbour directions
    (towards straightening; :func:`kink_force`). Half of the reaction goes to each neighbour, so
    the three forces sum to zero and bending cannot push the hose as a whole (the paper leaves the
    reaction out).
    """
    n = nhat.shape[0]
    c8ei = 8.0 * ei
    # Node j takes -f_(j-1)/2 + f_j - f_(j+1)/2 from the kinks at j-1, j, j+1 (none at the tow
    # point nor at the hose end): gathered per node, the kink forces stay in registers.
    fpx = fpy = fpz = 0.0  # f_(j-1)
    fx = fy = fz = 0.0  # f_j
    for j in range(n + 1):
        gx = gy = gz = 0.0  # f_(j+1)
        if j + 1 < n:
            gx, gy, gz = kink_force(length, nhat, c8ei, j)
        F[j, 0] = F[j, 0] - 0.5 * fpx + fx - 0.5 * gx
        F[j, 1] = F[j, 1] - 0.5 * fpy + fy - 0.5 * gy
        F[j, 2] = F[j, 2] - 0.5 * fpz + fz - 0.5 * gz
        fpx, fpy, fpz = fx, fy, fz
        fx, fy, fz = gx, gy, gz


@inline_kernel
def node_forces(D, length, nhat, m_node, g, ei, bend_on, F_end, F, chord, kink):
    """External node forces: gravity, half of each adjacent link's drag, bending, an end load; N.

    Parameters
    ----------
    D : (n, 3) link drag, N. length : (n,) link lengths, m. nhat : (n, 3) link unit vectors.
    m_node : (n+1,) node masses, kg. g : gravity, m/s^2 (along +Z).
    ei : bending stiffness, N m^2. bend_on : bool.
    F_end : (3,) load on node n (the drogue), N. F : (n+1, 3) output, N.
    chord : (n, 3) scratch, kink : (n,) scratch.

    Notes
    -----
    F_j = m_j g e_Z + (D_(j-1) + D_j) / 2 + bending (as :func:`bending_forces`) + F_end [j = n],
    summed in that order. The bending magnitudes run in a loop of their own, which vectorizes.
    """
    n = D.shape[0]
    for j in range(n + 1):
        sx = 0.0
        sy = 0.0
        sz = m_node[j] * g
        if j > 0:
            sx += 0.5 * D[j - 1, 0]
            sy += 0.5 * D[j - 1, 1]
            sz += 0.5 * D[j - 1, 2]
        if j < n:
            sx += 0.5 * D[j, 0]
            sy += 0.5 * D[j, 1]
            sz += 0.5 * D[j, 2]
        F[j, 0] = sx
        F[j, 1] = sy
        F[j, 2] = sz
    if bend_on:
        # kink i, at node i+1: chord b_i = n_(i+1) - n_i, then |F_e| / |b_i| (kink_force)
        for i in range(n - 1):
            s = 0.0
            for k in range(3):
                chord[i, k] = nhat[i + 1, k] - nhat[i, k]
                s += chord[i, k] * chord[i, k]
            kink[i] = 0.25 * s
        c8ei = 8.0 * ei
        big = 0
        for i in range(n - 1):
            s2 = kink[i]
            big += s2 >= _ASIN_SERIES_MAX_S2
            ll = length[i] + length[i + 1]
            kink[i] = c8ei / (ll * ll) * kink_angle_over_chord_series(s2)
        if big > 0:
            for i in range(n - 1):
                s2 = 0.25 * (chord[i, 0] * chord[i, 0] + chord[i, 1] * chord[i, 1] + chord[i, 2] * chord[i, 2])
                if s2 >= _ASIN_SERIES_MAX_S2:
                    ll = length[i] + length[i + 1]
                    kink[i] = c8ei / (ll * ll) * kink_angle_over_chord(s2)
        # node j: -f_(j-1)/2 + f_j - f_(j+1)/2, with f_(i+1) = kink_i b_i
        for j in range(n + 1):
            for k in range(3):
                f = F[j, k]
                if j >= 2:
                    f -= 0.5 * (kink[j - 2] * chord[j - 2, k])
                if 1 <= j < n:
                    f += kink[j - 1] * chord[j - 1, k]
                if j < n - 1:
                    f -= 0.5 * (kink[j] * chord[j, k])
                F[j, k] = f
    for k in range(3):
        F[n, k] += F_end[k]


# Continuants stay far from overflow and underflow inside this range; outside it the solve falls back
# to the classical pivot recurrence.
_CONTINUANT_MAX = 2.0**600
_CONTINUANT_MIN = 2.0**-600


@inline_kernel
def solve_tensions(r, length, nhat, V, F, m_inv, rest_length, bg_omega, bg_zeta, sub, diag, sup, rhs, t):
    """Link tensions from the second derivative of the link constraints, O(n).

    Parameters
    ----------
    r : (n, 3) link vectors, m. length : (n,) |r_i|, m. nhat : (n, 3) unit vectors.
    V : (n+1, 3) node velocities (row 0 fixed, zero), m/s.
    F : (n+1, 3) external node forces, N (row 0 unused).
    m_inv : (n+1,) inverse node masses, 1/kg, with m_inv[0] = 0 (the fixed tow point).
    rest_length : (n,) constrained link lengths, m.
    bg_omega, bg_zeta : Baumgarte stabilization frequency (rad/s) and damping ratio.
    sub, diag, sup, rhs : (n,) scratch. t : (n,) output tensions, N (positive = taut).

    Notes
    -----
    With m_i a_i = F_i - t_i n_i + t_(i+1) n_(i+1) and the stabilized constraint
    g_i = (|r_i|^2 - l_i^2)/2, g'' + 2 zeta omega g' + omega^2 g = 0, link i gives
    -(1/m_i + 1/m_(i-1)) t_i + (n_i.n_(i+1))/m_i t_(i+1) + (n_i.n_(i-1))/m_(i-1) t_(i-1)
      = -(|r_i'|^2 + 2 zeta omega g_i' + omega^2 g_i)/|r_i| - n_i.(F_i/m_i - F_(i-1)/m_(i-1)).
    The symmetric tridiagonal system is solved by :func:`solve_symmetric_tridiagonal`.
    """
    n = r.shape[0]
    w2 = bg_omega * bg_omega
    c1 = 2.0 * bg_zeta * bg_omega
    for i in range(n):
        # link i joins nodes i (left) and i+1 (right) in (n+1)-row arrays
        dvx = V[i + 1, 0] - V[i, 0]
        dvy = V[i + 1, 1] - V[i, 1]
        dvz = V[i + 1, 2] - V[i, 2]
        rdot2 = dvx * dvx + dvy * dvy + dvz * dvz
        gdot = r[i, 0] * dvx + r[i, 1] * dvy + r[i, 2] * dvz
        g = 0.5 * (length[i] * length[i] - rest_length[i] * rest_length[i])
        mr = m_inv[i + 1]
        ml = m_inv[i]
        nF = 0.0
        for k in range(3):
            nF += nhat[i, k] * (F[i + 1, k] * mr - F[i, k] * ml)
        rhs[i] = -(rdot2 + c1 * gdot + w2 * g) / length[i] - nF
        diag[i] = -(mr + ml)
        sup[i] = 0.0
        if i + 1 < n:
            sup[i] = (nhat[i, 0] * nhat[i + 1, 0] + nhat[i, 1] * nhat[i + 1, 1] + nhat[i, 2] * nhat[i + 1, 2]) * mr
    solve_symmetric_tridiagonal(diag, sup, rhs, sub, t)


@inline_kernel
def solve_symmetric_tridiagonal(diag, off, b, work, x):
    """Solve T x = b for symmetric tridiagonal T with nonsingular leading minors (e.g. definite).

    Parameters
    ----------
    diag : (n,) T_ii, overwritten. off : (n,) T_(i,i+1) = T_(i+1,i) (off[n-1] unused),
        overwritten. b : (n,) right-hand side, overwritten. work : (n,) scratch. x : (n,) output.

    Notes
    -----
    Gaussian elimination without pivoting (the Thomas algorithm), with the pivots taken from the
    continuants (leading minors) theta_i = T_ii theta_(i-1) - T_(i-1,i)^2 theta_(i-2),
    theta_-1 = 1: pivot_i = theta_i / theta_(i-1). Each step of that recurrence waits on one
    multiply-add, where the classical pivot_i = T_ii - T_(i-1,i)^2 / pivot_(i-1) waits on a
    division; the divisions become independent of each other. With g_i = T_(i,i+1) / pivot_i:
    z_i = b_i - g_(i-1) z_(i-1), x_i = z_i / pivot_i - g_i x_(i+1).
    """
    n = diag.shape[0]
    th_prev = 1.0
    th = diag[0]
    work[0] = th
    lo = hi = abs(th)
    for i in range(1, n):
        th_next = diag[i] * th - off[i - 1] * off[i - 1] * th_prev
        th_prev = th
        th = th_next
        work[i] = th
        lo = min(lo, abs(th))
        hi = max(hi, abs(th))
    # inverse pivots (into diag)
    if _CONTINUANT_MIN < lo and hi < _CONTINUANT_MAX:
        diag[0] = 1.0 / work[0]
        for i in range(1, n):
            diag[i] = work[i - 1] / work[i]
    else:
        p = diag[0]
        diag[0] = 1.0 / p
        for i in range(1, n):
            p = diag[i] - off[i - 1] * off[i - 1] * diag[i - 1]
            diag[i] = 1.0 / p
    for i in range(n):
        off[i] *= diag[i]  # g_i
    for i in range(1, n):
        b[i] -= off[i - 1] * b[i - 1]  # z_i
    for i in range(n):
        b[i] *= diag[i]  # z_i / pivot_i
    x[n - 1] = b[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = b[i] - off[i] * x[i + 1]


@inline_kernel
def node_accelerations(F, t, nhat, m_inv, A):
    """Node accelerations a_i = (F_i - t_i n_i + t_(i+1) n_(i+1)) / m_i, m/s^2, rows 1..n of ``A``."""
    n = nhat.shape[0]
    for k in range(3):
        A[0, k] = 0.0
    for i in range(1, n + 1):
        for k in range(3):
            f = F[i, k] - t[i - 1] * nhat[i - 1, k]
            if i < n:
                f += t[i] * nhat[i, k]
            A[i, k] = f * m_inv[i]


def second_moment_of_area(d_outer_m: float, d_inner_m: float) -> float:
    """I = pi/64 (d_o^4 - d_i^4), m^4 (paper eq. 11)."""
    return math.pi / 64.0 * (d_outer_m**4 - d_inner_m**4)


def lumped_masses(link_lengths_m: np.ndarray, linear_density_kg_per_m: float, drogue_mass_kg: float) -> np.ndarray:
    """Node masses m_1..m_n (paper eq. 1), kg: half of each adjacent link, plus the drogue at node n."""
    half = 0.5 * linear_density_kg_per_m * np.asarray(link_lengths_m, dtype=float)
    m = half.copy()
    m[:-1] += half[1:]
    m[-1] += drogue_mass_kg
    return m
