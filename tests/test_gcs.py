"""The ground-station stream (link.gcs) as a ground station sees it, and the geodetic conversion.

The listener is pymavlink's own ``mavutil.mavlink_connection('udpin:...')``, the way MAVProxy
listens; ports are chosen by the OS, every wait is bounded.
"""

from __future__ import annotations

import math
import os
import threading
import time

os.environ["MAVLINK20"] = "1"  # before mavutil is imported: MAVLink 2 (link.gcs sends nothing else)

import numpy as np
import pytest
from pymavlink import mavutil

from link import records
from link.gcs import NAMED_VALUES, GcsFrames, GcsStream, euler_rad, heading_cdeg, parse_endpoint
from link.geodetic import WGS84_A_M, WGS84_F, GeodeticOrigin
from link.samples import TruthSample

pytestmark = pytest.mark.timeout(60)
MAV = mavutil.mavlink
ORIGIN = GeodeticOrigin(47.397742, 8.545594, 6000.0)


# geodetic -----------------------------------------------------------------------------------------
def _ecef(lat_deg, lon_deg, h_m):
    """Exact WGS-84 geodetic -> ECEF, m."""
    e2 = WGS84_F * (2 - WGS84_F)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A_M / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.stack([(n + h_m) * np.cos(lat) * np.cos(lon), (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1 - e2) + h_m) * np.sin(lat)], axis=-1)


def _ned_of(origin: GeodeticOrigin, geo: np.ndarray) -> np.ndarray:
    """Exact local NED at ``origin`` of geodetic points (..., 3): through ECEF and the NED rotation."""
    lat, lon = np.radians(origin.lat_deg), np.radians(origin.lon_deg)
    r = np.array([[-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)],
                  [-np.sin(lon), np.cos(lon), 0.0],
                  [-np.cos(lat) * np.cos(lon), -np.cos(lat) * np.sin(lon), -np.sin(lat)]])
    d = _ecef(geo[..., 0], geo[..., 1], geo[..., 2]) - _ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
    return d @ r.T


@pytest.mark.parametrize("lat", [0.0, 47.397742, -60.0, 85.0])
def test_flat_earth_conversion_matches_the_exact_ellipsoid_within_50_m(lat):
    origin = GeodeticOrigin(lat, 8.5, 6000.0)
    p = np.random.default_rng(3).uniform(-50.0, 50.0, (200, 3))
    back = _ned_of(origin, origin.to_geodetic(p))
    r = 6.3e6  # below every radius of curvature of the ellipsoid
    # horizontal: the lat/lon grid is not the tangent plane; they part as d^2 tan(lat) / (2 R)
    d2 = np.sum(p[:, :2] ** 2, axis=1)
    bound = d2 * abs(math.tan(math.radians(lat))) / (2 * r) + 1e-5
    assert np.all(np.abs(back[:, :2] - p[:, :2]).max(axis=1) <= bound)
    # the altitude ignores the earth's curvature: the exact down differs by d^2 / (2 R), no more
    assert np.all(np.abs(back[:, 2] - p[:, 2]) <= d2 / (2 * r) + 1e-6)
    if lat == 47.397742:  # the default origin: well below the 1.1 cm step of degE7
        assert np.abs(back - p).max() < 0.5e-3


def test_one_metre_north_and_east_are_what_the_radii_say():
    # at 45 deg on WGS-84 the meridian radius is 6367381.8 m and the prime-vertical one 6388838.3 m
    o = GeodeticOrigin(45.0, 0.0, 0.0)
    lat, lon, alt = o.to_geodetic([1.0, 1.0, -2.0])  # 2 m up
    assert math.radians(lat - 45.0) * (6367381.816 + 2.0) == pytest.approx(1.0, rel=1e-9)
    # ... the parallel halfway up, 0.5 m north
    lat_mid = math.radians(45.0 + 0.5 * (lat - 45.0))
    assert math.radians(lon) * (6388838.290 + 2.0) * math.cos(lat_mid) == pytest.approx(1.0, rel=1e-9)
    assert alt == 2.0


