"""Per-direction and per-session link keys (issue 18, point 2).

The plant signs with the up key, the controller with the down key, and the recorder holds the up
key alone, so it verifies the plant's frames and cannot forge a command. Plant and controller meet
with heartbeats carrying a fresh nonce each (link/handshake.py) and sign everything after the
meeting with session keys of both nonces: a frame captured in one session on a prefix is refused in
the next on the same prefix with the same secret, and a replayed old heartbeat cannot make a side
accept old frames.

Two real meetings (plant and controller processes over Zenoh on loopback, no run) share a module
fixture; every check then works on their encoders and decoders, without a clock."""

from __future__ import annotations

import argparse
import os
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from flight_controller.process import ControllerLinkOptions, ControllerProcess
from flight_controller.runner import ControllerSide
from link.handshake import confirmation, hello, nonce_of
from link.keys import Keys
from link.messages import Decoder, Encoder, Stream
from link.samples import CONTROLLER, PLANT, FinCommand, FinMode, Heartbeat, ImuSample, State
from link.signing import DEFAULT_KEY_ENV, LinkKeys, SigningKey, SigningKeyError
from link.transport import free_tcp_endpoint, session
from plant.process import PlantLinkOptions, PlantProcess

KEYS = Keys("drogue/direction-keys")
SECRET = SigningKey(bytes(range(32)))  # the README's exported secret, reused for every session
LINK = LinkKeys.of_run(SECRET.for_run(KEYS.prefix))

pytestmark = pytest.mark.timeout(120)


def _plant_side():
    """What the plant process's meeting reads of its plant side (the run_info record)."""
    scenario = SimpleNamespace(settling_s=0.0, capture_radius_m=0.5)
    return SimpleNamespace(t_ns=0, failsafe=False, setup=SimpleNamespace(p_ref_T=np.zeros(3)),
                           cfg=SimpleNamespace(scenario=scenario))


def _tap(publisher, sent: list) -> None:
    put = publisher.put

    def tapped(payload):
        sent.append(bytes(payload))
        put(payload)

    publisher.put = tapped


def _meet() -> SimpleNamespace:
    """A plant and a controller process meet over loopback; their heartbeats on the wire are kept."""
    endpoint = free_tcp_endpoint()
    with session("peer", listen=[endpoint]) as zp, session("peer", listen=[], connect=[endpoint]) as zc:
        plant = PlantProcess(_plant_side(), zp, KEYS, LINK, PlantLinkOptions(mode="lockstep", meet_timeout_s=60.0))
        ctrl = ControllerProcess(ControllerSide(None, (0.0, 0.0)), zc, KEYS, LINK,
                                 ControllerLinkOptions(mode="lockstep", meet_timeout_s=60.0))
        wire = SimpleNamespace(plant=plant, ctrl=ctrl, plant_hb=[], ctrl_hb=[])
        _tap(plant.pub_hb, wire.plant_hb)
        _tap(ctrl.pub_hb, wire.ctrl_hb)
        errors = []

        def controller():
            try:
                ctrl.meet()
            except Exception as e:  # noqa: BLE001 - reported below
                errors.append(e)

        th = threading.Thread(target=controller, daemon=True)
        th.start()
        plant.meet()
        th.join(60)
        assert not th.is_alive() and not errors, errors
    wire.session = LINK.session(plant.nonce, ctrl.nonce)
    return wire


@pytest.fixture(scope="module")
def sessions():
    """Two sessions on the same prefix with the same secret, one after the other."""
    return _meet(), _meet()


def _cmd(t_ns: int) -> FinCommand:
    return FinCommand(t_ns, 0.05, -0.05, FinMode.ACTIVE, True)


def _imu(t_ns: int) -> ImuSample:
    return ImuSample(t_ns, (0.0, 0.0, -9.8), (0.0, 0.01, 0.0))


def _received(*payloads):
    return [SimpleNamespace(payload=p, receive_ns=0) for p in payloads]


def test_the_meeting_agrees_on_the_session_keys_of_both_fresh_nonces(sessions):
    a, b = sessions
    for s in (a, b):
        assert s.plant.controller_nonce == s.ctrl.nonce and s.ctrl.plant_nonce == s.plant.nonce
        # the genuine traffic of the session passes both ways
        assert s.plant.dec_cmd.decode(s.ctrl.enc.encode(_cmd(0))) is not None
        assert s.ctrl.decoders[KEYS.of("imu")].decode(s.plant.enc.encode(_imu(0))) is not None
    assert (a.plant.nonce, a.ctrl.nonce) != (b.plant.nonce, b.ctrl.nonce)
    assert a.session.up != b.session.up and a.session.down != b.session.down
    # each meeting heartbeat carries its sender's nonce; the plant's last one confirms the controller's
    heartbeat = Decoder(Stream.HEARTBEAT, key=LINK.up, senders=[PLANT.address], drop_stale=False)
    beats = [heartbeat.decode(f) for f in a.plant_hb]
    assert beats[-1].state is State.STANDBY and nonce_of(beats[-1]) == a.ctrl.nonce
    assert all(b.state is State.BOOT and nonce_of(b) == a.plant.nonce for b in beats[:-1])


