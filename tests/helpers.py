"""Small builders shared by the plant tests (no physics asserted here)."""

from __future__ import annotations

import numpy as np

from plant.drogue import AERO_DRAG_AREA
from plant.environment import Environment, make_environment
from plant.model import build_model


def still_air(n_points: int = 401) -> Environment:
    return make_environment(np.zeros(3), n_points)


def stream(w_inf_T, n_points: int = 401) -> Environment:
    return make_environment(w_inf_T, n_points)


def chain(n=20, length=10.0, rho_l=1.0, drogue_mass=0.0, drag=False, bending=False, cds=0.0, **kw):
    """A hose model with simple round numbers (air at sea level)."""
    args = dict(
        segments=n, length_m=length, linear_density_kg_per_m=rho_l, outer_diameter_m=0.067,
        inner_diameter_m=0.05, youngs_modulus_pa=13.8e6, drogue_mass_kg=drogue_mass,
        tow_point_T_m=(0.0, 0.0, 0.0), density_kg_m3=1.225, kinematic_viscosity_m2_s=1.46e-5,
        gravity_mps2=9.81, drag=drag, bending=bending, aero_model=AERO_DRAG_AREA, drag_area_m2=cds,
    )
    args.update(kw)
    return build_model(**args)


def start_by_hand(children: dict, tmp_path, common: list[str], env: dict, plant_ep: str,
                  controller_connect: list[str]) -> None:
    """Plant and controller started as two terminals would (``drogue-hil plant`` listening on
    ``plant_ep``, ``drogue-hil controller`` connecting to each of ``controller_connect``), with
    their reports and logs in ``tmp_path``, as launcher children (``drogue_hil.launcher.Child``)
    put into ``children`` before each starts, so the caller can summarise them as the launcher
    does, wait for them and kill whatever is left even if a start fails."""
    import subprocess
    import sys

    from drogue_hil.launcher import Child

    cli = [sys.executable, "-m", "drogue_hil.cli"]
    argv = {"plant": ["plant", *common, "--zenoh-listen", plant_ep],
            "controller": ["controller", *common, *(a for ep in controller_connect for a in ("--zenoh-connect", ep))]}
    for name, args in argv.items():
        c = children[name] = Child(name, [], tmp_path / f"{name}.json", tmp_path / f"{name}.log")
        with open(c.log, "w") as log:
            c.proc = subprocess.Popen(cli + args + ["--report", str(c.report)], stdout=subprocess.DEVNULL,
                                      stderr=log, env=env)
