"""The recorder process over a real Zenoh session pair on loopback, stopped by SIGTERM or by POWEROFF."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from link.keys import Keys, new_run_id
from link.signing import DEFAULT_KEY_ENV, SigningKey
from link.transport import Publisher, free_tcp_endpoint, session, wait_for_peer
from telemetry.rrdread import read_recording
from telemetry.synthetic import make_traffic
from telemetry.tlog import count_by_type

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(300)


def _start(tmp_path, prefix, endpoint, key):
    env = dict(os.environ, **{DEFAULT_KEY_ENV: key.hex()}, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "telemetry.recorder", "--prefix", prefix, "--connect", endpoint,
                             "--out", str(tmp_path)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _publish(s, keys, traffic):
    pubs = {}
    for k, payload, _ in traffic.payloads:
        if k not in pubs:
            pubs[k] = Publisher(s, f"{keys.prefix}/{k}", block=True)
            if not wait_for_peer(pubs[k], 60.0):
                raise AssertionError(f"the recorder never subscribed to {k}")
        pubs[k].put(payload)
    return pubs


def _recorded_frames(tmp_path) -> int:
    """Payloads the running recorder has counted so far (its statistics file, rewritten at each flush)."""
    try:
        return int(json.loads((tmp_path / "recorder.json").read_text())["frames"])
    except (FileNotFoundError, ValueError, KeyError):
        return 0


def _check_outputs(tmp_path, traffic):
    stats = json.loads((tmp_path / "recorder.json").read_text())
    for k, n in traffic.counts.items():
        assert stats["keys"][k]["frames"] == n, k
        assert stats["keys"][k]["rejected"] == 0, k
    r = read_recording(tmp_path / "run.rrd")
    assert len(r.entities["/plant/p_TD_T"]) == traffic.counts["telemetry/plant"]
    # the controller's frames recorded unverified: the recorder holds the up key only
    assert len(r.entities["/controller/fins/delta_fwd_rad"]) == traffic.counts["cmd/fins"]
    assert stats["keys"]["cmd/fins"]["unverified"] == traffic.counts["cmd/fins"]
    assert stats["verification"].startswith("up key")
    assert r.run_info()["meta"]["control"] is True
    counts = count_by_type(tmp_path / "run.tlog")
    assert counts["HIGHRES_IMU"] == traffic.counts["sensors/imu"]
    assert counts["HIL_ACTUATOR_CONTROLS"] == traffic.counts["cmd/fins"]
    out = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(tmp_path / "run.rrd")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    return stats


def test_recorder_process_records_a_run_and_stops_on_sigterm(tmp_path):
    key = SigningKey.generate()
    keys = Keys.for_run(new_run_id())
    endpoint = free_tcp_endpoint()
    # the run's up key (synthetic traffic has no meeting: no session keys); the recorder gets the secret
    traffic = make_traffic(0.3, key=key.for_run(keys.prefix).for_direction("up"), poweroff=False)
    with session("peer", listen=[endpoint]) as s:
        proc = _start(tmp_path, keys.prefix, endpoint, key)
        try:
            pubs = _publish(s, keys, traffic)
            # SIGTERM once the recorder's running statistics show every payload arrived
            total = sum(traffic.counts.values())
            deadline = time.monotonic() + 120.0
            while _recorded_frames(tmp_path) < total:
                assert time.monotonic() < deadline, f"the recorder saw {_recorded_frames(tmp_path)} of {total} payloads"
                assert proc.poll() is None, proc.communicate()[1]
                time.sleep(0.05)
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
        for p in pubs.values():
            p.close()
    assert proc.returncode == 0, err
    stats = _check_outputs(tmp_path, traffic)
    assert stats["stopped_by"] == "SIGTERM"


def test_recorder_process_stops_by_itself_after_plant_poweroff(tmp_path):
    key = SigningKey.generate()
    keys = Keys.for_run(new_run_id())
    endpoint = free_tcp_endpoint()
    traffic = make_traffic(0.3, key=key.for_run(keys.prefix).for_direction("up"), poweroff=True)
    with session("peer", listen=[endpoint]) as s:
        proc = _start(tmp_path, keys.prefix, endpoint, key)
        try:
            pubs = _publish(s, keys, traffic)
            _, err = proc.communicate(timeout=60)  # POWEROFF, then 1 s of quiet, bounded at 5 s
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
        for p in pubs.values():
            p.close()
    assert proc.returncode == 0, err
    stats = _check_outputs(tmp_path, traffic)
    assert stats["stopped_by"] == "plant poweroff"
