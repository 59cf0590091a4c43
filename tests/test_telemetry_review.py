"""Post-flight review: metrics recomputed from a recording equal the plant's on the same samples."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from drogue_hil.cli import main as cli_main
from telemetry.metrics import deviation_metrics, trajectory_digest
from link import records
from link.signing import SigningKey
from telemetry import review
from telemetry.recorder import Recorder
from telemetry.synthetic import make_traffic


def _record(path, traffic, key):
    with Recorder(path, None, key=key) as rec:
        for k, p, t in traffic.payloads:
            rec.on_payload(k, p, t)
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    key = SigningKey.generate()
    d = tmp_path_factory.mktemp("review")
    on = make_traffic(0.6, key=key, seed=1, control=True, settling_s=0.25)
    off = make_traffic(0.6, key=key, seed=2, control=False, settling_s=0.25)
    return d, (on, _record(d / "on.rrd", on, key)), (off, _record(d / "off.rrd", off, key))


def _expected(traffic):
    t_ns, p = traffic.fed["/plant/p_TD_T"]
    ri = traffic.run_info
    m = deviation_metrics(t_ns * 1e-9, p, ri["reference_position_m"], ri["settling_s"], ri["capture_radius_m"])
    return m, trajectory_digest(p)


def test_json_metrics_equal_deviation_metrics_on_the_fed_samples(runs, capsys):
    d, (on, on_path), _ = runs
    assert cli_main(["review", str(on_path), "--out", str(d / "one"), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""  # quiet under --json
    out = json.loads(captured.out)
    (got,) = out["recordings"]
    m, digest = _expected(on)
    for k, v in m.items():
        assert got[k] == v, k  # bit-equal: the float64 positions and ns times survive the recording
    assert got["trajectory_digest"] == digest
    assert got["control"] is True and got["scenario"] == "synthetic"
    assert got["samples"] == len(on.fed["/plant/p_TD_T"][0])
    # lockstep: no wall-clock latency, said so instead of plotted
    assert got["mode"] == "lockstep" and got["latency_ms"] is None
    assert any("lockstep" in n and "no histogram" in n for n in got["notes"])
    assert not (d / "one" / "latency.png").exists()


def test_two_recordings_compare_controlled_and_uncontrolled(runs, capsys, monkeypatch):
    d, (_, on_path), (off, off_path) = runs
    out_dir = d / "two"
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # a terminal: the progress bar shows
    assert review.main([str(off_path), str(on_path), "--out", str(out_dir)]) == 0
    captured = capsys.readouterr()
    assert "review" in captured.err and "step" in captured.err  # tqdm, on stderr
    assert "step" not in captured.out and captured.out.startswith(str(off_path))
    for name in ("displacement.png", "fins.png", "report.md"):
        assert (out_dir / name).stat().st_size > 0, name
    report = (out_dir / "report.md").read_text()
    assert "](displacement.png)" in report and "| control | False | True |" in report
    runs_ = [review.Run(review.read_recording(p, review._WANTED)) for p in (on_path, off_path)]
    # legends name each run: scenario, profile (none recorded here), arm, seed
    assert [r.label for r in runs_] == ["synthetic · profile ? · controlled · seed 1",
                                        "synthetic · profile ? · uncontrolled · seed 2"]
    assert f"| | {runs_[1].label} | {runs_[0].label} |" in report
    assert review.FIN_FORCE_NOTE in report
    assert runs_[1].metrics()["trajectory_digest"] == _expected(off)[1]


def test_quiet_and_json_keep_progress_off_stdout(runs, capsys, monkeypatch):
    d, (_, on_path), _ = runs
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert review.main([str(on_path), "--out", str(d / "q"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert review.main([str(on_path), "--out", str(d / "j"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["recordings"][0]["control"] is True  # stdout: the one JSON object


def test_two_runs_that_read_alike_are_told_apart_by_their_files(runs):
    d, (_, on_path), _ = runs
    twin = d / "twin" / "on.rrd"
    twin.parent.mkdir(exist_ok=True)
    twin.write_bytes(on_path.read_bytes())
    a, b = (review.Run(review.read_recording(p, review._WANTED)) for p in (on_path, twin))
    la, lb = review._labels([a, b])
    assert la != lb and la.startswith(a.label) and "twin/on.rrd" in lb


def test_missing_file_exits_2_with_a_message(tmp_path, capsys):
    assert review.main([str(tmp_path / "nope.rrd"), "--out", str(tmp_path)]) == 2
    assert "nope.rrd: no such file" in capsys.readouterr().err


def test_not_a_recording_exits_2(tmp_path, capsys):
    f = tmp_path / "x.rrd"
    f.write_text("hello\n")
    assert review.main([str(f), "--json"]) == 2
    captured = capsys.readouterr()
    assert "not a readable Rerun recording" in captured.err and captured.out == ""


def test_recording_without_plant_data_exits_2(tmp_path, capsys):
    with Recorder(tmp_path / "r.rrd", None, key=None) as rec:
        rec.on_payload("telemetry/run_info", records.encode(
            "run_info", 0, {"reference_position_m": [0.0, 0.0, 0.0], "settling_s": 0.0, "capture_radius_m": 1.0}), 0)
    assert review.main([str(tmp_path / "r.rrd"), "--out", str(tmp_path / "o")]) == 2
    assert "no plant data" in capsys.readouterr().err


def test_recording_without_run_info_exits_2(tmp_path, capsys):
    with Recorder(tmp_path / "r.rrd", None, key=None) as rec:
        rec.on_payload("telemetry/plant", records.encode("plant", 0, {"p_TD_T": [1.0, 2.0, 3.0]}), 0)
    assert review.main([str(tmp_path / "r.rrd"), "--out", str(tmp_path / "o")]) == 2
    assert "no run_info" in capsys.readouterr().err


def test_realtime_latency_is_per_frame_receive_minus_epoch_minus_t(tmp_path):
    """Each sensor frame's and fin command's one-way delay comes back exactly, ns for ns, from the
    receive stamps (stored on the wall clock) and run_info's epoch."""
    key = SigningKey.generate()
    tr = make_traffic(0.3, key=key, mode="realtime", epoch_ns=7_000_000_123)
    path = _record(tmp_path / "rt.rrd", tr, key)
    run = review.Run(review.read_recording(path, review._WANTED))
    for stream, k in (("imu", "sensors/imu"), ("attitude", "sensors/attitude"), ("dgps", "sensors/dgps"),
                      ("fins", "cmd/fins")):
        np.testing.assert_array_equal(np.sort(run.latency[stream]), np.sort(tr.delay_ns[k]) * 1e-6, err_msg=stream)
    m = run.metrics()
    assert m["latency_ms"]["imu"]["max"] == tr.delay_ns["sensors/imu"].max() * 1e-6
    assert m["latency_ms"]["imu"]["n"] == tr.counts["sensors/imu"]
    out = review.review([path], tmp_path / "out")
    assert (tmp_path / "out" / "latency.png").stat().st_size > 0 and "latency" in out["plots"]