@pytest.mark.parametrize("text", ["udp:127.0.0.1", "tcp:127.0.0.1:14550", "udp::14550", "udp:h:0", "udp:h:70000",
                                  "127.0.0.1:14550"])
def test_bad_endpoints_are_refused_by_name(text):
    with pytest.raises(ValueError, match="udp:HOST:PORT"):
        parse_endpoint(text)


def test_endpoint_and_origin_parse():
    assert parse_endpoint("udp:localhost:14550") == ("localhost", 14550)
    assert GeodeticOrigin.parse("10,20", default_alt_m=7.0).as_list() == [10.0, 20.0, 7.0]
    assert GeodeticOrigin.parse(" -35.363261, 149.165230, 584").as_list() == [-35.363261, 149.16523, 584.0]
    for bad in ("10", "a,b", "95,0", "10,20,30,40"):
        with pytest.raises(ValueError, match="geodetic origin"):
            GeodeticOrigin.parse(bad)


def test_euler_angles_are_pymavlinks():
    from pymavlink.quaternion import QuaternionBase

    rng = np.random.default_rng(5)
    for q in rng.standard_normal((200, 4)):
        q = q / np.linalg.norm(q)
        np.testing.assert_allclose(euler_rad(tuple(q)), QuaternionBase(list(q)).euler, rtol=0, atol=1e-12)
    assert heading_cdeg((math.cos(-0.25 * math.pi), 0.0, 0.0, math.sin(-0.25 * math.pi))) == 27000  # yaw -90 deg


# the stream ---------------------------------------------------------------------------------------
def _truth(t_ns: int, yaw_rad: float, p_T=(-20.0, 1.5, 6.0)) -> TruthSample:
    q = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))  # a pure yaw: roll = pitch = 0
    return TruthSample(t_ns, q, (0.01, 0.02, 0.03), p_T, (0.5, -0.25, 0.125), (0.1, 0.2, -9.7), 160.0, 150.0)


def _record(t_ns: int, fin_rad, cmd_rad, deviation=(0.1, -0.3, 0.4), failsafe=0.0) -> bytes:
    return records.encode("plant", t_ns, {"deviation_T": deviation, "fin_rad": fin_rad, "fin_cmd_rad": cmd_rad,
                                          "failsafe": failsafe})


class Listener:
    """A ground station: pymavlink on udpin at a free port, collecting in a thread until POWEROFF."""

    def __init__(self):
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
        self.port = self.conn.port.getsockname()[1]
        self.msgs = []
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            self.msgs.append(m)
            if m.get_type() == "HEARTBEAT" and m.system_status == MAV.MAV_STATE_POWEROFF:
                break
        self.done.set()

    def wait(self, timeout_s: float = 20.0):
        assert self.done.wait(timeout_s), "the stream's POWEROFF heartbeat never came"
        self.conn.close()
        return self.msgs

    def of(self, name):
        return [m for m in self.msgs if m.get_type() == name]


@pytest.fixture(scope="module")
def streamed():
    """One second of 100 Hz truth and records, fins turning through +-180 deg, at 20 Hz to a listener."""
    gs = Listener()
    stream = GcsStream(f"udp:127.0.0.1:{gs.port}", ORIGIN, rate_hz=20.0).start()
    fed = []
    for k in range(101):
        t = k * 10_000_000
        yaw = math.radians(-170.0 + 3.0 * k)  # through 180 deg at k = 20/3 * ... (hdg wraps)
        fin = (math.radians(170.0 + 0.5 * k) % (2 * math.pi), math.radians(-170.0 - 0.5 * k) % (2 * math.pi))
        cmd = tuple(math.remainder(a + 0.01, 2 * math.pi) for a in fin)  # (-pi, pi], 0.57 deg ahead
        truth = _truth(t, yaw, (-20.0 + 0.01 * k, 1.5, 6.0 - 0.02 * k))
        stream.offer([truth], [_record(t, fin, cmd, failsafe=1.0 if k >= 60 else 0.0)])
        fed.append((truth, fin, cmd))
    stream.close()
    return gs.wait(), gs, stream, fed


