"""Declarative, checked configuration: TOML tables into frozen dataclasses.

A config section is a frozen dataclass whose fields are declared with :func:`param` (unit, default,
bounds, description) or are nested section dataclasses. :func:`build` turns a TOML table into the
dataclass, refusing unknown keys, wrong types, values out of bounds and missing required values,
each with one :class:`ConfigError` naming the file, the dotted key and the problem.
:func:`check_fields` applies the same declarations to an object built in code (in
``__post_init__``), and :func:`parameter_table` lists them. This module imports nothing of the
project's: the plant and the flight controller declare their parameters with it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

_MISSING = dataclasses.MISSING


class ConfigError(ValueError):
    """A configuration file is unreadable or invalid.

    The message names the file, the dotted key and the problem.
    """

    def __init__(self, source: str | Path, key: str, problem: str):
        self.source = str(source)
        self.key = key
        self.problem = problem
        where = f"{self.source}: {key}" if key else self.source
        super().__init__(f"{where}: {problem}")


def param(
    default: Any = _MISSING,
    *,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    min_exclusive: bool = False,
    choices: tuple | None = None,
    doc: str = "",
):
    """Declare a configuration parameter.

    Parameters
    ----------
    default : any, optional
        Default value; omit for a required parameter. ``None`` makes the parameter optional.
    unit : str
        Physical unit (SI), for documentation and error messages.
    min, max : float, optional
        Inclusive bounds (``min`` exclusive when ``min_exclusive``); applied element-wise to lists.
    choices : tuple, optional
        Allowed values for strings.
    doc : str
        One-line description.
    """
    meta = dict(unit=unit, min=min, max=max, min_exclusive=min_exclusive, choices=choices, doc=doc)
    if isinstance(default, dict):
        return dataclasses.field(default_factory=lambda d=default: dict(d), metadata=meta)
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(cls):
    """Declare a nested section field whose defaults come from ``cls``."""
    return dataclasses.field(default_factory=cls, metadata={"section": True})


def read_toml(path: str | Path) -> dict:
    """Read a TOML file, raising :class:`ConfigError` naming the file on any failure."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(path, "", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"unreadable TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc}") from None


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_number(value, meta, source, key, unit_txt):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, key, f"expected a number{unit_txt}, got {value!r}")
    if math.isnan(value) or math.isinf(value):
        raise ConfigError(source, key, f"must be finite, got {value!r}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and (value < lo or (meta.get("min_exclusive") and value == lo)):
        op = ">" if meta.get("min_exclusive") else ">="
        raise ConfigError(source, key, f"value {value!r}{unit_txt} out of bounds: must be {op} {lo}")
    if hi is not None and value > hi:
        raise ConfigError(source, key, f"value {value!r}{unit_txt} out of bounds: must be <= {hi}")


def _coerce(value, tp, meta, source, key):
    unit_txt = f" {meta['unit']}" if meta.get("unit") else ""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or (origin is not None and type(None) in args):
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], meta, source, key)
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(source, key, f"expected a list, got {value!r}")
        elem_t = args[0]
        if len(args) == 2 and args[1] is Ellipsis:
            items = value
        else:
            if len(value) != len(args):
                raise ConfigError(source, key, f"expected {len(args)} values, got {len(value)}")
            items = value
        return tuple(_coerce(v, elem_t, meta, source, f"{key}[{i}]") for i, v in enumerate(items))
    if tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"expected a table, got {value!r}")
        for k, v in value.items():
            ok = isinstance(v, (int, float, str, bool)) or (
                isinstance(v, list) and all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in v))
            if not ok:
                raise ConfigError(source, f"{key}.{k}", f"expected a number, string, boolean or list of numbers, got {v!r}")
        return dict(value)
    if tp is float:
        _check_number(value, meta, source, key, unit_txt)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer{unit_txt}, got {value!r}")
        _check_number(value, meta, source, key, unit_txt)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(source, key, f"value {value!r} is not one of {list(choices)}")
        return value
    raise TypeError(f"unsupported config type {_type_name(tp)} at {key}")


