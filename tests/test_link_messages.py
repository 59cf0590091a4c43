"""MAVLink mapping, sequence numbers, signing and key names of the link layer."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from link.keys import KeyExprError, Keys, validate_key
from link.messages import (
    CONTROLLER, PLANT, AttitudeSample, Decoder, DgpsSample, Encoder, FinCommand, FinMode, Heartbeat,
    ImuSample, Stream, TruthSample, quantize, stream_of,
)
from link.samples import RECORDER, State
from link.signing import (
    DEFAULT_KEY_ENV, SignatureChecker, SigningKey, SigningKeyError, configure_sender, generate_key,
    load_key, signing_timestamp,
)

F32_REL = 2.0 ** -24  # float32 round-to-nearest relative error bound
G0 = 9.80665
TS0 = signing_timestamp()


def f32(x: float) -> float:
    return float(np.float32(x))


def raw(frame: bytes):
    """Decode a frame with bare pymavlink (no key, no checks of ours) to inspect wire fields."""
    return mav.MAVLink(None).decode(bytearray(frame))


@pytest.fixture
def key():
    return SigningKey(bytes(range(32)))


def roundtrip(sample, stream, key=None):
    key = key if stream is Stream.FINS else None  # only commands travel signed
    enc = Encoder(CONTROLLER if stream is Stream.FINS else PLANT, key=key, signing_timestamp=TS0)
    dec = Decoder(stream, key=key, signing_timestamp=TS0)
    frame = enc.encode(sample)
    out = dec.decode(frame)
    assert out is not None, dec.stats
    return frame, out


# --- round trips and quantization ------------------------------------------------------------------

def test_imu_round_trip_is_float32_exact_and_time_floored_to_us():
    rng = np.random.default_rng(1)
    for _ in range(200):
        f = tuple(rng.normal(0, 10, 3) * 10.0 ** rng.integers(-6, 4, 3))
        w = tuple(rng.normal(0, 2, 3))
        t = int(rng.integers(0, 10**13))
        frame, out = roundtrip(ImuSample(t, f, w), Stream.IMU)
        assert out.t_ns == t - t % 1000 and 0 <= t - out.t_ns < 1000
        for a, b in zip(out.f_D + out.omega_D, f + w):
            assert a == f32(b)
            assert abs(a - b) <= abs(b) * F32_REL
    m = raw(frame)
    assert m.get_msgId() == 105 and m.fields_updated == 0x3F
    assert (m.xacc, m.ygyro) == (out.f_D[0], out.omega_D[1])  # body axes: x -> x, y -> y


def test_attitude_round_trip_and_ms_time():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    s = AttitudeSample(1_234_567_891, q, (0.5, -0.25, 3.0))
    frame, out = roundtrip(s, Stream.ATTITUDE)
    assert out.t_ns == 1_234_000_000
    assert out.q_TD == tuple(f32(c) for c in q) and out.omega_D == (0.5, -0.25, 3.0)
    m = raw(frame)
    assert m.get_msgId() == 31 and (m.q1, m.q2) == (f32(q[0]), f32(q[1]))  # w first


def test_dgps_round_trip_half_mm_and_ned_mapping():
    rng = np.random.default_rng(2)
    for _ in range(200):
        p = tuple(rng.uniform(-100, 100, 3))
        s = DgpsSample(int(rng.integers(0, 10**12)) * 1000, p, accuracy_m=float(rng.uniform(0, 0.1)), nsats=14)
        frame, out = roundtrip(s, Stream.DGPS)
        assert max(abs(a - b) for a, b in zip(out.p_TD_T, p)) <= 0.5e-3 + 1e-12
        assert abs(out.accuracy_m - s.accuracy_m) <= 0.5e-3 + 1e-12 and out.nsats == 14
        assert out.t_ns == s.t_ns // 1_000_000 * 1_000_000
    m = raw(frame)
    assert m.get_msgId() == 127 and m.baseline_coords_type == mav.RTK_BASELINE_COORDINATE_SYSTEM_NED
    # tanker X fwd / Y right / Z down = north / east / down for a level tanker heading north
    assert (m.baseline_a_mm, m.baseline_b_mm, m.baseline_c_mm) == tuple(round(c * 1000) for c in p)
    assert m.wn * 604_800_000 + m.tow == m.time_last_baseline_ms


def test_dgps_long_time_uses_week_and_tow():
    t_ns = (3 * 604_800_000 + 1234) * 1_000_000
    frame, out = roundtrip(DgpsSample(t_ns, (0, 0, 0)), Stream.DGPS)
    m = raw(frame)
    assert (m.wn, m.tow) == (3, 1234) and out.t_ns == t_ns


@pytest.mark.parametrize("mode", list(FinMode))
@pytest.mark.parametrize("lockstep", [False, True])
def test_fin_command_round_trip_all_modes(key, mode, lockstep):
    s = FinCommand(20_000_500, -math.pi, 0.123456789, mode, lockstep)
    frame, out = roundtrip(s, Stream.FINS, key)
    assert out.mode is mode and out.lockstep is lockstep and out.t_ns == 20_000_000
    assert out.delta_fwd_rad == f32(-math.pi) and out.delta_aft_rad == f32(0.123456789)
    m = raw(frame)
    assert m.get_msgId() == 93 and m.get_signed() is False  # bare pymavlink: no key, not checked
    assert m.controls[2:] == [0.0] * 14
    assert m.flags == (mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0)
    assert m.mode & mav.MAV_MODE_FLAG_HIL_ENABLED
    assert bool(m.mode & mav.MAV_MODE_FLAG_STABILIZE_ENABLED) == (mode is FinMode.ACTIVE)
    assert bool(m.mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) == (mode is not FinMode.PASSIVE)


def test_truth_round_trip_bounds_and_field_scaling():
    rng = np.random.default_rng(3)
    mg = G0 / 1000
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        s = TruthSample(int(rng.integers(0, 10**12)), q, rng.normal(size=3), rng.uniform(-50, 50, 3),
                        rng.uniform(-20, 20, 3), rng.uniform(-100, 100, 3), rng.uniform(0, 300), rng.uniform(0, 300))
        frame, out = roundtrip(s, Stream.TRUTH)
        assert out.q_TD == tuple(f32(c) for c in q)
        assert max(abs(a - b) for a, b in zip(out.p_TD_T, s.p_TD_T)) <= 0.5e-3 + 1e-12
        assert max(abs(a - b) for a, b in zip(out.v_TD_T, s.v_TD_T)) <= 0.5e-2 + 1e-12
        assert max(abs(a - b) for a, b in zip(out.f_D, s.f_D)) <= 0.5 * mg + 1e-12
        assert abs(out.tas_mps - s.tas_mps) <= 0.005 + 1e-12 and abs(out.ias_mps - s.ias_mps) <= 0.005 + 1e-12
    m = raw(frame)
    assert m.get_msgId() == 115
    assert (m.lat, m.lon, m.alt) == (round(s.p_TD_T[0] * 1000), round(s.p_TD_T[1] * 1000), -round(s.p_TD_T[2] * 1000))
    assert m.zacc == round(s.f_D[2] / mg)  # mG


def test_truth_int16_fields_saturate():
    s = TruthSample(0, (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (400.0, -400.0, 1.0), (0, 0, -400.0), 700.0, -1.0)
    _, out = roundtrip(s, Stream.TRUTH)
    assert out.v_TD_T == (327.67, -327.68, 1.0)
    assert out.f_D[2] == pytest.approx(-32.768 * G0)
    assert (out.tas_mps, out.ias_mps) == (655.35, 0.0)


@pytest.mark.parametrize("comp", [PLANT, CONTROLLER, RECORDER])
def test_heartbeat_round_trip_names_the_sender(comp):
    enc = Encoder(comp)
    frame = enc.encode(Heartbeat(7_000_900_000, comp.name, State.CRITICAL))
    out = Decoder(Stream.HEARTBEAT).decode(frame)
    assert out == Heartbeat(7_000_000_000, comp.name, State.CRITICAL)
    m = raw(frame)
    assert (m.get_srcSystem(), m.get_srcComponent()) == comp.address and m.custom_mode == 7000


def test_heartbeat_component_must_match_encoder():
    with pytest.raises(ValueError, match="does not match"):
        Encoder(PLANT).encode(Heartbeat(0, "controller"))


def test_quantize_equals_wire_decode(key):
    samples = [ImuSample(1_000_001, (0.1, 0.2, 9.81), (0.3, 0.4, 0.5)),
               AttitudeSample(10_500_000, (0.6, 0.8, 0, 0), (0.1, 0.1, 0.1)),
               DgpsSample(50_000_000, (-18.0004, 0.3336, 7.1), 0.0101, 9),
               FinCommand(10_000_000, 0.1, -0.1, FinMode.FAILSAFE, True),
               TruthSample(1, (1, 0, 0, 0), (0, 0, 1e-3), (1.0004, 2, 3), (0.004, 0, 0), (0, 0, -9.81), 160.0),
               Heartbeat(1_000_000, "plant", State.STANDBY)]
    for s in samples:
        _, wire = roundtrip(s, stream_of(s), key)
        assert quantize(s) == wire
        assert quantize(wire) == wire  # idempotent


@pytest.mark.parametrize("bad, match", [
    (ImuSample(0, (math.nan, 0, 0), (0, 0, 0)), "finite"),
    (ImuSample(0, (1e39, 0, 0), (0, 0, 0)), "finite float32"),
    (AttitudeSample(0, (1, 1, 0, 0), (0, 0, 0)), "unit quaternion"),
    (AttitudeSample(2**32 * 1_000_000, (1, 0, 0, 0), (0, 0, 0)), "uint32 millisecond"),
    (DgpsSample(0, (3e6, 0, 0)), "representable range"),
    (DgpsSample(0, (0, 0, 0), accuracy_m=-1.0), "representable range"),
    (TruthSample(0, (1, 0, 0, 0), (0, 0, 0), (0, math.inf, 0), (0, 0, 0), (0, 0, 0)), "finite"),
])
def test_unrepresentable_values_are_refused_on_encode(bad, match):
    with pytest.raises(ValueError, match=match):
        Encoder(PLANT).encode(bad)


def test_bad_fin_angle_and_unsigned_command_refused(key):
    with pytest.raises(ValueError, match=r"\[-pi, pi\]"):
        Encoder(CONTROLLER, key=key).encode(FinCommand(0, 3.2, 0.0))
    with pytest.raises(ValueError, match="signed"):
        Encoder(CONTROLLER).encode(FinCommand(0, 0.0, 0.0))
    with pytest.raises(TypeError, match="not a bench sample"):
        Encoder(PLANT).encode("hello")


def test_sample_field_checks():
    with pytest.raises(ValueError, match=">= 0"):
        ImuSample(-1, (0, 0, 0), (0, 0, 0))
    with pytest.raises(TypeError, match="integer number of nanoseconds"):
        ImuSample(1.5, (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="3 components"):
        ImuSample(0, (0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="unknown component"):
        Heartbeat(0, "nobody")
    assert ImuSample(np.int64(5), np.zeros(3), [1, 2, 3]) == ImuSample(5, (0, 0, 0), (1.0, 2.0, 3.0))


# --- sequence numbers --------------------------------------------------------------------------

def imu(i: int, period_ns: int = 5_000_000) -> ImuSample:
    return ImuSample(i * period_ns, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))


def test_each_stream_has_its_own_header_sequence():
    enc = Encoder(PLANT)
    frames = [enc.encode(imu(i)) for i in range(300)]
    assert [f[4] for f in frames] == [i % 256 for i in range(300)]
    att = enc.encode(AttitudeSample(0, (1, 0, 0, 0), (0, 0, 0)))
    assert att[4] == 0 and enc.next_seq(Stream.IMU) == 300 % 256


def test_sequence_gaps_count_lost_frames():
    enc = Encoder(PLANT)
    frames = [enc.encode(imu(i)) for i in range(1000)]
    rng = np.random.default_rng(4)
    keep = rng.random(1000) > 0.1
    keep[0] = keep[-1] = True
    dec = Decoder(Stream.IMU)
    got = [dec.decode(f) for f, k in zip(frames, keep) if k]
    assert all(g is not None for g in got)
    assert dec.stats.lost == int((~keep).sum()) and dec.stats.accepted == int(keep.sum())


def test_long_outage_counted_exactly_with_period_and_aliased_without():
    enc = Encoder(PLANT)
    frames = [enc.encode(imu(i)) for i in range(400)]
    sent = frames[:50] + frames[350:]  # 300 frames lost, more than 8 bits can tell
    with_period, without = Decoder(Stream.IMU, period_ns=5_000_000), Decoder(Stream.IMU)
    for f in sent:
        with_period.decode(f)
        without.decode(f)
    assert with_period.stats.lost == 300
    assert without.stats.lost == 300 - 256  # the documented 8-bit aliasing


def test_duplicates_and_late_frames_are_counted_and_dropped():
    enc = Encoder(PLANT)
    f = [enc.encode(imu(i)) for i in range(5)]
    dec = Decoder(Stream.IMU)
    out = [dec.decode(x) for x in (f[0], f[2], f[1], f[2], f[3], f[4])]
    assert [o is not None for o in out] == [True, True, False, False, True, True]
    s = dec.stats
    assert (s.late, s.duplicate, s.lost, s.accepted) == (1, 1, 1, 4)
    keep_all = Decoder(Stream.IMU, drop_stale=False)
    assert all(keep_all.decode(x) is not None for x in (f[0], f[2], f[1]))
    assert keep_all.stats.late == 1


def test_sender_restart_is_not_counted_as_loss():
    a, b = Encoder(PLANT), Encoder(PLANT)
    dec = Decoder(Stream.IMU, period_ns=5_000_000)
    for i in range(100):
        dec.decode(a.encode(imu(i)))
    for i in range(100, 110):  # a new process: seq starts again at 0, time goes on
        assert dec.decode(b.encode(imu(i))) is not None
    assert dec.stats.restarts == 1 and dec.stats.accepted == 110


# --- signing ---------------------------------------------------------------------------------------

def cmd(i: int) -> FinCommand:
    return FinCommand(i * 10_000_000, 0.01 * (i % 10), -0.01, FinMode.ACTIVE)


def test_signed_command_accepted_with_right_key(key):
    enc = Encoder(CONTROLLER, key=key, link_id=7, signing_timestamp=TS0)
    dec = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    for i in range(50):
        assert dec.decode(enc.encode(cmd(i))) == quantize(cmd(i))
    assert dec.stats.accepted == 50 and dec.last_frame.signed and dec.last_frame.link_id == 7


def test_unsigned_wrong_key_and_replayed_rejected_by_reason(key):
    good = Encoder(CONTROLLER, key=key, signing_timestamp=TS0)
    wrong = Encoder(CONTROLLER, key=SigningKey(b"\x55" * 32), signing_timestamp=TS0 + 10**6)
    dec = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    bare = mav.MAVLink(None, *CONTROLLER.address)  # a well-formed command, just not signed
    unsigned = [bare.hil_actuator_controls_encode(i, [0.1] + [0.0] * 15, 176, 0).pack(bare) for i in (2, 3)]
    f0, f1 = good.encode(cmd(0)), good.encode(cmd(1))
    assert dec.decode(f1) is not None
    for frame in unsigned:
        assert not frame[2] & mav.MAVLINK_IFLAG_SIGNED and dec.decode(frame) is None
    for i in range(3):
        assert dec.decode(wrong.encode(cmd(4 + i))) is None
    assert dec.decode(f1) is None and dec.decode(f0) is None  # replay, and an older genuine frame
    s = dec.stats
    assert (s.accepted, s.unsigned, s.bad_signature, s.replayed) == (1, 2, 3, 2)
    assert s.rejected_security == 7 and s.malformed == 0
    assert dec.decode(good.encode(cmd(9))) is not None  # the genuine sender is not locked out


def test_forged_frame_cannot_advance_replay_window(key):
    """pymavlink stores a stream's timestamp before checking the hash; we must undo that."""
    good = Encoder(CONTROLLER, key=key, signing_timestamp=TS0)
    forger = Encoder(CONTROLLER, key=SigningKey(b"\xaa" * 32), signing_timestamp=TS0 + 10**12)
    dec = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    assert dec.decode(good.encode(cmd(0))) is not None
    assert dec.decode(forger.encode(cmd(1))) is None
    assert dec.decode(good.encode(cmd(2))) is not None
    assert (dec.stats.bad_signature, dec.stats.accepted) == (1, 2)
    # and the same against a fresh receiver whose first frame is the forgery
    dec2 = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    assert dec2.decode(forger.encode(cmd(3))) is None
    assert dec2.decode(good.encode(cmd(4))) is not None


