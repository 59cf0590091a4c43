"""Recorder in process: synthetic run traffic in, the .rrd and .tlog read back and compared."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from pymavlink.dialects.v20 import common as MAV

from link import records
from link.geodetic import GeodeticOrigin
from link.messages import Encoder
from link.samples import CONTROLLER, PLANT, FinCommand, ImuSample
from link.signing import SigningKey
from telemetry.recorder import Recorder
from telemetry.rrdread import read_recording
from telemetry.synthetic import make_traffic
from telemetry.tlog import RunTlog, count_by_type, read_tlog

RERUN = Path(sys.executable).with_name("rerun")
RECV0 = 5_000_000_000  # receive stamps: monotonic ns, offset from the sample time
WALL = 1_700_000_000_000_000_000  # wall_offset_ns: puts receive_time on a fixed Unix epoch

MAV_KEYS = {"sensors/imu": "HIGHRES_IMU", "sensors/attitude": "ATTITUDE_QUATERNION", "sensors/dgps": "GPS_RTK",
            "truth/state": "HIL_STATE_QUATERNION", "cmd/fins": "HIL_ACTUATOR_CONTROLS",
            "heartbeat/plant": "HEARTBEAT"}


@pytest.fixture(scope="module")
def key():
    return SigningKey.generate()


@pytest.fixture(scope="module")
def traffic(key):
    return make_traffic(0.5, key=key, n_links=40)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, key, traffic):
    d = tmp_path_factory.mktemp("rec")
    rec = Recorder(d / "run.rrd", d / "run.tlog", key=key, wall_offset_ns=WALL)
    for i, (k, payload, t_ns) in enumerate(traffic.payloads):
        rec.on_payload(k, payload, RECV0 + t_ns + i)
        if i % 200 == 199:
            rec.flush()  # several flushes: an entity spread over several chunks
    rec.close()
    return d, rec, read_recording(d / "run.rrd")


def test_every_fed_signal_comes_back_with_its_times_and_values(traffic, recorded):
    _, _, r = recorded
    for path, (t_ns, values) in traffic.fed.items():
        ent = r.entities.get(path)
        assert ent is not None, f"entity {path} missing"
        assert len(ent) == len(t_ns), path
        np.testing.assert_array_equal(ent.t_ns, t_ns, err_msg=path)
        if path == "/world/hose":
            strips = np.asarray([row.reshape(-1, 3) for row in ent.components["LineStrips3D:strips"]])
            np.testing.assert_array_equal(strips, values.reshape(strips.shape).astype(np.float32))
            continue
        got = ent.scalars()
        if path.startswith(("/plant/", "/controller/x_hat", "/link/")):
            np.testing.assert_array_equal(got, values, err_msg=path)  # records: float64 end to end
        else:  # decoded MAVLink: what the wire carries (float32, mm) is what was fed
            np.testing.assert_array_equal(got, values.astype(got.dtype), err_msg=path)


def test_receive_time_is_the_receive_stamp_plus_the_wall_offset(traffic, recorded):
    _, _, r = recorded
    stamps = [RECV0 + t + i for i, (k, _, t) in enumerate(traffic.payloads) if k == "telemetry/plant"]
    np.testing.assert_array_equal(r.entities["/plant/p_TD_T"].recv_ns, np.asarray(stamps) + WALL)


def test_entity_tree_scene_and_run_info(traffic, recorded):
    _, _, r = recorded
    n_plant = traffic.counts["telemetry/plant"]
    drogue = r.entities["/world/drogue"]
    assert len(drogue) == n_plant and len(r.entities["/world/receiver"]) == n_plant
    p = traffic.fed["/plant/p_TD_T"][1]
    t = np.asarray(drogue.components["Transform3D:translation"])
    np.testing.assert_array_equal(t, p.astype(np.float32))
    q_wxyz = r.entities["/plant/q_TD"].scalars()
    q_xyzw = np.asarray(drogue.components["Transform3D:quaternion"])
    np.testing.assert_array_equal(q_xyzw, q_wxyz[:, [1, 2, 3, 0]].astype(np.float32))
    for static in ("/world", "/world/tanker", "/world/drogue/canopy", "/world/receiver/nose", "/run_info"):
        assert static in r.static, static
    # tanker axes: X forward, Y right, Z down (rerun's ViewDir codes Forward 5, Right 3, Down 2)
    assert r.static["/world"]["ViewCoordinates:xyz"] == [[5, 3, 2]]
    info = r.run_info()
    assert info["meta"] == traffic.run_info["meta"]
    assert info["fields"]["reference_position_m"] == list(traffic.run_info["reference_position_m"])
    assert len(r.entities["/link/heartbeat/plant/state"]) == 2
    assert len(r.entities["/controller/fins/mode"]) == traffic.counts["cmd/fins"]


def test_events_carry_record_events_and_heartbeat_state_changes(recorded):
    _, _, r = recorded
    ev = r.entities["/events"]
    texts = [x[0] for x in ev.components["TextLog:text"]]
    levels = [x[0] for x in ev.components["TextLog:level"]]
    assert "[controller] failsafe entered" in texts
    assert levels[texts.index("[controller] failsafe entered")] == "WARN"
    assert "[plant] run started" in texts
    assert any("ACTIVE -> POWEROFF" in x for x in texts)


def test_stats_count_every_payload(traffic, recorded):
    _, rec, _ = recorded
    s = rec.stats()
    for k, n in traffic.counts.items():
        assert s["keys"][k]["frames"] == n and s["keys"][k]["decoded"] == n and s["keys"][k]["rejected"] == 0, k
    assert s["plant_poweroff_seen"]
    assert s["samples_per_s"] > 0 and s["flushes"] >= 2


def test_rrd_verify_passes(recorded):
    d, _, _ = recorded
    assert RERUN.exists(), "the rerun CLI is expected beside the interpreter"
    out = subprocess.run([str(RERUN), "rrd", "verify", str(d / "run.rrd")], capture_output=True, text=True,
                         timeout=60, check=False)
    assert out.returncode == 0, out.stderr + out.stdout


def test_blueprint_is_in_the_file(recorded):
    from rerun.chunk import RrdReader

    d, _, _ = recorded
    assert len(RrdReader(d / "run.rrd").blueprints()) == 1


def test_tlog_holds_every_wire_frame_and_the_positions_standard_tools_look_for(traffic, recorded):
    d, rec, _ = recorded
    counts = count_by_type(d / "run.tlog")
    expected = {}
    for k, name in MAV_KEYS.items():
        expected[name] = expected.get(name, 0) + traffic.counts[k]
    # one GLOBAL_POSITION_INT per truth sample, one GPS_RAW_INT per DGPS fix
    expected |= {"GLOBAL_POSITION_INT": traffic.counts["truth/state"], "GPS_RAW_INT": traffic.counts["sensors/dgps"]}
    assert dict(counts) == expected
    assert rec.stats()["tlog_frames"] == sum(expected.values())


def _tlog_by_type(path):
    out = {}
    for m in read_tlog(path):
        out.setdefault(m.get_type(), []).append(m)
    return out


def test_tlog_fin_controls_are_normalised_to_the_specs_range(traffic, recorded):
    d, _, _ = recorded
    fins = _tlog_by_type(d / "run.tlog")["HIL_ACTUATOR_CONTROLS"]
    fed = traffic.fed["/controller/fins/delta_fwd_rad"][1][:, 0]  # float32 radians, as on the wire
    got = np.asarray([m.controls[0] for m in fins])
    np.testing.assert_allclose(got, fed.astype(np.float64) / np.pi, rtol=0, atol=1e-7)  # +-pi rad -> +-1
    assert all(-1.0 <= c <= 1.0 for m in fins for c in m.controls)
    # re-encoded, so no longer signed (the signature covered the radians); mode and flags as sent
    assert not any(m.get_msgbuf()[2] & 1 for m in fins)
    assert {(m.mode, m.flags) for m in fins} == {(176, 1)}
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in fins} == {CONTROLLER.address}


def test_tlog_truth_and_dgps_are_geodetic_through_the_origin(traffic, recorded):
    d, _, _ = recorded
    by = _tlog_by_type(d / "run.tlog")
    origin = GeodeticOrigin()  # the synthetic run_info names none: the default, at 0 m
    truth_p = traffic.fed["/sensors/truth/p_TD_T"][1]  # mm-rounded, as the wire carries them
    want = [origin.to_mavlink(p) for p in truth_p]
    assert [(m.lat, m.lon, m.alt) for m in by["HIL_STATE_QUATERNION"]] == want
    assert [(m.lat, m.lon, m.alt) for m in by["GLOBAL_POSITION_INT"]] == want
    assert [m.relative_alt for m in by["GLOBAL_POSITION_INT"]] == [round(-p[2] * 1000) for p in truth_p]
    dgps_p = traffic.fed["/sensors/dgps/p_TD_T"][1]
    fixes = by["GPS_RAW_INT"]
    assert [(m.lat, m.lon, m.alt) for m in fixes] == [origin.to_mavlink(p) for p in dgps_p]
    assert {(m.fix_type, m.satellites_visible, m.h_acc) for m in fixes} == {(6, 12, 20)}  # RTK fixed, 2 cm
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in fixes} == {PLANT.address}


def test_tlog_heartbeats_name_a_real_autopilot(recorded):
    d, _, _ = recorded
    hb = _tlog_by_type(d / "run.tlog")["HEARTBEAT"]
    assert {m.autopilot for m in hb} == {MAV.MAV_AUTOPILOT_GENERIC} and {m.type for m in hb} == {MAV.MAV_TYPE_GENERIC}
    assert [m.custom_mode for m in hb] == [0, 0]
    assert hb[0].base_mode == MAV.MAV_MODE_FLAG_HIL_ENABLED | MAV.MAV_MODE_FLAG_SAFETY_ARMED  # ACTIVE
    assert [m.system_status for m in hb] == [MAV.MAV_STATE_ACTIVE, MAV.MAV_STATE_POWEROFF]


def test_lockstep_tlog_stamps_are_sim_time_from_the_runs_start(traffic, recorded):
    d, rec, _ = recorded
    msgs = read_tlog(d / "run.tlog")
    t0_us = (RECV0 + WALL) // 1000  # run_info, the first payload, was received at RECV0 + 0 + 0
    assert rec.stats()["tlog_info"]["clock"] == "sim"
    for m in msgs:
        t_us = getattr(m, "time_usec", None)
        if t_us is None and hasattr(m, "time_boot_ms"):
            t_us = m.time_boot_ms * 1000
        if t_us is not None:  # every frame stamped with its own sim time (the synthetic run is in order)
            assert round(m._timestamp * 1e6) == t0_us + t_us, m.get_type()
    assert msgs[-1]._timestamp - msgs[0]._timestamp == pytest.approx(0.5)  # the simulated 0.5 s


def test_realtime_tlog_stamps_are_receive_times(tmp_path, key):
    tr = make_traffic(0.1, key=key, mode="realtime")
    with Recorder(tmp_path / "r.rrd", tmp_path / "r.tlog", key=key, wall_offset_ns=WALL) as rec:
        for k, p, recv in tr.payloads:
            rec.on_payload(k, p, recv)
    assert rec.stats()["tlog_info"]["clock"] == "receive"
    imu = [m for m in read_tlog(tmp_path / "r.tlog") if m.get_type() == "HIGHRES_IMU"]
    recv = [r for k, _, r in tr.payloads if k == "sensors/imu"]
    assert [round(m._timestamp * 1e6) for m in imu] == [(r + WALL) // 1000 for r in recv]


def _with_origin(traffic, origin: GeodeticOrigin) -> list:
    """The traffic's payloads with ``geodetic_origin`` in its run_info (as the plant sends it)."""
    info = traffic.run_info
    meta = dict(info["meta"], geodetic_origin=origin.as_list())
    first = ("telemetry/run_info", records.encode("run_info", 0, {k: info[k] for k in (
        "reference_position_m", "settling_s", "capture_radius_m")}, **meta), 0)
    assert traffic.payloads[0][0] == "telemetry/run_info"
    return [first, *traffic.payloads[1:]]


