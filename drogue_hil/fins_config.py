"""The fin model and table a configuration names: ``fins.*`` keys to :class:`FinModelParams`, the
table loaded with ``fins.force_scale`` applied, and the check that the table was generated from
the model the configuration describes (its JSON sidecar), so trim and table cannot disagree.
"""

from __future__ import annotations

import dataclasses
import json
import os

from plant.fins.model import FinModelParams
from plant.fins.table import FinTable, FinTableArrays, scale_control_increments, sidecar_path

from .config import Config, config_relative
from .schema import ConfigError

#: the Fins keys that describe the fin model (each the FinModelParams field of the same name)
MODEL_KEYS = ("incidence_deg", "vortex_lift", "vortex_kv", "body_interference", "body_radius_forward_m",
              "body_radius_aft_m", "q_ratio_forward", "q_ratio_aft", "cn_max")


def fin_model_params(cfg: Config) -> FinModelParams:
    """The synthetic fin model the configuration describes (geometry: paper Fig. 10 defaults)."""
    return FinModelParams(**{key: getattr(cfg.fins, key) for key in MODEL_KEYS})


def check_table_model(cfg: Config) -> None:
    """Refuse a table whose sidecar records model parameters other than the configuration's.

    A table without a sidecar (e.g. CFD data) is taken as it is. Missing sidecar keys take the
    model defaults (the shipped table predates the layers).

    Raises
    ------
    ConfigError
        Naming ``fins.table``, the differing parameter and both values.
    """
    path = config_relative(cfg.fins.table)
    side = sidecar_path(path)
    if not os.path.exists(side):
        return
    with open(side) as fh:
        recorded = json.load(fh).get("model_parameters", {})
    want = dataclasses.asdict(fin_model_params(cfg))
    default = dataclasses.asdict(FinModelParams())
    for key, value in want.items():
        got = recorded.get(key, default[key])
        if got != value and not (isinstance(got, (int, float)) and isinstance(value, (int, float))
                                 and not isinstance(got, bool) and abs(got - value) <= 1e-12 * max(1.0, abs(value))):
            raise ConfigError(cfg.source, "fins.table",
                              f"{cfg.fins.table} was generated with {key} = {got!r} but the configuration's fin model "
                              f"has {value!r}; regenerate it (python -m plant.fins.generate_table --profile ...) "
                              "or name the matching table")


def load_config_fin_table(cfg: Config) -> FinTableArrays:
    """The configuration's fin table: checked against its model, ``fins.force_scale`` applied."""
    check_table_model(cfg)
    tab = FinTable.load(config_relative(cfg.fins.table))
    return scale_control_increments(tab, cfg.fins.force_scale)
