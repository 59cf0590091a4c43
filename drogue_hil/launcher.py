"""``drogue-hil run``: start plant, controller and recorder as separate processes, run, stop, report.

Wiring of a run, in one place:

* a fresh run id, key prefix ``<link.key_root>/<run id>`` and output folder ``runs/<run id>/``;
* a signing secret handed to the plant and the controller in the environment (never on a command
  line): a fresh one per run, or the key of ``link.signing_key_file``, loaded and checked here
  before any child starts. The recorder gets only the run's up key (``RECORDER_KEY_ENV``,
  :meth:`Launcher.child_env`): it verifies the plant's frames and cannot forge a command;
* the plant listens on ``--zenoh-listen`` (default: a free loopback port), the controller and the
  recorder connect to it;
* the plant waits for the controller and the recorder before its first step; the children are
  supervised, so their own meeting timeouts are long (``SUPERVISED_MEET_TIMEOUT_S``: a first run
  compiles the kernels for a minute or more) and the launcher fails the run at once, with the
  last lines of its log, when a child dies before the run starts;
* the run's time budget counts from the moment the plant reports it met the others (its log
  line "met the controller"), not from the start of the set-up;
* the children run the launcher's own code: ``python -P`` keeps the current directory off their
  ``sys.path``;
* the children die with the launcher (``PR_SET_PDEATHSIG``), and every child still alive when the
  run ends, fails or is interrupted is terminated, then killed.

The summary merges the children's reports into the run summary (docs/design.md).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from link.keys import Keys, new_run_id
from link.signing import DEFAULT_KEY_ENV, LinkKeys, generate_key
from link.transport import free_tcp_endpoint

from .config import Config
from .linkconfig import signing_key

_PR_SET_PDEATHSIG = 1
#: how long a supervised child waits for its peers after its own set-up, s (the launcher stops
#: everything sooner if a child dies)
SUPERVISED_MEET_TIMEOUT_S = 1800.0
#: the set-up of the children (equilibrium, meshes, compilation on a cold cache) may take this long, s
SETUP_TIMEOUT_S = 1800.0
#: how long the recorder may take to drain the run after the plant's end before it is stopped, s
RECORDER_DRAIN_S = 60.0
#: the plant's log line once it has met the others and starts its loop
_PLANT_RUNNING = "met the controller"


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

    def log_tail(self, lines: int = 8) -> str:
        """The last ``lines`` lines of the child's log (stderr), for error messages."""
        try:
            text = self.log.read_text(errors="replace").rstrip().splitlines()
        except OSError:
            return "(no log)"
        return "\n    ".join(text[-lines:]) or "(empty log)"

    def log_has(self, needle: str) -> bool:
        try:
            return needle in self.log.read_text(errors="replace")
        except OSError:
            return False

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
    plant_args: list[str] = field(default_factory=list)  # for the plant only (--gcs, --geodetic-origin)


class _ControllerPause:
    """The ``faults.controller_pause_*`` fault of a realtime run: SIGSTOP the controller process
    ``start_s`` after the plant started its loop, SIGCONT it ``duration_s`` later (wall time, so
    within the launcher's 50 ms poll of the plant's log of the sim-time instant)."""

    def __init__(self, proc: subprocess.Popen, start_s: float, duration_s: float, say):
        self.proc, self.say, self.stopped = proc, say, False
        self._lock = threading.Lock()
        self._timers = [threading.Timer(start_s, self._signal, (signal.SIGSTOP,)),
                        threading.Timer(start_s + duration_s, self._signal, (signal.SIGCONT,))]
        for t in self._timers:
            t.daemon = True
            t.start()

    def _signal(self, sig: signal.Signals) -> None:
        with self._lock:
            if self.proc.poll() is not None or (sig == signal.SIGCONT) != self.stopped:
                return
            self.proc.send_signal(sig)
            self.stopped = sig == signal.SIGSTOP
        self.say(f"fault: controller (pid {self.proc.pid}) {'paused (SIGSTOP)' if self.stopped else 'resumed (SIGCONT)'}")

    def cancel(self) -> None:
        """Stop the timers and resume a paused controller (a stopped process would not see SIGTERM)."""
        for t in self._timers:
            t.cancel()
        self._signal(signal.SIGCONT)


