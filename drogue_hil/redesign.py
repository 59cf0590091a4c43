"""A controller designed for a configuration, on demand: ``drogue-hil design``'s write path, and
the per-grid-point designs of a campaign whose grid changes the plant.

:func:`design_to_file` designs (:func:`drogue_hil.design.design`), writes a candidate gains file,
checks it on the nonlinear plant (:func:`nonlinear_check`) and only then puts it in place.
:func:`gains_for` does that once per configuration: the file is named by a hash of everything the
design reads (:func:`design_key`), so a campaign run again, or another campaign over the same
points, reuses it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

import numpy as np

from .config import Config, config_relative

NONLINEAR_CHECK_S = 5.0
NONLINEAR_CHECK_LIMIT_M = 0.05

#: config sections a design depends on (the plant at trim, its sensors, the design's own keys); a
#: campaign grid key under one of them gets a design per grid point
DESIGN_SECTIONS = ("flight", "hose", "drogue", "fins", "design", "tanker", "wake", "sensors")


def nonlinear_check(cfg: Config) -> dict:
    """The config's gains on the nonlinear plant: hold the wake equilibrium on the scenario's sensors
    for :data:`NONLINEAR_CHECK_S`; passed when the peak radial deviation is at most
    :data:`NONLINEAR_CHECK_LIMIT_M` (m).

    The linear checks (full-order radius, margins) cannot see saturation, the servo rate limit
    or what sensor noise does through them; a loop that drifts off its own trim with no
    disturbance but the noise is refused (seen: a design for three times the fin force passed
    the linear checks and held 0.3 mm with ideal sensors, but wandered 0.65 m on noisy ones).
    """
    from flight_controller.law import angle_diff

    from .simulation import simulate

    c = dataclasses.replace(
        cfg, bow_wave=dataclasses.replace(cfg.bow_wave, enabled=False),
        turbulence=dataclasses.replace(cfg.turbulence, enabled=False),
        scenario=dataclasses.replace(cfg.scenario, settling_s=0.0))
    run = simulate(c, duration_s=NONLINEAR_CHECK_S)
    s = run["_series"]
    du = np.abs(angle_diff(s["cmd_rad"], s["cmd_rad"][0]))
    peak = run["peak_deviation_m"]["radial"]
    return {"duration_s": NONLINEAR_CHECK_S, "peak_radial_m": peak, "limit_m": NONLINEAR_CHECK_LIMIT_M,
            "fin_max_deg": float(np.degrees(du.max())), "passed": bool(peak <= NONLINEAR_CHECK_LIMIT_M)}


class NonlinearCheckFailed(RuntimeError):
    """The gains pass the linear checks but not the nonlinear wake hold (``check`` has the figures)."""

    def __init__(self, message: str, check: dict):
        super().__init__(message)
        self.check = check


def design_to_file(cfg: Config, path: str | Path | None = None, *, check: bool = True, keep_failed: bool = False,
                   progress=None):
    """Design the controller of ``cfg`` and write its gains to ``path`` (default: ``design.gains_file``).

    Returns ``(DesignResult, nonlinear check dict or None)``. The file appears only whole (a
    candidate is written beside it and renamed). Raises :class:`NonlinearCheckFailed` when the
    nonlinear check fails, writing nothing unless ``keep_failed``.
    """
    from .design import design, write_gains

    say = progress or (lambda m: None)
    final = config_relative(cfg.design.gains_file if path is None else str(path))
    final.parent.mkdir(parents=True, exist_ok=True)
    r = design(cfg, progress=progress)
    candidate = final.with_name(final.stem + f".candidate-{os.getpid()}.toml")
    cand_cfg = dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, gains_file=str(candidate)))
    write_gains(r, cand_cfg)
    result = None
    try:
        if check:
            say(f"nonlinear check: {NONLINEAR_CHECK_S:g} s in the tanker wake")
            result = nonlinear_check(cand_cfg)
            if not result["passed"] and not keep_failed:
                raise NonlinearCheckFailed(
                    f"the gains pass the linear checks but not the nonlinear plant: in the tanker wake alone, "
                    f"with the scenario's sensors, the controlled drogue moves {result['peak_radial_m']:.3f} m (limit "
                    f"{result['limit_m']} m; fins up to {result['fin_max_deg']:.0f} deg from trim). Nothing written; "
                    f"soften the weights (design.bryson_position_m, design.bryson_force_n)", result)
        os.replace(candidate, final)
    finally:
        Path(candidate).unlink(missing_ok=True)
    return r, result


def design_key(cfg: Config) -> str:
    """SHA-256 (hex, 16 chars) of what a design of ``cfg`` reads: the :data:`DESIGN_SECTIONS` and
    the scenario's sensor choice (the nonlinear check runs on them); not the gains file's name."""
    d = dataclasses.replace(cfg.design, gains_file="")
    parts = [repr(getattr(cfg, s) if s != "design" else d) for s in DESIGN_SECTIONS]
    parts.append(repr(cfg.scenario.ideal_sensors))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def needs_design(keys) -> bool:
    """True when any of the dotted config ``keys`` changes what a design reads (the gains file's
    own key excluded: naming one means using it)."""
    keys = list(keys)
    if "design.gains_file" in keys:
        return False
    return any(k.split(".", 1)[0] in DESIGN_SECTIONS for k in keys)


def gains_for(cfg: Config, cache_dir: str | Path, progress=None) -> tuple[Path, dict | None, bool]:
    """The gains file designed for ``cfg`` in ``cache_dir`` (made if missing): ``(path, nonlinear
    check or None when reused, designed now)``. A design that fails the nonlinear check is kept
    (the campaign measures what it does) and its check returned."""
    path = Path(cache_dir) / f"gains-{design_key(cfg)}.toml"
    if path.exists():
        return path, None, False
    _, check = design_to_file(cfg, path, keep_failed=True, progress=progress)
    return path, check, True
