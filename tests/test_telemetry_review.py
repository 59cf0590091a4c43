"""Post-flight review: metrics recomputed from a recording equal the plant's on the same samples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drogue_hil.cli import main as cli_main
from drogue_hil.metrics import deviation_metrics, trajectory_digest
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
    lat = np.concatenate([on.fed[f"/link/{c}/latency_ms"][1][:, 0] for c in ("plant", "controller")])
    assert got["latency_ms"]["max"] == lat.max()


def test_two_recordings_compare_controlled_and_uncontrolled(runs, capsys):
    d, (_, on_path), (off, off_path) = runs
    out_dir = d / "two"
    assert review.main([str(off_path), str(on_path), "--out", str(out_dir)]) == 0
    err = capsys.readouterr().err
    assert "reading" in err  # progress on stderr
    for name in ("displacement.png", "fins.png", "latency.png", "report.md"):
        assert (out_dir / name).stat().st_size > 0, name
    report = (out_dir / "report.md").read_text()
    assert "](displacement.png)" in report and "| control | False | True |" in report
    runs_ = [review.Run(review.read_recording(p, review._WANTED)) for p in (on_path, off_path)]
    assert [r.label for r in runs_] == ["controlled", "uncontrolled"]
    assert runs_[1].metrics()["trajectory_digest"] == _expected(off)[1]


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