#: Environment variable that hands the recorder the run's up key (hex), and nothing else
RECORDER_KEY_ENV = "DROGUE_HIL_UP_KEY"


def _cli() -> list[str]:
    # -P: not the current directory's copy of the package, the one this launcher runs
    return [sys.executable, "-P", "-m", "drogue_hil.cli"]


class Launcher:
    def __init__(self, cfg: Config, opt: RunOptions):
        # a bad key file fails the run here, before an output folder or a child exists
        self.signing_key = signing_key(cfg) if cfg.link.signing_key_file else generate_key()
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
        return a + list(o.link_args) + ["--set", f"link.meet_timeout_s={SUPERVISED_MEET_TIMEOUT_S:g}"]

    def _plan(self) -> None:
        o = self.opt
        listen = o.listen or [self.endpoint]
        plant = _cli() + ["plant", *self._common(), *o.plant_args, "--json", "--report", str(self.out / "plant.json")]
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
            # normal scheduling, niced: at SCHED_IDLE a recorder on a busy machine gets no CPU at all
            # (the run's tail is lost, or it cannot even stop); the realtime loops run SCHED_FIFO
            # where allowed, above any niced process
            rec = _cli() + ["record", "--sched", "other", "--prefix", self.keys.prefix, "--connect", self.endpoint,
                            "--out", str(self.out), "--rrd", str(rrd), "--tlog", str(self.out / "run.tlog"),
                            "--up-key-env", RECORDER_KEY_ENV, "--stats", str(self.out / "recorder.json")]
            self.children["recorder"] = Child("recorder", rec, self.out / "recorder.json", self.out / "recorder.log")

    def child_env(self, name: str, base: dict[str, str]) -> dict[str, str]:
        """The environment of child ``name``: ``base`` and its key. Plant and controller get the
        secret (in ``link.signing_key_env``); the recorder gets the run's up key alone (in
        :data:`RECORDER_KEY_ENV`), and no secret, not even one the user exported."""
        env = dict(base)
        secret_vars = {self.cfg.link.signing_key_env, DEFAULT_KEY_ENV}
        if name != "recorder":
            env[self.cfg.link.signing_key_env] = self.signing_key.hex()
            return env
        for var in secret_vars:
            env.pop(var, None)
        env[RECORDER_KEY_ENV] = LinkKeys.of_run(self.signing_key.for_run(self.keys.prefix)).up.hex()
        return env

    def _start(self, env: dict) -> None:
        for c in self.children.values():
            c.log.parent.mkdir(parents=True, exist_ok=True)
            with open(c.log, "wb") as log:
                c.proc = subprocess.Popen(c.argv, stdout=subprocess.DEVNULL, stderr=log,
                                          env=self.child_env(c.name, env), preexec_fn=_die_with_parent)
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
            try:
                c.proc.wait(60)
            except subprocess.TimeoutExpired:  # reaped by the kernel eventually; never crash the summary
                self._say(f"{c.name} (pid {c.proc.pid}) has not exited 60 s after SIGKILL")

    def run(self) -> dict:
        cfg = self.cfg
        self._plan()
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")  # keys: child_env
        t0 = time.monotonic()
        duration = self.opt.duration_s or cfg.scenario.duration_s
        # from the moment the plant runs: the run itself, generously (a lockstep step may be slow on
        # a busy machine), and the end of the run (reports, the recorder's last flush)
        budget = 60.0 + duration * (2.0 if self.opt.mode == "realtime" else 10.0)
        self._say(f"{cfg.meta.name} {self.opt.mode}, prefix {self.keys.prefix}, plant on {self.endpoint}, "
                  f"files in {self.out}/")
        failure = None
        interrupted = None
        pause = None
        # handlers can only be installed from the main thread (a campaign worker runs us in another)
        in_main = threading.current_thread() is threading.main_thread()
        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if in_main else {}

        def on_signal(signum, _frame):
            nonlocal interrupted
            interrupted = signal.Signals(signum).name

        for s in previous:
            signal.signal(s, on_signal)
        try:
            self._start(env)
            plant, ctrl = self.children["plant"], self.children["controller"]
            reported = set()
            running_since = None
            while plant.returncode is None:
                if interrupted:
                    failure = f"interrupted by {interrupted}"
                    self._stop(plant, 10.0)  # the plant writes its report on SIGTERM
                    break
                if running_since is None:
                    if plant.log_has(_PLANT_RUNNING):
                        running_since = time.monotonic()
                        self._say(f"plant and controller met after {running_since - t0:.1f} s of set-up: running")
                        f = cfg.faults
                        # lockstep and simulate model the pause in sim time (drogue_hil.plant_side)
                        if self.opt.mode == "realtime" and f.controller_pause_duration_s > 0:
                            pause = _ControllerPause(ctrl.proc, f.controller_pause_start_s,
                                                     f.controller_pause_duration_s, self._say)
                    else:
                        dead = [c for c in self.children.values() if c.name != "plant" and c.returncode is not None]
                        if dead:
                            c = dead[0]
                            failure = (f"{c.name} ended ({c.describe_exit()}) before the run started; "
                                       f"last lines of {c.log}:\n    {c.log_tail()}")
                            self._stop(plant, 10.0)
                            break
                        if time.monotonic() - t0 > SETUP_TIMEOUT_S:
                            failure = f"set-up took longer than {SETUP_TIMEOUT_S:.0f} s: stopped"
                            break
                elif time.monotonic() - running_since > budget:
                    failure = f"the run took longer than {budget:.0f} s after the start: stopped"
                    break
                for c in self.children.values():
                    if c.name not in reported and c.name != "plant" and c.returncode is not None:
                        reported.add(c.name)
                        c.ended = time.monotonic()
                        level = "" if c.returncode == 0 else " before the plant finished"
                        self._say(f"{c.name} ended ({c.describe_exit()}){level}")
                time.sleep(0.05)
            plant.ended = time.monotonic()
            if pause is not None:  # a controller still stopped could not end by itself
                pause.cancel()
            if plant.returncode not in (0, None):
                failure = failure or (f"plant ended with {plant.describe_exit()}; last lines of {plant.log}:"
                                      f"\n    {plant.log_tail()}")
            # the controller stops by itself when the plant powers off; the recorder drains and closes
            deadline = time.monotonic() + cfg.link.peer_timeout_s + 5.0
            while ctrl.returncode is None and time.monotonic() < deadline:
                time.sleep(0.05)
            self._stop(ctrl, 5.0)
            if "recorder" in self.children:
                rec = self.children["recorder"]
                # it stops by itself once it has drained the run (1 s of quiet after POWEROFF); at
                # idle priority on a busy machine that can take a while
                deadline = time.monotonic() + RECORDER_DRAIN_S
                while rec.returncode is None and time.monotonic() < deadline:
                    time.sleep(0.05)
                self._stop(rec, 20.0)
        finally:
            if pause is not None:
                pause.cancel()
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
        """The run summary (docs/design.md, Run summary JSON): every key of the contract, from what
        each side reported; a value only one side could know is null when that side's report is
        missing (a killed child), and the causes of a failed run are listed under ``failures``."""
        plant, ctrl, rec = self._report("plant"), self._report("controller"), self._report("recorder")
        processes = {n: {"exit": c.describe_exit(), "report": str(c.report) if c.report.exists() else None,
                         "log": str(c.log)} for n, c in self.children.items()}
        out = {"scenario": self.cfg.meta.name, "profile": self.cfg.profile or None, "run_id": self.run_id,
               "mode": self.opt.mode, "control": self.opt.control, "processes": processes, "output_dir": str(self.out)}
        p, c = plant or {}, ctrl or {}
        for k in ("seed", "peak_deviation_m", "rms_deviation_m", "final_deviation_m", "within_capture_radius",
                  "capture_radius_m", "duration_s", "realtime_factor", "trajectory_digest", "out_of_mesh_lookups",
                  "reference_position_m", "max_link_length_error", "segments", "deadline_misses", "scheduling",
                  "fin_activity_rad", "faults"):
            out[k] = p.get(k)
        out["wall_s"] = wall_s
        out["link"] = self._link(plant, ctrl)
        plant_events = None if plant is None else p.get("plant_failsafe_events", 0)
        controller_entries = None if ctrl is None else c.get("failsafe_events", 0)
        out["failsafe_events"] = (None if plant_events is None or controller_entries is None
                                  else plant_events + controller_entries)
        out["failsafe"] = {"plant_events": plant_events, "controller_entries": controller_entries,
                           "controller_modes": c.get("controller_modes")}
        out["rejected_commands"] = None if plant is None else p.get("rejected_commands", 0)
        out["rejected_commands_by_reason"] = p.get("rejected_commands_by_reason")
        # every frame from the plant the controller dropped (sensor frames, step markers, heartbeats:
        # all signed), by reason; a controller report without the breakdown counts its sensor frames
        rejected = c.get("rejected")
        out["rejected_sensor_frames"] = (None if ctrl is None else sum(rejected.values()) if rejected is not None
                                         else c.get("rejected_frames", 0) + c.get("implausible_timestamp", 0))
        out["rejected"] = rejected
        out["rejected_controller_heartbeats"] = None if plant is None else p.get("rejected_heartbeats", 0)
        out["malformed_frames"] = {"commands": None if plant is None else p.get("malformed_commands", 0),
                                   "sensors": None if ctrl is None else c.get("rejected_frames", 0)}
        out["timing"] = {
            "round_trip_ms": _round_trip(p.get("_per_command"), c.get("_per_command")),
            "plant_loop": p.get("loop"), "controller_loop": c.get("loop"),
            "sensor_to_command_ms": c.get("sensor_to_command_ms"),
            "command_applied_ms": p.get("command_applied_ms"),
            "controller_tick_us": c.get("controller_tick_us"),
            "scheduling": {"plant": p.get("scheduling"), "controller": c.get("scheduling"),
                           "plant_transport": p.get("transport_scheduling"),
                           "controller_transport": c.get("transport_scheduling"),
                           "plant_threads": p.get("threads"), "controller_threads": c.get("threads")},
        }
        out["controller"] = c.get("controller")
        out["controller_lost_at_s"] = p.get("controller_lost_at_s")
        out["controller_lost_declared_at_s"] = p.get("controller_lost_declared_at_s")
        if p.get("controller_lost_at_s") is not None:
            self._say(f"controller lost: its last command came at t = {p['controller_lost_at_s']:.2f} s, declared "
                      f"lost at t = {p['controller_lost_declared_at_s']:.2f} s: the plant flew on in fail-safe")
        out["telemetry_dropped"] = None
        out["telemetry_dropped_by_key"] = None
        out["recording"] = None
        out["recorder"] = None
        if rec is not None:
            out["recording"] = {k: rec.get(k) for k in ("rrd", "tlog") if k in rec} or None
            out["recorder"] = {k: v for k, v in rec.items() if k not in ("rrd", "tlog")}
            by_key = _dropped_by_key(plant, ctrl, rec)
            out["telemetry_dropped_by_key"] = by_key
            out["telemetry_dropped"] = sum(by_key.values())
        out["events"] = self.events
        out["failures"] = self._failures(failure, plant, ctrl, rec)
        out["failed"] = bool(out["failures"])
        out["error"] = "; ".join(out["failures"]) or None
        return out

    def _link(self, plant: dict | None, ctrl: dict | None) -> dict:
        """Frames and commands each way: sent by one side, received by the other, each count from
        the side that saw it (null when that side's report is missing), lost when both are known."""
        p, c = plant or {}, ctrl or {}
        lockstep = self.opt.mode == "lockstep"
        up_sent = None if plant is None else p["sensor_frames"]["offered"]
        up_recv = None if ctrl is None else sum(c.get("accepted", {}).values())
        down_sent = None if ctrl is None else c.get("commands_sent", 0)
        # every command that reached the plant: applied, overtaken (stale), or arrived after its last step
        down_recv = (None if plant is None else
                     p["commands"]["applied"] + p["commands"]["stale"] + p["commands"].get("implausible_timestamp", 0)
                     + p.get("commands_after_end", 0))

        def lost(sent, received):
            return None if sent is None or received is None else max(sent - received, 0)

        return {
            "up": {"sent": up_sent, "received": up_recv, "lost": lost(up_sent, up_recv),
                   "latency_ms": (p.get("up_injected") or {}).get("latency_ms") if lockstep
                   else c.get("sensor_latency_ms"),
                   "injected": p.get("up_injected")},
            "down": {"sent": down_sent, "received": down_recv, "lost": lost(down_sent, down_recv),
                     "latency_ms": (p.get("down_injected") or {}).get("latency_ms") if lockstep
                     else p.get("command_latency_ms"),
                     "injected": p.get("down_injected") if lockstep else c.get("down_injected")},
            "latency_clock": "sim time (injected)" if lockstep else "wall time (measured one-way)",
        }

    def _failures(self, failure: str | None, plant: dict | None, ctrl: dict | None, rec: dict | None) -> list[str]:
        """Why the run is not a clean run, one cause an entry (empty: exit code 0)."""
        out = [failure] if failure else []
        p = plant or {}
        if plant is None and not failure:
            out.append("the plant wrote no report (see its log)")
        c = self.children.get("controller")
        if c is not None and c.returncode not in (0, None):
            out.append(f"controller ended ({c.describe_exit()}) before the plant finished (log: {c.log})")
        if p.get("controller_lost_at_s") is not None:
            out.append(f"controller lost: no command after t = {p['controller_lost_at_s']:.2f} s "
                       f"(the plant flew on in fail-safe)")
        commands = p.get("commands") or {}
        if self.opt.control and ctrl and ctrl.get("commands_sent", 0) > 0 and plant is not None \
                and commands.get("applied", 0) == 0:
            out.append(f"no command of the controller was accepted ({p.get('rejected_commands', 0)} rejected): "
                       "do plant and controller share the signing key?")
        r = self.children.get("recorder")
        if r is not None:
            if rec is None:
                out.append(f"recording incomplete: the recorder ({r.describe_exit()}) wrote no statistics (log: {r.log})")
            elif rec.get("stopped_by") != "plant poweroff":
                how = (f"was stopped ({rec['stopped_by']})" if rec.get("stopped_by")
                       else f"ended ({r.describe_exit()}) without a word")
                out.append(f"recording incomplete: the recorder {how} before it had drained the run "
                           f"(its last statistics: {r.report}; log: {r.log})")
        return out


def _dropped_by_key(plant: dict | None, ctrl: dict | None, rec: dict) -> dict[str, int]:
    """Telemetry the recorder never saw, per key: what the processes published for it less the
    frames the recorder received there, for every key whose publishers all reported (the plant
    and the controller share ``telemetry/events``). A key no process reported on counts its
    records missing from their sequence numbers instead (records the recorder did see, numbered
    past a gap)."""
    published: dict[str, list[int | None]] = {}
    for report in (plant, ctrl):
        for key, n in ((report or {}).get("recorder_published") or {}).items():
            published.setdefault(key, []).append(n)
    shared = {"telemetry/events"}
    keys = rec.get("keys", {})
    out = {}
    for key, counts in published.items():
        if key in shared and (plant is None or ctrl is None):
            continue
        seen = int((keys.get(key) or {}).get("frames", 0))
        out[key] = max(sum(counts) - seen, 0)
    for key, k in keys.items():
        if key not in out and key not in published and k.get("seq_lost"):
            out[key] = int(k["seq_lost"])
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
