"""Authenticated telemetry records (issue 18, point 1; link/records.py, Authentication).

Every record a bench process publishes carries an HMAC-SHA256 tag of its sender's session key
(HKDF info b"records"), the key it travels on and a number per sender and key. The realtime
controller takes its clock's epoch from the plant's run_info only when the tag verifies; the
recorder, holding the up key, verifies the plant's records and records the controller's
unverified. Everything here runs on one Zenoh session that talks to nobody: the meeting is played
through the processes' own meeting code with heartbeats their encoders made."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from flight_controller.process import ControllerLinkOptions, ControllerProcess
from flight_controller.runner import ControllerSide
from link import records
from link.handshake import confirmation, hello
from link.keys import Keys
from link.samples import CONTROLLER, PLANT
from link.signing import LinkKeys, SigningKey
from link.transport import Publisher, session
from plant.process import PlantLinkOptions, PlantProcess

KEYS = Keys("drogue/signed-records")
SECRET = SigningKey(bytes(range(32)))
LINK = LinkKeys.of_run(SECRET.for_run(KEYS.prefix))
SESSION = LINK.session(0x01020304, 0x0A0B0C0D)
INFO = "telemetry/run_info"
GENUINE_EPOCH, FORGED_EPOCH = 123_456_789_000, 987_654_321_000
REF_GENUINE, REF_FORGED = [-20.0, 0.5, 6.0], [-30.0, 2.0, 9.0]

pytestmark = pytest.mark.timeout(120)


def _run_info(epoch: int = GENUINE_EPOCH, ref=REF_GENUINE) -> bytes:
    return records.encode("run_info", 0, {"reference_position_m": ref, "settling_s": 0.5, "capture_radius_m": 0.3},
                          mode="realtime", epoch_monotonic_ns=epoch)


def _plant(t_ns: int = 10_000_000) -> bytes:
    return records.encode("plant", t_ns, {"p_TD_T": [1.0, 2.0, 3.0]}, seq=0)


# --- the tag ---------------------------------------------------------------------------------------
def test_a_tagged_record_verifies_and_decodes_as_it_was_packed():
    signer = records.RecordSigner(SESSION.up, "up")
    payload = signer.tag(INFO, _run_info())
    assert len(payload) == len(_run_info()) + records.TRAILER_LEN
    ver = records.RecordVerifier({"up": SESSION.up})
    got = ver.check(INFO, payload)
    assert ver.last == "accepted" and got.tag == records.Tag("up", 0)
    assert got.meta["epoch_monotonic_ns"] == GENUINE_EPOCH
    np.testing.assert_array_equal(got.fields["reference_position_m"], REF_GENUINE)
    plain = records.decode(payload)  # a reader that does not check still reads it
    assert plain.meta == got.meta and plain.tag == got.tag
    assert records.decode(_run_info()).tag is None
    # the numbering is per key: two keys each start at 0, and go on across a change of key
    assert records.decode(signer.tag("telemetry/plant", _plant())).tag.number == 0
    signer.rekey(SESSION.down)
    assert records.decode(signer.tag(INFO, _run_info())).tag.number == 1


def _flip(payload: bytes, at: int) -> bytes:
    b = bytearray(payload)
    b[at] ^= 0x01
    return bytes(b)


def _raw_session_key_tag(payload: bytes) -> bytes:
    """A tag computed with the session key itself, not the record key derived from it."""
    import hashlib
    import hmac
    import struct

    n = INFO.encode()
    signed = payload + struct.pack("<4sBQ", records.TAG_MAGIC, 0, 0)
    return signed + hmac.new(SESSION.up.secret, struct.pack("<H", len(n)) + n + signed, hashlib.sha256).digest()


def _cases():
    genuine = records.RecordSigner(SESSION.up, "up").tag(INFO, _run_info())
    body = len(_run_info())
    epoch_at = genuine.index(str(GENUINE_EPOCH).encode()) + len(str(GENUINE_EPOCH)) - 1  # its last digit
    other_session = LINK.session(0x01020304, 0x0A0B0C0E)  # the controller's nonce differs by one
    return {
        "untagged": ([_run_info()], "unsigned"),
        "tampered epoch digit": ([_flip(genuine, epoch_at)], "bad_signature"),
        "tampered field value": ([_flip(genuine, body - 1)], "bad_signature"),
        "tampered number": ([_flip(genuine, body + 5)], "bad_signature"),
        "tampered tag": ([_flip(genuine, len(genuine) - 1)], "bad_signature"),
        "run's up key, not the session's": ([records.RecordSigner(LINK.up, "up").tag(INFO, _run_info())],
                                            "bad_signature"),
        "another session's up key": ([records.RecordSigner(other_session.up, "up").tag(INFO, _run_info())],
                                     "bad_signature"),
        "the session key itself, underived": ([_raw_session_key_tag(_run_info())], "bad_signature"),
        "a genuine record moved to another key": (
            [records.RecordSigner(SESSION.up, "up").tag("telemetry/plant", _run_info())], "bad_signature"),
        "tagged by the controller": ([records.RecordSigner(SESSION.down, "down").tag(INFO, _run_info())],
                                     "unexpected_source"),
        "replayed": ([genuine, genuine], "replayed"),
        "truncated tag": ([genuine[:-1]], "malformed"),
        "junk": ([b"DHR1\x00\x00\x00\x00"], "malformed"),
    }


@pytest.mark.parametrize("case", list(_cases()))
def test_a_record_that_fails_its_tag_is_refused_with_its_reason(case):
    payloads, reason = _cases()[case]
    ver = records.RecordVerifier({"up": SESSION.up})
    results = [ver.check(INFO, p) for p in payloads]
    assert results[-1] is None and ver.last == reason
    want = {r: int(r == reason) for r in records.REJECTIONS}
    assert {r: getattr(ver.stats, r) for r in records.REJECTIONS} == want
    assert ver.stats.accepted == len(payloads) - 1


def test_an_older_number_is_replayed_and_a_forged_high_number_does_not_move_the_newest_on():
    signer = records.RecordSigner(SESSION.up, "up")
    first, second = signer.tag(INFO, _run_info()), signer.tag(INFO, _run_info())
    forger = records.RecordSigner(SigningKey(bytes(32)), "up")
    forger._next[INFO] = 2**40  # a forgery numbered far ahead of the genuine stream
    ver = records.RecordVerifier({"up": SESSION.up})
    assert ver.check(INFO, forger.tag(INFO, _run_info())) is None and ver.last == "bad_signature"
    assert ver.check(INFO, second) is not None  # number 1
    assert ver.check(INFO, first) is None and ver.last == "replayed"  # number 0, after 1
    # numbers are kept per key: number 0 on another key is fresh
    assert ver.check("telemetry/plant", signer.tag("telemetry/plant", _plant())) is not None


# --- the processes ---------------------------------------------------------------------------------
def _tap(publisher, sent: list) -> None:
    put = publisher.put

    def tapped(payload):
        sent.append(bytes(payload))
        put(payload)

    publisher.put = tapped


def _plant_side():
    scenario = SimpleNamespace(settling_s=0.5, capture_radius_m=0.3)
    return SimpleNamespace(t_ns=0, failsafe=False, setup=SimpleNamespace(p_ref_T=np.array(REF_GENUINE)),
                           cfg=SimpleNamespace(scenario=scenario))


@pytest.fixture(scope="module")
def bench():
    """A plant and a realtime controller that met, their tagged records as published, and a forger's
    publisher on the run_info key, all on one session that talks to nobody."""
    with session("peer", listen=[], connect=[]) as z:
        plant = PlantProcess(_plant_side(), z, KEYS, LINK, PlantLinkOptions(mode="lockstep"))
        ctrl = ControllerProcess(ControllerSide(None, (0.0, 0.0)), z, KEYS, LINK,
                                 ControllerLinkOptions(mode="realtime", peer_timeout_s=2.0))
        wire = {name: [] for name in ("info", "plant", "plant_events", "ctrl", "ctrl_events")}
        for name, pub in (("info", plant.pub_info), ("plant", plant.pub_rec), ("plant_events", plant.pub_events),
                          ("ctrl", ctrl.pub_rec), ("ctrl_events", ctrl.pub_events)):
            _tap(pub.publisher, wire[name])
        plant.event(0, "info", "plant: before the meeting")  # tagged with the run's up key
        plant_hb = [plant.enc.encode(hello(PLANT, plant.nonce))]
        plant._meeting([SimpleNamespace(payload=ctrl.enc.encode(hello(CONTROLLER, ctrl.nonce)), receive_ns=0)])
        plant_hb.append(plant.enc.encode(confirmation(plant.controller_nonce)))
        plant._start_session()
        ctrl._meeting([SimpleNamespace(payload=p, receive_ns=0) for p in plant_hb])
        assert ctrl._meeting_frame is not None  # the controller is in the session
        forger = Publisher(z, KEYS.telemetry("run_info"), block=True)
        k = LINK.session(plant.nonce, ctrl.nonce)
        yield SimpleNamespace(plant=plant, ctrl=ctrl, wire=wire, plant_hb=plant_hb, forger=forger, session=k, z=z)


def test_the_controller_takes_the_genuine_epoch_and_counts_forged_run_info(bench):
    ctrl, k = bench.ctrl, bench.session
    ctrl.sub_info.drain()  # what other tests of the module had the plant publish
    before = dict(ctrl._rejected_by_reason())
    forged = [_run_info(FORGED_EPOCH),  # untagged
              records.RecordSigner(LINK.up, "up").tag(INFO, _run_info(FORGED_EPOCH)),  # the run's key
              records.RecordSigner(k.down, "down").tag(INFO, _run_info(FORGED_EPOCH)),  # the controller's own
              b"DHR1 junk"]
    for p in forged:
        bench.forger.put(p)
    bench.plant.pub_info.put(_run_info(GENUINE_EPOCH))  # as the plant's meeting sends it
    assert ctrl._plant_epoch() == GENUINE_EPOCH
    after = ctrl._rejected_by_reason()
    delta = {r: after[r] - before[r] for r in after}
    assert delta == {**dict.fromkeys(after, 0), "unsigned": 1, "bad_signature": 1, "unexpected_source": 1,
                     "malformed": 1}
    # the launcher's rejected_sensor_frames sums the breakdown: the records are in it
    assert sum(after.values()) - sum(before.values()) == len(forged)
    # a replay of the genuine run_info (the plant's meeting repeated) is refused
    bench.forger.put(bench.wire["info"][-1])
    ctrl.opt.peer_timeout_s = 0.5  # _plant_epoch then waits that long for a genuine one after it
    assert ctrl._plant_epoch() is None and ctrl._rejected_by_reason()["replayed"] == before["replayed"] + 1


def test_the_recorder_verifies_the_plants_records_and_records_the_controllers_unverified(bench, tmp_path):
    from telemetry.recorder import Recorder

    plant, ctrl, k, wire = bench.plant, bench.ctrl, bench.session, bench.wire
    pre_session_event = wire["plant_events"][0]
    plant.pub_info.put(_run_info(GENUINE_EPOCH))
    plant.pub_rec.put(_plant())
    plant.event(10_000_000, "warning", "plant: in the session")
    ctrl.pub_rec.put(records.encode("controller", 10_000_000, {"u_cmd_rad": [0.1, -0.1]}, seq=0))
    ctrl.event(10_000_000, "info", "controller: in the session")
    genuine_info = wire["info"][-1]
    forged_info = records.RecordSigner(k.down, "up").tag(INFO, _run_info(FORGED_EPOCH, REF_FORGED))
    feed = [("telemetry/events", pre_session_event), *(("heartbeat/plant", p) for p in bench.plant_hb),
            (INFO, forged_info), (INFO, genuine_info), (INFO, genuine_info),  # forged, genuine, replayed
            (INFO, _run_info(FORGED_EPOCH, REF_FORGED)),  # untagged
            ("telemetry/plant", wire["plant"][-1]),
            # a forged plant record claiming the controller as sender: refused, not recorded unverified
            ("telemetry/plant", records.RecordSigner(k.down, "down").tag("telemetry/plant", _plant(20_000_000))),
            ("telemetry/events", wire["plant_events"][-1]),
            ("telemetry/controller", wire["ctrl"][-1]), ("telemetry/events", wire["ctrl_events"][-1])]
    with Recorder(tmp_path / "r.rrd", None, up_key=LINK.up, wall_offset_ns=0, blueprint=False) as rec:
        for i, (key, p) in enumerate(feed):
            rec.on_payload(key, p, i)
        rec.flush()
        st = rec.stats()
    assert rec.session_nonces == (plant.nonce, ctrl.nonce)
    info = st["keys"][INFO]
    assert (info["decoded"], info["rejected"], info["unverified"]) == (1, 3, 0)
    assert info["reasons"] == {"bad_signature": 1, "replayed": 1, "unsigned": 1}
    # the metrics' reference is the genuine one
    assert st["run_info"]["fields"]["reference_position_m"] == REF_GENUINE
    assert st["run_info"]["meta"]["epoch_monotonic_ns"] == GENUINE_EPOCH
    assert st["keys"]["telemetry/plant"]["reasons"] == {"unexpected_source": 1}
    assert st["keys"]["telemetry/plant"]["decoded"] == 1 and st["keys"]["telemetry/plant"]["unverified"] == 0
    # the plant's events (before and in the session) verified, the controller's taken unverified
    ev = st["keys"]["telemetry/events"]
    assert (ev["decoded"], ev["rejected"], ev["unverified"]) == (3, 0, 1)
    ctl = st["keys"]["telemetry/controller"]
    assert (ctl["decoded"], ctl["rejected"], ctl["unverified"]) == (1, 0, 1)
    assert st["rejected_records"] == {"malformed": 0, "unsigned": 1, "unexpected_source": 1, "bad_signature": 1,
                                      "replayed": 1}
