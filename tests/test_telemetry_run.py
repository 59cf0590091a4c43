"""End to end: one real lockstep run (plant, controller, recorder as processes), then its files.

``drogue-hil run wake --mode lockstep --duration 1`` once per module. Lockstep publishers block, so
nothing may be missing: every count in the recording and the .tlog must equal what the processes
say they sent, and the review's metrics, recomputed from the recording, must equal the plant's
summary bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"  # before mavutil is imported: the ground station listens for MAVLink 2

import numpy as np
import pytest
from pymavlink import mavutil

from drogue_hil.config import load_config, resolve_scenario_path
from link.geodetic import GeodeticOrigin
from telemetry import review
from telemetry.rrdread import read_recording
from telemetry.tlog import count_by_type, read_tlog

ROOT = Path(__file__).resolve().parents[1]
_GROUND_STATION: list = []  # what the run fixture's ground station received
SCENARIO, DURATION_S = "wake", 1.0
pytestmark = pytest.mark.timeout(180)


class GroundStation:
    """pymavlink listening on udpin at a free port, as MAVProxy does, collecting until POWEROFF."""

    def __init__(self):
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
        self.port = self.conn.port.getsockname()[1]
        self.msgs = []
        self.done = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        deadline = time.monotonic() + 150.0
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                self.msgs.append(m)
                if m.get_type() == "HEARTBEAT" and m.system_status == mavutil.mavlink.MAV_STATE_POWEROFF:
                    break
        self.done.set()

    def of(self, name):
        return [m for m in self.msgs if m.get_type() == name]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    gs = GroundStation()
    p = subprocess.run([sys.executable, "-m", "drogue_hil.cli", "run", SCENARIO, "--mode", "lockstep",
                        "--duration", repr(DURATION_S), "--out", str(out), "--json",
                        "--gcs", f"udp:127.0.0.1:{gs.port}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 0, f"drogue-hil run failed ({p.returncode}):\n{p.stderr[-3000:]}"
    assert gs.done.wait(10.0), "the ground station never saw the stream's POWEROFF heartbeat"
    gs.conn.close()
    _GROUND_STATION.append(gs)
    summary = json.loads((out / "summary.json").read_text())
    assert not summary.get("failed"), summary.get("error")
    assert json.loads(p.stdout) == summary
    # lockstep publishes blocking: every record the processes sent for the recorder arrived
    assert summary["telemetry_dropped"] == 0 and set(summary["telemetry_dropped_by_key"]) >= {
        "truth/state", "telemetry/plant", "telemetry/controller", "telemetry/events"}
    files = {n: json.loads((out / f"{n}.json").read_text()) for n in ("plant", "controller", "recorder")}
    rec = read_recording(out / "run.rrd")
    reviewed = review.review([out / "run.rrd"], out / "review")
    return out, summary, files, rec, reviewed


def test_review_metrics_equal_the_plant_summary_exactly(run):
    _, summary, _, _, reviewed = run
    (m,) = reviewed["recordings"]
    for k in ("peak_deviation_m", "rms_deviation_m", "final_deviation_m", "within_capture_radius",
              "capture_radius_m", "trajectory_digest"):
        assert m[k] == summary[k], k
    assert m["differs_from_summary"] == []
    assert m["control"] is True is summary["control"]  # from the fin commands' modes on the wire
    assert m["mode"] == "lockstep" and m["latency_ms"] is None


def test_every_entity_has_the_expected_sample_count(run):
    _, summary, files, rec, _ = run
    cfg = load_config(resolve_scenario_path(SCENARIO))
    plant_records = round(DURATION_S * cfg.scenario.record_rate_hz) + 1  # t = 0 included
    steps = round(DURATION_S * cfg.design.controller_rate_hz)
    ticks = files["controller"]["commands_sent"]
    accepted = files["controller"]["accepted"]
    assert sum(accepted.values()) == files["plant"]["sensor_frames"]["published"] == summary["link"]["up"]["sent"]
    expected = {
        "/plant/p_TD_T": plant_records, "/plant/fin_rad": plant_records, "/plant/tension_N": plant_records,
        "/world/hose": plant_records, "/world/drogue": plant_records, "/sensors/truth/p_TD_T": plant_records,
        "/controller/u_cmd_rad": ticks, "/controller/x_hat": ticks, "/controller/fin_mode": ticks, "/controller/watchdog_mode": ticks,
        "/controller/fins/delta_fwd_rad": summary["link"]["down"]["sent"], "/controller/fins/mode": ticks,
        "/sensors/imu/f_D": accepted["imu"], "/sensors/attitude/q_TD": accepted["attitude"],
        "/sensors/dgps/p_TD_T": accepted["dgps"],
        "/link/step/frames_sent": steps,
        "/link/plant/sent": int(DURATION_S),  # link statistics at 1 Hz
    }
    counts = {path: len(rec.entities[path]) if path in rec.entities else None for path in expected}
    assert counts == expected
    assert ticks == steps - 1  # the final step marker ends the run, it gets no command
    for c in ("plant", "controller"):
        assert len(rec.entities[f"/link/heartbeat/{c}/state"]) >= 1, c
    assert rec.run_info()["meta"]["scenario"] == SCENARIO
    assert rec.wall_offset_ns() is not None


def test_recorder_rejected_nothing_and_stopped_on_poweroff(run):
    _, _, files, _, _ = run
    st = files["recorder"]
    assert st["rejected"] == 0, {k: v["reasons"] for k, v in st["keys"].items() if v["rejected"]}
    assert st["stopped_by"] == "plant poweroff"
    assert st["keys"]["cmd/fins"]["decoded"] == files["controller"]["commands_sent"]  # signed with the run's key


def test_rrd_verifies(run):
    out = run[0]
    p = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(out / "run.rrd")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert p.returncode == 0, p.stderr


def test_tlog_counts_equal_the_link_statistics(run):
    out, summary, files, _, _ = run
    counts = count_by_type(out / "run.tlog")
    link = summary["link"]
    assert counts["HIGHRES_IMU"] + counts["ATTITUDE_QUATERNION"] + counts["GPS_RTK"] == link["up"]["sent"]
    assert counts["HIL_ACTUATOR_CONTROLS"] == link["down"]["sent"]
    cfg = load_config(resolve_scenario_path(SCENARIO))
    # truth rides with the plant records; one step marker per controller instant
    assert counts["HIL_STATE_QUATERNION"] == round(DURATION_S * cfg.scenario.record_rate_hz) + 1
    assert counts["TIMESYNC"] == round(DURATION_S * cfg.design.controller_rate_hz)
    assert sum(counts.values()) == files["recorder"]["tlog_frames"]


def test_review_writes_plots_and_report(run):
    out, _, _, _, reviewed = run
    d = out / "review"
    for name in ("displacement.png", "fins.png", "report.md"):
        assert (d / name).stat().st_size > 0, name
    assert "latency" not in reviewed["plots"]  # lockstep: sim time, no wall latency to plot
    report = (d / "report.md").read_text()
    assert "wall-clock latency means nothing" in report and "| differs from summary.json | nothing |" in report


def test_a_ground_station_sees_the_drogue_where_the_recording_has_it(run):
    _, _, files, rec, _ = run
    (gs,) = _GROUND_STATION
    stats = files["plant"]["gcs"]
    assert stats["offered"] == round(DURATION_S * 20) + 1  # 20 Hz of sim time, t = 0 included
    assert stats["sent_instants"] + stats["dropped"] == stats["offered"] and stats["send_errors"] == 0
    hb = gs.of("HEARTBEAT")
    assert {(m.type, m.autopilot) for m in hb} == {(mavutil.mavlink.MAV_TYPE_GENERIC,
                                                    mavutil.mavlink.MAV_AUTOPILOT_GENERIC)}
    pos = gs.of("GLOBAL_POSITION_INT")
    assert len(pos) == len(gs.of("ATTITUDE")) == stats["sent_instants"]
    assert len(gs.of("NAMED_VALUE_FLOAT")) == 7 * stats["sent_instants"]
    cfg = load_config(resolve_scenario_path(SCENARIO))
    origin = GeodeticOrigin(alt_m=cfg.flight.altitude_m)  # the default: PX4 SITL's home at the flight altitude
    assert rec.run_info()["meta"]["geodetic_origin"] == origin.as_list()
    plant = rec.entities["/plant/p_TD_T"]
    at = {int(t) // 1_000_000: p for t, p in zip(plant.t_ns, plant.scalars())}
    for m in pos:
        want = origin.to_mavlink(at[m.time_boot_ms])
        assert abs(m.lat - want[0]) <= 1 and abs(m.lon - want[1]) <= 1 and abs(m.alt - want[2]) <= 1


def test_tlog_is_on_sim_time_and_mavsummarize_finds_the_drogue(run):
    out = run[0]
    msgs = read_tlog(out / "run.tlog")
    t0 = msgs[0]._timestamp  # the meeting's heartbeats, at sim time 0
    steps = [m for m in msgs if m.get_type() == "TIMESYNC"]
    # each step marker stamped with its own sim time: the plant waits for the controller between steps
    assert [round((m._timestamp - t0) * 1e6) for m in steps] == [m.ts1 // 1000 for m in steps]
    assert msgs[-1]._timestamp - t0 == pytest.approx(DURATION_S, abs=0.011)
    stamps = np.asarray([m._timestamp for m in msgs])
    assert np.all(np.diff(stamps) >= 0)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]  # plant (1/1) and controller (1/191)
    assert {m.get_srcComponent() for m in hb} == {1, 191}
    assert {(m.type, m.autopilot, m.custom_mode) for m in hb} == {(mavutil.mavlink.MAV_TYPE_GENERIC,
                                                                    mavutil.mavlink.MAV_AUTOPILOT_GENERIC, 0)}
    fins = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert fins and all(-1.0 <= c <= 1.0 for m in fins for c in m.controls)
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    p = subprocess.run([sys.executable, str(Path(sys.executable).with_name("mavsummarize.py")), str(out / "run.tlog")],
                       capture_output=True, text=True, timeout=60, check=True, env=env, cwd=out)
    assert "No GPS data" not in p.stdout and "Travelled from (47.39" in p.stdout, p.stdout
