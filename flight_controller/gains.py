"""The controller's gains file: schema, validated loading, quantization, deterministic writing.

The offline design tool (outside ``flight_controller``) linearizes the plant, computes the LQR
gain K and the steady-state observer gains L_g, and writes the file with :func:`dumps`; the
controller reads it with :meth:`Gains.load`. This module does no I/O except reading that file.

Schema (version 1; every table and key is required unless marked optional; unknown keys are
errors). ``n`` states, ``p`` inputs, ``m_g`` measurements in group ``g``::

    [meta]
    schema = 1
    created_by = "..."                       # tool and version that wrote the file
    dt_s = 0.01                              # controller period (s)
    state_names = ["y", "z", "v", "w", "alpha", "beta", "omega_z", "omega_y"]
    state_units = ["m", "m", "m/s", "m/s", "rad", "rad", "rad/s", "rad/s"]
    input_names = ["delta_f", "delta_a"]     # fin shaft angles (rad)
    group_names = ["dgps", "att", "imu"]     # measurement groups, in correction order
    failsafe_group = "dgps"                  # its loss beyond the failsafe timeout holds trim
    x_dev_max = [...]                        # (n,) design envelope of |x - x_trim| (state units)
    lqr_Q = [[...]]                          # (n, n) weights K was designed with (paper 3.4)
    lqr_R = [[...]]                          # (p, p)
    slew_rate_dps = 400.0                    # optional: the rings' slew limit the design assumed (deg/s)

    [group.<g>]                              # one table per group name
    measurement_names = [...]                # (m_g,)
    units = [...]                            # (m_g,)
    rate_hz = 20.0                           # nominal sample rate
    timeout_s = 0.15                         # older samples are not used; group then stale
    y_dev_max = [...]                        # (m_g,) physical bound of |y - y_trim|: beyond = invalid

    [trim]
    x_trim = [...]                           # (n,) trim state (absolute, state units)
    u_trim_rad = [...]                       # (p,) trim shaft angles (rad)
    [trim.y_trim]
    <g> = [...]                              # (m_g,) measurement at trim, subtracted from raw data

    [float]                                  # discrete model and gains on deviations from trim
    A = [[...]]                              # (n, n)  x+ = A x + B du
    B = [[...]]                              # (n, p)
    B_couple = [[...]]                       # (n, 2), optional (polar allocation): x+ += B_couple c, c the aft pair's couple input
    K = [[...]]                              # (p, n)  du = -K x
    [float.C]
    <g> = [[...]]                            # (m_g, n) y_g - y_trim_g = C_g x
    [float.L]
    <g> = [[...]]                            # (n, m_g) x += L_g (y_g - y_trim_g - C_g x)

    [allocation]                             # optional: the law allocates forces (flight_controller.allocation)
    force_ratio = 0.94                       # aft / forward pair force
    relative_min_rad = 0.17                  # clamp of |delta_a - delta_f|
    relative_max_rad = 2.97
    # or, for a force-unit design (inputs: fin force over the forward pair's, trim at Delta = pi):
    # kind = "polar"; force_ratio = 0.94; hysteresis = 0.1   (flight_controller.allocation.PolarAllocation)
    # method = "line"                        # optional: line tracking instead of the exact target ("exact")

    [fixed]                                  # optional; written by dumps, checked on load
    word_bits, accumulator_bits, rounding, overflow, angle    # descriptive
    [fixed.format]  x, du, A, B, K = [int_bits, frac_bits]; [fixed.format.y|C|L] <g> = [...]
    [fixed.raw]     A, B, K, u_trim_bam (integers); [fixed.raw.y_trim|y_dev_max|C|L] <g> = ...

Q-format rule (:func:`quantize`), 32-bit words, 64-bit accumulators:

* state estimate x: one format, range = largest ``x_dev_max`` with one guard bit;
* input deviation du: the signed binary angle, Q-1.32 in turns (lsb 2**-32 turn), so the fixed
  B and K act on turns: ``B * 2*pi`` and ``K / (2*pi)``;
* measurement group g: range = largest ``|y_trim| + y_dev_max`` with one guard bit;
* each matrix: the row-sum rule of :func:`fixedpoint.matrix_format` (every row's sum of absolute
  raw entries fits the word, so no accumulator can saturate), fractional bits capped so that
  every rescale shift is at most 62.

The bound between the fixed and the float law that follows from these formats is computed by
:func:`flight_controller.law.step_error_bound`.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from flight_controller import toml_writer
from flight_controller.allocation import Allocation, FixedAllocation, PolarAllocation
from flight_controller.fixedpoint import (
    BAM_DEVIATION_FORMAT,
    MAX_SHIFT,
    FixedMatrix,
    QFormat,
    bam_to_rad,
    format_for_range,
    matrix_format,
    quantize as quantize_values,
    rad_to_bam,
)
from flight_controller.params import slew_rate_range_dps

SCHEMA_VERSION = 1
WORD_BITS = 32
ACCUMULATOR_BITS = 64
STATE_GUARD_BITS = 1
MEASUREMENT_GUARD_BITS = 1
TWO_PI = 2.0 * math.pi

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_META_KEYS = ("schema", "created_by", "dt_s", "state_names", "state_units", "input_names",
              "group_names", "failsafe_group", "x_dev_max", "lqr_Q", "lqr_R")
_GROUP_KEYS = ("measurement_names", "units", "rate_hz", "timeout_s", "y_dev_max")
_TRIM_KEYS = ("x_trim", "u_trim_rad", "y_trim")
_FLOAT_KEYS = ("A", "B", "K", "C", "L")
_ALLOCATION_KEYS = ("force_ratio", "relative_min_rad", "relative_max_rad")
_POLAR_ALLOCATION_KEYS = ("force_ratio", "hysteresis")


class GainsError(ValueError):
    """A gains file (or in-memory gains) that is missing, malformed or inconsistent."""


def _error(source: str, key: str, problem: str) -> GainsError:
    return GainsError(f"gains file {source}: key '{key}': {problem}")


# ----------------------------------------------------------------------------- value checks


def _numeric_nest(value: Any, depth: int, key: str, source: str, path: str = "") -> None:
    if depth == 0:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise _error(source, key, f"expected a number at {path or 'top level'}, got {value!r}")
        return
    if not isinstance(value, (list, tuple)):
        raise _error(source, key, f"expected a {depth}-D array of numbers, got {value!r}"
                     + (f" at {path}" if path else ""))
    for i, item in enumerate(value):
        _numeric_nest(item, depth - 1, key, source, f"{path}[{i}]")


def _array(value: Any, shape: tuple[int, ...], key: str, source: str) -> np.ndarray:
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise _error(source, key, f"expected numbers, got dtype {value.dtype}")
    else:
        _numeric_nest(value, len(shape), key, source)
    try:
        a = np.array(value, dtype=np.float64)
    except ValueError:
        raise _error(source, key, "ragged array (rows of different lengths)") from None
    if a.shape != shape:
        raise _error(source, key, f"expected shape {shape}, got {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        index = tuple(int(i) for i in bad[0])
        raise _error(source, key, f"non-finite value {a[index]} at index {list(index)}")
    a.setflags(write=False)
    return a


def _number(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _error(source, key, f"expected a finite number, got {value!r}")
    return float(value)


def _positive(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _error(source, key, f"expected a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise _error(source, key, f"must be finite and > 0, got {value!r}")
    return float(value)


def _slew_rate(value: Any, key: str, source: str) -> float:
    """A slew limit in deg/s within the law's declared range (:attr:`LawParams.slew_rate_dps`)."""
    lo, hi = slew_rate_range_dps()
    v = _number(value, key, source)
    if not lo <= v <= hi:
        raise _error(source, key, f"must be in [{lo:g}, {hi:g}] deg/s, got {value!r}")
    return v


