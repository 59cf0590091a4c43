"""``drogue-hil design`` refuses gains the nonlinear plant cannot fly, and writes nothing then."""

import csv
import json
import os
import subprocess
import sys

from drogue_hil.config import CONFIG_DIR


def design(*args):
    p = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "design", *args, "--json"], capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    return p.returncode, (json.loads(p.stdout) if p.returncode == 0 else None), p.stderr


def test_shipped_design_passes_the_nonlinear_check(tmp_path):
    out = tmp_path / "gains.toml"
    rc, r, err = design("combined", "--out", str(out))
    assert rc == 0, err
    c = r["nonlinear_check"]
    assert c["passed"] and c["peak_radial_m"] < c["limit_m"]
    assert out.exists() and not list(tmp_path.glob("*candidate*"))


def test_gains_that_pass_the_linear_checks_but_wander_are_refused(tmp_path):
    """Three times the fin forces with softer position weight: stable on the full linear plant,
    but on the nonlinear plant with sensor noise the drogue wanders off the wake equilibrium."""
    rows = list(csv.reader(open(CONFIG_DIR / "aero" / "strake_fins.csv")))
    table = tmp_path / "fins3x.csv"
    with open(table, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(rows[0])
        for r in rows[1:]:
            w.writerow(r[:4] + [repr(3.0 * float(x)) for x in r[4:]])
    gains = tmp_path / "gains.toml"
    cfg = tmp_path / "strong_fins.toml"
    cfg.write_text(f'base = "{CONFIG_DIR / "scenarios" / "combined.toml"}"\n[fins]\ntable = "{table}"\n'
                   f'[design]\nq_position = 1.0e3\ngains_file = "{gains}"\n')
    # the base configuration's ring-angle design this case was found with (no profile: the paper
    # profile's force design holds it, and its gains file must not be the one overwritten)
    rc, _, err = design(str(cfg), "--profile", "", "--set", f"design.gains_file={gains}")
    assert rc == 2
    assert "not the nonlinear plant" in err and "Nothing written" in err
    assert not gains.exists() and not list(tmp_path.glob("*candidate*"))
