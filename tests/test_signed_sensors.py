"""Every frame of a run is signed: sensor frames, step markers and heartbeats (issue 18, item 1).

Unit level: the plant's frames verify under the run's key on the controller's side, each stream on
its own link id; unsigned, other-run and replayed frames are dropped and counted by reason (in the
decoders and in the recorder). Process level: an intruder on a lockstep run's Zenoh network forges
GPS_RTK frames and a plant POWEROFF heartbeat; the run is unchanged and counts them.
"""

from __future__ import annotations

import json
import os
import threading
import time

import pytest
from helpers import start_by_hand
from pymavlink.dialects.v20 import common as mav

from link.messages import LINK_IDS, Decoder, Encoder, Stream, quantize
from link.samples import (
    CONTROLLER, PLANT, AttitudeSample, DgpsSample, Heartbeat, ImuSample, State, StepMarker,
)
from link.signing import SigningKey, signing_timestamp

TS0 = signing_timestamp()
SECRET = SigningKey(bytes(range(32)))
RUN_KEY = SECRET.for_run("drogue/run-a")
OTHER_RUN_KEY = SECRET.for_run("drogue/run-b")  # same secret, another run


def plant_samples(i: int):
    t = i * 10_000_000
    return [ImuSample(t, (0.1 * i, 0.0, -9.8), (0.0, 0.01, 0.0)),
            AttitudeSample(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.02 * i)),
            DgpsSample(t, (-20.0 + 0.001 * i, 0.5, 6.0), 0.02, 12),
            StepMarker(t, 3 * (i + 1), False),
            Heartbeat(t, PLANT.name, State.ACTIVE)]


STREAMS = (Stream.IMU, Stream.ATTITUDE, Stream.DGPS, Stream.STEP, Stream.HEARTBEAT)


def test_link_ids_are_distinct_and_the_command_link_is_unchanged():
    assert set(LINK_IDS) == set(Stream)
    assert len(set(LINK_IDS.values())) == len(LINK_IDS)
    assert LINK_IDS[Stream.FINS] == 0 and all(0 <= v <= 255 for v in LINK_IDS.values())


def test_plant_frames_verify_under_the_run_key_each_stream_on_its_link_id():
    enc = Encoder(PLANT, key=RUN_KEY, signing_timestamp=TS0)
    decs = {s: Decoder(s, key=RUN_KEY, signing_timestamp=TS0) for s in STREAMS}
    for i in range(20):
        for smp, st in zip(plant_samples(i), STREAMS):
            frame = enc.encode(smp)
            assert frame[2] & mav.MAVLINK_IFLAG_SIGNED and frame[-13] == LINK_IDS[st]
            assert decs[st].decode(frame) == quantize(smp), decs[st].stats
    assert all(d.stats.accepted == 20 and d.stats.rejected_security == 0 for d in decs.values())


def test_one_decoder_for_all_plant_streams_needs_their_distinct_link_ids():
    """All streams start at the same signing timestamp: on one link id their replay state would
    collide and a receiver decoding them together would refuse all but the first stream."""
    frames = []
    enc = Encoder(PLANT, key=RUN_KEY, signing_timestamp=TS0)
    for i in range(5):
        frames += [enc.encode(s) for s in plant_samples(i)]
    dec = Decoder(STREAMS, key=RUN_KEY, signing_timestamp=TS0, drop_stale=False)
    assert all(dec.decode(f) is not None for f in frames) and dec.stats.replayed == 0
    shared = Encoder(PLANT, key=RUN_KEY, link_id=LINK_IDS[Stream.IMU], signing_timestamp=TS0)
    one_link = [shared.encode(s) for s in plant_samples(0)]
    dec = Decoder(STREAMS, key=RUN_KEY, signing_timestamp=TS0, drop_stale=False)
    assert [dec.decode(f) is not None for f in one_link] == [True] + [False] * 4
    assert dec.stats.replayed == 4