def test_old_recording_is_rejected_by_a_fresh_receiver(key):
    old = Encoder(CONTROLLER, key=key, signing_timestamp=TS0 - 61 * 100_000)  # 61 s ago
    dec = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    assert dec.decode(old.encode(cmd(0))) is None and dec.stats.replayed == 1


def test_command_from_wrong_address_rejected_even_if_signed(key):
    dec = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    assert dec.decode(Encoder(PLANT, key=key, signing_timestamp=TS0).encode(cmd(0))) is None
    assert dec.stats.unexpected_source == 1


def test_command_decoder_requires_the_key():
    with pytest.raises(ValueError, match="requires the SigningKey"):
        Decoder(Stream.FINS)
    with pytest.raises(ValueError, match="requires the SigningKey"):
        Decoder([Stream.IMU, Stream.FINS])


def test_sensor_decoder_with_key_requires_signatures(key):
    dec = Decoder(Stream.IMU, key=key)
    assert dec.decode(Encoder(PLANT).encode(imu(0))) is None and dec.stats.unsigned == 1


def test_signature_checker_tells_forgery_from_replay(key):
    frame = Encoder(CONTROLLER, key=key, signing_timestamp=TS0).encode(cmd(0))
    chk = SignatureChecker(key)
    assert chk.authentic(frame, *CONTROLLER.address) and chk.authentic(frame, *CONTROLLER.address)
    assert not SignatureChecker(generate_key()).authentic(frame, *CONTROLLER.address)


