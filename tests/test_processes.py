"""Plant and controller as separate processes over Zenoh (loopback, free ports, bounded waits).

The central promise: a lockstep run over the wire equals the in-process run of the same scenario
and seed sample for sample, with and without injected impairments (they are applied in sim time
by the same code in both). Then the fail-safes: a controller or plant killed with SIGKILL, forged
commands, and a short realtime run with jitter and loss.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drogue_hil.commands._process_args import DEFAULT_PROFILE
from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.linkconfig import load_profiles
from drogue_hil.simulation import simulate

RUN_TIMEOUT_S = 180


def drogue_hil(*args, timeout=RUN_TIMEOUT_S) -> tuple[int, dict | None, str]:
    """Run the CLI; return (exit code, the JSON object on stdout or None, stderr)."""
    p = subprocess.run([sys.executable, "-m", "drogue_hil.cli", *args], capture_output=True, text=True,
                       timeout=timeout, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    try:
        out = json.loads(p.stdout) if p.stdout.strip() else None
    except ValueError:
        out = None
    return p.returncode, out, p.stderr


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose (its parent has not reaped it yet)
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def processes_left(out_dir: Path) -> list[str]:
    info = json.loads((out_dir / "processes.json").read_text())
    return [f"{n} (pid {d['pid']})" for n, d in info.items() if alive(d["pid"])]


@pytest.fixture(scope="module")
def cfg():
    """The combined scenario as the command line loads it (its default profile)."""
    return load_config(resolve_scenario_path("combined"), profile=DEFAULT_PROFILE)


# --- lockstep equals in process --------------------------------------------------------------------
def test_lockstep_run_equals_simulate_sample_for_sample(tmp_path, cfg):
    rc, run, err = drogue_hil("run", "combined", "--mode", "lockstep", "--duration", "1.0", "--no-record",
                              "--out", str(tmp_path), "--json")
    assert rc == 0, err
    assert run["failures"] == [] and run["rejected_sensor_frames"] == 0
    ref = simulate(cfg, duration_s=1.0)
    assert run["trajectory_digest"] == ref["trajectory_digest"]
    assert run["peak_deviation_m"] == ref["peak_deviation_m"]
    assert run["link"]["up"]["lost"] == 0 and run["link"]["down"]["lost"] == 0
    # one command per step but the last (the run ends there: nothing waits for it)
    assert run["link"]["down"]["sent"] == run["link"]["down"]["received"] == 99
    assert run["rejected_commands"] == 0 and run["failsafe_events"] == 0
    assert processes_left(tmp_path) == []
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["trajectory_digest"] == run["trajectory_digest"]


def test_lockstep_with_impairments_equals_simulate_with_the_same_profile(tmp_path, cfg):
    """Loss, duplication and reordering, both directions, seeded: still deterministic, and the
    controller sees exactly what the in-process run's controller sees."""
    rc, run, err = drogue_hil("run", "combined", "--mode", "lockstep", "--duration", "1.0", "--no-record",
                              "--link-profile", "lossy", "--latency-ms", "7", "--out", str(tmp_path), "--json")
    assert rc == 0, err
    up, down = load_profiles("lossy")
    import dataclasses
    up, down = dataclasses.replace(up, latency_ms=7.0), dataclasses.replace(down, latency_ms=7.0)
    ref = simulate(cfg, duration_s=1.0, up=up, down=down)
    assert run["trajectory_digest"] == ref["trajectory_digest"]
    assert ref["trajectory_digest"] != simulate(cfg, duration_s=1.0)["trajectory_digest"]
    inj_up, inj_down = run["link"]["up"]["injected"], run["link"]["down"]["injected"]
    assert inj_up["lost"] > 0 and inj_down["lost"] > 0
    # the wire itself lost nothing: everything the sim-time channel delivered was received
    assert run["link"]["up"]["received"] == inj_up["delivered"] - inj_up["duplicated"]  # duplicates dropped as stale
    assert abs(inj_up["latency_ms"]["p50"] - 7.0) < 1e-9