def test_pymavlink_log_tools_read_the_tlog_as_meant(tmp_path, key, traffic):
    origin = GeodeticOrigin(-35.363261, 149.165230, 584.0)  # ArduPilot SITL's home, from run_info
    with Recorder(tmp_path / "r.rrd", tmp_path / "r.tlog", key=key, wall_offset_ns=WALL) as rec:
        for k, p, t in _with_origin(traffic, origin):
            rec.on_payload(k, p, RECV0 + t)
    tools = Path(sys.executable).parent
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}  # as a user runs them
    summary = subprocess.run([sys.executable, str(tools / "mavsummarize.py"), str(tmp_path / "r.tlog")],
                             capture_output=True, text=True, timeout=60, check=True, env=env, cwd=tmp_path).stdout
    assert "No GPS data" not in summary
    lat0, lon0, _ = origin.to_mavlink(traffic.fed["/sensors/dgps/p_TD_T"][1][0])
    assert f"Travelled from ({lat0 / 1e7}, {lon0 / 1e7})" in summary
    assert "Total time (mm:ss):   0:00" in summary  # 0.5 s of sim time, whatever the wall clock did
    dump = subprocess.run([sys.executable, str(tools / "mavlogdump.py"), "--format", "json", "--types",
                           "GPS_RAW_INT,GLOBAL_POSITION_INT,HEARTBEAT,HIL_ACTUATOR_CONTROLS", str(tmp_path / "r.tlog")],
                          capture_output=True, text=True, timeout=60, check=True, env=env, cwd=tmp_path).stdout
    rows = [json.loads(line) for line in dump.splitlines() if line.startswith("{")]
    kinds = Counter(r["meta"]["type"] for r in rows)
    assert kinds == {"GPS_RAW_INT": traffic.counts["sensors/dgps"], "GLOBAL_POSITION_INT": traffic.counts["truth/state"],
                     "HEARTBEAT": 2, "HIL_ACTUATOR_CONTROLS": traffic.counts["cmd/fins"]}
    pos = [r["data"] for r in rows if r["meta"]["type"] == "GLOBAL_POSITION_INT"]
    assert all(abs(p["lat"] * 1e-7 - origin.lat_deg) < 1e-3 and abs(p["alt"] * 1e-3 - 584.0 + 6.0) < 0.2 for p in pos)