def test_key_sources(tmp_path, key, monkeypatch):
    hexfile = tmp_path / "k.hex"
    assert key.write(hexfile) == hexfile and (os.stat(hexfile).st_mode & 0o777) == 0o600
    rawfile = tmp_path / "k.bin"
    rawfile.write_bytes(key.secret)
    rawfile.chmod(0o600)  # a key file must be private (tests/test_key_file.py)
    assert SigningKey.from_file(hexfile) == key == SigningKey.from_file(rawfile)
    assert load_key(path=hexfile) == key
    monkeypatch.setenv("MY_KEY", key.hex())
    assert load_key(env="MY_KEY") == key
    assert SigningKey.from_env(DEFAULT_KEY_ENV, {DEFAULT_KEY_ENV: " " + key.hex() + "\n"}) == key
    assert "00010203" not in repr(key)
    a, b = generate_key(), generate_key()
    assert a != b and len(a.secret) == 32


@pytest.mark.parametrize("content, match", [
    (b"abc", "neither 32 raw bytes nor 64 hex digits"),
    (b"\xff" * 64, "neither 32 raw bytes nor 64 hex digits"),
    (b"zz" * 32, "not a hexadecimal key"),
    (b"00" * 31, "neither 32 raw bytes nor 64 hex digits"),
    (b"00" * 33 + b"\n", "neither 32 raw bytes nor 64 hex digits"),
])
def test_bad_key_files_name_the_file(tmp_path, content, match):
    p = tmp_path / "bad.key"
    p.write_bytes(content)
    p.chmod(0o600)
    with pytest.raises(SigningKeyError, match=match) as e:
        SigningKey.from_file(p)
    assert str(p) in str(e.value)