def test_heartbeats_declare_a_real_vehicle_and_end_in_poweroff(streamed):
    _, gs, _, _ = streamed
    hb = gs.of("HEARTBEAT")
    assert len(hb) >= 2
    assert {(m.type, m.autopilot) for m in hb} == {(MAV.MAV_TYPE_GENERIC, MAV.MAV_AUTOPILOT_GENERIC)}
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == MAV.MAV_COMP_ID_AUTOPILOT1 for m in gs.msgs)
    assert hb[-1].system_status == MAV.MAV_STATE_POWEROFF
    assert all(m.base_mode & MAV.MAV_MODE_FLAG_HIL_ENABLED for m in hb)
    assert len(gs.of("SYS_STATUS")) == len(hb) - 1  # with every periodic beat


def test_every_due_instant_arrives_once_at_the_stream_rate(streamed):
    _, gs, stream, _ = streamed
    t_ms = [m.time_boot_ms for m in gs.of("ATTITUDE")]
    assert t_ms == list(range(0, 1001, 50))  # 20 Hz of bench time, t = 0 included
    assert [m.time_boot_ms for m in gs.of("GLOBAL_POSITION_INT")] == t_ms
    assert [m.time_usec for m in gs.of("HIGHRES_IMU")] == [t * 1000 for t in t_ms]
    assert len(gs.of("NAMED_VALUE_FLOAT")) == len(NAMED_VALUES) * len(t_ms)
    assert stream.stats()["dropped"] == 0 and stream.stats()["offered"] == len(t_ms)
    assert gs.conn.mav_loss == 0  # the listener's own count of sequence gaps