def test_malformed_payloads_are_counted_and_dropped(tmp_path, key):
    enc = Encoder(PLANT, key=key)  # signed, as the plant sends it
    good = enc.encode(ImuSample(1_000_000, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0)))
    bad_crc = bytearray(good)
    bad_crc[-MAV.MAVLINK_SIGNATURE_BLOCK_LEN - 1] ^= 0xFF  # the CRC's high byte, just before the signature
    forged = Encoder(CONTROLLER, key=SigningKey.generate()).encode(FinCommand(1_000_000, 0.1, 0.1))
    junk = [("sensors/imu", b""), ("sensors/imu", b"\xfd\x01"), ("sensors/imu", bytes(bad_crc)),
            ("sensors/imu", good + good), ("cmd/fins", forged), ("cmd/fins", good),
            ("telemetry/plant", b"DHR1\xff\xff\xff\xff"), ("telemetry/plant", b"not a record"),
            ("telemetry/plant", records.encode("plant", 0, {"p_TD_T": [1.0, 2.0, 3.0]})[:-3]),
            ("no/such/key", b"x"), ("heartbeat/plant", b"\x00" * 30)]
    with Recorder(tmp_path / "r.rrd", tmp_path / "r.tlog", key=key, wall_offset_ns=0) as rec:
        for i, (k, p) in enumerate(junk):
            rec.on_payload(k, p, 1000 + i)
        rec.on_payload("sensors/imu", good, 2000)
        rec.flush()
        s = rec.stats()
    assert s["rejected"] == len(junk) and s["decoded"] == 1
    imu = s["keys"]["sensors/imu"]["decoder"]
    assert (imu["not_mavlink2"], imu["truncated"], imu["bad_crc"], imu["bad_length"], imu["accepted"]) == (1, 1, 1, 1, 1)
    fins = s["keys"]["cmd/fins"]["decoder"]
    assert fins["bad_signature"] == 1 and fins["unexpected_msgid"] == 1
    assert s["keys"]["telemetry/plant"]["reasons"] == {"malformed_record": 3}
    assert s["keys"]["no/such/key"]["reasons"] == {"unknown_key": 1}
    r = read_recording(tmp_path / "r.rrd")
    assert len(r.entities["/sensors/imu/f_D"]) == 1 and "/plant/p_TD_T" not in r.entities
    texts = " ".join(x[0] for x in r.entities["/events"].components["TextLog:text"])
    assert "rejected on sensors/imu" in texts and "bad_signature" in texts
    # the forged (but well-formed) fin frame is kept in the .tlog as seen on the wire; the corrupt ones are not
    assert dict(count_by_type(tmp_path / "r.tlog")) == {"HIGHRES_IMU": 1, "HIL_ACTUATOR_CONTROLS": 1}


