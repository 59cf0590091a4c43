"""A hostile local process on a realtime run's loopback network: on the plant's endpoint during
a `drogue-hil run`, and as a peer the controller connects to (plant and controller by hand).

Any process on the machine can connect to the plant's Zenoh endpoint and learn the run's prefix by
subscribing to everything. This intruder does, then, for the middle of the run (from 0.5 s of bench
time to 1.5 s before the end, read off the plant's own truth frames, so that everything it sends
arrives while the plant is reading), publishes on every key of the run: forged fin commands
(unsigned, signed with another secret, stamped an hour ahead, garbage, and replays of whatever
genuine frames it overheard), forged controller heartbeats saying POWEROFF, replays of the
plant's own frames on the sensor, step, heartbeat, truth and telemetry keys, and forged plant
frames for the controller (GPS_RTK moved 0.5 m, unsigned, with another key and an hour ahead;
plant POWEROFF heartbeats).

The run must not change in kind: it ends cleanly with every command the plant applied its
controller's, the drogue inside the capture radius, no fail-safe anywhere; and every frame that
reached the plant's subscribers is counted as rejected (commands: `rejected_commands` plus
`malformed_commands`; heartbeats: `rejected_controller_heartbeats`), and every one that reached
the controller's (sensor keys, the plant's heartbeat) in `rejected_sensor_frames`. Timing-dependent (a realtime
run on a possibly busy machine): marked ``realtime``, outside `make test`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest
from helpers import start_by_hand

pytestmark = pytest.mark.realtime

DURATION_S = 5.0
RUN_TIMEOUT_S = 300


class Intruder(threading.Thread):
    """The hostile process (a thread here, with a Zenoh session of its own): connects to
    ``connect``, listens on ``listen`` (empty: nowhere), learns the prefix from the plant's truth
    frames and forges for the middle of the run (module notes). ``sent`` counts what it published
    per kind, ``to_controller`` per key the controller reads."""

    def __init__(self, connect: str, listen: list[str]):
        super().__init__(daemon=True)
        self.connect, self.listen = connect, listen
        self.stop, self.started, self.done = threading.Event(), threading.Event(), threading.Event()
        self.sent = {"cmd": 0, "heartbeat": 0, "replayed_plant_frames": 0}
        self.to_controller: dict[str, int] = {}
        self.failed: list[str] = []

    def run(self):
        from pymavlink.dialects.v20 import common as mav

        from link.messages import Decoder, Encoder, Stream
        from link.samples import CONTROLLER, PLANT, DgpsSample, FinCommand, Heartbeat, State
        from link.signing import SigningKey
        from link.transport import Publisher, Subscriber, open_session

        z, sent, to_controller = None, self.sent, self.to_controller
        try:
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while z is None and not self.stop.is_set() and time.monotonic() < deadline:
                try:
                    z = open_session("peer", listen=self.listen, connect=[self.connect])
                except Exception:  # noqa: BLE001 - the plant is not listening yet
                    time.sleep(0.2)
            if z is None:
                return
            everything = Subscriber(z, "**", fifo=100_000)
            truth = Decoder(Stream.TRUTH, key=None, drop_stale=False)  # reads signed frames unchecked
            prefix, t_s, captured = None, 0.0, {}
            while not self.stop.is_set() and t_s < 0.5:
                for r in everything.drain():
                    if r.key.endswith("/truth/state"):
                        prefix = r.key[: -len("/truth/state")]
                        sample = truth.decode(r.payload)
                        t_s = sample.t_ns * 1e-9 if sample is not None else t_s
                    captured.setdefault(r.key, r.payload)
                time.sleep(0.005)
            if prefix is None:
                return
            fins = Publisher(z, f"{prefix}/cmd/fins", block=True)
            beat = Publisher(z, f"{prefix}/heartbeat/{CONTROLLER.name}", block=True)
            gps = Publisher(z, f"{prefix}/sensors/dgps", block=True)
            plant_beat = Publisher(z, f"{prefix}/heartbeat/{PLANT.name}", block=True)
            replays = {k: Publisher(z, k, block=True) for k in captured if k.startswith(prefix) and "/cmd/" not in k
                       and k not in (gps.key, plant_beat.key)}
            read_by_controller = {k for k in replays if "/sensors/" in k}
            bare = mav.MAVLink(None, srcSystem=CONTROLLER.system_id, srcComponent=CONTROLLER.component_id)
            wrong = Encoder(CONTROLLER, key=SigningKey.generate().for_run(prefix))
            ahead = Encoder(CONTROLLER, key=SigningKey.generate().for_run(prefix))
            bare_plant, wrong_plant = Encoder(PLANT), Encoder(PLANT, key=SigningKey.generate().for_run(prefix))
            self.started.set()
            k = 0
            while not self.stop.is_set() and t_s < DURATION_S - 1.5:
                k += 1
                now_ns = int(t_s * 1e9)
                frames = [bare.hil_actuator_controls_encode(k * 10_000, [1.0, -1.0] + [0.0] * 14, 176, 0).pack(bare),
                          wrong.encode(FinCommand(now_ns, 1.0, -1.0)),
                          ahead.encode(FinCommand(now_ns + 3600 * 10**9, 1.0, -1.0)),
                          b"\xfd\x00garbage"]
                for r in everything.drain():  # replay anything genuine overheard on the command key
                    if r.key == fins.key:
                        frames.append(r.payload)
                    elif r.key.endswith("/truth/state"):
                        sample = truth.decode(r.payload)
                        t_s = sample.t_ns * 1e-9 if sample is not None else t_s
                for f in frames:
                    fins.put(f)
                    sent["cmd"] += 1
                for f in (bare.heartbeat_encode(0, 0, 0, 0, int(State.POWEROFF), 3).pack(bare),
                          wrong.encode(Heartbeat(now_ns, CONTROLLER.name, State.POWEROFF))):
                    beat.put(f)
                    sent["heartbeat"] += 1
                for key, pub in replays.items():
                    pub.put(captured[key])
                    sent["replayed_plant_frames"] += 1
                    if key in read_by_controller:
                        to_controller[key] = to_controller.get(key, 0) + 1
                # forged plant frames for the controller: GPS moved 0.5 m (unsigned, another key,
                # an hour ahead), a replayed genuine plant heartbeat and forged POWEROFF ones
                off = DgpsSample(now_ns, (-19.0, 0.5, 5.0), 0.02, 12)
                ahead_fix = DgpsSample(now_ns + 3600 * 10**9, (-19.0, 0.5, 5.0), 0.02, 12)
                for f in (bare_plant.encode(off), wrong_plant.encode(off), wrong_plant.encode(ahead_fix)):
                    gps.put(f)
                    to_controller[gps.key] = to_controller.get(gps.key, 0) + 1
                for f in ([captured[plant_beat.key]] if plant_beat.key in captured else []) + [
                        wrong_plant.encode(Heartbeat(now_ns, PLANT.name, State.POWEROFF))]:
                    plant_beat.put(f)
                    to_controller[plant_beat.key] = to_controller.get(plant_beat.key, 0) + 1
                time.sleep(0.01)
            self.done.set()
        except Exception as e:  # noqa: BLE001 - reported by the test, not lost in a thread
            self.failed.append(repr(e))
        finally:
            if z is not None:
                z.close()


def _check_the_plant_side(intruder: Intruder, run: dict, plant: dict) -> None:
    assert not intruder.failed, intruder.failed
    assert intruder.started.is_set() and intruder.done.is_set(), "the intruder never ran its whole window"
    assert run["failures"] == [] and run["within_capture_radius"] and run["failsafe_events"] == 0
    assert run["controller_lost_at_s"] is None
    assert intruder.sent["cmd"] > 200 and intruder.sent["heartbeat"] > 40
    # every forged frame that reached the plant is counted; none was applied
    assert run["rejected_commands"] + plant["malformed_commands"] == intruder.sent["cmd"]
    assert run["rejected_controller_heartbeats"] == intruder.sent["heartbeat"] and plant["heartbeats_unread"] == 0
    assert run["link"]["down"]["received"] == run["link"]["down"]["sent"] - run["link"]["down"]["lost"]


def test_a_hostile_process_on_the_plants_endpoint_changes_nothing_and_is_counted(tmp_path):
    """`drogue-hil run` as a user starts it; the intruder joins the plant's loopback endpoint.
    The controller listens nowhere and Zenoh peers do not forward for each other, so nothing the
    intruder publishes for the controller reaches it: it counts no rejection at all."""
    from link.transport import free_tcp_endpoint

    endpoint = free_tcp_endpoint()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "drogue_hil.cli", "run", "wake", "--mode", "realtime", "--duration", str(DURATION_S),
           "--zenoh-listen", endpoint, "--no-record", "--out", str(tmp_path / "run"), "--json"]
    intruder = Intruder(endpoint, [])
    intruder.start()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=RUN_TIMEOUT_S)
    finally:
        intruder.stop.set()
        intruder.join(20)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads(proc.stdout)
    _check_the_plant_side(intruder, run, json.loads((tmp_path / "run" / "plant.json").read_text()))
    assert run["rejected_sensor_frames"] == 0 and run["link"]["up"]["lost"] == 0


def test_a_hostile_peer_the_controller_connects_to_changes_nothing_and_is_counted(tmp_path):
    """Plant and controller started by hand in realtime, the controller connecting to the plant and
    to the intruder's endpoint too (a hostile peer on its network): every forged or replayed plant
    frame that reached the controller (sensor keys, the plant's heartbeat) is counted there."""
    from drogue_hil.config import load_config, resolve_scenario_path
    from drogue_hil.launcher import Launcher, RunOptions
    from link.keys import Keys
    from link.signing import SigningKey
    from link.transport import free_tcp_endpoint

    plant_ep, intruder_ep = free_tcp_endpoint(), free_tcp_endpoint()
    keys, secret = Keys("drogue/hostile-peer"), SigningKey.generate()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", DROGUE_HIL_SIGNING_KEY=secret.hex())
    common = ["wake", "--mode", "realtime", "--duration", str(DURATION_S), "--prefix", keys.prefix, "--json"]
    children = {}
    intruder = Intruder(plant_ep, [intruder_ep])
    intruder.start()
    t0 = time.monotonic()
    try:
        start_by_hand(children, tmp_path, common, env, plant_ep, [plant_ep, intruder_ep])
        for c in children.values():
            assert c.proc.wait(RUN_TIMEOUT_S) == 0, c.log_tail(20)
    finally:
        intruder.stop.set()
        intruder.join(20)
        for c in children.values():
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait(10)
    cfg = load_config(resolve_scenario_path("wake"))
    launcher = Launcher(cfg, RunOptions(scenario="wake", mode="realtime", duration_s=DURATION_S,
                                        out_dir=tmp_path / "run", record=False, quiet=True))
    launcher.children = children
    run = launcher.summary(time.monotonic() - t0, None)
    _check_the_plant_side(intruder, run, json.loads(children["plant"].report.read_text()))
    forged = sum(intruder.to_controller.values())
    assert forged > 100
    assert run["rejected_sensor_frames"] == forged, (run["rejected"], intruder.to_controller)
    assert run["link"]["up"]["lost"] == 0
