"""Campaigns: spec checks, the capture criterion, Wilson intervals, results that survive SIGKILL,
failed runs, spec guard, and the same digests in process and on a 2-worker Dask cluster."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drogue_hil import cli
from drogue_hil.campaign import SpecMismatch, parse_spec, plan, run_campaign
from drogue_hil.campaign.capture import capture_from_series, capture_from_summary, contact_time_s
from drogue_hil.campaign.engine import config_key
from drogue_hil.campaign.spec import toml_value
from drogue_hil.campaign.stats import wilson_interval
from drogue_hil.campaign.store import DB_NAME
from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.schema import ConfigError
from drogue_hil.simulation import simulate

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def write_spec(path: Path, *, name="t", scenario="turbulence", seeds=(1, 2), control=(True, False),
               duration_s=0.5, mode="simulate", grid=None, extra="") -> Path:
    lines = ["[campaign]", f'name = "{name}"', f'scenario = "{scenario}"', f"seeds = [{seeds[0]}, {seeds[1]}]",
             f"control = [{', '.join('true' if c else 'false' for c in control)}]", f'mode = "{mode}"',
             f"duration_s = {duration_s}", extra]
    if grid:
        lines.append("[grid]")
        lines += [f'"{k}" = {json.dumps(v)}' for k, v in grid.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def db_rows(out: Path, columns="run_id, status, trajectory_digest") -> list[tuple]:
    con = sqlite3.connect(f"file:{out / DB_NAME}?mode=ro", uri=True)
    try:
        return con.execute(f"SELECT {columns} FROM runs ORDER BY run_id").fetchall()
    finally:
        con.close()


GRID = {"turbulence.intensity": ["light", "severe"]}


@pytest.fixture(scope="module")
def client():
    """One 2-worker LocalCluster for the module (a start costs seconds). Its workers warm up in
    the background while the tests before the cluster tests run."""
    from dask.distributed import Client

    from drogue_hil.campaign.engine import _local_cluster
    from drogue_hil.campaign.worker import warm_up

    cluster = _local_cluster(2)
    c = Client(cluster)
    wake = load_config(resolve_scenario_path("wake"))
    warm = [c.submit(warm_up, wake, pure=False, workers=[w], allow_other_workers=False)
            for w in c.scheduler_info(n_workers=-1)["workers"]]
    yield c
    c.gather(warm)
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def base(tmp_path_factory, client):
    """An 8-run campaign (2 intensities x 2 seeds x 2 arms, 0.5 s) run in this process (the
    cluster starts first, so that its workers warm up meanwhile)."""
    d = tmp_path_factory.mktemp("campaign")
    p = plan(parse_spec(write_spec(d / "spec.toml", grid=GRID)))
    summary = run_campaign(p, d / "inproc", workers=0, quiet=True)
    return p, d, summary


# --- statistics and the capture criterion (pure) ---------------------------------------------------

@pytest.mark.parametrize("k,n", [(0, 20), (20, 20), (7, 20), (1, 3), (13, 40)])
def test_wilson_interval_matches_closed_form(k, n):
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 / (1 + Z95**2 / n) * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n))
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(max(centre - half, 0.0), abs=1e-12)
    assert hi == pytest.approx(min(centre + half, 1.0), abs=1e-12)
    assert wilson_interval(0, 0) is None


def _track(radial_of_t, t_end=7.0, rate_hz=100.0, angle=0.7):
    """Synthetic drogue positions about a reference: radial deviation radial_of_t(t) at a fixed angle."""
    t = np.arange(0.0, t_end + 1e-9, 1.0 / rate_hz)
    p_ref = np.array([-39.4, 12.5, 6.8])
    r = radial_of_t(t)
    p = np.tile(p_ref, (t.size, 1))
    p[:, 1] += r * math.cos(angle)
    p[:, 2] += r * math.sin(angle)
    return t, p, p_ref


def test_capture_over_the_last_second():
    rc = 0.3
    # far out until just before the last second, then inside: captured
    t, p, ref = _track(lambda t: np.where(t < 5.99, 0.9, 0.2))
    c = capture_from_series(t, p, ref, rc)
    assert c.captured and c.radial_m == pytest.approx(0.2) and c.t_s == pytest.approx(6.0)
    # one excursion past Rc inside the last second (its first sample included): not captured
    for t_bump in (6.0, 6.5, 7.0):
        t, p, ref = _track(lambda t, tb=t_bump: np.where(np.isclose(t, tb), 0.31, 0.1))
        c = capture_from_series(t, p, ref, rc)
        assert not c.captured and c.radial_m == pytest.approx(0.31)
    # exactly at Rc counts as captured (at most Rc)
    t, p, ref = _track(lambda t: np.full_like(t, rc))
    assert capture_from_series(t, p, ref, rc).captured


def test_capture_at_the_probe_contact_time():
    cfg = load_config(resolve_scenario_path("bow_wave"))
    b = cfg.bow_wave
    t_contact = b.start_s + (b.start_behind_drogue_m - b.stop_behind_drogue_m) / b.closing_speed_mps
    assert contact_time_s(cfg, 7.0) == pytest.approx(t_contact)
    assert contact_time_s(cfg, 3.0) == 3.0  # clipped to the run
    assert contact_time_s(load_config(resolve_scenario_path("turbulence")), 7.0) is None
    # a linear drift: the radial deviation at contact is interpolated exactly between samples
    for slope, captured in ((0.04, True), (0.05, False)):
        t, p, ref = _track(lambda t, s=slope: s * t)
        c = capture_from_series(t, p, ref, 0.3, t_contact)
        assert c.radial_m == pytest.approx(slope * t_contact, rel=1e-12)
        assert c.captured is captured
    # far off before and after contact, inside at contact: captured (the last second does not matter)
    t, p, ref = _track(lambda t: np.where(np.abs(t - t_contact) < 0.05, 0.1, 2.0))
    assert capture_from_series(t, p, ref, 0.3, t_contact).captured
    assert not capture_from_series(t, p, ref, 0.3).captured


def test_capture_bound_without_series():
    def summary(peak, fy, fz):
        return {"peak_deviation_m": {"radial": peak}, "final_deviation_m": {"y": fy, "z": fz}, "duration_s": 7.0}

    assert capture_from_summary(summary(0.25, 0.1, 0.1), 0.3, 0.0).captured is True
    assert capture_from_summary(summary(0.9, 0.3, 0.2), 0.3, 0.0).captured is False  # final radial 0.36
    assert capture_from_summary(summary(0.9, 0.1, 0.1), 0.3, 0.0).captured is None
    assert capture_from_summary(summary(0.9, 0.3, 0.2), 0.3, 0.0, t_contact_s=6.0).captured is None
    assert capture_from_summary(summary(0.25, 0.1, 0.1), 0.3, 6.5).captured is None  # peak misses [6, 7]


# --- the spec -------------------------------------------------------------------------------------

def test_spec_errors_name_file_key_and_value(tmp_path, capsys):
    bad = write_spec(tmp_path / "bad.toml", grid={"turbulence.intensity": ["light", "extreme"]})
    with pytest.raises(ConfigError) as e:
        plan(parse_spec(bad))
    assert str(bad) in str(e.value) and "grid.turbulence.intensity" in str(e.value) and "'extreme'" in str(e.value)
    seeds = write_spec(tmp_path / "seeds.toml", seeds=(5, 1))
    with pytest.raises(ConfigError, match=r"seeds\.toml: campaign\.seeds: .*\[5, 1\]"):
        parse_spec(seeds)
    unknown = write_spec(tmp_path / "unknown.toml", extra="sedes = [1, 2]")
    with pytest.raises(ConfigError, match=r"unknown\.toml: campaign\.sedes: unknown key"):
        parse_spec(unknown)
    nokey = write_spec(tmp_path / "nokey.toml", grid={"turbulence.intensitty": ["light"]})
    with pytest.raises(ConfigError, match=r"nokey\.toml: grid\.turbulence\.intensitty: .*unknown key"):
        plan(parse_spec(nokey))
    # the command line: exit code 2 and the message on stderr, nothing on stdout
    assert cli.main(["campaign", str(bad), "--out", str(tmp_path / "o"), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "grid.turbulence.intensity" in err and "extreme" in err
    assert not (tmp_path / "o").exists()


_scalars = (st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12) | st.booleans()
            | st.integers(-2**63, 2**63 - 1) | st.floats(allow_nan=False, allow_infinity=False))


@settings(max_examples=100, deadline=None)
@given(st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4), max_leaves=8))
def test_grid_values_round_trip_through_set_strings(v):
    # a grid value reaches the config as a --set KEY=VALUE string: it must read back as itself
    assert tomllib.loads(f"v = {toml_value(v)}")["v"] == v


def test_shipped_campaigns_are_valid():
    from drogue_hil.config import CONFIG_DIR

    files = {f.stem: f for f in (CONFIG_DIR / "campaigns").glob("*.toml")}
    assert {"wake", "bow_wave", "turbulence", "combined"} <= set(files)
    for name, f in files.items():
        p = plan(parse_spec(f))
        assert p.spec.seeds == (1, 20) and set(p.spec.control) == {True, False}
        assert len(p.runs) == 40 * len(p.spec.grid_points())
        if name in ("wake", "bow_wave", "turbulence", "combined"):
            assert p.configs[0].meta.name == name and not p.spec.grid


def test_a_different_spec_on_the_same_dir_is_refused(base, tmp_path):
    p, d, _ = base
    other = plan(parse_spec(write_spec(tmp_path / "spec.toml", seeds=(1, 3), grid=GRID)))
    with pytest.raises(SpecMismatch, match="differing in: seeds"):
        run_campaign(other, d / "inproc", workers=0, quiet=True)
    with pytest.raises(SpecMismatch, match="differing in: profile"):
        run_campaign(plan(p.spec, profile="physics"), d / "inproc", workers=0, quiet=True)
    assert len(db_rows(d / "inproc")) == len(p.runs)


# --- running ----------------------------------------------------------------------------------------

def test_summary_groups_csv_and_rerun(base, capsys):
    p, d, s = base
    out = d / "inproc"
    assert (s["runs"], s["completed"], s["failed"], s["executed"]) == (8, 8, 0, 8)
    assert json.loads((out / "summary.json").read_text())["groups"] == json.loads(json.dumps(s["groups"]))
    assert [g["params"] for g in s["groups"]] == [
        {"turbulence.intensity": i, "control": c} for i in ("light", "severe") for c in (True, False)]
    rows = {r[0]: r for r in db_rows(out, "run_id, peak_radial_m, captured, control")}
    for g in s["groups"]:
        i = ["light", "severe"].index(g["params"]["turbulence.intensity"])
        sel = [r for r in rows.values() if r[0].startswith(f"p{i}-") and bool(r[3]) == g["params"]["control"]]
        assert g["n"] == 2
        assert g["peak_radial_m"]["median"] == pytest.approx(np.median([r[1] for r in sel]))
        k = sum(r[2] for r in sel)
        assert g["capture_rate"] == k / 2 and g["capture_rate_ci95"] == pytest.approx(list(wilson_interval(k, 2)))
        assert ("suppression" in g) == g["params"]["control"]
        if g["params"]["control"]:
            ratios = [1 - rows[f"p{i}-s{seed}-ctrl"][1] / rows[f"p{i}-s{seed}-free"][1] for seed in (1, 2)]
            assert g["suppression"]["median"] == pytest.approx(np.median(ratios))
    csv_lines = (out / "runs.csv").read_text().splitlines()
    con = sqlite3.connect(out / DB_NAME)
    cols = [c[1] for c in con.execute("PRAGMA table_info(runs)")]
    con.close()
    assert csv_lines[0].split(",") == cols and len(csv_lines) == 9
    assert {"turbulence.intensity", "seed", "control", "trajectory_digest", "captured"} <= set(cols)
    for png in s["plots"]:
        assert Path(png).stat().st_size > 10_000
    # the same command again: nothing to run, one JSON object on stdout
    assert cli.main(["campaign", p.spec.source, "--out", str(out), "--workers", "0", "--quiet", "--json"]) == 0
    stdout = capsys.readouterr().out
    again = json.loads(stdout)
    assert stdout.count("\n") == 1 and (again["executed"], again["skipped"], again["completed"]) == (0, 8, 8)


def test_failing_run_is_recorded_and_the_campaign_goes_on(tmp_path):
    # a 3 ms step does not divide the 10 ms record period: the plant side refuses it at set-up
    spec = write_spec(tmp_path / "spec.toml", scenario="wake", seeds=(1, 1), control=(True,),
                      grid={"integration.dt_ns": [3_000_000, 2_500_000]})
    p = plan(parse_spec(spec))
    s = run_campaign(p, tmp_path / "out", workers=0, quiet=True, plots=False)
    assert (s["completed"], s["failed"]) == (1, 1)
    rows = db_rows(tmp_path / "out", "run_id, status, error, trajectory_digest")
    assert rows[0][:2] == ("p0-s1-ctrl", "failed") and "ValueError" in rows[0][2] and "3000000" in rows[0][2]
    assert rows[0][3] is None and rows[1][1] == "ok" and rows[1][3]
    assert [g["failed"] for g in s["groups"]] == [1, 0] and s["groups"][0]["n"] == 0
    again = run_campaign(p, tmp_path / "out", workers=0, quiet=True, plots=False)
    assert (again["executed"], again["failed"]) == (0, 1)
    retried = run_campaign(p, tmp_path / "out", workers=0, quiet=True, plots=False, retry_failed=True)
    assert (retried["executed"], retried["failed"]) == (1, 1) and len(db_rows(tmp_path / "out")) == 2


def test_resume_after_sigkill_loses_nothing_committed(tmp_path):
    spec = write_spec(tmp_path / "spec.toml", name="kill", scenario="wake", seeds=(1, 8))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "drogue_hil.cli", "campaign", str(spec), "--out", str(out),
                             "--workers", "0", "--quiet", "--no-plots", "--json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    deadline = time.monotonic() + 120.0
    n = 0
    try:
        while n < 1:  # poll the database until a row is committed
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no row committed in 120 s"
            if (out / DB_NAME).exists():
                try:
                    n = len(db_rows(out))
                except sqlite3.OperationalError:  # the table is not there yet
                    n = 0
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    before = db_rows(out)
    assert 1 <= len(before) < 16, "the campaign finished before it was killed: nothing tested"
    con = sqlite3.connect(out / DB_NAME)
    assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    con.close()
    assert all(status == "ok" and len(digest) == 16 for _, status, digest in before)
    s = run_campaign(plan(parse_spec(spec)), out, workers=0, quiet=True, plots=False)
    after = db_rows(out)
    assert s["executed"] == 16 - len(before) and s["completed"] == 16 and len(after) == 16
    assert len({r[0] for r in after}) == 16 and set(before) <= set(after)


def test_same_digests_in_process_and_on_two_workers(base, client):
    p, d, _ = base
    s2 = run_campaign(p, d / "two", scheduler=client.scheduler.address, quiet=True, plots=False)
    assert s2["workers"] == 2 and s2["completed"] == 8
    assert db_rows(d / "two") == db_rows(d / "inproc")
    # and equal to a plain in-process simulate with nothing reused
    run = next(r for r in p.runs if r.run_id == "p1-s2-ctrl")
    plain = simulate(p.configs[run.point], control=True, seed=2, duration_s=0.5)
    assert dict((r[0], r[2]) for r in db_rows(d / "two"))["p1-s2-ctrl"] == plain["trajectory_digest"]
    # the workers ran with one OpenBLAS thread and kept both configurations prepared
    from drogue_hil.campaign.worker import cache_info

    info = client.run(cache_info)
    assert all(i["openblas_threads"] == "1" for i in info.values())
    assert set().union(*(i["configs"] for i in info.values())) == {config_key(c) for c in p.configs}


def test_lockstep_run_on_a_worker_equals_simulate(tmp_path, client):
    # plant and controller as processes over the link, launched from a Dask worker's thread
    spec = write_spec(tmp_path / "spec.toml", scenario="wake", seeds=(1, 1), control=(True,), mode="lockstep",
                      duration_s=0.5)
    p = plan(parse_spec(spec))
    s = run_campaign(p, tmp_path / "out", client=client, quiet=True, plots=False)
    assert s["completed"] == 1, db_rows(tmp_path / "out", "error")
    (run_id, digest, basis), = db_rows(tmp_path / "out", "run_id, trajectory_digest, capture_basis")
    assert digest == simulate(p.configs[0], control=True, seed=1, duration_s=0.5)["trajectory_digest"]
    assert basis.startswith("bound") and (tmp_path / "out" / "runs" / run_id / "plant.json").exists()