def test_a_command_signed_with_an_up_key_is_rejected_by_the_plant(sessions):
    s = sessions[0]
    dec = s.plant.dec_cmd
    before = dec.stats.bad_signature
    for key in (LINK.up, s.session.up):  # the run's up key and the session's: all a recorder can hold
        assert dec.decode(Encoder(CONTROLLER, key=key).encode(_cmd(10_000_000))) is None
    assert dec.stats.bad_signature == before + 2


def test_plant_frames_signed_with_a_down_key_are_rejected_by_the_controller(sessions):
    s = sessions[0]
    dec = s.ctrl.decoders[KEYS.of("imu")]
    before = dec.stats.bad_signature
    for key in (LINK.down, s.session.down):
        assert dec.decode(Encoder(PLANT, key=key).encode(_imu(5_000_000))) is None
    assert dec.stats.bad_signature == before + 2


def test_a_frame_captured_in_one_session_is_rejected_in_the_next_on_the_same_prefix(sessions):
    a, b = sessions
    old_cmd, old_imu = a.ctrl.enc.encode(_cmd(20_000_000)), a.plant.enc.encode(_imu(20_000_000))
    old_beat = a.ctrl.enc.encode(Heartbeat(20_000_000, CONTROLLER.name, State.ACTIVE))
    cmd_bad, imu_bad = b.plant.dec_cmd.stats.bad_signature, b.ctrl.decoders[KEYS.of("imu")].stats.bad_signature
    assert b.plant.dec_cmd.decode(old_cmd) is None
    assert b.ctrl.decoders[KEYS.of("imu")].decode(old_imu) is None
    assert b.plant.dec_hb.decode(old_beat) is None
    # refused for the key, not for age: the frames are seconds old, inside MAVLink's 60 s window
    assert b.plant.dec_cmd.stats.bad_signature == cmd_bad + 1
    assert b.ctrl.decoders[KEYS.of("imu")].stats.bad_signature == imu_bad + 1


def test_a_replayed_old_heartbeat_does_not_make_a_side_accept_old_frames(sessions):
    a = sessions[0]
    old_cmd, old_imu = a.ctrl.enc.encode(_cmd(30_000_000)), a.plant.enc.encode(_imu(30_000_000))
    with session("peer", listen=[], connect=[]) as z:
        # a new plant on the prefix hears only the old controller's meeting heartbeat, replayed
        plant = PlantProcess(_plant_side(), z, KEYS, LINK, PlantLinkOptions(mode="lockstep"))
        plant._meeting(_received(a.ctrl_hb[0]))
        assert plant.controller_nonce == a.ctrl.nonce  # taken: it is a genuine meeting heartbeat
        plant._start_session()
        assert plant.dec_cmd.decode(old_cmd) is None and plant.dec_cmd.stats.bad_signature == 1
        # a new controller hears the old plant's meeting heartbeats, its confirmation included
        ctrl = ControllerProcess(ControllerSide(None, (0.0, 0.0)), z, KEYS, LINK,
                                 ControllerLinkOptions(mode="lockstep"))
        ctrl._meeting(_received(*a.plant_hb))
        assert ctrl.plant_nonce == a.plant.nonce and ctrl._meeting_frame is None  # not its nonce: no session
        dec = ctrl.decoders[KEYS.of("imu")]
        assert dec.decode(old_imu) is None and dec.stats.bad_signature == 1
        # nor would the old confirmation help it to the old session's keys: its own nonce enters them
        assert LINK.session(a.plant.nonce, ctrl.nonce).up != a.session.up


def test_the_recorder_verifies_the_plants_session_frames_and_records_commands_unverified(sessions, tmp_path):
    from telemetry.recorder import Recorder

    s = sessions[0]
    genuine_imu = s.plant.enc.encode(_imu(40_000_000))
    forged_imu = Encoder(PLANT, key=LINK.up).encode(_imu(45_000_000))  # the run's up key: not the session's
    command = s.ctrl.enc.encode(_cmd(40_000_000))
    with Recorder(tmp_path / "r.rrd", None, up_key=LINK.up, wall_offset_ns=0, blueprint=False) as rec:
        for p in s.ctrl_hb:
            rec.on_payload("heartbeat/controller", p, 0)
        for p in s.plant_hb:
            rec.on_payload("heartbeat/plant", p, 0)
        for key, p in (("sensors/imu", genuine_imu), ("sensors/imu", forged_imu), ("cmd/fins", command)):
            rec.on_payload(key, p, 0)
        rec.flush()
        st = rec.stats()
    assert rec.session_nonces == (s.plant.nonce, s.ctrl.nonce) and st["session_started"]
    imu = st["keys"]["sensors/imu"]
    assert imu["decoded"] == 1 and imu["rejected"] == 1 and imu["decoder"]["bad_signature"] == 1
    assert imu["unverified"] == 0 and st["keys"]["heartbeat/plant"]["unverified"] == 0
    assert st["keys"]["cmd/fins"]["decoded"] == st["keys"]["cmd/fins"]["unverified"] == 1
    assert st["keys"]["heartbeat/controller"]["unverified"] == len(s.ctrl_hb)
    assert st["unverified"] == 1 + len(s.ctrl_hb)
    # a plant heartbeat on the controller's key is not taken unverified: a forged plant POWEROFF
    # must not stop the recorder
    with Recorder(tmp_path / "p.rrd", None, up_key=LINK.up, wall_offset_ns=0, blueprint=False) as rec:
        rec.on_payload("heartbeat/controller", Encoder(PLANT).encode(Heartbeat(0, PLANT.name, State.POWEROFF)), 0)
        rec.flush()
        assert rec.poweroff_receive_ns is None
        assert rec.stats()["keys"]["heartbeat/controller"]["decoder"]["unexpected_source"] == 1