def test_unsigned_other_run_and_replayed_sensor_frames_are_dropped_by_reason():
    genuine = Encoder(PLANT, key=RUN_KEY, signing_timestamp=TS0)
    unsigned = Encoder(PLANT)
    other_run = Encoder(PLANT, key=OTHER_RUN_KEY, signing_timestamp=TS0 + 10**9)  # far ahead: no help
    dec = Decoder(Stream.DGPS, key=RUN_KEY, signing_timestamp=TS0)
    gps = [DgpsSample(i * 50_000_000, (-20.0, 0.1 * i, 6.0), 0.02, 12) for i in range(8)]
    f0, f1 = genuine.encode(gps[0]), genuine.encode(gps[1])
    assert dec.decode(f0) is not None and dec.decode(f1) is not None
    for s in gps[2:5]:
        assert dec.decode(unsigned.encode(s)) is None
    for s in gps[5:7]:
        assert dec.decode(other_run.encode(s)) is None
    assert dec.decode(f1) is None and dec.decode(f0) is None  # a copy, and an older genuine frame
    st = dec.stats
    assert (st.accepted, st.unsigned, st.bad_signature, st.replayed, st.malformed) == (2, 3, 2, 2, 0)
    assert dec.decode(genuine.encode(gps[7])) == quantize(gps[7])  # the plant is not locked out


def test_forged_plant_poweroff_is_refused_and_the_controllers_heartbeat_verifies():
    poweroff = Heartbeat(5_000_000_000, PLANT.name, State.POWEROFF)
    ctrl_side = Decoder(Stream.HEARTBEAT, key=RUN_KEY, senders=[PLANT.address], drop_stale=False,
                        signing_timestamp=TS0)
    assert ctrl_side.decode(Encoder(PLANT).encode(poweroff)) is None
    assert ctrl_side.decode(Encoder(PLANT, key=OTHER_RUN_KEY, signing_timestamp=TS0).encode(poweroff)) is None
    genuine = Encoder(PLANT, key=RUN_KEY, signing_timestamp=TS0).encode(poweroff)
    assert ctrl_side.decode(genuine).state is State.POWEROFF and ctrl_side.decode(genuine) is None
    assert (ctrl_side.stats.unsigned, ctrl_side.stats.bad_signature, ctrl_side.stats.replayed) == (1, 1, 1)
    # the plant's side: the controller's heartbeats are signed too, and only the controller's count
    plant_side = Decoder(Stream.HEARTBEAT, key=RUN_KEY, senders=[CONTROLLER.address], drop_stale=False,
                         signing_timestamp=TS0)
    beat = Encoder(CONTROLLER, key=RUN_KEY, signing_timestamp=TS0).encode(Heartbeat(0, CONTROLLER.name, State.BOOT))
    assert beat[2] & mav.MAVLINK_IFLAG_SIGNED and plant_side.decode(beat) is not None
    assert plant_side.decode(genuine) is None and plant_side.stats.unexpected_source == 1


def test_recorder_verifies_sensor_frames_and_counts_rejections(tmp_path):
    from telemetry.recorder import Recorder

    genuine = Encoder(PLANT, key=RUN_KEY)
    imu = [ImuSample(i * 5_000_000, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0)) for i in range(6)]
    good = [genuine.encode(s) for s in imu[:3]]
    forged = [Encoder(PLANT).encode(imu[3]), Encoder(PLANT, key=OTHER_RUN_KEY).encode(imu[4])]
    with Recorder(tmp_path / "r.rrd", None, key=RUN_KEY, wall_offset_ns=0, blueprint=False) as rec:
        for i, f in enumerate(good + forged + [good[1]]):
            rec.on_payload("sensors/imu", f, i)
        rec.flush()
        s = rec.stats()
    d = s["keys"]["sensors/imu"]["decoder"]
    assert (d["accepted"], d["unsigned"], d["bad_signature"], d["replayed"]) == (3, 1, 1, 1)
    assert s["keys"]["sensors/imu"]["rejected"] == 3
    assert s["rejected_security"]["unsigned"] == 1 and s["rejected_security"]["bad_signature"] == 1


# --- process level ------------------------------------------------------------------------------------

RUN_TIMEOUT_S = 180