def test_without_a_key_fins_are_counted_not_decoded(tmp_path, key):
    cmd = Encoder(CONTROLLER, key=key).encode(FinCommand(10_000_000, 0.05, -0.05))
    with Recorder(tmp_path / "r.rrd", tmp_path / "r.tlog", key=None) as rec:
        for i in range(3):
            rec.on_payload("cmd/fins", cmd, 100 + i)
    s = rec.stats()
    assert s["keys"]["cmd/fins"]["undecoded"] == 3 and s["keys"]["cmd/fins"]["decoded"] == 0
    r = read_recording(tmp_path / "r.rrd")
    assert not any(e.startswith("/controller/fins") for e in r.entities)
    texts = [x[0] for x in r.entities["/events"].components["TextLog:text"]]
    assert sum("no signing key" in t for t in texts) == 1
    assert count_by_type(tmp_path / "r.tlog")["HIL_ACTUATOR_CONTROLS"] == 3


def test_field_shape_change_and_unknown_record_kinds_are_logged(tmp_path):
    with Recorder(tmp_path / "r.rrd", None, key=None, wall_offset_ns=0) as rec:
        rec.on_payload("telemetry/plant", records.encode("plant", 0, {"tension_N": [1.0, 2.0]}), 1)
        rec.on_payload("telemetry/plant", records.encode("plant", 10, {"tension_N": [1.0, 2.0, 3.0]}), 2)
        rec.on_payload("telemetry/fc/estimate", records.encode("estimate", 5, {"b": [[1.0, 2.0], [3.0, 4.0]]}), 3)
    r = read_recording(tmp_path / "r.rrd")
    rows = r.entities["/plant/tension_N"].components["Scalars:scalars"]
    assert [list(x) for x in rows] == [[1.0, 2.0], [1.0, 2.0, 3.0]]
    np.testing.assert_array_equal(r.entities["/telemetry/fc/estimate/b"].scalars(), [[1.0, 2.0, 3.0, 4.0]])


