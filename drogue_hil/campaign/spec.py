"""A campaign's specification: the TOML file, checked, expanded into its runs.

::

    [campaign]
    name = "fig19"
    scenario = "combined"            # a scenario name or a TOML path (relative to this file)
    seeds = [1, 20]                  # first and last, inclusive
    control = [true, false]          # both arms on the same seeds
    mode = "simulate"                # or "lockstep" (real processes and link)
    duration_s = 7.0                 # optional, default: the scenario's
    profile = "paper"                # optional; --profile overrides it
    [grid]                           # optional; every combination; keys are config keys
    "turbulence.intensity" = ["light", "moderate", "severe"]

Every grid point is loaded as a configuration up front (profile, then the campaign's ``--set``
overrides, then the point's values), so a bad key or value fails before any run starts, with one
:class:`~drogue_hil.schema.ConfigError` naming the spec file, the key and the value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..config import Config, load_config, resolve_scenario_path
from ..schema import ConfigError, read_toml

DEFAULT_PROFILE = "paper"
MODES = ("simulate", "lockstep")
_CAMPAIGN_KEYS = ("name", "scenario", "seeds", "control", "mode", "duration_s", "profile")


@dataclass(frozen=True)
class CampaignSpec:
    """A checked campaign file. ``grid`` maps dotted config keys to their values, in file order."""

    source: str
    name: str
    scenario: str
    seeds: tuple[int, int]
    control: tuple[bool, ...]
    mode: str = "simulate"
    duration_s: float | None = None
    profile: str | None = None
    grid: dict = field(default_factory=dict)

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds[0], self.seeds[1] + 1))

    def scenario_path(self) -> Path:
        """The scenario file: a path relative to the spec file, as given, or a name under configs/scenarios/."""
        p = Path(self.scenario)
        if p.suffix == ".toml" and not p.is_absolute():
            beside = Path(self.source).resolve().parent / p
            if beside.exists():
                return beside
        try:
            return resolve_scenario_path(self.scenario)
        except ConfigError as exc:
            raise ConfigError(self.source, "campaign.scenario", f"{self.scenario!r}: {exc.problem}") from None

    def grid_points(self) -> list[dict]:
        """Every combination of the grid values, ``{config key: value}``, the last key varying fastest."""
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.grid[k] for k in keys))]


@dataclass(frozen=True)
class Run:
    """One run of a campaign: a grid point, a seed, an arm."""

    run_id: str
    point: int  #: index into :meth:`CampaignSpec.grid_points`
    params: dict  #: the grid point, ``{config key: value}``
    seed: int
    control: bool


@dataclass(frozen=True)
class Plan:
    """A spec resolved against the command line: the effective profile and overrides, every grid
    point's configuration and the list of runs."""

    spec: CampaignSpec
    profile: str
    sets: tuple[str, ...]
    scenario_path: Path
    configs: tuple[Config, ...]  #: one per grid point
    point_overrides: tuple[tuple[str, ...], ...]  #: the ``--set`` strings of each grid point (sets first)
    runs: tuple[Run, ...]

    @property
    def grid_keys(self) -> list[str]:
        return list(self.spec.grid)

    def normalized(self) -> dict:
        """What decides the campaign's results; its hash guards a results directory."""
        s = self.spec
        return {"name": s.name, "scenario": s.scenario, "seeds": list(s.seeds), "control": sorted(s.control),
                "mode": s.mode, "duration_s": s.duration_s, "grid": {k: list(v) for k, v in s.grid.items()},
                "profile": self.profile, "sets": list(self.sets)}

    def spec_hash(self) -> str:
        text = json.dumps(self.normalized(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def toml_value(v) -> str:
    """A TOML literal for a value read from TOML (for ``--set KEY=VALUE`` strings)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        # a TOML basic string: JSON escapes what TOML must have escaped, except DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(e)}" for k, e in v.items()) + "}"
    raise TypeError(f"no TOML literal for {v!r}")


def _flatten_grid(table: dict, source: str, prefix: str = "") -> dict:
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten_grid(v, source, f"{key}."))
        elif isinstance(v, list):
            if not v:
                raise ConfigError(source, f"grid.{key}", "expected a non-empty list of values, got []")
            if len(set(map(toml_value, v))) != len(v):
                raise ConfigError(source, f"grid.{key}", f"repeated values in {v!r}")
            out[key] = tuple(v)
        else:
            raise ConfigError(source, f"grid.{key}", f"expected a list of values, got {v!r}")
    return out


def parse_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file (its own keys; the grid's keys are checked by :func:`plan`)."""
    source = str(path)
    raw = read_toml(path)
    for k in raw:
        if k not in ("campaign", "grid"):
            raise ConfigError(source, k, "unknown table (known: campaign, grid)")
    c = raw.get("campaign")
    if not isinstance(c, dict):
        raise ConfigError(source, "campaign", "missing [campaign] table")
    for k in c:
        if k not in _CAMPAIGN_KEYS:
            raise ConfigError(source, f"campaign.{k}", f"unknown key (known keys here: {', '.join(_CAMPAIGN_KEYS)})")
    for k in ("name", "scenario", "seeds"):
        if k not in c:
            raise ConfigError(source, f"campaign.{k}", "missing required value")

    def string(k, v):
        if not isinstance(v, str) or not v.strip():
            raise ConfigError(source, f"campaign.{k}", f"expected a non-empty string, got {v!r}")
        return v

    name = string("name", c["name"])
    if any(ch in name for ch in "/\\") or name in (".", ".."):
        raise ConfigError(source, "campaign.name", f"{name!r}: a name, not a path")
    seeds = c["seeds"]
    if (not isinstance(seeds, list) or len(seeds) != 2
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds) or seeds[0] > seeds[1]):
        raise ConfigError(source, "campaign.seeds", f"expected [first, last] with 0 <= first <= last, got {seeds!r}")
    control = c.get("control", [True, False])
    if isinstance(control, bool):
        control = [control]
    if (not isinstance(control, list) or not control or any(not isinstance(v, bool) for v in control)
            or len(set(control)) != len(control)):
        raise ConfigError(source, "campaign.control", f"expected a list of distinct true/false, got {control!r}")
    mode = c.get("mode", "simulate")
    if mode not in MODES:
        raise ConfigError(source, "campaign.mode", f"value {mode!r} is not one of {list(MODES)}")
    duration = c.get("duration_s")
    if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                 or not math.isfinite(duration) or duration <= 0):
        raise ConfigError(source, "campaign.duration_s", f"expected a positive number of seconds, got {duration!r}")
    profile = string("profile", c["profile"]) if "profile" in c else None
    grid = raw.get("grid", {})
    if not isinstance(grid, dict):
        raise ConfigError(source, "grid", f"expected a table, got {grid!r}")
    return CampaignSpec(source=source, name=name, scenario=string("scenario", c["scenario"]),
                        seeds=(seeds[0], seeds[1]), control=tuple(control), mode=mode,
                        duration_s=None if duration is None else float(duration), profile=profile,
                        grid=_flatten_grid(grid, source))