def test_position_and_attitude_are_the_truth_through_the_origin(streamed):
    _, gs, _, fed = streamed
    by_t = {tr.t_ns // 1_000_000: tr for tr, _, _ in fed}
    for m in gs.of("GLOBAL_POSITION_INT"):
        tr = by_t[m.time_boot_ms]
        north, east, down = _ned_of(ORIGIN, np.array([m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3]))
        assert north == pytest.approx(tr.p_TD_T[0], abs=0.006)  # degE7: 1.1 cm of latitude
        assert east == pytest.approx(tr.p_TD_T[1], abs=0.006)
        assert down == pytest.approx(tr.p_TD_T[2], abs=0.001)
        assert m.alt == round((ORIGIN.alt_m - tr.p_TD_T[2]) * 1000)
        assert m.relative_alt == round(-tr.p_TD_T[2] * 1000)
        assert (m.vx, m.vy, m.vz) == (50, -25, 12)  # cm/s, rounded half to even as Python rounds
    for m in gs.of("ATTITUDE"):
        yaw = math.radians(-170.0 + 3.0 * (m.time_boot_ms // 10))
        assert m.roll == pytest.approx(0.0, abs=1e-6) and m.pitch == pytest.approx(0.0, abs=1e-6)
        assert math.remainder(m.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
        assert (m.rollspeed, m.pitchspeed, m.yawspeed) == pytest.approx((0.01, 0.02, 0.03))
    for m in gs.of("GLOBAL_POSITION_INT"):
        yaw_cdeg = (-17000 + 300 * (m.time_boot_ms // 10)) % 36000
        assert abs((m.hdg - yaw_cdeg + 18000) % 36000 - 18000) <= 1
    imu = gs.of("HIGHRES_IMU")[3]
    assert (imu.xacc, imu.yacc, imu.zacc) == pytest.approx((0.1, 0.2, -9.7))
    assert imu.fields_updated == 0x3F


def test_named_values_carry_deviation_and_continuous_fin_angles(streamed):
    _, gs, _, fed = streamed
    vals: dict[str, list] = {}
    for m in gs.of("NAMED_VALUE_FLOAT"):
        vals.setdefault(m.name, []).append(m.value)
    assert set(vals) == set(NAMED_VALUES)
    assert vals["dev_y"][0] == pytest.approx(-0.3) and vals["dev_z"][0] == pytest.approx(0.4)
    assert vals["dev_radial"][0] == pytest.approx(0.5)
    # the achieved forward fin goes 170 -> 220 deg, the aft one -170 -> -220: no 360 deg jump, and
    # each command is 0.57 deg from its fin on the same turn (the fed commands are wrapped to +-180)
    for name, start in (("fin_fwd", 170.0), ("fin_aft", -170.0)):
        v = np.asarray(vals[name])
        expected = start + np.sign(start) * 0.5 * np.arange(0, 101, 5)
        np.testing.assert_allclose(v, expected, atol=1e-4)
        np.testing.assert_allclose(np.asarray(vals["cmd_" + name[4:]]) - v, np.degrees(0.01), atol=1e-4)


def test_fail_safe_shows_in_sys_status_and_heartbeat_state():
    frames = GcsFrames(ORIGIN)
    ok = frames._mav.decode(bytearray(frames.sys_status(False, 0, 10)))
    bad = frames._mav.decode(bytearray(frames.sys_status(True, 3, 10)))
    stab = MAV.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    assert ok.onboard_control_sensors_health & stab and not bad.onboard_control_sensors_health & stab
    assert (bad.errors_comm, bad.drop_rate_comm) == (3, 3000)  # 3 of 10 instants dropped: 30.00 %
    stream = GcsStream("udp:127.0.0.1:9", ORIGIN)  # driven by hand, no thread
    assert stream._state() == MAV.MAV_STATE_BOOT
    for k, failsafe in enumerate((0.0, 1.0, 0.0)):
        t = k * 50_000_000
        stream.offer([_truth(t, 0.0)], [_record(t, (0.1, 0.2), (0.1, 0.2), failsafe=failsafe)])
        stream._instant(stream._pop())
        hb = frames._mav.decode(bytearray(stream.frames.heartbeat(stream._state())))
        assert hb.system_status == (MAV.MAV_STATE_CRITICAL if failsafe else MAV.MAV_STATE_ACTIVE)
        assert hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    stream.close()


def test_a_full_queue_drops_the_oldest_and_counts_it():
    gs = Listener()
    stream = GcsStream(f"udp:127.0.0.1:{gs.port}", ORIGIN, rate_hz=100.0, capacity=8)  # not started: nobody sends
    for k in range(20):
        t = k * 10_000_000
        stream.offer([_truth(t, 0.0)], [_record(t, (0.1, 0.2), (0.1, 0.2))])
    assert (stream.offered, stream.dropped) == (20, 12)
    stream.start()
    stream.close()
    gs.wait()
    assert [m.time_boot_ms for m in gs.of("ATTITUDE")] == [10 * k for k in range(12, 20)]  # the newest 8
    assert gs.of("SYS_STATUS")[0].errors_comm == 12


def test_a_stuck_sender_never_holds_up_the_offering_loop():
    release = threading.Event()
    stream = GcsStream("udp:127.0.0.1:9", ORIGIN, rate_hz=100.0, capacity=4)
    inner = stream._send
    stream._send = lambda frames: (release.wait(10.0), inner(frames))  # a consumer that hangs
    stream.start()
    for k in range(200):  # returns at once every time; the sender is stuck on its first beat
        t = k * 10_000_000
        stream.offer([_truth(t, 0.0)], [_record(t, (0.1, 0.2), (0.1, 0.2))])
    assert stream.offered == 200 and stream.dropped == 196
    release.set()
    stream.close()


def test_offers_between_due_instants_are_skipped_without_queueing():
    stream = GcsStream("udp:127.0.0.1:9", ORIGIN, rate_hz=20.0)
    for k in range(0, 1001):  # 1 ms apart
        stream.offer([_truth(k * 1_000_000, 0.0)], [])
    assert stream.offered == 21
    stream.offer([], [])
    assert stream.offered == 21
    stream.close()


@pytest.mark.parametrize("command", ["run", "plant"])
def test_a_bad_gcs_endpoint_stops_the_command_before_anything_starts(command, capsys):
    from drogue_hil.cli import main

    assert main([command, "wake", "--gcs", "tcp:127.0.0.1:14550", "--json"]) == 2
    captured = capsys.readouterr()
    assert "expected udp:HOST:PORT" in captured.err and captured.out == ""
    assert main([command, "wake", "--geodetic-origin", "91,0", "--json"]) == 2
    assert "geodetic origin lat_deg = 91.0" in capsys.readouterr().err