def test_on_payload_is_thread_safe(tmp_path):
    import threading

    p = records.encode("controller", 0, {"mode": 0.0})
    with Recorder(tmp_path / "r.rrd", None, key=None) as rec:
        threads = [threading.Thread(target=lambda: [rec.on_payload("telemetry/controller", p, i) for i in range(500)])
                   for _ in range(4)]
        for t in threads:
            t.start()
        for _ in range(5):
            rec.flush()
        for t in threads:
            t.join()
    assert rec.stats()["keys"]["telemetry/controller"]["decoded"] == 2000
    assert len(read_recording(tmp_path / "r.rrd").entities["/controller/mode"]) == 2000


def test_a_file_is_readable_while_the_recorder_still_runs(tmp_path, key):
    tr = make_traffic(0.1, key=key)
    rec = Recorder(tmp_path / "r.rrd", tmp_path / "r.tlog", key=key)
    try:
        for k, p, t in tr.payloads:
            rec.on_payload(k, p, t)
        rec.flush()
        # no footer yet (as after a crash): the chunks flushed so far are readable
        r = read_recording(tmp_path / "r.rrd")
        assert len(r.entities["/plant/p_TD_T"]) == tr.counts["telemetry/plant"]
    finally:
        rec.close()


def test_sequence_gaps_show_as_lost_frames_per_key(tmp_path):
    enc = Encoder(PLANT)
    frames = [enc.encode(ImuSample(i * 5_000_000, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0))) for i in range(6)]
    with Recorder(tmp_path / "r.rrd", None, key=None) as rec:
        for i, f in enumerate(frames):
            if i not in (2, 3):  # two frames lost on the way
                rec.on_payload("sensors/imu", f, i)
    r = read_recording(tmp_path / "r.rrd")
    frames_seen, decoded, rejected, lost = r.entities["/link/recorder/sensors/imu"].scalars()[-1]
    assert (frames_seen, decoded, rejected, lost) == (4, 4, 0, 2)
    assert rec.stats()["keys"]["sensors/imu"]["decoder"]["lost"] == 2