def test_missing_key_sources_are_clear(tmp_path):
    with pytest.raises(SigningKeyError, match="no_such"):
        SigningKey.from_file(tmp_path / "no_such")
    with pytest.raises(SigningKeyError, match="NOT_SET_VAR"):
        SigningKey.from_env("NOT_SET_VAR", {})
    with pytest.raises(SigningKeyError, match="exactly one"):
        load_key()
    with pytest.raises(SigningKeyError, match="32 bytes"):
        SigningKey(b"short")


def test_signing_timestamp_epoch():
    assert signing_timestamp(1_420_070_400.0) == 0
    assert signing_timestamp(1_420_070_401.5) == 150_000  # 10 us units


# --- malformed frames ------------------------------------------------------------------------------

def test_malformed_frames_counted_by_reason(key):
    enc = Encoder(PLANT)
    good = enc.encode(imu(1))
    dec = Decoder(Stream.IMU)
    flipped = bytearray(good)
    flipped[12] ^= 0x04
    v1 = mav.MAVLink(None, 1, 1).highres_imu_encode(0, *[0.0] * 13, 0x3F).pack(mav.MAVLink(None, 1, 1), force_mavlink1=True)
    flags = bytearray(good)
    flags[2] = 0x02
    cases = {
        "bad_crc": bytes(flipped),
        "truncated": good[:-1],
        "bad_length": good + good,
        "not_mavlink2": v1,
        "bad_flags": bytes(flags),
        "unexpected_msgid": enc.encode(AttitudeSample(0, (1, 0, 0, 0), (0, 0, 0))),
        "unexpected_source": Encoder(CONTROLLER).encode(imu(2)),
    }
    for reason, frame in cases.items():
        before = getattr(dec.stats, reason)
        assert dec.decode(frame) is None, reason
        assert getattr(dec.stats, reason) == before + 1, reason
    assert dec.decode(b"") is None and dec.decode(b"\xfd\x01") is None
    assert dec.stats.not_mavlink2 == 2 and dec.stats.truncated == 2
    assert dec.decode(good) is not None and dec.stats.accepted == 1


