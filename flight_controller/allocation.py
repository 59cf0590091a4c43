r"""Fin control allocation: the exact inverse of the two-ring force map, in float and in integers.

Each fin pair k pushes the drogue with a force of nearly fixed size F_k whose direction its ring
angle sets (:mod:`plant.fins.model`): in the drogue's (Y, Z) plane, normalized by the forward
pair's force,

.. math:: F(\delta_f, \delta_a) = v(\delta_f) + \rho\, v(\delta_a), \quad
          v(\delta) = (-\sin\delta, -\cos\delta), \quad \rho = F_a / F_f .

The LQR works on small deviations du of the ring angles from trim, where the force changes by
J du (J the Jacobian at trim). Read as a *force* request, T = F_0 + J du, its command can be
met exactly far beyond the linear range: the two rings then turn to whatever angles give the
resultant T. With the complex notation y + iz, F = -i e^{-i\delta_f}(1 + \rho e^{-i\Delta}),
\Delta = \delta_a - \delta_f, so

.. math:: \cos\Delta = \frac{|T|^2 - 1 - \rho^2}{2\rho}, \qquad
          \delta_f = -\arg(iT) + \arg(1 + \rho e^{-i\Delta}), \qquad \delta_a = \delta_f + \Delta,

with \Delta on the trim's side (its sign) and |\Delta| clamped to [relative_min, relative_max],
away from 0 and pi where the map loses rank. A request beyond the reachable ring of forces gets
the largest (or smallest) resultant in its direction. Near trim the allocation is the identity
to first order, so the linear design and its margins are unchanged; what changes is the large
signal: the ring travel is no longer clipped at the limit of the linearization (45 deg), and the
whole force disc is reachable.

The observer must see what the fins actually did: after the rate limiter, the applied angles
map back to the *equivalent* linear input du_eq = J^{-1} (F(u) - F_0), which is what the
model's B multiplies.

:class:`Allocation` is the float64 reference. :class:`FixedAllocation` holds the same constants
as integers and :func:`allocate_bam` / :func:`equivalent_bam` run the law's integer path:
forces in Q28, CORDIC for atan2 and sin/cos on binary angles (2^32 per turn), an integer square
root; no floating point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["Allocation", "FixedAllocation", "PolarAllocation", "allocate_bam", "allocate_polar_bam",
           "atan2_bam", "coordinated_step", "coordinated_step_bam", "equivalent_bam", "isqrt", "sincos_bam"]

FORCE_FRAC = 28  #: Q28 forces (normalized by the forward pair): |T| < 8 keeps squares in int64
UNIT_FRAC = 30  #: sin/cos results
_CORDIC_FRAC = 56  #: internal precision of the rotation iterations
_TURN = 1 << 32
_HALF = 1 << 31
_QUARTER = 1 << 30
_MASK = _TURN - 1
_ITER = 32
#: atan(2^-i) in binary angles
_ATAN_BAM = np.array([round(math.atan(2.0 ** -i) / (2.0 * math.pi) * _TURN) for i in range(_ITER)], dtype=np.int64)
#: 1 / prod sqrt(1 + 2^-2i): the rotation mode starts from this so that it ends on the unit circle
_CORDIC_K = math.prod(1.0 / math.sqrt(1.0 + 2.0 ** (-2 * i)) for i in range(_ITER))
_K_Q56 = round(_CORDIC_K * 2.0 ** _CORDIC_FRAC)

# layout of the integer constants array (FixedAllocation.constants)
_F0Y, _F0Z, _J, _JI, _RHO, _ONE_RHO2, _INV2RHO, _C_LO, _C_HI, _SIGN, _DU_MAX = 0, 1, 2, 6, 10, 11, 12, 13, 14, 15, 16
N_CONSTANTS = 17
_J_SHIFT = FORCE_FRAC + 32 - FORCE_FRAC  # J (Q28 force per turn) times du (2^-32 turn) -> Q28
_JI_FRAC = 30
_JI_SHIFT = _JI_FRAC + FORCE_FRAC - 32  # J^-1 (Q30 turn per force) times force (Q28) -> 2^-32 turn


def _v(d: float) -> np.ndarray:
    return np.array([-math.sin(d), -math.cos(d)])


def _dv(d: float) -> np.ndarray:
    return np.array([-math.cos(d), math.sin(d)])


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Allocation:
    """The allocation in float64 (reference).

    Parameters
    ----------
    force_ratio : float
        rho = F_aft / F_forward, in [0.1, 1.5].
    u_trim_rad : array (2,)
        Trim ring angles (forward, aft), rad.
    relative_min_rad, relative_max_rad : float
        Clamp of |delta_a - delta_f|, 0 < min < max < pi; the trim's relative angle lies inside.
    """

    force_ratio: float
    u_trim_rad: tuple[float, float]
    relative_min_rad: float
    relative_max_rad: float

    def __post_init__(self):
        rho, lo, hi = self.force_ratio, self.relative_min_rad, self.relative_max_rad
        if not (math.isfinite(rho) and 0.1 <= rho <= 1.5):
            raise ValueError(f"allocation.force_ratio = {rho!r}: must be in [0.1, 1.5]")
        if not (0.0 < lo < hi < math.pi):
            raise ValueError(f"allocation relative angles [{lo!r}, {hi!r}] rad: need 0 < min < max < pi")
        u = tuple(float(x) for x in self.u_trim_rad)
        object.__setattr__(self, "u_trim_rad", u)
        rel = abs(_wrap_pi(u[1] - u[0]))
        if not lo <= rel <= hi:
            raise ValueError(f"trim relative ring angle {math.degrees(rel):.2f} deg lies outside the "
                             f"allocation's [{math.degrees(lo):.2f}, {math.degrees(hi):.2f}] deg")
        # the trim's force, Jacobian and its inverse, once (the law uses them every tick)
        J = np.column_stack([_dv(u[0]), rho * _dv(u[1])])
        for name, value in (("_f0", _v(u[0]) + rho * _v(u[1])), ("_J", J), ("_Ji", np.linalg.inv(J))):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_sign", 1 if _wrap_pi(u[1] - u[0]) >= 0 else -1)

    @property
    def sign(self) -> int:
        """Side of the relative angle the trim is on (+1: aft ring ahead of the forward one)."""
        return self._sign

    @property
    def trim_force(self) -> np.ndarray:
        """F_0, (2,) normalized."""
        return self._f0

    @property
    def jacobian(self) -> np.ndarray:
        """J = dF/du at trim, (2, 2), normalized force per rad."""
        return self._J

    def force(self, u_rad) -> np.ndarray:
        """F(u), (2,): the resultant of both pairs in the drogue's (Y, Z) plane, normalized."""
        return _v(float(u_rad[0])) + self.force_ratio * _v(float(u_rad[1]))

    def allocate(self, du_rad) -> np.ndarray:
        """Ring angles in [0, 2 pi) (2,) that produce the force F_0 + J du (or its reachable nearest in direction)."""
        rho = self.force_ratio
        t = self.trim_force + self.jacobian @ np.asarray(du_rad, dtype=float)
        c = (t @ t - 1.0 - rho * rho) / (2.0 * rho)
        c = min(max(c, math.cos(self.relative_max_rad)), math.cos(self.relative_min_rad))
        s = self.sign * math.sqrt(1.0 - c * c)
        delta = math.atan2(s, c)
        d_f = math.atan2(-rho * s, 1.0 + rho * c) - math.atan2(t[0], -t[1])
        return np.mod(np.array([d_f, d_f + delta]), 2.0 * math.pi)

    def equivalent(self, u_rad) -> np.ndarray:
        """du_eq = J^-1 (F(u) - F_0), (2,) rad: the linear input the applied angles amount to."""
        return self._Ji @ (self.force(u_rad) - self._f0)