def test_record_sequence_gaps_are_counted_per_key(tmp_path):
    """Records numbered in their header (``seq`` 0, 1, 2, ... per key): the gaps are the losses."""
    rec = Recorder(tmp_path / "s.rrd", None, key=None)
    kept = [0, 1, 2, 5, 6, 9]  # 3, 4, 7, 8 lost on the way
    for i in kept:
        rec.on_payload("telemetry/controller", records.encode("controller", i * 10_000_000, {"mode": 0.0}, seq=i), i)
    rec.on_payload("telemetry/plant", records.encode("plant", 0, {"p_TD_T": [0.0, 0.0, 0.0]}), 0)  # unnumbered
    # two sources on one key, each numbered from 0: plant loses 1, controller none
    for src, seqs in (("plant", [0, 2]), ("controller", [0, 1])):
        for i in seqs:
            rec.on_payload("telemetry/events", records.encode_event(i, src, "x", seq=i), i)
    rec.close()
    keys = rec.stats()["keys"]
    assert keys["telemetry/controller"]["seq_lost"] == 4
    assert keys["telemetry/events"]["seq_lost"] == 1
    assert "seq_lost" not in keys["telemetry/plant"]
    lost = read_recording(tmp_path / "s.rrd").entities["/link/recorder/telemetry/controller"].scalars()[-1, 3]
    assert lost == 4


def test_a_stream_without_run_info_is_written_on_the_receive_clock(tmp_path):
    """Frames wait for run_info (mode, origin); past the limit they go out as received."""
    enc = Encoder(PLANT)
    log = RunTlog(tmp_path / "r.tlog", max_pending=3)
    for i in range(5):
        log.write(enc.encode(ImuSample(i * 5_000_000, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0))), WALL + i * 1000, i * 5_000_000)
        assert log.frames == (0 if i < 3 else i + 1)
    log.close()
    assert log.clock == "receive"
    assert [round(m._timestamp * 1e6) for m in read_tlog(tmp_path / "r.tlog")] == [WALL // 1000 + i for i in range(5)]