def build(cls, table: dict, source: str | Path, prefix: str = ""):
    """Build a frozen section dataclass from a TOML table.

    Parameters
    ----------
    cls : type
        A dataclass declared with :func:`param` / :func:`section` fields.
    table : dict
        The parsed TOML table.
    source : str or Path
        File the table came from, for error messages.
    prefix : str
        Dotted key of the table, for error messages.
    """
    if not isinstance(table, dict):
        raise ConfigError(source, prefix.rstrip("."), f"expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in table:
        if k not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(source, f"{prefix}{k}", f"unknown key (known keys here: {known})")
    values = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        if f.metadata.get("section"):
            values[name] = build(hints[name], table.get(name, {}), source, f"{key}.")
            continue
        if name in table:
            values[name] = _coerce(table[name], hints[name], f.metadata, source, key)
        elif f.default is _MISSING and f.default_factory is _MISSING:
            unit = f.metadata.get("unit")
            raise ConfigError(source, key, f"missing required value{f' ({unit})' if unit else ''}")
    obj = cls(**values)
    check = getattr(obj, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as exc:
            raise ConfigError(source, prefix.rstrip("."), str(exc)) from None
    return obj


def checked(cls, name: str, value, source: str = "command line", key: str | None = None):
    """``value`` checked against the declaration of field ``name`` of section ``cls`` (bounds,
    type, choices), for overrides that do not come from a file."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return _coerce(value, typing.get_type_hints(cls)[name], f.metadata, source, key or name)


def deep_merge(base: dict, override: dict) -> dict:
    """Recursively merge ``override`` into a copy of ``base`` (tables merge, values replace)."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


@dataclasses.dataclass(frozen=True)
class ParamRow:
    """One declared parameter: dotted name, unit, default, bounds (nan where open), description."""

    name: str
    unit: str
    default: Any
    min: float
    max: float
    doc: str


def parameter_table(cls, prefix: str = "") -> list[ParamRow]:
    """The declared parameters of section ``cls``, nested sections flattened to dotted names, in
    declaration order (a required parameter's default is ``"(required)"``)."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("section"):
            rows += parameter_table(hints[f.name], f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not _MISSING else (
            f.default_factory() if f.default_factory is not _MISSING else "(required)")
        lo, hi = f.metadata.get("min"), f.metadata.get("max")
        rows.append(ParamRow(f"{prefix}{f.name}", f.metadata.get("unit", ""), default,
                             math.nan if lo is None else lo, math.nan if hi is None else hi,
                             f.metadata.get("doc", "")))
    return rows


_HINTS: dict[type, dict] = {}


def _check_value(where: str, v, elem: type, meta, shown, unit_txt: str):
    """``v`` as ``elem`` if it is of that kind and within the declared bounds, else ValueError."""
    if elem is str:
        if not isinstance(v, str):
            raise ValueError(f"{where} must be a string, got {shown!r}")
        if meta.get("choices") and v not in meta["choices"]:
            raise ValueError(f"{where} = {shown!r}: not one of {list(meta['choices'])}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (elem is int and not float(v).is_integer()):
        raise ValueError(f"{where} must be {'an integer' if elem is int else 'a number'}{unit_txt}, got {shown!r}")
    if not math.isfinite(v):
        raise ValueError(f"{where} = {shown!r}{unit_txt}: must be finite")
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and (v < lo or (meta.get("min_exclusive") and v == lo))) or (hi is not None and v > hi):
        lo_txt = "-inf" if lo is None else lo
        hi_txt = "inf" if hi is None else hi
        raise ValueError(f"{where} = {shown!r}{unit_txt}: out of bounds "
                         f"{'(' if meta.get('min_exclusive') else '['}{lo_txt}, {hi_txt}]{unit_txt}")
    return elem(v)


def check_fields(obj) -> None:
    """Check every declared field of the frozen dataclass ``obj`` against its declaration (type,
    bounds, choices, tuple length) and normalise it in place (ints to floats where a float is
    declared, lists to tuples), for objects built in code rather than by :func:`build`.

    Raises ``ValueError`` naming ``Class.field``, the value and the bound it breaks (``TypeError``
    for a nested section of the wrong class). A ``None`` passes where the declared type allows it.
    """
    cls = type(obj)
    hints = _HINTS.setdefault(cls, typing.get_type_hints(cls))
    for f in dataclasses.fields(obj):
        where, value, meta = f"{cls.__name__}.{f.name}", getattr(obj, f.name), f.metadata
        tp = hints[f.name]
        if meta.get("section"):
            if not isinstance(value, tp):
                raise TypeError(f"{where} must be a {_type_name(tp)}, got {value!r}")
            continue
        if "unit" not in meta and "doc" not in meta:
            continue  # not a declared parameter (bookkeeping fields)
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if (origin is typing.Union or origin is types.UnionType) and type(None) in args:
            if value is None:
                continue
            tp = next(a for a in args if a is not type(None))
            origin, args = typing.get_origin(tp), typing.get_args(tp)
        unit_txt = f" {meta['unit']}" if meta.get("unit") else ""
        if tp is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{where} must be true or false, got {value!r}")
        elif origin is tuple:
            fixed_len = not (len(args) == 2 and args[1] is Ellipsis)
            if not isinstance(value, (tuple, list)) or (fixed_len and len(value) != len(args)):
                raise ValueError(f"{where} must be {len(args) if fixed_len else 'a list of'} numbers{unit_txt}, "
                                 f"got {value!r}")
            object.__setattr__(obj, f.name, tuple(_check_value(where, v, args[0], meta, value, unit_txt)
                                                  for v in value))
        elif tp in (int, float, str):
            object.__setattr__(obj, f.name, _check_value(where, value, tp, meta, value, unit_txt))