# ----------------------------------------------------------------------------- integer path


@numba.njit(cache=True)
def _round_shift(v, s):
    """``v * 2**-s`` rounded to nearest, ties away from zero (s >= 0)."""
    if s == 0:
        return v
    half = np.int64(1) << (s - 1)
    return (v + half) >> s if v >= 0 else -((half - v) >> s)


@numba.njit(cache=True)
def _limit(v, lo, hi):
    """``v`` limited to [lo, hi]."""
    if v < lo:
        return lo
    return hi if v > hi else v


@numba.njit(cache=True)
def isqrt(n):
    """floor(sqrt(n)) for an int64 n >= 0 (0 for n <= 0), by Newton's iteration on integers."""
    if n <= 0:
        return np.int64(0)
    bits = 0
    m = n
    while m > 0:
        m >>= 1
        bits += 1
    x = np.int64(1) << ((bits + 1) // 2)  # >= sqrt(n): the iteration then decreases to the floor
    while True:
        y = (x + n // x) >> 1
        if y >= x:
            return x
        x = y


@numba.njit(cache=True)
def atan2_bam(y, x):
    """atan2(y, x) as a binary angle in [0, 2^32) by CORDIC vectoring (0 at the origin).

    Inputs are int64 of any common scale with |x|, |y| < 2^61; they are normalized to
    2^56..2^57 first, so the result is good to a few LSB (2^-32 turn) whatever their size.
    """
    if x == 0 and y == 0:
        return np.int64(0)
    ax = x if x >= 0 else -x
    ay = y if y >= 0 else -y
    m = ax if ax > ay else ay
    while m < (np.int64(1) << 56):
        x <<= 1
        y <<= 1
        m <<= 1
    while m >= (np.int64(1) << 57):
        x >>= 1
        y >>= 1
        m >>= 1
    ang = np.int64(0)
    if x < 0:  # into the right half-plane, where the iteration converges
        x, y, ang = -x, -y, np.int64(_HALF)
    for i in range(_ITER):
        if y > 0:
            x, y, ang = x + (y >> i), y - (x >> i), ang + _ATAN_BAM[i]
        else:
            x, y, ang = x - (y >> i), y + (x >> i), ang - _ATAN_BAM[i]
    return ang & _MASK


@numba.njit(cache=True)
def sincos_bam(a):
    """(cos a, sin a) of a binary angle, both in Q30, by CORDIC rotation."""
    s = a & _MASK
    if s >= _HALF:
        s -= _TURN
    flip = False
    if s > _QUARTER:  # fold into [-90, 90] deg, where the iteration converges
        s -= _HALF
        flip = True
    elif s < -_QUARTER:
        s += _HALF
        flip = True
    x, y, z = np.int64(_K_Q56), np.int64(0), s
    for i in range(_ITER):
        if z >= 0:
            x, y, z = x - (y >> i), y + (x >> i), z - _ATAN_BAM[i]
        else:
            x, y, z = x + (y >> i), y - (x >> i), z + _ATAN_BAM[i]
    c = _round_shift(x, _CORDIC_FRAC - UNIT_FRAC)
    sn = _round_shift(y, _CORDIC_FRAC - UNIT_FRAC)
    if flip:
        c, sn = -c, -sn
    return c, sn


@numba.njit(cache=True)
def _request_bam(d0, d1, k):
    """The force request T = F_0 + J d of the command (d0, d1), limited to +-``k[16]`` first:
    (T_y, T_z, |T|^2), force format."""
    dmax = k[_DU_MAX]
    d0 = _limit(d0, -dmax, dmax)
    d1 = _limit(d1, -dmax, dmax)
    ty = k[_F0Y] + _round_shift(k[_J] * d0 + k[_J + 1] * d1, _J_SHIFT)
    tz = k[_F0Z] + _round_shift(k[_J + 2] * d0 + k[_J + 3] * d1, _J_SHIFT)
    return ty, tz, _round_shift(ty * ty + tz * tz, FORCE_FRAC)


@numba.njit(cache=True)
def _triangle_bam(r2, k, sign):
    """The two-ring triangle of a force of squared size ``r2``: the rings' difference delta (law
    of cosines, its sign ``sign``) and the forward ring's angle psi from the resultant (binary)."""
    c = _round_shift((r2 - k[_ONE_RHO2]) * k[_INV2RHO], FORCE_FRAC)
    c = _limit(c, k[_C_LO], k[_C_HI])
    s = isqrt((np.int64(1) << (2 * FORCE_FRAC)) - c * c)
    if sign < 0:
        s = -s
    delta = atan2_bam(s, c)
    psi = atan2_bam(-_round_shift(k[_RHO] * s, FORCE_FRAC),
                    (np.int64(1) << FORCE_FRAC) + _round_shift(k[_RHO] * c, FORCE_FRAC))
    return delta, psi


@numba.njit(cache=True)
def allocate_bam(d0, d1, k):
    """Ring angles (binary angles) for the linear command (d0, d1) in 2^-32 turn; ``k`` the
    :attr:`FixedAllocation.constants` (the command is first limited to +-``k[16]``)."""
    ty, tz, r2 = _request_bam(d0, d1, k)
    delta, psi = _triangle_bam(r2, k, k[_SIGN])
    phi = atan2_bam(ty, -tz)
    d_f = (psi - phi) & _MASK
    return d_f, (d_f + delta) & _MASK


@numba.njit(cache=True)
def equivalent_bam(u0, u1, k, lo, hi):
    """du_eq (2^-32 turn each, saturated to [lo, hi]) of the applied ring angles u0, u1 (binary)."""
    cf, sf = sincos_bam(u0)
    ca, sa = sincos_bam(u1)
    to_force = UNIT_FRAC - FORCE_FRAC
    ey = -_round_shift(sf, to_force) - _round_shift(k[_RHO] * sa, UNIT_FRAC) - k[_F0Y]
    ez = -_round_shift(cf, to_force) - _round_shift(k[_RHO] * ca, UNIT_FRAC) - k[_F0Z]
    du0 = _round_shift(k[_JI] * ey + k[_JI + 1] * ez, _JI_SHIFT)
    du1 = _round_shift(k[_JI + 2] * ey + k[_JI + 3] * ez, _JI_SHIFT)
    return _limit(du0, lo, hi), _limit(du1, lo, hi)


def _q(x: float, frac: int) -> int:
    return int(round(x * 2.0 ** frac))


@dataclass(frozen=True, eq=False)
class FixedAllocation:
    """The allocation's constants as integers (see :func:`allocate_bam` for their use).

    ``constants`` (int64, :data:`N_CONSTANTS`): F_0 (Q28, 2), J in Q28 force per turn (2x2,
    row-major), J^-1 in Q30 turn per force (2x2), rho (Q28), 1 + rho^2 (Q28), 1 / (2 rho) (Q28),
    the clamp of cos(Delta) (Q28, low and high), the trim's side (+-1), the command limit
    (2^-32 turn; 0 here, set by the law from its parameters).
    """

    source: Allocation | PolarAllocation
    constants: np.ndarray

    @property
    def polar(self) -> bool:
        """True for the polar allocation's constants (:func:`allocate_polar_bam`)."""
        return self.constants.shape[0] == N_POLAR_CONSTANTS

    @classmethod
    def from_float(cls, a: Allocation | PolarAllocation) -> FixedAllocation:
        if isinstance(a, PolarAllocation):
            return cls(a, polar_constants(a))
        rho = a.force_ratio
        J_turn = a.jacobian * (2.0 * math.pi)
        Ji_turn = a._Ji / (2.0 * math.pi)
        if np.max(np.abs(Ji_turn)) >= 2.0:
            raise ValueError(f"allocation: J^-1 entries up to {np.max(np.abs(Ji_turn)):.3g} turn per unit force do not "
                             f"fit Q1.30: the trim relative angle is too close to 0 or 180 deg")
        f0 = a.trim_force
        k = [_q(f0[0], FORCE_FRAC), _q(f0[1], FORCE_FRAC)]
        k += [_q(v, FORCE_FRAC) for v in J_turn.ravel()]
        k += [_q(v, _JI_FRAC) for v in Ji_turn.ravel()]
        k += [_q(rho, FORCE_FRAC), _q(1.0 + rho * rho, FORCE_FRAC), _q(1.0 / (2.0 * rho), FORCE_FRAC),
              _q(math.cos(a.relative_max_rad), FORCE_FRAC), _q(math.cos(a.relative_min_rad), FORCE_FRAC),
              a.sign, 0]
        return cls(a, np.array(k, dtype=np.int64))

    def with_limit(self, du_max_turn_raw: int, max_step_raw: int = 0) -> np.ndarray:
        """The constants with the command limit set (2^-32 turn), and for the polar allocation the
        slew step (binary angle per tick, line tracking's); checked against int64 overflow.

        Worst products: J times the limited command, and the squared request |T|^2, both with
        Python integers (exact); line tracking's step times its dead band.
        """
        k = self.constants.copy()
        k[_DU_MAX] = int(du_max_turn_raw)
        if self.polar:
            if not 0 <= int(max_step_raw) < 1 << 29:
                raise ValueError(f"allocation: slew step {max_step_raw!r} (binary angle) outside [0, 2^29)")
            k[_STEP] = int(max_step_raw)
        j_row = max(abs(int(k[_J])) + abs(int(k[_J + 1])), abs(int(k[_J + 2])) + abs(int(k[_J + 3])))
        t_max = max(abs(int(k[_F0Y])), abs(int(k[_F0Z]))) + ((j_row * int(du_max_turn_raw)) >> _J_SHIFT) + 1
        r2_max = (2 * t_max * t_max) >> FORCE_FRAC
        cos_product = (r2_max + int(k[_ONE_RHO2])) * int(k[_INV2RHO])
        if j_row * int(du_max_turn_raw) >= 1 << 63 or 2 * t_max * t_max >= 1 << 63 or cos_product >= 1 << 63:
            raise ValueError(f"allocation: a command limit of {du_max_turn_raw / 2**32 * 360:.1f} deg overflows "
                             f"the 64-bit force arithmetic")
        return k


# ----------------------------------------------------------------------------- polar allocation
#
# The force-unit design (``design.input = "force"``): the LQR's input *is* the fin force at the
# drogue, normalized by the forward pair's force, and the trim sits at the rings' opposition
# (Delta = pi, the resultant's smallest size 1 - rho), so the reachable disc is centred on the
# operating point. The law's deviation du is then a force (normalized; stored in the same
# binary-angle format as a ring deviation: one "rad" of du is one unit of force), J = I.
#
# Request T = F_0 + du. Its size sets the rings' difference (law of cosines), its direction their
# common angle; both signs of Delta give the same force and the one with the least ring travel
# from the applied angles is taken. Below ``hysteresis`` in size (a little above the pairs'
# difference 1 - rho, the hole no configuration reaches) the exact inverse would turn both rings
# by up to half a turn whenever sensor noise flips the request's direction; there the forward
# ring holds and the aft ring turns to the force closest to the request that it can add
# (w_a = rho (T - w_f) / |T - w_f|): exact for requests across the forward pair's axis, the
# common small-signal case at trim, off by at most about twice the hole along it. Saturation keeps the direction: |T| is clamped to [1 - rho, 1 + rho]
# by clamping cos(Delta) to [-1, 1]. The rings then slew together (:func:`coordinated_step_bam`):
# both move along the straight line to their targets, the faster one at the slew limit.

_HYST2 = N_CONSTANTS  #: slot of the hysteresis threshold, squared size in Q28
# line tracking's slots: the method (0 exact, 1 line), the slew step (binary angle per tick, set by
# the law), 1 - rho, |1 - rho|, (1 - rho)^2, 1 / (4 rho), 1 + rho, 1 / (1 + rho), the dead band,
# the largest sine of the half-difference and its square (all Q28)
(_METHOD, _STEP, _OMR, _OMR_ABS, _OMR2, _INV4RHO, _OPR, _INV_OPR, _DEAD, _SIN_MAX, _SIN2_MAX) = range(
    N_CONSTANTS + 1, N_CONSTANTS + 12)
N_POLAR_CONSTANTS = N_CONSTANTS + 12
POLAR_DU_MAX = 2.0  #: per-axis limit of a force request (normalized), beyond the disc's 1 + rho
POLAR_METHODS = ("exact", "line", "plan")
#: ``method = "plan"``: a miss across the rings' line beyond this many dead bands is planned
#: (a ratio of integers, which the integer path compares with)
_PLAN_BAND_NUM, _PLAN_BAND_DEN = 3, 2
PLAN_BAND_FACTOR = _PLAN_BAND_NUM / _PLAN_BAND_DEN
#: ``method = "plan"``: ticks each candidate's straight path is followed ahead
PLAN_HORIZON_TICKS = 10
#: ``method = "plan"``: each ring's rate of a candidate, in slew steps per tick (each of 3 x 3 pairs)
PLAN_RATES = (-1, 0, 1)
#: ``method = "plan"``: when the chosen path comes nearest at its first tick, the first step may be
#: cut to these quarters of itself (the nearest of the full step and these): a fast servo's whole
#: step would jump past the request
PLAN_STEP_QUARTERS = (1, 2, 3)
#: line tracking keeps the rings' half-difference inside +-(90 deg - 1.15 deg): the rings never quite
#: align, where the line's representation (c, e) would jump by half a turn
LINE_SIN_MAX = math.cos(0.02)


def _wrap_2pi(a: float) -> float:
    r = a % (2.0 * math.pi)
    return 0.0 if r >= 2.0 * math.pi else r  # a tiny negative angle rounds up to 2 pi


@dataclass(frozen=True)
class PolarAllocation:
    """The polar allocation in float64 (reference of :func:`allocate_polar_bam`).

    Parameters
    ----------
    force_ratio : float
        rho = F_aft / F_forward, in [0.1, 1.5], not 1 (the pairs must differ for a unique inverse
        at zero request; equal pairs are fine too, the inner hole is then a point).
    u_trim_rad : (2,) trim ring angles (forward, aft), rad; their difference should be near pi.
    hysteresis : float
        ``method = "exact"``: request size (normalized force) below which the applied force's
        direction is kept. ``method = "line"``: the dead band of the force across the rings' line
        (normalized) below which their common angle holds. In [0, 1].
    method : {"exact", "line", "plan"}
        ``"exact"``: the law of cosines' target, then the coordinated slew (:func:`coordinated_step`).
        ``"line"``: line tracking (:meth:`allocate` with the slew step): the rings' half-difference
        sets the force along their line at once, their common angle turns towards the exact
        solution only while the force across the line misses by more than ``hysteresis``.
        ``"plan"``: line tracking, except that a miss across the line beyond
        :data:`PLAN_BAND_FACTOR` dead bands takes one step of the ring-rate pair (each ring at
        -1, 0 or +1 slew step per tick) whose straight path comes nearest the request within
        :data:`PLAN_HORIZON_TICKS` ticks, cut to a quarter, half or three quarters where that
        comes nearer still and the path is nearest at its first tick (:meth:`_plan`).
    """

    force_ratio: float
    u_trim_rad: tuple[float, float]
    hysteresis: float
    method: str = "exact"

    def __post_init__(self):
        rho, h = self.force_ratio, self.hysteresis
        if not (math.isfinite(rho) and 0.1 <= rho <= 1.5):
            raise ValueError(f"allocation.force_ratio = {rho!r}: must be in [0.1, 1.5]")
        if not (math.isfinite(h) and 0.0 <= h <= 1.0):
            raise ValueError(f"allocation.hysteresis = {h!r}: must be in [0, 1] (normalized force)")
        if self.method not in POLAR_METHODS:
            raise ValueError(f"allocation.method = {self.method!r}: must be one of {list(POLAR_METHODS)}")
        if self.method != "exact" and not (h > 0.0 and abs(1.0 - rho) > 1e-3):
            raise ValueError(f"allocation: line tracking needs hysteresis > 0 and unequal pairs (rho = {rho!r}, "
                             f"hysteresis = {h!r})")
        u = tuple(float(x) for x in self.u_trim_rad)
        object.__setattr__(self, "u_trim_rad", u)
        f0 = _v(u[0]) + rho * _v(u[1])
        f0.setflags(write=False)
        object.__setattr__(self, "_f0", f0)

    kind = "polar"

    @property
    def trim_force(self) -> np.ndarray:
        """F_0, (2,) normalized."""
        return self._f0

    def force(self, u_rad) -> np.ndarray:
        """F(u), (2,): the resultant of both pairs in the drogue's (Y, Z) plane, normalized."""
        return _v(float(u_rad[0])) + self.force_ratio * _v(float(u_rad[1]))

    def allocate(self, du, u_now_rad, max_step_rad: float = math.inf) -> np.ndarray:
        """Ring angles in [0, 2 pi) (2,) for the force request F_0 + du (normalized), from the applied
        ``u_now_rad``. ``"exact"``: the target (the law slews to it). ``"line"``: the next angles,
        each within ``max_step_rad`` (rad per tick) of ``u_now_rad``."""
        rho = self.force_ratio
        t = self._f0 + np.clip(np.asarray(du, dtype=float), -POLAR_DU_MAX, POLAR_DU_MAX)
        if self.method != "exact":
            return self._track_line(t, u_now_rad, max_step_rad)
        r2 = float(t @ t)
        if r2 < self.hysteresis ** 2:
            # hold the forward ring, turn the aft one to the nearest force it can add
            e = t - _v(float(u_now_rad[0]))
            return np.array([_wrap_2pi(float(u_now_rad[0])), _wrap_2pi(math.atan2(-e[0], -e[1]))])
        phi = math.atan2(t[0], -t[1])
        c = min(max((r2 - 1.0 - rho * rho) / (2.0 * rho), -1.0), 1.0)
        s = math.sqrt(1.0 - c * c)
        delta = math.atan2(s, c)
        psi = math.atan2(-rho * s, 1.0 + rho * c)
        best, travel = None, None
        for sign in (1.0, -1.0):
            d_f = sign * psi - phi
            cand = np.array([_wrap_2pi(d_f), _wrap_2pi(d_f + sign * delta)])
            tr = float(np.max(np.abs((cand - np.asarray(u_now_rad) + math.pi) % (2 * math.pi) - math.pi)))
            if travel is None or tr < travel:
                best, travel = cand, tr
        return best

    def equivalent(self, u_rad) -> np.ndarray:
        """du_eq = F(u) - F_0, (2,) normalized: the force the applied angles make, less the trim's."""
        return self.force(u_rad) - self._f0

    def couple(self, u_rad) -> np.ndarray:
        """The aft pair's force less its trim value, rho (v(delta_a) - v(delta_a,0)), (2,) normalized.

        The law's model takes the resultant at the forward pair's station; the aft pair pushes
        ``x_a - x_f`` behind it, so its force also brings the couple of this vector over that arm
        (an input of its own in the model, ``Gains.B_couple``)."""
        return self.force_ratio * (_v(float(u_rad[1])) - _v(self.u_trim_rad[1]))

    def _track_line(self, t, u_now_rad, step: float) -> np.ndarray:
        """Line tracking, float reference of :func:`_allocate_line_bam` (see the section comment)."""
        rho, h = self.force_ratio, self.hysteresis
        omr, opr = 1.0 - rho, 1.0 + rho
        e = _wrap_pi(float(u_now_rad[1]) - float(u_now_rad[0]) - math.pi) / 2.0
        c = float(u_now_rad[0]) + e
        r2 = float(t @ t)
        across = abs(float(t @ _v(c)) - omr * math.cos(e))  # miss across the line, kept as it is
        if self.method == "plan" and across > PLAN_BAND_FACTOR * h:
            return self._plan(t, u_now_rad, step)
        dc = 0.0
        if math.sqrt(r2) > abs(omr) and across > h:
            s2 = min(max((r2 - omr * omr) / (4.0 * rho), 0.0), LINE_SIN_MAX ** 2)
            sn = math.sqrt(s2)
            cn = math.sqrt(1.0 - s2)
            e_star = math.atan2(sn, cn)
            gamma = math.atan2(-t[0], -t[1])
            beta = math.atan2(-opr * sn, omr * cn)
            best = None
            for c_star, e_s in ((gamma - beta, e_star), (gamma + beta, -e_star)):
                travel = abs(_wrap_pi(c_star - c)) + abs(e_s - e)
                if best is None or travel < best[0]:
                    best = (travel, c_star)
            dc_max = step * min(h, across - h) / h
            dc = min(max(_wrap_pi(best[1] - c), -dc_max), dc_max)
        c += dc
        sn_t = min(max(-float(t @ _dv(c)) / opr, -LINE_SIN_MAX), LINE_SIN_MAX)
        e_t = math.atan2(sn_t, math.sqrt(1.0 - sn_t * sn_t))
        room = step - abs(dc)
        e += min(max(e_t - e, -room), room)
        return np.array([_wrap_2pi(c - e), _wrap_2pi(c + e + math.pi)])


    def _plan(self, t, u_now_rad, step: float) -> np.ndarray:
        """One step of the ring-rate pair (r_f, r_a) in :data:`PLAN_RATES`^2 (slew steps per tick)
        whose straight path u + k (r_f, r_a) step, k = 1 .. :func:`plan_horizon_ticks`, comes
        nearest the request: min over the pair of min over k of |F - T|^2 (the first pair in
        row-major order wins a tie). Where that pair is nearest at k = 1, the step is cut to the
        nearest of 1, and :data:`PLAN_STEP_QUARTERS` / 4 of itself (the full step wins a tie).
        Float reference of :func:`_plan_bam`.

        .. math:: (r_f, r_a) = \\arg\\min \\min_k |v(u_f + k r_f s) + \\rho v(u_a + k r_a s) - T|^2
        """
        rho = self.force_ratio
        k = np.arange(1, plan_horizon_ticks(step) + 1, dtype=float)
        u0, u1 = float(u_now_rad[0]), float(u_now_rad[1])
        best, pick, first = math.inf, (0, 0), False
        for r0 in PLAN_RATES:
            x0 = u0 + r0 * step * k
            for r1 in PLAN_RATES:
                x1 = u1 + r1 * step * k
                miss = (-np.sin(x0) - rho * np.sin(x1) - t[0]) ** 2 + (-np.cos(x0) - rho * np.cos(x1) - t[1]) ** 2
                j = int(np.argmin(miss))
                if miss[j] < best:
                    best, pick, first = float(miss[j]), (r0, r1), j == 0
        cut = 1.0
        if first:  # nearest at the first tick: the nearest of the full step and its quarters
            for q in PLAN_STEP_QUARTERS:
                x0, x1 = u0 + pick[0] * step * q / 4.0, u1 + pick[1] * step * q / 4.0
                miss = float((-math.sin(x0) - rho * math.sin(x1) - t[0]) ** 2
                             + (-math.cos(x0) - rho * math.cos(x1) - t[1]) ** 2)
                if miss < best:
                    best, cut = miss, q / 4.0
        return np.array([_wrap_2pi(u0 + pick[0] * step * cut), _wrap_2pi(u1 + pick[1] * step * cut)])


def plan_horizon_ticks(step_rad: float) -> int:
    """Ticks a planned path is followed: :data:`PLAN_HORIZON_TICKS`, or fewer where the rings would
    turn more than half a turn (a fast servo's longer path would come round to where it began)."""
    return min(PLAN_HORIZON_TICKS, max(1, int(math.pi / step_rad + 1e-9))) if step_rad > 0 else PLAN_HORIZON_TICKS


def coordinated_step(u_rad, target_rad, max_step_rad) -> np.ndarray:
    """Both rings towards their targets (each the short way) along one straight line in ring
    space, the one with further to go at ``max_step_rad``; float reference of :func:`coordinated_step_bam`."""
    d = (np.asarray(target_rad) - np.asarray(u_rad) + math.pi) % (2 * math.pi) - math.pi
    m = float(np.max(np.abs(d)))
    if m > max_step_rad:
        d = d * (max_step_rad / m)
    return np.mod(np.asarray(u_rad) + d, 2 * math.pi)


@numba.njit(cache=True)
def _bam_sdiff(a, b):
    return ((a - b + _HALF) & _MASK) - _HALF


@numba.njit(cache=True)
def coordinated_step_bam(u0, u1, t0, t1, max_step):
    """:func:`coordinated_step` on binary angles (integers; the shorter move scaled with rounding)."""
    d0 = _bam_sdiff(t0, u0)
    d1 = _bam_sdiff(t1, u1)
    a0 = d0 if d0 >= 0 else -d0
    a1 = d1 if d1 >= 0 else -d1
    m = a0 if a0 > a1 else a1
    if m > max_step:
        # |d| < 2^31 and max_step < 2^31: the products fit int64
        d0 = _div_round(d0 * max_step, m)
        d1 = _div_round(d1 * max_step, m)
    return (u0 + d0) & _MASK, (u1 + d1) & _MASK


@numba.njit(cache=True)
def _div_round(a, m):
    """a / m rounded to nearest, ties away from zero (m > 0)."""
    if a >= 0:
        return (2 * a + m) // (2 * m)
    return -((2 * (-a) + m) // (2 * m))


@numba.njit(cache=True)
def _travel(d0, d1):
    """The larger of |d0|, |d1| (integers)."""
    if d0 < 0:
        d0 = -d0
    if d1 < 0:
        d1 = -d1
    return d0 if d0 > d1 else d1


@numba.njit(cache=True)
def allocate_polar_bam(d0, d1, u0, u1, k):
    """Ring angles (binary) for the force request F_0 + (d0, d1) (du format), from the applied
    angles (u0, u1); ``k`` the polar :attr:`FixedAllocation.constants` (limit in ``k[16]``)."""
    if k[_METHOD] >= 1:
        return _allocate_line_bam(d0, d1, u0, u1, k)
    ty, tz, r2 = _request_bam(d0, d1, k)
    if r2 < k[_HYST2]:
        # hold the forward ring, turn the aft one to the nearest force it can add
        cf, sf = sincos_bam(u0)
        to_force = UNIT_FRAC - FORCE_FRAC
        ey = ty + _round_shift(sf, to_force)
        ez = tz + _round_shift(cf, to_force)
        return u0 & _MASK, atan2_bam(-ey, -ez)
    delta, psi = _triangle_bam(r2, k, 1)
    phi = atan2_bam(ty, -tz)
    # branch +: (psi - phi, + delta); branch -: (-psi - phi, - delta), the exact mirror
    fp_ = (psi - phi) & _MASK
    ap_ = (fp_ + delta) & _MASK
    fm_ = (-psi - phi) & _MASK
    am_ = (fm_ - delta) & _MASK
    tp = _travel(_bam_sdiff(fp_, u0), _bam_sdiff(ap_, u1))
    tm = _travel(_bam_sdiff(fm_, u0), _bam_sdiff(am_, u1))
    if tm < tp:
        return fm_, am_
    return fp_, ap_


@numba.njit(cache=True)
def couple_bam(u1, u1_trim, k, lo, hi):
    """The couple input (2^-32 turn each, saturated to [lo, hi]) of the applied aft ring angle
    ``u1`` (binary): rho (v(u1) - v(u1_trim)) scaled as :func:`equivalent_bam` scales forces;
    integer reference of :meth:`PolarAllocation.couple`."""
    ca, sa = sincos_bam(u1)
    c0, s0 = sincos_bam(u1_trim)
    ey = _round_shift(k[_RHO] * (s0 - sa), UNIT_FRAC)
    ez = _round_shift(k[_RHO] * (c0 - ca), UNIT_FRAC)
    du0 = _round_shift(k[_JI] * ey + k[_JI + 1] * ez, _JI_SHIFT)
    du1 = _round_shift(k[_JI + 2] * ey + k[_JI + 3] * ez, _JI_SHIFT)
    return _limit(du0, lo, hi), _limit(du1, lo, hi)


def polar_constants(a: PolarAllocation) -> np.ndarray:
    """The integer constants of :func:`allocate_polar_bam` / :func:`equivalent_bam` (J = I)."""
    rho = a.force_ratio
    f0 = a.trim_force
    k = [_q(f0[0], FORCE_FRAC), _q(f0[1], FORCE_FRAC)]
    k += [_q(v, FORCE_FRAC) for v in (np.eye(2) * 2.0 * math.pi).ravel()]
    k += [_q(v, _JI_FRAC) for v in (np.eye(2) / (2.0 * math.pi)).ravel()]
    k += [_q(rho, FORCE_FRAC), _q(1.0 + rho * rho, FORCE_FRAC), _q(1.0 / (2.0 * rho), FORCE_FRAC),
          -(1 << FORCE_FRAC), 1 << FORCE_FRAC, 1, 0, _q(a.hysteresis ** 2, FORCE_FRAC)]
    omr = 1.0 - rho
    k += [POLAR_METHODS.index(a.method), 0, _q(omr, FORCE_FRAC), _q(abs(omr), FORCE_FRAC), _q(omr * omr, FORCE_FRAC),
          _q(1.0 / (4.0 * rho), FORCE_FRAC), _q(1.0 + rho, FORCE_FRAC), _q(1.0 / (1.0 + rho), FORCE_FRAC),
          _q(a.hysteresis, FORCE_FRAC), _q(LINE_SIN_MAX, FORCE_FRAC), _q(LINE_SIN_MAX ** 2, FORCE_FRAC)]
    return np.array(k, dtype=np.int64)


# ----------------------------------------------------------------------------- line tracking
#
# With c the rings' common angle and e half their difference from opposition (delta_f = c - e,
# delta_a = c + e + pi, e in [-pi/2, pi/2)), the resultant is
#
#     F = (1 - rho) cos(e) v(c) - (1 + rho) sin(e) v'(c),
#
# an ellipse turned by c: along the rings' line v'(c) it reaches +-(1 + rho), across it only the
# pairs' difference. So the half-difference sets the force along the line at once and through zero
# without a flip (one ring each way), and only the force across the line needs the common angle to
# turn. Each tick: if the request misses across the line by more than the dead band, c turns towards
# the exact solution on the branch of least travel (at a rate rising from 0 at the dead band to the
# slew limit at twice it: noise-sized requests never turn it); then e takes the request's component
# along the new line (exact once c has arrived), with what is left of the step.


@numba.njit(cache=True)
def _sbam(a):
    """A binary angle as a signed turn fraction in [-2^31, 2^31)."""
    return ((a + _HALF) & _MASK) - _HALF


@numba.njit(cache=True)
def _plan_bam(ty, tz, u0, u1, k):
    """:meth:`PolarAllocation._plan` in integers: the request (ty, tz) in the force format, the
    applied angles and the slew step (``k[_STEP]``) binary; the next ring angles (binary)."""
    step = k[_STEP]
    rho = k[_RHO]
    n = PLAN_HORIZON_TICKS  # plan_horizon_ticks on the binary step: at most half a turn ahead
    if step > 0 and _HALF // step < n:
        n = _HALF // step  # >= 4: the step is below 2^29 (with_limit)
    to_force = UNIT_FRAC - FORCE_FRAC
    m = len(PLAN_RATES)
    # each ring's force along its paths: v(u + r k step) in the force format (the aft pair's times rho)
    fy0 = np.empty((m, n), dtype=np.int64)
    fz0 = np.empty((m, n), dtype=np.int64)
    fy1 = np.empty((m, n), dtype=np.int64)
    fz1 = np.empty((m, n), dtype=np.int64)
    for i in range(m):
        r = np.int64(PLAN_RATES[i])
        for j in range(n):
            if r == 0 and j > 0:  # a ring at rest: the same force all along
                fy0[i, j], fz0[i, j], fy1[i, j], fz1[i, j] = fy0[i, 0], fz0[i, 0], fy1[i, 0], fz1[i, 0]
                continue
            c0, s0 = sincos_bam((u0 + r * (j + 1) * step) & _MASK)
            c1, s1 = sincos_bam((u1 + r * (j + 1) * step) & _MASK)
            fy0[i, j] = -_round_shift(s0, to_force)
            fz0[i, j] = -_round_shift(c0, to_force)
            fy1[i, j] = -_round_shift(rho * s1, UNIT_FRAC)
            fz1[i, j] = -_round_shift(rho * c1, UNIT_FRAC)
    best = np.int64(-1)
    p0 = np.int64(0)
    p1 = np.int64(0)
    first = False
    for i in range(m):
        for i1 in range(m):
            for j in range(n):
                ey = fy0[i, j] + fy1[i1, j] - ty
                ez = fz0[i, j] + fz1[i1, j] - tz
                cost = ey * ey + ez * ez  # |e| < 2^31 in Q28: the squares fit int64
                if best < 0 or cost < best:
                    best = cost
                    p0 = np.int64(PLAN_RATES[i])
                    p1 = np.int64(PLAN_RATES[i1])
                    first = j == 0
    d0 = p0 * step
    d1 = p1 * step
    if first:  # nearest at the first tick: the nearest of the full step and its quarters
        for q in PLAN_STEP_QUARTERS:
            q0 = _div_round(p0 * step * q, np.int64(4))
            q1 = _div_round(p1 * step * q, np.int64(4))
            c0, s0 = sincos_bam((u0 + q0) & _MASK)
            c1, s1 = sincos_bam((u1 + q1) & _MASK)
            ey = -_round_shift(s0, to_force) - _round_shift(rho * s1, UNIT_FRAC) - ty
            ez = -_round_shift(c0, to_force) - _round_shift(rho * c1, UNIT_FRAC) - tz
            cost = ey * ey + ez * ez
            if cost < best:
                best = cost
                d0 = q0
                d1 = q1
    return (u0 + d0) & _MASK, (u1 + d1) & _MASK


@numba.njit(cache=True)
def _allocate_line_bam(d0, d1, u0, u1, k):
    """Line tracking in integers (:meth:`PolarAllocation.allocate` with ``method = "line"``): the
    next ring angles (binary), each within ``k[_STEP]`` of (u0, u1)."""
    ty, tz, r2 = _request_bam(d0, d1, k)
    one = np.int64(1) << FORCE_FRAC
    step = k[_STEP]
    e = _bam_sdiff(u1, (u0 + _HALF) & _MASK) >> 1
    c = (u0 + e) & _MASK
    cc, sc = sincos_bam(c)
    ce = sincos_bam(e & _MASK)[0]
    # T . v(c) with v(c) = (-sin c, -cos c)
    t_v = -_round_shift(ty * sc + tz * cc, UNIT_FRAC)
    across = t_v - _round_shift(k[_OMR] * ce, UNIT_FRAC)
    if across < 0:
        across = -across
    t_size = isqrt(r2 << FORCE_FRAC)
    dc = np.int64(0)
    h = k[_DEAD]
    if k[_METHOD] == 2 and _PLAN_BAND_DEN * across > _PLAN_BAND_NUM * h:
        return _plan_bam(ty, tz, u0, u1, k)
    if t_size > k[_OMR_ABS] and across > h:
        s2 = _limit(_round_shift((r2 - k[_OMR2]) * k[_INV4RHO], FORCE_FRAC), np.int64(0), k[_SIN2_MAX])
        sn = isqrt(s2 << FORCE_FRAC)
        cn = isqrt((one << FORCE_FRAC) - sn * sn)
        e_star = atan2_bam(sn, cn)
        gamma = atan2_bam(-ty, -tz)
        beta = atan2_bam(-_round_shift(k[_OPR] * sn, FORCE_FRAC), _round_shift(k[_OMR] * cn, FORCE_FRAC))
        c_p = (gamma - beta) & _MASK
        c_m = (gamma + beta) & _MASK
        e_s = _sbam(e_star)
        tp = abs(_bam_sdiff(c_p, c)) + abs(e_s - e)
        tm = abs(_bam_sdiff(c_m, c)) + abs(-e_s - e)
        c_star = c_m if tm < tp else c_p
        over = across - h
        dc_max = _div_round(step * (over if over < h else h), h)
        dc = _limit(_bam_sdiff(c_star, c), -dc_max, dc_max)
    c = (c + dc) & _MASK
    cc, sc = sincos_bam(c)
    # T . v'(c) with v'(c) = (-cos c, sin c); the half-difference's sine is -(that) / (1 + rho)
    t_p = _round_shift(-ty * cc + tz * sc, UNIT_FRAC)
    sn_t = _limit(-_round_shift(t_p * k[_INV_OPR], FORCE_FRAC), -k[_SIN_MAX], k[_SIN_MAX])
    cn_t = isqrt((one << FORCE_FRAC) - sn_t * sn_t)
    e_t = _sbam(atan2_bam(sn_t, cn_t))
    room = step - abs(dc)
    de = _limit(e_t - e, -room, room)
    # from the applied angles, not from (c, e): e dropped the low bit of an odd difference
    return (u0 + dc - de) & _MASK, (u1 + dc + de) & _MASK