def test_nan_latency_and_no_mode_do_not_crash(tmp_path):
    """A link record whose latency is NaN (the plant's in lockstep) is skipped; with no mode the
    finite values of the link records are what is left."""
    with Recorder(tmp_path / "r.rrd", None, key=None) as rec:
        rec.on_payload("telemetry/run_info", records.encode(
            "run_info", 0, {"reference_position_m": [0.0, 0.0, 0.0], "settling_s": 0.0, "capture_radius_m": 1.0}), 0)
        for i in range(3):
            rec.on_payload("telemetry/plant", records.encode("plant", i * 10_000_000, {"p_TD_T": [0.1 * i, 0.0, 0.0]}), i)
        for i, lat in enumerate((float("nan"), 0.75, float("nan"))):
            rec.on_payload("telemetry/link/plant", records.encode(
                "link", i * 1_000_000_000, {"sent": [1.0], "latency_ms": lat}, streams=["imu"]), 5 + i)
        rec.on_payload("telemetry/link/controller", records.encode(
            "link", 0, {"sent": [1.0], "latency_ms": float("nan")}, streams=["fins"]), 9)
    out = review.review([tmp_path / "r.rrd"], tmp_path / "o")
    (m,) = out["recordings"]
    assert m["latency_ms"] == {"plant": {"p50": 0.75, "p99": 0.75, "max": 0.75, "n": 1}}
    assert m["control"] is None  # no fin commands, nothing declared
    assert (tmp_path / "o" / "report.md").exists()


@pytest.mark.parametrize(("modes", "expected"), [
    ([1, 1, 2, 1], True), ([0, 0, 0], False), ([0, 2, 2, 0], False), ([2, 2], None), ([], None), (None, None),
    ([0, 1, 0], True), ([0.0, float("nan")], False)])
def test_control_from_fin_modes(modes, expected):
    arr = None if modes is None else np.asarray(modes, dtype=float)
    assert review.control_from_fin_modes(arr) is expected