# --- fail-safes -------------------------------------------------------------------------------------
def _start_run(tmp_path: Path, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "drogue_hil.cli", "run", *args, "--out", str(tmp_path), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


def _wait_running(tmp_path: Path, timeout_s: float = 120.0) -> dict:
    """The children's pids once plant and controller have both met the other and started their loops."""
    def running(name: str) -> bool:
        log = tmp_path / f"{name}.log"
        return log.exists() and "running" in log.read_text()

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if running("plant") and running("controller") and (tmp_path / "processes.json").exists():
            return json.loads((tmp_path / "processes.json").read_text())
        time.sleep(0.05)
    raise TimeoutError("plant and controller never both started running")


def _run_and_kill_controller(tmp_path: Path) -> tuple[int, dict]:
    """A 5 s realtime wake run whose controller is SIGKILLed as soon as both loops run: (exit code, summary)."""
    p = _start_run(tmp_path, "wake", "--mode", "realtime", "--duration", "5.0", "--no-record")
    try:
        pids = _wait_running(tmp_path)
        os.kill(pids["controller"]["pid"], signal.SIGKILL)
        out, _ = p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(30)
    return p.returncode, json.loads(out)


def test_controller_killed_plant_flies_on_in_failsafe(tmp_path):
    # peer timeout 3 s: the plant declares the controller lost 3 s after its last heartbeat
    returncode, summary = _run_and_kill_controller(tmp_path)
    assert summary["processes"]["controller"]["exit"] == "killed by SIGKILL"
    assert summary["duration_s"] == pytest.approx(5.0)  # the run completed
    assert summary["failsafe"]["plant_events"] >= 1  # the servo fail-safe tripped
    # stamped at its last accepted command, declared lost once its heartbeats had been silent for
    # the peer timeout (3 s of wall time)
    lost, declared = summary["controller_lost_at_s"], summary["controller_lost_declared_at_s"]
    assert lost is not None and declared is not None and lost < declared <= 5.0
    assert any("controller ended (killed by SIGKILL) before the plant finished" in e for e in summary["events"])
    # a run that lost its controller is not a clean run: exit 1, and the summary says why
    assert returncode == 1 and summary["failed"]
    assert any("controller ended (killed by SIGKILL)" in f for f in summary["failures"])
    assert any("controller lost" in f for f in summary["failures"])
    assert processes_left(tmp_path) == []


def test_plant_killed_controller_stops_cleanly(tmp_path):
    p = _start_run(tmp_path, "wake", "--mode", "realtime", "--duration", "20.0", "--no-record")
    try:
        pids = _wait_running(tmp_path)
        os.kill(pids["plant"]["pid"], signal.SIGKILL)
        out, err = p.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1
    summary = json.loads(out)
    assert summary["failed"] and "plant" in summary["error"]
    assert summary["processes"]["plant"]["exit"] == "killed by SIGKILL"
    assert summary["processes"]["controller"]["exit"] == "exit code 0"  # noticed and stopped by itself
    ctrl = json.loads((tmp_path / "controller.json").read_text())
    assert ctrl["plant_lost"] is True
    assert processes_left(tmp_path) == []


# --- security ---------------------------------------------------------------------------------------
def test_forged_commands_are_rejected_and_never_acted_on(tmp_path, cfg):
    """An intruder on the run's Zenoh network sends unsigned, wrong-key, replayed and garbage fin
    commands throughout a lockstep run: all counted, none applied (the trajectory is unchanged).

    Plant and controller are started by hand, as in two terminals, so that the intruder is
    publishing before the controller arrives and the run begins."""
    from pymavlink.dialects.v20 import common as mav

    from link.keys import Keys
    from link.messages import Encoder
    from link.samples import CONTROLLER, FinCommand
    from link.signing import SigningKey
    from link.transport import Publisher, Subscriber, free_tcp_endpoint, open_session, wait_for_peer

    endpoint, keys, key = free_tcp_endpoint(), Keys("drogue/intruded"), SigningKey.generate()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", DROGUE_HIL_SIGNING_KEY=key.hex())
    common = ["combined", "--mode", "lockstep", "--duration", "1.0", "--prefix", keys.prefix, "--json"]
    cli = [sys.executable, "-m", "drogue_hil.cli"]
    plant_log = tmp_path / "plant.log"
    with open(plant_log, "w") as log:
        plant = subprocess.Popen(cli + ["plant", *common, "--zenoh-listen", endpoint, "--report",
                                        str(tmp_path / "plant.json")], stdout=subprocess.DEVNULL, stderr=log, env=env)
    controller = None
    stop, ready = threading.Event(), threading.Event()
    sent = {"n": 0}

    def intruder():
        z = open_session("peer", listen=[], connect=[endpoint])
        try:
            pub = Publisher(z, keys.fins, block=True)
            # the plant's command subscriber (before ours exists: matching counts local ones too)
            if not wait_for_peer(pub, 120.0):
                return
            genuine = Subscriber(z, keys.fins, fifo=10_000)
            bare = mav.MAVLink(None, srcSystem=CONTROLLER.system_id, srcComponent=CONTROLLER.component_id)
            wrong = Encoder(CONTROLLER, key=SigningKey.generate())
            k = 0
            while not stop.is_set():
                k += 1
                cmd = FinCommand(k * 10_000_000, 1.0, -1.0)
                unsigned = bare.hil_actuator_controls_encode(k * 10_000, [1.0, -1.0] + [0.0] * 14, 176, 0).pack(bare)
                for frame in (unsigned, wrong.encode(cmd), b"\xfd\x00garbage"):
                    pub.put(frame)
                    sent["n"] += 1
                for g in genuine.drain()[:1]:  # replay a genuine signed command
                    pub.put(g.payload)
                    sent["n"] += 1
                if k == 20:
                    ready.set()
                time.sleep(0.002)
        finally:
            z.close()

    th = threading.Thread(target=intruder, daemon=True)
    th.start()
    try:
        assert ready.wait(120), "the intruder never reached the plant"
        controller = subprocess.Popen(cli + ["controller", *common, "--zenoh-connect", endpoint],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        assert plant.wait(RUN_TIMEOUT_S) == 0, plant_log.read_text()[-2000:]
        assert controller.wait(120) == 0
    finally:
        stop.set()
        th.join(5)
        for p in (plant, controller):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(5)
    report = json.loads((tmp_path / "plant.json").read_text())
    dec = report["decoder"]
    assert sent["n"] > 60
    assert report["rejected_commands"] > 0 and report["malformed_commands"] > 0
    assert dec["unsigned"] > 0 and dec["bad_signature"] > 0
    assert report["trajectory_digest"] == simulate(cfg, duration_s=1.0)["trajectory_digest"]


# --- realtime ---------------------------------------------------------------------------------------
def _realtime_run_with_jitter_and_loss(tmp_path) -> dict:
    rc, run, err = drogue_hil("run", "wake", "--mode", "realtime", "--duration", "2.0", "--no-record",
                              "--latency-ms", "5", "--jitter-ms", "1", "--loss", "0.05", "--out", str(tmp_path),
                              "--json")
    assert rc == 0, err
    return run


def _assert_link_counts_reconcile(run: dict) -> None:
    """Accounting identities that hold however late the machine runs."""
    up, down = run["link"]["up"], run["link"]["down"]
    # sensors: 200 + 100 + 20 Hz for 2 s of bench time (a late loop catches up, it never skips)
    assert up["sent"] == pytest.approx(640, abs=3)
    assert 0 < up["injected"]["lost"] < 0.12 * up["sent"]
    # every frame sent either arrived, was dropped by the injection, or was still in its delay line
    assert up["lost"] == up["injected"]["lost"] + up["injected"]["in_flight"]
    # commands: the same, exactly, including those sent after the plant's last step
    # (tests/test_link_accounting.py forces that interleaving)
    assert 0 < down["injected"]["lost"] < 0.12 * down["sent"]
    assert down["lost"] == down["injected"]["lost"] + down["injected"]["in_flight"]
    assert down["injected"]["sent"] == down["sent"]


def test_short_realtime_run_with_jitter_and_loss(tmp_path):
    run = _realtime_run_with_jitter_and_loss(tmp_path)
    _assert_link_counts_reconcile(run)
    assert run["duration_s"] == pytest.approx(2.0)
    assert not run.get("failed")
    assert processes_left(tmp_path) == []


@pytest.mark.realtime
def test_realtime_latency_and_scheduling_figures(tmp_path):
    """Wall-clock figures of a realtime run (make test-realtime: they depend on the machine's load)."""
    run = _realtime_run_with_jitter_and_loss(tmp_path)
    _assert_link_counts_reconcile(run)
    up, down = run["link"]["up"], run["link"]["down"]
    # the injected 5 +- 1 ms is the floor; loop phase and a busy machine add a few ms on top
    assert 4.5 < up["latency_ms"]["p50"] < 15 and 4.5 < down["latency_ms"]["p50"] < 15
    assert run["timing"]["plant_loop"]["lateness_ms"]["p50"] < 0.5
    assert run["timing"]["controller_loop"]["iterations"] > 150
    sched = run["timing"]["scheduling"]
    for side in ("plant", "controller"):
        if sched[side].startswith("SCHED_FIFO"):
            # every thread of the process (Zenoh's too) is realtime: none can hold the GIL while an
            # ordinary process preempts it (link.clock.transport_scheduling)
            threads = sched[f"{side}_threads"]
            assert threads and all(k.startswith("SCHED_FIFO") for k in threads), threads
            assert sched[f"{side}_transport"] == f"SCHED_FIFO {min(int(sched[side].split()[1]) + 1, 99)}"
        else:
            assert sched[side].startswith("refused") or sched[side].startswith("not requested")
    assert processes_left(tmp_path) == []


@pytest.mark.realtime
def test_controller_loss_is_declared_one_peer_timeout_after_its_last_heartbeat(tmp_path):
    _, summary = _run_and_kill_controller(tmp_path)
    assert 2.5 < summary["controller_lost_declared_at_s"] < 5.0  # 3 s after its last 1 Hz heartbeat
    assert summary["controller_lost_at_s"] < 1.5  # killed as soon as both ran: its last command came early


# --- launcher ---------------------------------------------------------------------------------------
def test_a_child_that_fails_in_set_up_is_reported_with_its_log(tmp_path):
    """Both children fail while setting up (no gains file): `run` fails at once and says why,
    quoting the child's own log, instead of waiting out a budget."""
    rc, run, err = drogue_hil("run", "wake", "--mode", "lockstep", "--no-record", "--out", str(tmp_path),
                              "--set", "design.gains_file=gains/does-not-exist.toml", "--json")
    assert rc == 1
    assert run["failed"]
    # whichever of the two fails first is named, with its exit and its log's own words
    assert re.search(r"(plant ended with |controller ended \()exit code 2", run["error"]), run["error"]
    assert "does-not-exist.toml" in run["error"] and "not found" in run["error"]
    assert processes_left(tmp_path) == []


def test_children_run_the_launchers_code_not_the_current_directorys(tmp_path):
    """A decoy `drogue_hil` package in the working directory is not what the children import."""
    decoy = tmp_path / "cwd" / "drogue_hil"
    decoy.mkdir(parents=True)
    (decoy / "__init__.py").write_text("raise SystemExit('imported the decoy package')\n")
    (decoy / "cli.py").write_text("raise SystemExit('imported the decoy package')\n")
    # the console script, as a user runs it (its own directory, not the current one, is on its path)
    launcher = subprocess.run([str(Path(sys.executable).with_name("drogue-hil")), "run", "wake", "--mode", "lockstep",
                               "--duration", "0.2", "--no-record", "--out", str(tmp_path / "out"), "--json"],
                              cwd=decoy.parent, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                              env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert launcher.returncode == 0, launcher.stderr + launcher.stdout
    assert json.loads(launcher.stdout)["duration_s"] == pytest.approx(0.2)


def test_bad_command_line_values_fail_before_any_child_starts(tmp_path):
    for args, needle in ((["--seed", "-1"], "--seed: seed: value -1 out of bounds"),
                         (["--duration", "0"], "--duration must be positive"),
                         (["--set", "link.peer_timeout_s=0"], "link.peer_timeout_s")):
        rc, run, err = drogue_hil("run", "wake", "--mode", "lockstep", "--out", str(tmp_path / "out"), *args)
        assert rc == 2 and needle in err, err
    assert not (tmp_path / "out").exists()  # nothing was started, nothing written
