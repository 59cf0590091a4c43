"""``drogue-hil run``: start plant, controller and recorder as separate processes, run, stop, report.

Wiring of a run, in one place:

* a fresh run id, key prefix ``<link.key_root>/<run id>`` and output folder ``runs/<run id>/``;
* a fresh command-signing key, handed to the children in the environment (never on a command line);
* the plant listens on ``--zenoh-listen`` (default: a free loopback port), the controller and the
  recorder connect to it;
* the plant waits for the controller and the recorder before its first step;
* the children die with the launcher (``PR_SET_PDEATHSIG``), and every child still alive when the
  run ends, fails or is interrupted is terminated, then killed.

The summary merges the children's reports into the run summary of DESIGN.md.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from link.keys import Keys, new_run_id
from link.signing import generate_key
from link.transport import free_tcp_endpoint

from .config import Config

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class Child:
    name: str
    argv: list[str]
    report: Path
    log: Path
    proc: subprocess.Popen | None = None
    started: float = 0.0
    ended: float | None = None

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def describe_exit(self) -> str:
        rc = self.returncode
        if rc is None:
            return "running"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return f"exit code {rc}"


@dataclass
class RunOptions:
    scenario: str
    mode: str
    control: bool = True
    duration_s: float | None = None
    seed: int | None = None
    link_args: list[str] = field(default_factory=list)
    listen: list[str] | None = None
    out_dir: Path | None = None
    rrd: Path | None = None
    record: bool = True
    quiet: bool = False


def _cli() -> list[str]:
    return [sys.executable, "-m", "drogue_hil.cli"]


class Launcher:
    def __init__(self, cfg: Config, opt: RunOptions):
        self.cfg = cfg
        self.opt = opt
        self.run_id = new_run_id()
        self.keys = Keys.for_run(self.run_id, cfg.link.key_root)
        self.out = Path(opt.out_dir) if opt.out_dir else (
            Path(opt.rrd).parent if opt.rrd else Path("runs") / self.run_id)
        self.out.mkdir(parents=True, exist_ok=True)
        self.endpoint = (opt.listen or [free_tcp_endpoint()])[0]
        self.children: dict[str, Child] = {}
        self.events: list[str] = []

    def _say(self, msg: str) -> None:
        self.events.append(msg)
        if not self.opt.quiet:
            sys.stderr.write(f"run: {msg}\n")
            sys.stderr.flush()

    def _common(self) -> list[str]:
        o = self.opt
        a = [o.scenario, "--mode", o.mode, "--prefix", self.keys.prefix]
        if o.duration_s is not None:
            a += ["--duration", repr(o.duration_s)]
        if o.seed is not None:
            a += ["--seed", str(o.seed)]
        return a + list(o.link_args)

    def _plan(self) -> None:
        o = self.opt
        listen = o.listen or [self.endpoint]
        plant = _cli() + ["plant", *self._common(), "--json", "--report", str(self.out / "plant.json")]
        for ep in listen:
            plant += ["--zenoh-listen", ep]
        if o.record:
            plant.append("--wait-recorder")
        if not o.control:
            plant.append("--no-control")
        ctrl = _cli() + ["controller", *self._common(), "--json", "--report", str(self.out / "controller.json"),
                         "--zenoh-connect", self.endpoint]
        if not o.control:
            ctrl.append("--no-control")
        self.children["plant"] = Child("plant", plant, self.out / "plant.json", self.out / "plant.log")
        self.children["controller"] = Child("controller", ctrl, self.out / "controller.json",
                                            self.out / "controller.log")
        if o.record:
            rrd = Path(o.rrd) if o.rrd else self.out / "run.rrd"
            rec = _cli() + ["record", "--prefix", self.keys.prefix, "--connect", self.endpoint,
                            "--out", str(self.out), "--rrd", str(rrd), "--tlog", str(self.out / "run.tlog"),
                            "--key-env", self.cfg.link.signing_key_env, "--stats", str(self.out / "recorder.json")]
            self.children["recorder"] = Child("recorder", rec, self.out / "recorder.json", self.out / "recorder.log")

    def _start(self, env: dict) -> None:
        for c in self.children.values():
            c.log.parent.mkdir(parents=True, exist_ok=True)
            with open(c.log, "wb") as log:
                c.proc = subprocess.Popen(c.argv, stdout=subprocess.DEVNULL, stderr=log, env=env,
                                          preexec_fn=_die_with_parent)
            c.started = time.monotonic()
        # who is running, for operators and for tests that kill one of them
        (self.out / "processes.json").write_text(json.dumps(
            {n: {"pid": c.proc.pid, "argv": c.argv} for n, c in self.children.items()}, indent=1))

    def _stop(self, c: Child, grace_s: float) -> None:
        if c.proc is None or c.proc.poll() is not None:
            return
        c.proc.send_signal(signal.SIGTERM)
        try:
            c.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            self._say(f"{c.name} did not stop on SIGTERM within {grace_s:g} s: killing it")
            c.proc.kill()
            c.proc.wait(5)

    def run(self) -> dict:
        cfg = self.cfg
        self._plan()
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        env[cfg.link.signing_key_env] = generate_key().hex()
        t0 = time.monotonic()
        duration = self.opt.duration_s or cfg.scenario.duration_s
        # generous: set-up (equilibrium, meshes, numba cache), the meeting, then the run itself
        budget = cfg.link.meet_timeout_s + 60.0 + duration * (2.0 if self.opt.mode == "realtime" else 10.0)
        self._say(f"{cfg.meta.name} {self.opt.mode}, prefix {self.keys.prefix}, plant on {self.endpoint}, "
                  f"files in {self.out}/")
        failure = None
        interrupted = None
        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def on_signal(signum, _frame):
            nonlocal interrupted
            interrupted = signal.Signals(signum).name

        for s in previous:
            signal.signal(s, on_signal)
        try:
            self._start(env)
            plant, ctrl = self.children["plant"], self.children["controller"]
            reported = set()
            while plant.returncode is None:
                if interrupted:
                    failure = f"interrupted by {interrupted}"
                    self._stop(plant, 10.0)  # the plant writes its report on SIGTERM
                    break
                if time.monotonic() - t0 > budget:
                    failure = f"run took longer than {budget:.0f} s: stopped"
                    break
                for c in self.children.values():
                    if c.name not in reported and c.name != "plant" and c.returncode is not None:
                        reported.add(c.name)
                        c.ended = time.monotonic()
                        level = "" if c.returncode == 0 else " before the plant finished"
                        self._say(f"{c.name} ended ({c.describe_exit()}){level}")
                time.sleep(0.05)
            plant.ended = time.monotonic()
            if plant.returncode not in (0, None):
                failure = failure or f"plant ended with {plant.describe_exit()} (log: {plant.log})"
            # the controller stops by itself when the plant powers off; the recorder drains and closes
            deadline = time.monotonic() + cfg.link.peer_timeout_s + 5.0
            while ctrl.returncode is None and time.monotonic() < deadline:
                time.sleep(0.05)
            self._stop(ctrl, 5.0)
            if "recorder" in self.children:
                rec = self.children["recorder"]
                deadline = time.monotonic() + 3.0
                while rec.returncode is None and time.monotonic() < deadline:
                    time.sleep(0.05)
                self._stop(rec, 20.0)
        finally:
            for c in self.children.values():
                self._stop(c, 5.0)
            for s, h in previous.items():
                signal.signal(s, h)
        return self.summary(time.monotonic() - t0, failure)

    # summary -------------------------------------------------------------------------------------
    def _report(self, name: str) -> dict | None:
        c = self.children.get(name)
        if c is None or not c.report.exists():
            return None
        try:
            return json.loads(c.report.read_text())
        except ValueError:
            return None

    def summary(self, wall_s: float, failure: str | None) -> dict:
        plant, ctrl, rec = self._report("plant"), self._report("controller"), self._report("recorder")
        processes = {n: {"exit": c.describe_exit(), "report": str(c.report) if c.report.exists() else None,
                         "log": str(c.log)} for n, c in self.children.items()}
        out = {"scenario": self.cfg.meta.name, "run_id": self.run_id, "mode": self.opt.mode,
               "control": self.opt.control, "processes": processes, "output_dir": str(self.out)}
        if plant is None:
            out.update(failed=True, error=failure or "the plant wrote no report (see its log)",
                       events=self.events, wall_s=wall_s)
            return out
        ctrl = ctrl or {}
        for k in ("seed", "peak_deviation_m", "rms_deviation_m", "final_deviation_m", "within_capture_radius",
                  "capture_radius_m", "duration_s", "realtime_factor", "trajectory_digest", "out_of_mesh_lookups",
                  "reference_position_m", "max_link_length_error", "segments", "deadline_misses", "scheduling",
                  "fin_activity_rad"):
            out[k] = plant.get(k)
        out["wall_s"] = wall_s
        up_sent = plant["sensor_frames"]["offered"]
        up_recv = sum(ctrl.get("accepted", {}).values()) if ctrl else 0
        down_sent = ctrl.get("commands_sent", 0)
        down_recv = plant["commands"]["applied"] + plant["commands"]["stale"]
        lockstep = self.opt.mode == "lockstep"
        out["link"] = {
            "up": {"sent": up_sent, "received": up_recv, "lost": max(up_sent - up_recv, 0),
                   "latency_ms": plant["up_injected"].get("latency_ms") if lockstep else ctrl.get("sensor_latency_ms"),
                   "injected": plant["up_injected"]},
            "down": {"sent": down_sent, "received": down_recv, "lost": max(down_sent - down_recv, 0),
                     "latency_ms": plant["down_injected"]["latency_ms"] if lockstep else plant.get("command_latency_ms"),
                     "injected": plant["down_injected"] if lockstep else ctrl.get("down_injected")},
            "latency_clock": "sim time (injected)" if lockstep else "wall time (measured one-way)",
        }
        out["failsafe_events"] = plant.get("plant_failsafe_events", 0) + ctrl.get("failsafe_events", 0)
        out["failsafe"] = {"plant_events": plant.get("plant_failsafe_events", 0),
                           "controller_entries": ctrl.get("failsafe_events", 0),
                           "controller_modes": ctrl.get("controller_modes")}
        out["rejected_commands"] = plant.get("rejected_commands", 0)
        out["malformed_frames"] = {"commands": plant.get("malformed_commands", 0),
                                   "sensors": ctrl.get("rejected_frames", 0)}
        out["timing"] = {
            "round_trip_ms": _round_trip(plant.get("_per_command"), ctrl.get("_per_command")),
            "plant_loop": plant.get("loop"), "controller_loop": ctrl.get("loop"),
            "sensor_to_command_ms": ctrl.get("sensor_to_command_ms"),
            "command_applied_ms": plant.get("command_applied_ms"),
            "controller_tick_us": ctrl.get("controller_tick_us"),
            "scheduling": {"plant": plant.get("scheduling"), "controller": ctrl.get("scheduling"),
                           "plant_transport": plant.get("transport_scheduling"),
                           "controller_transport": ctrl.get("transport_scheduling"),
                           "plant_threads": plant.get("threads"), "controller_threads": ctrl.get("threads")},
        }
        out["controller"] = ctrl.get("controller")
        if plant.get("controller_lost_at_s") is not None:
            out["controller_lost_at_s"] = plant["controller_lost_at_s"]
            self._say(f"controller lost at t = {plant['controller_lost_at_s']:.2f} s: the plant flew on in fail-safe")
        if rec is not None:
            out["recording"] = {k: rec.get(k) for k in ("rrd", "tlog") if k in rec} or None
            out["recorder"] = {k: v for k, v in rec.items() if k not in ("rrd", "tlog")}
        out["events"] = self.events
        if failure:
            out.update(failed=True, error=failure)
        return out


def _round_trip(plant_cmds: dict | None, ctrl_cmds: dict | None) -> dict:
    """Sensor -> command -> applied, per command: the age of the IMU sample the controller used
    when it sent the command, plus how long after its tick the plant applied it; {p50, p99, max} ms."""
    import numpy as np

    none = {"p50": None, "p99": None, "max": None, "commands": 0}
    if not plant_cmds or not ctrl_cmds or not plant_cmds.get("t_ns") or not ctrl_cmds.get("t_ns"):
        return none
    age = dict(zip(ctrl_cmds["t_ns"], ctrl_cmds["data_age_ns"]))
    rt = [age[t] + a for t, a in zip(plant_cmds["t_ns"], plant_cmds["applied_after_ns"]) if t in age]
    if not rt:
        return none
    a = np.asarray(rt, dtype=float) / 1e6
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max()), "commands": len(rt)}