def test_invalid_values_in_well_formed_frames_are_dropped(key):
    """A frame with a correct CRC can still carry garbage (a buggy or hostile sender)."""
    m = mav.MAVLink(None, *PLANT.address)
    nan_imu = m.highres_imu_encode(1000, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x3F).pack(m)
    no_gyro = m.highres_imu_encode(1000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x07).pack(m)
    ecef = m.gps_rtk_encode(0, 0, 0, 0, 0, 0, 0, mav.RTK_BASELINE_COORDINATE_SYSTEM_ECEF, 1, 2, 3, 0, 0).pack(m)
    dec = Decoder([Stream.IMU, Stream.DGPS])
    assert all(dec.decode(f) is None for f in (nan_imu, no_gyro, ecef))
    assert dec.stats.invalid_value == 3
    c = mav.MAVLink(None, *CONTROLLER.address)
    configure_sender(c, key, timestamp=TS0)
    bad_cmds = [c.hil_actuator_controls_encode(1000, [4.0] + [0.0] * 15, 176, 0).pack(c),
                c.hil_actuator_controls_encode(1000, [0.0] * 16, 99, 0).pack(c),
                c.hil_actuator_controls_encode(1000, [0.0] * 16, 176, 2).pack(c),
                c.hil_actuator_controls_encode(1000, [0.0] * 15 + [1.0], 176, 0).pack(c)]
    dcmd = Decoder(Stream.FINS, key=key, signing_timestamp=TS0)
    assert all(dcmd.decode(f) is None for f in bad_cmds)
    assert dcmd.stats.invalid_value == 4 and dcmd.stats.accepted == 0