def test_forged_gps_and_poweroff_are_dropped_and_the_run_is_unchanged(tmp_path):
    """An intruder forges GPS_RTK frames (unsigned, and signed with another run's key) in lockstep
    payloads and plant POWEROFF heartbeats throughout a lockstep run: the trajectory is the
    in-process one (= the run without the intruder, tests/test_processes.py), the controller flies to
    the end, and the run summary counts the forgeries by reason.

    Zenoh peers do not forward for each other, so an intruder reaches the controller only over a
    link of its own: the controller connects to the plant and to the intruder's endpoint. Plant and
    controller are started by hand (as in tests/test_processes.py's intruder test), the intruder
    publishing before the controller arrives; the summary is the launcher's, from their reports."""
    from drogue_hil.commands._process_args import DEFAULT_PROFILE
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.launcher import Launcher, RunOptions
    from drogue_hil.simulation import simulate
    from link.keys import Keys
    from link.transport import Publisher, free_tcp_endpoint, open_session, wait_for_peer

    plant_ep, intruder_ep = free_tcp_endpoint(), free_tcp_endpoint()
    keys, secret = Keys("drogue/signed-sensors"), SigningKey.generate()
    wrong_key = SigningKey.generate().for_run(keys.prefix)  # a run of another secret on this prefix
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", DROGUE_HIL_SIGNING_KEY=secret.hex())
    common = ["combined", "--mode", "lockstep", "--duration", "1.0", "--prefix", keys.prefix, "--json"]
    stop, started = threading.Event(), threading.Event()
    sent = {"gps": 0, "heartbeat": 0}
    failed: list[str] = []

    def intrude():
        z = open_session("peer", listen=[intruder_ep], connect=[])
        try:
            step = Publisher(z, keys.lockstep, block=True)
            beat = Publisher(z, keys.heartbeat(PLANT.name), block=True)
            # the controller's subscribers exist from its start, before it meets the plant
            if not (wait_for_peer(step, 120.0) and wait_for_peer(beat, 120.0)):
                return
            bare, wrong = Encoder(PLANT), Encoder(PLANT, key=wrong_key)
            k = 0
            while not stop.is_set():
                gps = DgpsSample(k * 50_000_000, (-5.0, 3.0, 1.0), 0.01, 20)  # far off the true position
                for enc in (bare, wrong):
                    step.put(enc.encode(gps))
                    sent["gps"] += 1
                    beat.put(enc.encode(Heartbeat(k * 10_000_000, PLANT.name, State.POWEROFF)))
                    sent["heartbeat"] += 1
                started.set()
                k += 1
                time.sleep(0.002)
        except Exception as e:  # noqa: BLE001 - reported by the test, not lost in a thread
            failed.append(repr(e))
        finally:
            z.close()

    th = threading.Thread(target=intrude, daemon=True)
    th.start()
    children = {}
    t0 = time.monotonic()
    try:
        start_by_hand(children, tmp_path, common, env, plant_ep, [plant_ep, intruder_ep])
        assert started.wait(120), "the intruder never reached the controller"
        for c in children.values():
            assert c.proc.wait(RUN_TIMEOUT_S) == 0, c.log_tail(20)
    finally:
        stop.set()
        th.join(10)
        for c in children.values():
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait(10)
    assert not failed, failed
    cfg = load_config(resolve_scenario_path("combined"), profile=DEFAULT_PROFILE)
    launcher = Launcher(cfg, RunOptions(scenario="combined", mode="lockstep", duration_s=1.0, out_dir=tmp_path / "run",
                                        record=False, quiet=True))
    launcher.children = children
    summary = launcher.summary(time.monotonic() - t0, None)
    ctrl = json.loads(children["controller"].report.read_text())
    assert summary["trajectory_digest"] == simulate(cfg, duration_s=1.0)["trajectory_digest"]
    assert summary["failures"] == [] and summary["duration_s"] == pytest.approx(1.0)
    # flown to the end: stopped by the final step marker, not by a forged POWEROFF or a loss
    assert ctrl["plant_done"] and not ctrl["plant_lost"] and ctrl["stopped_by"] is None
    assert summary["link"]["up"]["lost"] == 0 and summary["link"]["down"]["lost"] == 0
    by = summary["rejected"]
    assert by["unsigned"] > 0 and by["bad_signature"] > 0
    assert by["replayed"] == by["malformed"] == by["implausible_timestamp"] == by["unexpected_source"] == 0
    assert summary["rejected_sensor_frames"] == sum(by.values()) <= sent["gps"] + sent["heartbeat"]
    assert 0 < ctrl["rejected_by_stream"]["dgps"] <= sent["gps"]
    assert 0 < ctrl["rejected_by_stream"]["heartbeat"] <= sent["heartbeat"]
    assert summary["rejected_commands"] == 0 and summary["rejected_controller_heartbeats"] == 0