def test_the_launchers_recorder_holds_the_up_key_alone(tmp_path, sessions):
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.launcher import RECORDER_KEY_ENV, Launcher, RunOptions

    cfg = load_config(resolve_scenario_path("wake"))
    launcher = Launcher(cfg, RunOptions(scenario="wake", mode="lockstep", out_dir=tmp_path, record=True, quiet=True))
    launcher._plan()
    exported = SigningKey(bytes(range(100, 132)))  # a secret the user exported as well
    base = {"PATH": os.environ.get("PATH", ""), DEFAULT_KEY_ENV: exported.hex()}
    rec_env = launcher.child_env("recorder", base)
    run_key = launcher.signing_key.for_run(launcher.keys.prefix)
    link = LinkKeys.of_run(run_key)
    held = " ".join(rec_env.values())
    for secret in (launcher.signing_key, exported, run_key, link.down):
        assert secret.hex() not in held
    assert rec_env[RECORDER_KEY_ENV] == link.up.hex()
    argv = launcher.children["recorder"].argv
    assert argv[argv.index("--up-key-env") + 1] == RECORDER_KEY_ENV and "--key-env" not in argv
    for name in ("plant", "controller"):
        assert launcher.child_env(name, base)[cfg.link.signing_key_env] == launcher.signing_key.hex()
    # no command signed with what the recorder holds (the up key, any session's up key) verifies at
    # a plant of that run
    with session("peer", listen=[], connect=[]) as z:
        plant = PlantProcess(_plant_side(), z, launcher.keys, link, PlantLinkOptions(mode="lockstep"))
        held_up = SigningKey.from_hex(rec_env[RECORDER_KEY_ENV])
        plant.controller_nonce = 7
        for key in (held_up, held_up.for_session(plant.nonce, 7)):
            assert plant.dec_meet.decode(Encoder(CONTROLLER, key=key).encode(hello(CONTROLLER, 7))) is None
        plant._start_session()
        for key in (held_up, held_up.for_session(plant.nonce, 7)):
            assert plant.dec_cmd.decode(Encoder(CONTROLLER, key=key).encode(_cmd(0))) is None
        assert plant.dec_cmd.stats.bad_signature == 2 and plant.dec_meet.stats.bad_signature == 2
        # while the controller's own key does
        genuine = Encoder(CONTROLLER, key=link.down.for_session(plant.nonce, 7)).encode(_cmd(0))
        assert plant.dec_cmd.decode(genuine) is not None


def test_a_hand_started_recorder_derives_the_up_key_and_drops_the_secret(monkeypatch):
    from telemetry.recorder import _up_key

    monkeypatch.setenv(DEFAULT_KEY_ENV, SECRET.hex())
    args = argparse.Namespace(up_key_env=None, key_env=DEFAULT_KEY_ENV, prefix=KEYS.prefix)
    assert _up_key(args) == LINK.up
    assert DEFAULT_KEY_ENV not in os.environ
    monkeypatch.setenv("DROGUE_HIL_UP_KEY", LINK.up.hex())
    args = argparse.Namespace(up_key_env="DROGUE_HIL_UP_KEY", key_env=DEFAULT_KEY_ENV, prefix=KEYS.prefix)
    assert _up_key(args) == LINK.up and "DROGUE_HIL_UP_KEY" not in os.environ
    with pytest.raises(SigningKeyError, match="DROGUE_HIL_UP_KEY"):
        _up_key(args)  # named but not set: an error, not a recorder verifying nothing


def test_session_keys_depend_on_both_nonces_and_the_direction():
    k = LINK.session(1, 2)
    assert len({k.up, k.down, LINK.session(2, 1).up, LINK.session(1, 3).up, LINK.up}) == 5
    assert k.up == LINK.up.for_session(1, 2)
    for bad in (-1, 1 << 32, 1.0):
        with pytest.raises(SigningKeyError, match="nonce"):
            LINK.up.for_session(bad, 0)
    with pytest.raises(ValueError, match="nonce"):
        confirmation(1 << 32)