def test_fin_commands_overrule_a_wrong_run_info(tmp_path):
    key = SigningKey.generate()
    tr = make_traffic(0.2, key=key, control=False)  # PASSIVE fin commands
    ri = tr.run_info
    lie = records.encode("run_info", 0, {k: ri[k] for k in ("reference_position_m", "settling_s", "capture_radius_m")},
                         **{**ri["meta"], "control": True})
    tr.payloads = [("telemetry/run_info", lie, 0) if k == "telemetry/run_info" else (k, p, t) for k, p, t in tr.payloads]
    run = review.Run(review.read_recording(_record(tmp_path / "l.rrd", tr, key), review._WANTED))
    assert run.control is False and run.arm == "uncontrolled" and "uncontrolled" in run.label
    assert any("run_info says control=True but the fin commands say control=False" in n for n in run.notes)


@pytest.mark.parametrize(("on", "spans"), [
    ([0, 1, 1, 0, 0, 1], [(0.1, 0.3), (0.5, 0.5)]), ([0, 0, 0, 0, 0, 0], []), ([1, 1, 1, 1, 1, 1], [(0.0, 0.5)])])
def test_mode_spans_run_from_first_sample_to_the_next_after(on, spans):
    t = np.arange(6) * 0.1
    got = review.mode_spans(t, np.asarray(on, bool))
    assert len(got) == len(spans) and all(g == pytest.approx(w) for g, w in zip(got, spans))


def _fin_recording(path, n=400, failsafe_from=250):
    """Plant records whose forward fin turns through the seam: achieved in [0, 2 pi) as the plant
    reports it, command in (-pi, pi] one step ahead; fail-safe from record ``failsafe_from`` on;
    controller records with a degraded watchdog for records 100..149."""
    with Recorder(path, None, key=None) as rec:
        rec.on_payload("telemetry/run_info", records.encode(
            "run_info", 0, {"reference_position_m": [0.0, 0.0, 0.0], "settling_s": 0.0, "capture_radius_m": 1.0},
            scenario="spin", seed=3, profile="physics", mode="lockstep", control=True), 0)
        for k in range(n):
            t = k * 10_000_000
            true = np.radians([100.0 + 1.5 * k, 40.0 - 1.0 * k])  # fwd 100 -> 698.5 deg, aft 40 -> -359 deg
            fields = {"p_TD_T": [0.0, 0.01 * k, 0.0], "fin_rad": np.mod(true, 2 * np.pi),
                      "fin_cmd_rad": np.remainder(true + np.radians(1.5) + np.pi, 2 * np.pi) - np.pi,
                      "failsafe": float(k >= failsafe_from)}
            rec.on_payload("telemetry/plant", records.encode("plant", t, fields), k)
            rec.on_payload("telemetry/controller", records.encode(
                "controller", t, {"watchdog_mode": 1.0 if 100 <= k < 150 else 0.0, "fin_mode": 1.0}), k)
            if k % 97 == 0:
                rec.flush()  # the fins entity must stay continuous across flushes
    return path


def test_fin_angles_are_unwrapped_on_one_turn_in_the_review_and_the_recording(tmp_path):
    path = _fin_recording(tmp_path / "spin.rrd")
    run = review.Run(review.read_recording(path, review._WANTED))
    (t, ach, _, what_a), (_, cmd, _, what_c) = review._fin_traces(run)
    assert (what_a, what_c) == ("achieved", "commanded")
    k = np.arange(400)
    np.testing.assert_allclose(ach[:, 0], 100.0 + 1.5 * k, atol=1e-9)  # through 360 and beyond, no jump
    np.testing.assert_allclose(ach[:, 1], 40.0 - 1.0 * k, atol=1e-9)
    np.testing.assert_allclose(cmd - ach, 1.5, atol=1e-9)  # the command one step ahead, on the same turn
    # the recorder's fins/* entities (what the blueprint shows): the same numbers, across 5 flushes
    r = review.read_recording(path, ["/fins/forward_deg", "/fins/aft_deg"])
    fwd, aft = r.entities["/fins/forward_deg"].scalars(), r.entities["/fins/aft_deg"].scalars()
    np.testing.assert_allclose(fwd, np.stack([cmd[:, 0], ach[:, 0]], axis=1), atol=1e-9)
    np.testing.assert_allclose(aft, np.stack([cmd[:, 1], ach[:, 1]], axis=1), atol=1e-9)
    assert run.spans == {"controller degraded": [pytest.approx((1.0, 1.5))], "controller fail-safe": [],
                         "plant fail-safe": [pytest.approx((2.5, 3.99))]}
    assert run.label == "spin · physics · controlled · seed 3"
    out = review.review([path], tmp_path / "out")
    assert (tmp_path / "out" / "fins.png").stat().st_size > 0 and out["notes"] == [review.FIN_FORCE_NOTE]
