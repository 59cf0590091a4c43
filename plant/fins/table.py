"""Fin-increment table: CSV format, loader and the numba interpolation kernel.

File format
-----------
A CSV file in long format, one row per grid point, header exactly::

    fin,alpha_deg,beta_deg,delta_deg,CD,CL,CY,Cl,Cm,Cn

- ``fin``: ``forward`` or ``aft`` (the fin pair the row belongs to);
- ``alpha_deg``, ``beta_deg``: angle of attack atan2(w, u) and sideslip asin(v / V) of the
  drogue's velocity relative to the air, deg;
- ``delta_deg``: the pair's shaft (ring roll) angle, deg;
- ``CD, CL, CY``: increments of that pair alone to the wind-axis drag, lift (positive up) and side
  force (positive starboard) coefficients; ``Cl, Cm, Cn``: increments to the body-axis (X forward,
  Y starboard, Z down) rolling, pitching and yawing moment coefficients about the CG; all on the
  drogue reference area S and length c, as :func:`plant.drogue.aero_loads` takes them.

The grid is the full tensor product of the unique values of each angle column, the same for both
fins, every point exactly once. ``alpha_deg`` and ``beta_deg`` must be evenly spaced (any start,
step and count, one value allowed). ``delta_deg`` is periodic: its n evenly spaced values must tile
the circle, n * step = 360 deg (so 0 and 360 may not both appear; any start, e.g. -180..170, is
fine). Row order is free; blank lines are skipped; no comments (provenance goes in a JSON sidecar).

Interpolation
-------------
:func:`fin_coefficients` returns the sum of both pairs' increments, each trilinear in
(alpha, beta, delta_k) on its own shaft angle: exact at grid points, periodic in delta (any real
angle), and linear extrapolation in alpha and beta from the edge cells, with no limit: the caller
keeps queries near the table (the paper's tables span +-6 deg; the drogue's steady angles are
small).
"""

from __future__ import annotations

import csv
import math
import os
from typing import NamedTuple

import numpy as np

from ..jit import kernel
from .model import FIN_NAMES

HEADER = ("fin", "alpha_deg", "beta_deg", "delta_deg", "CD", "CL", "CY", "Cl", "Cm", "Cn")
COEF_NAMES = HEADER[4:]
_ANGLE_TOL_DEG = 1e-6


class FinTableError(ValueError):
    """A fin table file or array that cannot be used; the message names where and what."""


class FinTableArrays(NamedTuple):
    """A fin table in kernel form (all angles rad).

    Axis k has values ``k0 + i * dk`` for i in 0..n_k-1; delta is periodic with n_delta * ddelta =
    2 pi. ``data[fin, i_alpha, i_beta, i_delta, :]`` = [CD, CL, CY, Cl, Cm, Cn], fin 0 forward,
    1 aft; shape (2, n_alpha, n_beta, n_delta, 6), float64, C-contiguous.
    """

    alpha0_rad: float
    dalpha_rad: float
    n_alpha: int
    beta0_rad: float
    dbeta_rad: float
    n_beta: int
    delta0_rad: float
    ddelta_rad: float
    n_delta: int
    data: np.ndarray


def _axis_values_deg(start_rad: float, step_rad: float, n: int) -> np.ndarray:
    return np.degrees(start_rad + step_rad * np.arange(n))