# --- keys ------------------------------------------------------------------------------------------

def test_default_keys():
    k = Keys.for_run("run-42")
    assert k.prefix == "drogue/run-42"
    assert (k.imu, k.attitude, k.dgps) == ("drogue/run-42/sensors/imu", "drogue/run-42/sensors/attitude",
                                           "drogue/run-42/sensors/dgps")
    assert k.fins == "drogue/run-42/cmd/fins" and k.truth == "drogue/run-42/truth/state"
    assert k.step == "drogue/run-42/sync/step"
    assert k.heartbeat("plant") == "drogue/run-42/heartbeat/plant"
    assert k.telemetry("fc/estimate") == "drogue/run-42/telemetry/fc/estimate"
    assert k.telemetry_all == "drogue/run-42/telemetry/**" and k.everything == "drogue/run-42/**"
    assert [k.of(s.value) for s in Stream if s is not Stream.HEARTBEAT] == [k.imu, k.attitude, k.dgps, k.fins, k.truth,
                                                                                   k.step]


@pytest.mark.parametrize("prefix, match", [
    ("", "empty"), ("/a", "empty chunk"), ("a/", "empty chunk"), ("a//b", "empty chunk"),
    ("a/*", "wildcards"), ("a/**", "wildcards"), ("a/$*", "wildcards"), ("a/b#c", "wildcards"),
    ("a/x?y", "wildcards"), ("a b", "whitespace"), ("a/@admin", "reserved"), (3, "string"),
])
def test_bad_prefixes_are_refused_clearly(prefix, match):
    with pytest.raises(KeyExprError, match=match):
        Keys(prefix)


def test_run_id_and_component_must_be_single_chunks():
    with pytest.raises(KeyExprError, match="single key chunk"):
        Keys.for_run("a/b")
    with pytest.raises(KeyExprError, match="single key chunk"):
        Keys("x").heartbeat("a/b")
    with pytest.raises(KeyExprError, match="telemetry name"):
        Keys("x").telemetry("a/**")
    with pytest.raises(KeyExprError, match="no fixed key"):
        Keys("x").of("heartbeat")


def test_our_rules_are_at_least_as_strict_as_zenoh():
    zenoh = pytest.importorskip("zenoh")
    k = Keys.for_run("r1")
    for key in (k.imu, k.fins, k.heartbeat("controller"), k.telemetry("a/b"), k.telemetry_all,
                k.everything, k.heartbeat_all, k.sensors_all):
        zenoh.KeyExpr(key)
    for bad in ("a//b", "/a", "a/$x", "a/b#", "a/*x"):
        with pytest.raises(KeyExprError):
            validate_key(bad)
        with pytest.raises(Exception):
            zenoh.KeyExpr(bad)