def plan(spec: CampaignSpec, *, profile: str | None = None, sets=()) -> Plan:
    """Resolve ``spec`` with the command line's ``--profile`` (over the spec's) and ``--set``s.

    Raises
    ------
    ConfigError
        Naming the spec file and ``grid.<key>`` for a bad grid key or value, ``--set`` or
        ``--profile`` for a bad command-line value, or the scenario file for a bad scenario.
    """
    profile = profile or spec.profile or DEFAULT_PROFILE
    sets = tuple(sets)
    set_keys = {s.partition("=")[0].strip() for s in sets}
    for k in spec.grid:
        if k in set_keys:
            raise ConfigError("--set", k, f"also a grid key of {spec.source}: give it in one place")
    path = spec.scenario_path()
    base = load_config(path, profile=profile, overrides=sets)  # a bad --set or profile fails naming itself
    configs, overrides, checked = [], [], set()
    for point in spec.grid_points():
        point_sets = []
        for k, v in point.items():
            one = f"{k}={toml_value(v)}"
            if one not in checked:
                try:
                    load_config(path, profile=profile, overrides=sets + (one,))
                except ConfigError as exc:
                    problem = exc.problem if exc.source == "--set" else str(exc)
                    raise ConfigError(spec.source, f"grid.{k}",
                                      problem if repr(v) in problem else f"value {v!r}: {problem}") from None
                checked.add(one)
            point_sets.append(one)
        ov = sets + tuple(point_sets)
        try:
            configs.append(load_config(path, profile=profile, overrides=ov) if point_sets else base)
        except ConfigError as exc:
            raise ConfigError(spec.source, "grid", f"the combination {point}: {exc}") from None
        overrides.append(ov)
    runs = []
    for i, point in enumerate(spec.grid_points()):
        for seed in spec.seed_list:
            for ctrl in spec.control:
                runs.append(Run(f"p{i}-s{seed}-{'ctrl' if ctrl else 'free'}", i, point, seed, ctrl))
    return Plan(spec, profile, sets, path, tuple(configs), tuple(overrides), tuple(runs))