def axes_deg(tab: FinTableArrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid values (alpha, beta, delta) of a table, deg."""
    return (_axis_values_deg(tab.alpha0_rad, tab.dalpha_rad, tab.n_alpha),
            _axis_values_deg(tab.beta0_rad, tab.dbeta_rad, tab.n_beta),
            _axis_values_deg(tab.delta0_rad, tab.ddelta_rad, tab.n_delta))


def _regular(values, periodic: bool):
    """(start, step, n) of evenly spaced sorted values, deg, or the offending value and reason."""
    v = np.asarray(values, dtype=float)
    n = v.size
    if n == 1:
        return (v[0], 360.0 if periodic else 1.0, 1), None
    step = (v[-1] - v[0]) / (n - 1)
    off = np.abs(v - (v[0] + step * np.arange(n))) > _ANGLE_TOL_DEG
    if off.any():
        bad = v[np.argmax(off)]
        return None, (bad, f"value {bad:g} is off the even spacing of the column's {n} values "
                           f"({v[0]:g} to {v[-1]:g}, step {step:g})")
    if periodic and abs(n * step - 360.0) > _ANGLE_TOL_DEG * n:
        return None, (v[-1], f"{n} values from {v[0]:g} to {v[-1]:g} step {step:g} do not tile the "
                             f"circle (periodic axis needs n * step = 360 deg, got {n * step:g})")
    return (v[0], step, n), None


def table_from_grid(alpha_deg, beta_deg, delta_deg, data) -> FinTableArrays:
    """Pack a table from its axis values (deg, evenly spaced; delta tiling the circle) and data
    of shape (2, n_alpha, n_beta, n_delta, 6)."""
    axes = []
    for name, values, periodic in (("alpha_deg", alpha_deg, False), ("beta_deg", beta_deg, False),
                                   ("delta_deg", delta_deg, True)):
        v = np.asarray(values, dtype=float)
        if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)) or np.any(np.diff(v) <= 0):
            raise FinTableError(f"{name}: need a non-empty increasing 1-D array of finite values")
        axis, err = _regular(v, periodic)
        if err is not None:
            raise FinTableError(f"{name}: {err[1]}")
        axes.append(axis)
    data = np.ascontiguousarray(data, dtype=np.float64)
    shape = (2, axes[0][2], axes[1][2], axes[2][2], 6)
    if data.shape != shape:
        raise FinTableError(f"data: expected shape {shape}, got {data.shape}")
    if not np.all(np.isfinite(data)):
        raise FinTableError("data: contains non-finite values")
    (a0, da, na), (b0, db, nb), (d0, dd, nd) = axes
    return FinTableArrays(
        math.radians(a0), math.radians(da), int(na),
        math.radians(b0), math.radians(db), int(nb),
        math.radians(d0), 2.0 * math.pi / nd, int(nd),
        data,
    )


def zero_table() -> FinTableArrays:
    """A table whose increments are zero everywhere (same numba type as a loaded one)."""
    return FinTableArrays(0.0, 1.0, 1, 0.0, 1.0, 1, 0.0, 2.0 * math.pi, 1, np.zeros((2, 1, 1, 1, 6)))


def scale_control_increments(tab: FinTableArrays, force_scale: float) -> FinTableArrays:
    """The table with each pair's control-force increments scaled by ``force_scale``.

    The control-force increment of pair k is its coefficient row minus the mean over its ring
    angle at the same (alpha, beta), ``dC_k = C_k(alpha, beta, delta) - <C_k(alpha, beta, .)>_delta``
    (the mean over the periodic delta grid, which is also the mean of the interpolant over the
    circle). The mean is the part the rings cannot move: the fins' share of the drogue's alpha/beta
    derivatives and drag. The result is ``<C_k> + force_scale dC_k``. ``force_scale == 1`` returns
    ``tab`` itself (bit for bit the file's values).
    """
    force_scale = float(force_scale)
    if not math.isfinite(force_scale) or force_scale < 0.0:
        raise FinTableError(f"force_scale must be finite and >= 0, got {force_scale!r}")
    if force_scale == 1.0:
        return tab
    mean = tab.data.mean(axis=3, keepdims=True)
    return tab._replace(data=np.ascontiguousarray(mean + force_scale * (tab.data - mean)))


def sidecar_path(path) -> str:
    """The JSON provenance file beside a table (same stem), written by :mod:`plant.fins.generate_table`."""
    root, _ = os.path.splitext(os.fspath(path))
    return root + ".json"


def write_csv(path, tab: FinTableArrays, float_format: str = "%.17g") -> None:
    """Write a table in the file format above (rows: fin, alpha, beta, delta, delta fastest)."""
    alpha, beta, delta = axes_deg(tab)
    fa, fb, fd = (np.round(x, 9) + 0.0 for x in (alpha, beta, delta))
    lines = [",".join(HEADER)]
    fmt = ",".join([float_format] * 6)
    for f, fin in enumerate(FIN_NAMES):
        for i, a in enumerate(fa):
            for j, b in enumerate(fb):
                for k, d in enumerate(fd):
                    lines.append(f"{fin},{a:.10g},{b:.10g},{d:.10g}," + fmt % tuple(tab.data[f, i, j, k]))
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(lines) + "\n")


class FinTable:
    """Loader: ``FinTable.load(path)`` returns the :class:`FinTableArrays` of a CSV fin table."""

    @staticmethod
    def load(path) -> FinTableArrays:
        """Read, validate and pack a fin table file (format in the module docstring).

        Raises
        ------
        FinTableError naming the file, line, column and value at fault.
        """
        name = os.fspath(path)
        try:
            fh = open(name, newline="", encoding="utf-8-sig")
        except OSError as exc:
            raise FinTableError(f"{name}: cannot open fin table: {exc.strerror}") from exc
        with fh:
            return _parse(csv.reader(fh), name)


def _parse(reader, name: str) -> FinTableArrays:
    header = next(reader, None)
    if header is None:
        raise FinTableError(f"{name}: line 1: empty file, expected header {','.join(HEADER)}")
    header = [h.strip() for h in header]
    if tuple(header) != HEADER:
        missing = [h for h in HEADER if h not in header]
        extra = [h for h in header if h not in HEADER]
        if missing:
            what = f"missing column(s) {', '.join(repr(m) for m in missing)}"
        elif extra:
            what = f"unknown column(s) {', '.join(repr(e) for e in extra)}"
        else:
            col = next(i for i, (g, e) in enumerate(zip(header, HEADER)) if g != e)
            what = f"column {col + 1} is {header[col]!r}, expected {HEADER[col]!r}"
        raise FinTableError(f"{name}: line 1: bad header: {what}; the header must be exactly "
                            f"{','.join(HEADER)}")
    fins, lines, rows = [], [], []
    for fields in reader:
        line = reader.line_num
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(HEADER):
            raise FinTableError(f"{name}: line {line}: expected {len(HEADER)} fields, got {len(fields)}")
        fin = fields[0].strip()
        if fin not in FIN_NAMES:
            raise FinTableError(f"{name}: line {line}: column 'fin': unknown fin {fin!r} "
                                f"(expected one of {', '.join(FIN_NAMES)})")
        vals = []
        for col, text in zip(HEADER[1:], fields[1:]):
            try:
                x = float(text)
            except ValueError:
                raise FinTableError(f"{name}: line {line}: column {col!r}: value {text.strip()!r} "
                                    "is not a number") from None
            if not math.isfinite(x):
                raise FinTableError(f"{name}: line {line}: column {col!r}: value {text.strip()!r} "
                                    "is not finite")
            vals.append(x)
        fins.append(FIN_NAMES.index(fin))
        lines.append(line)
        rows.append(vals)
    if not rows:
        raise FinTableError(f"{name}: no data rows after the header")
    fins = np.asarray(fins)
    lines = np.asarray(lines)
    rows = np.asarray(rows)
    index, axes, shape = [], [], [2]
    for c, (col, periodic) in enumerate((("alpha_deg", False), ("beta_deg", False), ("delta_deg", True))):
        uniq, first = np.unique(rows[:, c], return_index=True)
        axis, err = _regular(uniq, periodic)
        if err is not None:
            bad_line = lines[first[np.searchsorted(uniq, err[0])]]
            raise FinTableError(f"{name}: line {bad_line}: column {col!r}: {err[1]}")
        index.append(np.searchsorted(uniq, rows[:, c]))
        shape.append(axis[2])
        axes.append(uniq)
    flat = np.ravel_multi_index((fins, *index), shape)
    order = np.argsort(flat, kind="stable")
    dup = np.flatnonzero(np.diff(flat[order]) == 0)
    if dup.size:
        first, second = order[dup[0]], order[dup[0] + 1]
        raise FinTableError(f"{name}: line {lines[second]}: duplicate grid point "
                            f"{_point(fins[second], rows[second])}, first given on line {lines[first]}")
    total = int(np.prod(shape))
    if flat.size != total:
        seen = np.zeros(total, dtype=bool)
        seen[flat] = True
        f, i, j, k = np.unravel_index(int(np.argmin(seen)), shape)
        point = _point(f, (axes[0][i], axes[1][j], axes[2][k]))
        raise FinTableError(f"{name}: incomplete grid: {flat.size} rows for {total} grid points "
                            f"(2 fins x {shape[1]} alpha x {shape[2]} beta x {shape[3]} delta); "
                            f"missing {point}")
    data = np.empty((total, 6))
    data[flat] = rows[:, 3:]
    return table_from_grid(axes[0], axes[1], axes[2], data.reshape(tuple(shape) + (6,)))


def _point(fin, angles) -> str:
    return (f"(fin={FIN_NAMES[int(fin)]}, alpha_deg={angles[0]:g}, beta_deg={angles[1]:g}, "
            f"delta_deg={angles[2]:g})")


@kernel
def _edge_cell(x, x0, dx, n):
    """Lower index and fraction on a bounded axis; edge cells extend linearly beyond the ends."""
    if n == 1:
        return 0, 0, 0.0
    t = (x - x0) / dx
    i = int(math.floor(t))
    if i < 0:
        i = 0
    elif i > n - 2:
        i = n - 2
    return i, i + 1, t - i


@kernel
def _periodic_cell(x, x0, dx, n):
    """Lower/upper index and fraction on a periodic axis of n values, n * dx = 2 pi."""
    t = (x - x0) / dx
    t = t - n * math.floor(t / n)
    i = int(math.floor(t))
    f = t - i
    if i >= n:  # t rounded up to n
        i -= n
    j = i + 1
    if j >= n:
        j -= n
    return i, j, f


@kernel
def fin_coefficients(tab, alpha_rad, beta_rad, delta_f_rad, delta_a_rad, out6):
    """Both pairs' increments [CD, CL, CY, Cl, Cm, Cn] summed into ``out6`` (6,).

    Parameters
    ----------
    tab : FinTableArrays.
    alpha_rad, beta_rad : angle of attack and sideslip, rad (linear extrapolation outside the grid).
    delta_f_rad, delta_a_rad : forward and aft shaft angles, rad, any real value (periodic).
    out6 : (6,) float64 output, overwritten.
    """
    ia0, ia1, fa = _edge_cell(alpha_rad, tab.alpha0_rad, tab.dalpha_rad, tab.n_alpha)
    ib0, ib1, fb = _edge_cell(beta_rad, tab.beta0_rad, tab.dbeta_rad, tab.n_beta)
    for m in range(6):
        out6[m] = 0.0
    d = tab.data
    for fin in range(2):
        delta = delta_f_rad if fin == 0 else delta_a_rad
        id0, id1, fd = _periodic_cell(delta, tab.delta0_rad, tab.ddelta_rad, tab.n_delta)
        w000 = (1.0 - fa) * (1.0 - fb) * (1.0 - fd)
        w001 = (1.0 - fa) * (1.0 - fb) * fd
        w010 = (1.0 - fa) * fb * (1.0 - fd)
        w011 = (1.0 - fa) * fb * fd
        w100 = fa * (1.0 - fb) * (1.0 - fd)
        w101 = fa * (1.0 - fb) * fd
        w110 = fa * fb * (1.0 - fd)
        w111 = fa * fb * fd
        for m in range(6):
            out6[m] += (w000 * d[fin, ia0, ib0, id0, m] + w001 * d[fin, ia0, ib0, id1, m]
                        + w010 * d[fin, ia0, ib1, id0, m] + w011 * d[fin, ia0, ib1, id1, m]
                        + w100 * d[fin, ia1, ib0, id0, m] + w101 * d[fin, ia1, ib0, id1, m]
                        + w110 * d[fin, ia1, ib1, id0, m] + w111 * d[fin, ia1, ib1, id1, m])


def evaluate(tab: FinTableArrays, alpha_rad: float, beta_rad: float, delta_f_rad: float,
             delta_a_rad: float) -> np.ndarray:
    """Checked wrapper of :func:`fin_coefficients`: the (6,) increments at one query."""
    args = (alpha_rad, beta_rad, delta_f_rad, delta_a_rad)
    for label, x in zip(("alpha_rad", "beta_rad", "delta_f_rad", "delta_a_rad"), args):
        if not math.isfinite(x):
            raise ValueError(f"fin table query: {label} must be finite, got {x!r}")
    out = np.empty(6)
    fin_coefficients(tab, *(float(x) for x in args), out)
    return out