def _names(value: Any, key: str, source: str, length: int | None = None,
           identifiers: bool = False) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise _error(source, key, f"expected a list of strings, got {value!r}")
    if length is None:
        if not value:
            raise _error(source, key, "must not be empty")
        if len(set(value)) != len(value):
            raise _error(source, key, f"names must be unique, got {list(value)}")
    elif len(value) != length:
        raise _error(source, key, f"expected {length} entries, got {len(value)}")
    if identifiers:
        for name in value:
            if not _NAME.fullmatch(name):
                raise _error(source, key, f"{name!r} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
    return tuple(value)


def _string(value: Any, key: str, source: str) -> str:
    if not isinstance(value, str):
        raise _error(source, key, f"expected a string, got {value!r}")
    return value


# ----------------------------------------------------------------------------- float gains


@dataclass(frozen=True, eq=False)
class GroupSpec:
    """One measurement group: its model rows, observer gain and sample policy.

    Attributes
    ----------
    name : str
    measurement_names, units : tuple of str, length m
    rate_hz : float
        Nominal sample rate (Hz).
    timeout_s : float
        Samples older than this are not used; the group is then stale (s).
    y_trim : ndarray, shape (m,)
        Measurement at trim, subtracted from the raw measurement.
    y_dev_max : ndarray, shape (m,)
        Physical bound of ``|y - y_trim|``; a sample beyond it is rejected.
    C : ndarray, shape (m, n)
    L : ndarray, shape (n, m)
        Steady-state observer gain applied when a fresh sample arrives.
    """

    name: str
    measurement_names: tuple[str, ...]
    units: tuple[str, ...]
    rate_hz: float
    timeout_s: float
    y_trim: np.ndarray
    y_dev_max: np.ndarray
    C: np.ndarray
    L: np.ndarray

    @property
    def size(self) -> int:
        return len(self.measurement_names)


@dataclass(frozen=True, eq=False)
class Gains:
    """The validated content of a gains file (float part); arrays are read-only float64.

    Constructing one validates it (shapes, finiteness, names) and raises :class:`GainsError`
    naming ``source`` and the file key of the first problem. Attributes follow the schema in
    the module docstring; matrices act on deviations from trim, inputs in rad.
    """

    dt_s: float
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    x_trim: np.ndarray
    x_dev_max: np.ndarray
    u_trim_rad: np.ndarray
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    groups: tuple[GroupSpec, ...]
    failsafe_group: str
    lqr_Q: np.ndarray
    lqr_R: np.ndarray
    created_by: str = "unknown"
    #: force allocation of the commands (None: the linear law, commands clipped at du_max_rad);
    #: PolarAllocation: the inputs are fin forces (normalized by the forward pair's), not ring angles
    allocation: Allocation | PolarAllocation | None = None
    #: (n, 2) where the aft pair's couple enters the prediction (polar allocation only; None:
    #: the model has no couple input). Input: :meth:`PolarAllocation.couple` of the applied angles.
    B_couple: np.ndarray | None = None
    #: the rings' slew limit the design assumed (deg/s; the law's :attr:`LawParams.slew_rate_dps`);
    #: None: the law's default
    slew_rate_dps: float | None = None
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self):
        src = self.source
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        put("dt_s", _positive(self.dt_s, "meta.dt_s", src))
        put("created_by", _string(self.created_by, "meta.created_by", src))
        states = _names(self.state_names, "meta.state_names", src)
        inputs = _names(self.input_names, "meta.input_names", src)
        n, p = len(states), len(inputs)
        put("state_names", states)
        put("input_names", inputs)
        put("state_units", _names(self.state_units, "meta.state_units", src, length=n))
        put("x_dev_max", _array(self.x_dev_max, (n,), "meta.x_dev_max", src))
        if np.any(self.x_dev_max <= 0):
            raise _error(src, "meta.x_dev_max", "every entry must be > 0")
        put("lqr_Q", _array(self.lqr_Q, (n, n), "meta.lqr_Q", src))
        put("lqr_R", _array(self.lqr_R, (p, p), "meta.lqr_R", src))
        put("x_trim", _array(self.x_trim, (n,), "trim.x_trim", src))
        put("u_trim_rad", _array(self.u_trim_rad, (p,), "trim.u_trim_rad", src))
        put("A", _array(self.A, (n, n), "float.A", src))
        put("B", _array(self.B, (n, p), "float.B", src))
        put("K", _array(self.K, (p, n), "float.K", src))
        if not isinstance(self.groups, (tuple, list)) or not self.groups:
            raise _error(src, "meta.group_names", "at least one measurement group is required")
        names = _names([g.name for g in self.groups], "meta.group_names", src, identifiers=True)
        put("groups", tuple(self._checked_group(g, n) for g in self.groups))
        if self.failsafe_group not in names:
            raise _error(src, "meta.failsafe_group",
                         f"{self.failsafe_group!r} is not one of the groups {list(names)}")
        if self.slew_rate_dps is not None:
            put("slew_rate_dps", _slew_rate(self.slew_rate_dps, "meta.slew_rate_dps", src))
        if self.B_couple is not None:
            put("B_couple", _array(self.B_couple, (n, 2), "float.B_couple", src))
            if not isinstance(self.allocation, PolarAllocation):
                raise _error(src, "float.B_couple", "a couple input needs the polar allocation")
        if self.allocation is not None:
            if p != 2:
                raise _error(src, "allocation", f"allocates two fin rings, the gains have {p} inputs")
            if not np.array_equal(np.asarray(self.allocation.u_trim_rad), self.u_trim_rad):
                raise _error(src, "allocation", "its trim angles differ from trim.u_trim_rad")

    def _checked_group(self, g: GroupSpec, n: int) -> GroupSpec:
        src, key = self.source, f"group.{g.name}"
        measured = _names(g.measurement_names, f"{key}.measurement_names", src)
        m = len(measured)
        checked = replace(
            g,
            measurement_names=measured,
            units=_names(g.units, f"{key}.units", src, length=m),
            rate_hz=_positive(g.rate_hz, f"{key}.rate_hz", src),
            timeout_s=_positive(g.timeout_s, f"{key}.timeout_s", src),
            y_dev_max=_array(g.y_dev_max, (m,), f"{key}.y_dev_max", src),
            y_trim=_array(g.y_trim, (m,), f"trim.y_trim.{g.name}", src),
            C=_array(g.C, (m, n), f"float.C.{g.name}", src),
            L=_array(g.L, (n, m), f"float.L.{g.name}", src),
        )
        if np.any(checked.y_dev_max <= 0):
            raise _error(src, f"{key}.y_dev_max", "every entry must be > 0")
        return checked

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def n_inputs(self) -> int:
        return len(self.input_names)

    @property
    def group_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.groups)

    @property
    def failsafe_index(self) -> int:
        return self.group_names.index(self.failsafe_group)

    def group(self, name: str) -> GroupSpec:
        """The group called ``name``."""
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(f"no measurement group {name!r}; groups are {list(self.group_names)}")

    @classmethod
    def load(cls, path: str | Path) -> Gains:
        """Read and validate a gains file (and its ``[fixed]`` section, when present).

        Raises
        ------
        GainsError
            Naming the file and the key of the first problem.
        """
        source = str(path)
        try:
            with open(path, "rb") as f:
                document = tomllib.load(f)
        except OSError as exc:
            raise GainsError(f"gains file {source}: cannot read: {exc.strerror or exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise GainsError(f"gains file {source}: not valid TOML: {exc}") from None
        return from_document(document, source)

    def dumps(self) -> str:
        """This gains set as gains-file text (see :func:`dumps`)."""
        return dumps(self)


def _table(document: Mapping[str, Any], key: str, expected: tuple[str, ...], source: str,
           optional: tuple[str, ...] = ()) -> Mapping[str, Any]:
    """The table at dotted ``key``, checked to hold exactly ``expected`` (+ ``optional``) keys."""
    table: Any = document
    for part in key.split("."):
        if not isinstance(table, Mapping) or part not in table:
            raise _error(source, key, "missing key")
        table = table[part]
    if not isinstance(table, Mapping):
        raise _error(source, key, f"expected a table, got {table!r}")
    for name in expected:
        if name not in table:
            raise _error(source, f"{key}.{name}", "missing key")
    unknown = sorted(set(table) - set(expected) - set(optional))
    if unknown:
        raise _error(source, f"{key}.{unknown[0]}", f"unknown key (expected {list(expected)})")
    return table


def from_document(document: Mapping[str, Any], source: str = "<memory>") -> Gains:
    """Validate a parsed gains document (the dict ``tomllib`` returns) into :class:`Gains`."""
    unknown = sorted(set(document) - {"meta", "group", "trim", "float", "allocation", "fixed"})
    if unknown:
        raise _error(source, unknown[0], "unknown table (expected meta, group, trim, float, allocation, fixed)")
    meta = _table(document, "meta", _META_KEYS, source, optional=("slew_rate_dps",))
    if meta["schema"] != SCHEMA_VERSION or isinstance(meta["schema"], bool):
        raise _error(source, "meta.schema", f"unsupported schema {meta['schema']!r} (expected {SCHEMA_VERSION})")
    names = _names(meta["group_names"], "meta.group_names", source, identifiers=True)
    _table(document, "group", names, source)
    trim = _table(document, "trim", _TRIM_KEYS, source)
    y_trim = _table(document, "trim.y_trim", names, source)
    flt = _table(document, "float", _FLOAT_KEYS, source, optional=("B_couple",))
    c_tab = _table(document, "float.C", names, source)
    l_tab = _table(document, "float.L", names, source)
    groups = []
    for name in names:
        g = _table(document, f"group.{name}", _GROUP_KEYS, source)
        groups.append(GroupSpec(
            name=name, measurement_names=g["measurement_names"], units=g["units"],
            rate_hz=g["rate_hz"], timeout_s=g["timeout_s"], y_trim=y_trim[name],
            y_dev_max=g["y_dev_max"], C=c_tab[name], L=l_tab[name],
        ))
    gains = Gains(
        dt_s=meta["dt_s"], state_names=meta["state_names"], state_units=meta["state_units"],
        input_names=meta["input_names"], x_trim=trim["x_trim"], x_dev_max=meta["x_dev_max"],
        u_trim_rad=trim["u_trim_rad"], A=flt["A"], B=flt["B"], K=flt["K"], groups=tuple(groups),
        failsafe_group=meta["failsafe_group"], lqr_Q=meta["lqr_Q"], lqr_R=meta["lqr_R"],
        created_by=meta["created_by"], slew_rate_dps=meta.get("slew_rate_dps"), source=source,
    )
    if "allocation" in document:  # on the validated trim
        polar = isinstance(document["allocation"], Mapping) and document["allocation"].get("kind") == "polar"
        keys = _POLAR_ALLOCATION_KEYS if polar else _ALLOCATION_KEYS
        al = _table(document, "allocation", keys + (("kind",) if polar else ()), source,
                    optional=("method",) if polar else ())
        values = {k: _number(al[k], f"allocation.{k}", source) for k in keys}
        if polar and "method" in al:
            values["method"] = al["method"]
        try:
            allocation = (PolarAllocation if polar else Allocation)(u_trim_rad=tuple(gains.u_trim_rad), **values)
        except ValueError as exc:
            raise _error(source, "allocation", str(exc)) from None
        gains = replace(gains, allocation=allocation)
    if "B_couple" in flt:  # with the allocation it needs
        gains = replace(gains, B_couple=flt["B_couple"])
    if "fixed" in document:
        _compare(document["fixed"], _fixed_document(quantize(gains)), "fixed", source)
    return gains


def _compare(found: Any, expected: Any, key: str, source: str) -> None:
    if isinstance(expected, Mapping):
        if not isinstance(found, Mapping):
            raise _error(source, key, "expected a table")
        for name in expected:
            if name not in found:
                raise _error(source, f"{key}.{name}", "missing key")
        for name in found:
            if name not in expected:
                raise _error(source, f"{key}.{name}", "unknown key")
            _compare(found[name], expected[name], f"{key}.{name}", source)
    elif found != expected or type(found) is not type(expected):
        raise _error(source, key, "does not match quantize() of the float gains (a stale or "
                     "hand-edited [fixed] section): regenerate the file with gains.dumps")


# ----------------------------------------------------------------------------- fixed gains


@dataclass(frozen=True, eq=False)
class FixedGroup:
    """Quantized measurement group: formats, raw trim and bound, fixed C and L."""

    name: str
    y_fmt: QFormat
    y_trim: np.ndarray  #: (m,) int64 raw in y_fmt
    y_dev_max: np.ndarray  #: (m,) int64 raw in y_fmt
    C: FixedMatrix  #: x_fmt -> y_fmt
    L: FixedMatrix  #: y_fmt -> x_fmt
    timeout_ns: int


@dataclass(frozen=True, eq=False)
class FixedGains:
    """Quantized gains (see the Q-format rule in the module docstring)."""

    source: Gains
    x_fmt: QFormat
    du_fmt: QFormat
    A: FixedMatrix  #: x -> x
    B: FixedMatrix  #: du (turns) -> x, i.e. B * 2*pi; with a couple input [B, B_couple] * 2*pi (n, 4)
    K: FixedMatrix  #: x -> du (turns), i.e. K / (2*pi)
    u_trim_bam: np.ndarray  #: (p,) int64 binary angles
    groups: tuple[FixedGroup, ...]
    allocation: FixedAllocation | None = None

    def dequantize(self) -> Gains:
        """The gains the fixed-point law actually applies, as floats (A, B, K, C, L, trims)."""
        groups = tuple(
            replace(g, y_trim=fq.y_fmt.lsb * fq.y_trim, C=fq.C.to_float(), L=fq.L.to_float())
            for g, fq in zip(self.source.groups, self.groups)
        )
        u_trim = bam_to_rad(self.u_trim_bam)
        allocation = self.source.allocation
        B = self.B.to_float() / TWO_PI
        return replace(
            self.source, A=self.A.to_float(), B=B[:, :2], B_couple=None if B.shape[1] == 2 else B[:, 2:],
            K=self.K.to_float() * TWO_PI, u_trim_rad=u_trim, groups=groups,
            allocation=None if allocation is None else replace(allocation, u_trim_rad=tuple(u_trim)),
        )


def _fixed_matrix(matrix: np.ndarray, in_fmt: QFormat, out_fmt: QFormat, key: str,
                  source: str) -> FixedMatrix:
    fmt = matrix_format(matrix, WORD_BITS, max_frac_bits=MAX_SHIFT + out_fmt.frac_bits - in_fmt.frac_bits)
    if fmt.frac_bits + in_fmt.frac_bits - out_fmt.frac_bits < -MAX_SHIFT:
        raise _error(source, key, f"entries too large for a {WORD_BITS}-bit fixed-point gain ({fmt})")
    return FixedMatrix.from_float(matrix, fmt)


def quantize(gains: Gains) -> FixedGains:
    """Choose Q formats by the documented rule and quantize every gain, trim and bound."""
    src = gains.source
    x_fmt = format_for_range(float(gains.x_dev_max.max()), WORD_BITS, STATE_GUARD_BITS)
    du_fmt = BAM_DEVIATION_FORMAT
    groups = []
    for g in gains.groups:
        y_fmt = format_for_range(float((np.abs(g.y_trim) + g.y_dev_max).max()), WORD_BITS,
                                 MEASUREMENT_GUARD_BITS)
        groups.append(FixedGroup(
            name=g.name, y_fmt=y_fmt,
            y_trim=quantize_values(g.y_trim, y_fmt), y_dev_max=quantize_values(g.y_dev_max, y_fmt),
            C=_fixed_matrix(g.C, x_fmt, y_fmt, f"float.C.{g.name}", src),
            L=_fixed_matrix(g.L, y_fmt, x_fmt, f"float.L.{g.name}", src),
            timeout_ns=int(round(g.timeout_s * 1e9)),
        ))
    return FixedGains(
        source=gains, x_fmt=x_fmt, du_fmt=du_fmt,
        A=_fixed_matrix(gains.A, x_fmt, x_fmt, "float.A", src),
        B=_fixed_matrix((gains.B if gains.B_couple is None else np.hstack([gains.B, gains.B_couple])) * TWO_PI,
                        du_fmt, x_fmt, "float.B", src),
        K=_fixed_matrix(gains.K / TWO_PI, x_fmt, du_fmt, "float.K", src),
        u_trim_bam=rad_to_bam(gains.u_trim_rad), groups=tuple(groups),
        allocation=None if gains.allocation is None else FixedAllocation.from_float(gains.allocation),
    )


# ----------------------------------------------------------------------------- writing


def _pair(fmt: QFormat) -> list[int]:
    return [fmt.int_bits, fmt.frac_bits]


def _fixed_document(fixed: FixedGains) -> dict[str, Any]:
    groups = fixed.groups
    return {
        "word_bits": WORD_BITS,
        "accumulator_bits": ACCUMULATOR_BITS,
        "rounding": "nearest, ties away from zero",
        "overflow": "saturate",
        "angle": "binary angle, 2^32 per turn; fixed B and K act on input deviations in turns "
                 "(B*2pi, K/2pi)",
        "format": {
            "x": _pair(fixed.x_fmt), "du": _pair(fixed.du_fmt), "A": _pair(fixed.A.fmt),
            "B": _pair(fixed.B.fmt), "K": _pair(fixed.K.fmt),
            "y": {g.name: _pair(g.y_fmt) for g in groups},
            "C": {g.name: _pair(g.C.fmt) for g in groups},
            "L": {g.name: _pair(g.L.fmt) for g in groups},
        },
        "raw": {
            "A": fixed.A.raw.tolist(), "B": fixed.B.raw.tolist(), "K": fixed.K.raw.tolist(),
            "u_trim_bam": fixed.u_trim_bam.tolist(),
            "y_trim": {g.name: g.y_trim.tolist() for g in groups},
            "y_dev_max": {g.name: g.y_dev_max.tolist() for g in groups},
            "C": {g.name: g.C.raw.tolist() for g in groups},
            "L": {g.name: g.L.raw.tolist() for g in groups},
            **({"allocation": fixed.allocation.constants.tolist()} if fixed.allocation is not None else {}),
        },
    }


def _allocation_document(a: Allocation | PolarAllocation) -> dict[str, Any]:
    if isinstance(a, PolarAllocation):
        doc = {"kind": "polar", "force_ratio": a.force_ratio, "hysteresis": a.hysteresis}
        return doc if a.method == "exact" else {**doc, "method": a.method}
    return {"force_ratio": a.force_ratio, "relative_min_rad": a.relative_min_rad,
            "relative_max_rad": a.relative_max_rad}


def to_document(gains: Gains) -> dict[str, Any]:
    """The gains as a nested dict in the file's layout (float and fixed sections)."""
    return {
        "meta": {
            "schema": SCHEMA_VERSION, "created_by": gains.created_by, "dt_s": gains.dt_s,
            "state_names": list(gains.state_names), "state_units": list(gains.state_units),
            "input_names": list(gains.input_names), "group_names": list(gains.group_names),
            "failsafe_group": gains.failsafe_group, "x_dev_max": gains.x_dev_max.tolist(),
            "lqr_Q": gains.lqr_Q.tolist(), "lqr_R": gains.lqr_R.tolist(),
            **({"slew_rate_dps": gains.slew_rate_dps} if gains.slew_rate_dps is not None else {}),
        },
        "group": {
            g.name: {
                "measurement_names": list(g.measurement_names), "units": list(g.units),
                "rate_hz": g.rate_hz, "timeout_s": g.timeout_s, "y_dev_max": g.y_dev_max.tolist(),
            }
            for g in gains.groups
        },
        "trim": {
            "x_trim": gains.x_trim.tolist(), "u_trim_rad": gains.u_trim_rad.tolist(),
            "y_trim": {g.name: g.y_trim.tolist() for g in gains.groups},
        },
        "float": {
            "A": gains.A.tolist(), "B": gains.B.tolist(), "K": gains.K.tolist(),
            **({"B_couple": gains.B_couple.tolist()} if gains.B_couple is not None else {}),
            "C": {g.name: g.C.tolist() for g in gains.groups},
            "L": {g.name: g.L.tolist() for g in gains.groups},
        },
        **({"allocation": _allocation_document(gains.allocation)} if gains.allocation is not None else {}),
        "fixed": _fixed_document(quantize(gains)),
    }


def dumps(gains: Gains) -> str:
    """Gains-file text for ``gains``: deterministic, and ``Gains.load`` reads it back exactly."""
    header = (f"drogue-hil flight-controller gains, schema {SCHEMA_VERSION}.\n"
              "Written by flight_controller.gains.dumps; [fixed] is derived from [float] and "
              "checked on load.")
    return toml_writer.dumps(to_document(gains), header=header)
