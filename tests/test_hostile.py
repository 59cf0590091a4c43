"""A hostile local process on the run's loopback endpoint during a realtime `drogue-hil run`.

Any process on the machine can connect to the plant's Zenoh endpoint and learn the run's prefix by
subscribing to everything. This intruder does, then, for the middle of the run (from 0.5 s of bench
time to 1.5 s before the end, read off the plant's own truth frames, so that everything it sends
arrives while the plant is reading), publishes on every key of the run: forged fin commands
(unsigned, signed with another secret, stamped an hour ahead, garbage, and replays of whatever
genuine frames it overheard), forged controller heartbeats saying POWEROFF, and replays of the
plant's own frames on the sensor, step and truth keys.

The run must not change in kind: it ends cleanly with every command the plant applied its
controller's, the drogue inside the capture radius, no fail-safe anywhere; and every frame that
reached the plant's subscribers is counted as rejected (commands: `rejected_commands` plus
`malformed_commands`; heartbeats: `rejected_controller_heartbeats`). Timing-dependent (a realtime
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

pytestmark = pytest.mark.realtime

DURATION_S = 5.0
RUN_TIMEOUT_S = 300


def test_a_hostile_process_on_the_loopback_endpoint_changes_nothing_and_is_counted(tmp_path):
    from pymavlink.dialects.v20 import common as mav

    from link.messages import Decoder, Encoder, Stream
    from link.samples import CONTROLLER, FinCommand, Heartbeat, State
    from link.signing import SigningKey
    from link.transport import Publisher, Subscriber, free_tcp_endpoint, open_session

    endpoint = free_tcp_endpoint()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "drogue_hil.cli", "run", "wake", "--mode", "realtime", "--duration", str(DURATION_S),
           "--zenoh-listen", endpoint, "--no-record", "--out", str(tmp_path / "run"), "--json"]
    stop, started, done = threading.Event(), threading.Event(), threading.Event()
    sent = {"cmd": 0, "heartbeat": 0, "replayed_plant_frames": 0}
    failed: list[str] = []

    def intrude():
        z = None
        try:
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while z is None and not stop.is_set() and time.monotonic() < deadline:
                try:
                    z = open_session("peer", listen=[], connect=[endpoint])
                except Exception:  # noqa: BLE001 - the plant is not listening yet
                    time.sleep(0.2)
            if z is None:
                return
            everything = Subscriber(z, "**", fifo=100_000)
            truth = Decoder(Stream.TRUTH, key=None, drop_stale=False)  # reads signed frames unchecked
            prefix, t_s, captured = None, 0.0, {}
            while not stop.is_set() and t_s < 0.5:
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
            replays = {k: Publisher(z, k, block=True) for k in captured if k.startswith(prefix) and "/cmd/" not in k}
            bare = mav.MAVLink(None, srcSystem=CONTROLLER.system_id, srcComponent=CONTROLLER.component_id)
            wrong = Encoder(CONTROLLER, key=SigningKey.generate().for_run(prefix))
            ahead = Encoder(CONTROLLER, key=SigningKey.generate().for_run(prefix))
            started.set()
            k = 0
            while not stop.is_set() and t_s < DURATION_S - 1.5:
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
                time.sleep(0.01)
            done.set()
        except Exception as e:  # noqa: BLE001 - reported by the test, not lost in a thread
            failed.append(repr(e))
        finally:
            if z is not None:
                z.close()

    th = threading.Thread(target=intrude, daemon=True)
    th.start()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=RUN_TIMEOUT_S)
    finally:
        stop.set()
        th.join(20)
    assert not failed, failed
    assert started.is_set() and done.is_set(), "the intruder never ran its whole window"
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads(proc.stdout)
    assert run["failures"] == [] and run["within_capture_radius"] and run["failsafe_events"] == 0
    assert run["controller_lost_at_s"] is None
    assert sent["cmd"] > 200 and sent["heartbeat"] > 40
    # every forged frame that reached the plant is counted; none was applied
    plant = json.loads((tmp_path / "run" / "plant.json").read_text())
    assert run["rejected_commands"] + plant["malformed_commands"] == sent["cmd"]
    assert run["rejected_controller_heartbeats"] == sent["heartbeat"] and plant["heartbeats_unread"] == 0
    assert run["link"]["down"]["received"] == run["link"]["down"]["sent"] - run["link"]["down"]["lost"]
    assert plant["commands"]["applied"] <= run["link"]["down"]["sent"]
