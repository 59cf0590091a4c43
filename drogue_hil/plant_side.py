"""The plant side of a run: plant, fin servos, sensor suite and the plant's command watchdog.

One component for every time mode. ``advance_to`` moves the plant to an instant and returns the
sensor samples the link delivers by then; ``push_command`` hands it a fin command as it enters the
link. The in-process batch run and the lockstep plant process drive it in sim time, with the
link impairments of both directions applied here in sim time (seeded, so runs repeat exactly);
the realtime plant process drives it from the monotonic clock with identity channels here and the
impairments applied on the wire in wall time instead. Injected faults (``[faults]``,
:mod:`plant.faults`) act here in sim time in every mode: the plant stops at each fault's start
and end, sets the servo parameters and logs the event; the sensors apply theirs by sample instant.

Inputs: fin commands (:class:`link.samples.FinCommand`). Outputs: sensor samples, the recorded
series, telemetry records, events. State: the plant, the servos, the sensors, the two channels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from flight_controller.law import angle_diff
from link import records
from link.impairments import NONE, ImpairedChannel, LinkProfile
from link.messages import MAX_AHEAD_NS
from link.samples import FinCommand, Sample, TruthSample
from plant.fins.actuators import make_actuators
from plant.environment import ON_BOW, ON_HELD, hold_steady_fields, receiver_position
from plant.faults import RINGS, FaultPlan, window
from plant.fins.servo import ServoParams
from plant.model import StateLayout
from plant.plant import Plant
from plant.sensors import SensorParams, SensorSuite, SensorTruth
from telemetry.metrics import deviation_metrics, trajectory_digest

from .assembly import RunSetup
from .config import Config

if TYPE_CHECKING:
    from .fused_tick import FusedSensors


@dataclass
class Event:
    """Something worth a line in the run's log. ``t_ns`` sim time; ``level`` info|warning|error."""

    t_ns: int
    level: str
    text: str


def fault_plan(cfg: Config) -> FaultPlan | None:
    """The ``[faults]`` table as a :class:`plant.faults.FaultPlan` on the plant's step grid; None
    when every fault is off (the run is then the very run of a configuration without the table)."""
    f, dt = cfg.faults, cfg.integration.dt_ns

    def w(name, key):
        return window(name, getattr(f, f"{key}_start_s"), getattr(f, f"{key}_duration_s"), dt)

    plan = FaultPlan(
        imu_bias=w("imu_bias", "imu_bias"),
        imu_bias_B=np.array([*f.imu_bias_accel_mps2, *f.imu_bias_gyro_radps], dtype=float),
        gyro_noise=w("gyro_noise", "gyro_noise"), gyro_noise_radps=f.gyro_noise_radps,
        dgps_dropout=w("dgps_dropout", "dgps_dropout"),
        dgps_jump=w("dgps_jump", "dgps_jump"), dgps_jump_T_m=np.array([0.0, *f.dgps_jump_m], dtype=float),
        fin_stuck=w(f"fin_stuck_{f.fin_stuck_ring}", "fin_stuck"), fin_stuck_ring=RINGS.index(f.fin_stuck_ring),
        fin_slow=w(f"fin_slow_{f.fin_slow_ring}", "fin_slow"), fin_slow_ring=RINGS.index(f.fin_slow_ring),
        fin_slow_factor=f.fin_slow_factor,
        servo_lag=w("servo_lag", "servo_lag"), servo_lag_s=f.servo_lag_s,
        controller_pause=w("controller_pause", "controller_pause"),
    )
    return plan if plan.windows else None


@dataclass
class CommandStats:
    """What became of the fin commands that reached the plant."""

    received: int = 0
    applied: int = 0
    stale: int = 0  #: older than one already applied (reordered or duplicated): dropped
    #: stamped more than MAX_AHEAD_NS after the plant's clock: dropped, its stamp not adopted
    implausible_timestamp: int = 0
    lost: int = 0  #: dropped by the injected impairment (sim-time channel)


@numba.njit(cache=True)
def _write_record(rows, i, t_s, y, p_at, fin_rad, cmd_rad):
    """Row ``i`` of ``rows``: t_s, the drogue position ``y[p_at: p_at + 3]``, fin angles, commands."""
    rows[i, 0] = t_s
    for j in range(3):
        rows[i, 1 + j] = y[p_at + j]
    for j in range(2):
        rows[i, 4 + j] = fin_rad[j]
        rows[i, 6 + j] = cmd_rad[j]


class Series:
    """The recorded series, one row a record: ``t_s`` (N,) s, ``p_D_T`` (N, 3) m (tanker axes),
    ``fin_rad`` (N, 2) and ``cmd_rad`` (N, 2) ring angles and commands, rad (views of one buffer,
    ``rows``, that grows as records come)."""

    def __init__(self, capacity: int):
        self.rows = np.zeros((max(capacity, 1), 8))
        self.n = 0

    def next_row(self) -> int:
        """The index of a new row (the buffer doubled when full)."""
        if self.n == self.rows.shape[0]:
            self.rows = np.concatenate([self.rows, np.zeros_like(self.rows)])
        self.n += 1
        return self.n - 1

    @property
    def t_s(self) -> np.ndarray:
        return self.rows[:self.n, 0]

    @property
    def p_D_T(self) -> np.ndarray:
        return self.rows[:self.n, 1:4]

    @property
    def fin_rad(self) -> np.ndarray:
        return self.rows[:self.n, 4:6]

    @property
    def cmd_rad(self) -> np.ndarray:
        return self.rows[:self.n, 6:8]


class PlantSide:
    """The plant of one run, advanced to instants and fed with fin commands.

    Parameters
    ----------
    cfg : Config
    setup : RunSetup
        Reference equilibrium and environment (:func:`drogue_hil.simulation.setup_run`).
    up, down : LinkProfile
        Impairments applied here in sim time: ``up`` to the sensor samples (plant -> controller),
        ``down`` to the fin commands (controller -> plant).
    telemetry : bool
        Build a plant telemetry record (:data:`link.records.PLANT_FIELDS`) every record period.
    """

    def __init__(self, cfg: Config, setup: RunSetup, *, up: LinkProfile = NONE, down: LinkProfile = NONE,
                 telemetry: bool = False):
        s = self.setup = setup
        self.cfg = cfg
        sp = ServoParams(tau_s=cfg.fins.servo_tau_s, rate_max_deg_s=cfg.fins.servo_rate_max_deg_s,
                         encoder_bits=cfg.fins.encoder_bits)
        self.u_trim_rad = np.asarray(s.u_trim, dtype=float).copy()
        self.act = make_actuators(s.table, s.u_trim, sp.tau_s, sp.rate_max_rad_s, sp.quant_rad)
        env = hold_steady_fields(s.env) if cfg.integration.steady_fields == "held_per_step" else s.env
        self.plant = Plant(s.model, env, s.reference.state(), cfg.integration.dt_ns, actuators=self.act)
        self.sensor_params = SensorParams.ideal(cfg.sensors) if cfg.scenario.ideal_sensors else cfg.sensors
        sensor_seed = int(np.random.SeedSequence(s.seed).spawn(1)[0].generate_state(1)[0])
        self.faults = fault_plan(cfg)
        self.sensors = SensorSuite(self.sensor_params, sensor_seed, step_ns=cfg.integration.dt_ns, faults=self.faults)
        self._servo_nominal = (sp.tau_s, sp.rate_max_rad_s)
        # the instants where a fault starts or ends: the plant stops there (servo parameters change
        # between steps) and logs the event
        self._fault_edges = [] if self.faults is None else sorted(
            {t for w in self.faults.windows for t in (w.start_ns, w.end_ns)})
        self._fault_log: dict[str, dict] = {}
        self.paused_commands = 0
        self.dt_ns = cfg.integration.dt_ns
        self._g_mps2 = float(s.model.g)  # a Python float: what SensorTruth.borrowed takes directly
        self.record_ns = int(round(1e9 / cfg.scenario.record_rate_hz))
        self.tick_ns = int(round(1e9 / cfg.design.controller_rate_hz))
        sp_ = self.sensor_params
        # the grid on which the plant side looks at the plant (sensors, commands, watchdog); Python
        # stops on the coarser one of records, ticks and the once-a-second drift check, and the
        # plant records the drogue's motion at the grid points in between (one kernel call a tick)
        self.chunk_ns = math.gcd(self.record_ns, self.tick_ns,
                                 *(p.period_ns for p in (sp_.imu, sp_.ahrs, sp_.dgps)))
        self.stop_ns = math.gcd(self.record_ns, self.tick_ns, 1_000_000_000)
        if self.chunk_ns % self.dt_ns or self.tick_ns % self.dt_ns:
            raise ValueError(f"{cfg.source}: record, controller and sensor periods must be multiples of "
                             f"integration.dt_ns = {self.dt_ns}")
        self.end_ns = int(round(s.duration_s * 1e9 / self.tick_ns)) * self.tick_ns
        # per-direction seeds spawned from the run seed: changing one direction's profile never
        # changes the other's draws
        self.up = ImpairedChannel(up, (s.seed, 1))
        self.down = ImpairedChannel(down, (s.seed, 2))
        self.command_timeout_ns = int(round(cfg.link.plant_command_timeout_s * 1e9))
        self.failsafe_policy = cfg.link.plant_failsafe
        self.failsafe = False
        self.failsafe_events = 0
        self.commands = CommandStats()
        self.events: list[Event] = []
        self.telemetry = telemetry
        self.records: list[bytes] = []
        self._snapshots: list[tuple] = []
        self._record_seq = 0
        self.truths: list[TruthSample] = []
        self.max_drift = 0.0
        self._last_cmd_t_ns = -1
        self._last_valid_ns = 0
        self._failsafe_ns = 0
        self.series = Series(self.end_ns // self.record_ns + 1)
        self._p_at = StateLayout(s.model.n).drogue_position.start
        self._fused: FusedSensors | None = None  #: the sensors latching in process (latch_sensors)
        self._delivered: list[FinCommand] = []  # commands due now, with the sensors latching
        self._down_used = False  # a command went into the down channel
        self.max_drift = self.plant.link_length_error()  # also loads the compiled kernel now
        self.sensors.warm(SensorTruth.borrowed(*self.plant.drogue_motion(), self._g_mps2))
        self._record()
        if telemetry:  # encode the first record now: loads the compiled helpers before any loop runs
            self._encode_snapshot(self._snapshots.pop())

    def latch_sensors(self, latch) -> bool:
        """Let the sensors latch their samples, as the link would deliver them, straight into the
        controller's ``latch`` (:class:`flight_controller.measurements.ArrayLatch`), one compiled
        call per plant stop (:class:`drogue_hil.fused_tick.FusedSensors`); True if they do.

        Only where no one needs the samples themselves: identity links both ways, no injected
        fault, nothing advanced yet, and stamps within the wire's 32-bit millisecond fields. From
        then on :meth:`advance_to` returns no samples (the latch has them), and a command pushed
        at or before the plant's time waits for the next step outside the link, where the
        identity link would deliver it.
        """
        from .fused_tick import FusedSensors

        if (self.faults is not None or not self.up.profile.is_identity or not self.down.profile.is_identity
                or self.plant.t_ns != 0 or self.end_ns // 1_000_000 >= 1 << 32 or self._fused is not None):
            return False
        self._fused = FusedSensors(self.sensors, latch, self.stop_ns, self.plant.drogue_motion(), self._g_mps2)
        return True

    # inputs ------------------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.plant.t_ns

    def push_command(self, cmd: FinCommand, t_ns: int | None = None) -> None:
        """A fin command entering the link at sim time ``t_ns`` (default: the command's own stamp).

        In an injected controller pause (:mod:`plant.faults`) the command never enters the link.
        """
        t = cmd.t_ns if t_ns is None else t_ns
        if self.faults is not None and self.faults.silent(t):
            self.paused_commands += 1
            return
        if self._fused is not None and t <= self.plant.t_ns and not self._down_used:
            self._delivered.append(cmd)  # the identity link's delivery: due at the next step
            return
        self._down_used = True
        self.down.push(t, cmd)

    def apply_command(self, cmd: FinCommand, now_ns: int | None = None) -> bool:
        """Apply a delivered command now if it is newer than the last applied one; True if applied.

        A command stamped more than :data:`link.messages.MAX_AHEAD_NS` after ``now_ns`` (the
        receiver's clock, ns of bench time; default the plant's sim time) is refused and counted
        in ``commands.implausible_timestamp``, its stamp not kept: kept as the newest, it would make
        every genuine command after it stale.
        """
        self.commands.received += 1
        if cmd.t_ns > (self.plant.t_ns if now_ns is None else now_ns) + MAX_AHEAD_NS:
            self.commands.implausible_timestamp += 1
            return False
        # equal stamps are fine (realtime commands carry the time of the data they used); older
        # ones were overtaken on the link
        if cmd.t_ns < self._last_cmd_t_ns:
            self.commands.stale += 1
            return False
        self._last_cmd_t_ns = cmd.t_ns
        self._last_valid_ns = self.plant.t_ns
        if self.failsafe:
            self.failsafe = False
            self.events.append(Event(self.plant.t_ns, "info", "plant: fin commands back, fail-safe cleared"))
        self.plant.command_fins((cmd.delta_fwd_rad, cmd.delta_aft_rad))
        self.commands.applied += 1
        return True

    # stepping ----------------------------------------------------------------------------------
    def advance_to(self, t_end_ns: int) -> list[Sample]:
        """Integrate to ``t_end_ns`` (ns); return the sensor samples delivered by then, in order.

        The plant side looks at the plant at every multiple of ``chunk_ns``, at command deliveries
        and at ``t_end_ns``: it applies the commands due, runs the watchdog, lets the sensors
        measure and records. Where only the sensors need the plant (between multiples of
        ``stop_ns``, no delivery, no watchdog deadline), one kernel call steps over those grid
        points and hands their drogue motion back (:meth:`plant.plant.Plant.advance_sampled`),
        with the very values a stop there would have seen. With the sensors latching
        (:meth:`latch_sensors`) the samples go to the controller's latch and the list is empty.
        """
        plant, dt = self.plant, self.dt_ns
        if t_end_ns % dt:
            raise ValueError(f"advance_to({t_end_ns}): not a multiple of the step {dt} ns")
        if self._fused is not None:
            self._advance_latched(t_end_ns)
            return []
        # locals: this loop runs every tick of every run
        down, up, sensors, chunk_ns, stop_ns, record_ns, g = (self.down, self.up, self.sensors, self.chunk_ns,
                                                              self.stop_ns, self.record_ns, self._g_mps2)
        edges = self._fault_edges
        while plant.t_ns < t_end_ns:
            for cmd in down.pop_due(plant.t_ns):
                self.apply_command(cmd)
            if edges and plant.t_ns >= edges[0]:
                self._fault_edge()
            self._watchdog()
            t = plant.t_ns
            nxt = min((t // stop_ns + 1) * stop_ns, t_end_ns)
            if edges and t < edges[0] < nxt:
                nxt = edges[0]
            due = down.next_due_ns()
            if due is not None and t < due < nxt:
                nxt = -(-due // dt) * dt  # deliveries take effect from the first step at or after them
            if not self.failsafe:  # stop where the watchdog would fire: the first grid point past the timeout
                fire = ((self._last_valid_ns + self.command_timeout_ns) // chunk_ns + 1) * chunk_ns
                if t < fire < nxt:
                    nxt = fire
            motion = plant.advance_sampled((nxt - t) // dt, chunk_ns)
            ts = (t // chunk_ns) * chunk_ns
            for row in motion:  # the grid points passed on the way, in order
                ts += chunk_ns
                if ts >= sensors.next_due_ns:
                    truth = SensorTruth.borrowed(row[0:3], row[3:6], row[6:10], row[10:13], g)
                    for sample in sensors.step(ts, truth):
                        up.push(ts, sample)
            now = plant.t_ns
            if now >= sensors.next_due_ns:
                # the plant's own arrays, read by the sensors right here (no copies; checked)
                for sample in sensors.step(now, SensorTruth.borrowed(*plant.drogue_motion(), g)):
                    up.push(now, sample)
            if now % record_ns == 0:
                self._record()
            if now % 1_000_000_000 == 0:
                self.max_drift = max(self.max_drift, plant.link_length_error())
        for cmd in down.pop_due(plant.t_ns):
            self.apply_command(cmd)
        return up.pop_due(plant.t_ns)

    def _advance_latched(self, t_end_ns: int) -> None:
        """:meth:`advance_to` with the sensors latching (:meth:`latch_sensors`): the same stops,
        without faults or link impairments to look after."""
        plant, dt, chunk_ns, stop_ns, sense = self.plant, self.dt_ns, self.chunk_ns, self.stop_ns, self._fused
        if self._delivered:
            self._apply_delivered()
        while plant.t_ns < t_end_ns:
            t = plant.t_ns
            if self._down_used:
                for cmd in self.down.pop_due(t):
                    self.apply_command(cmd)
            if not self.failsafe and t - self._last_valid_ns > self.command_timeout_ns:
                self._watchdog()
            nxt = min((t // stop_ns + 1) * stop_ns, t_end_ns)
            if self._down_used:
                due = self.down.next_due_ns()
                if due is not None and t < due < nxt:
                    nxt = -(-due // dt) * dt
            if not self.failsafe:
                fire = ((self._last_valid_ns + self.command_timeout_ns) // chunk_ns + 1) * chunk_ns
                if t < fire < nxt:
                    nxt = fire
            motion = plant.advance_sampled((nxt - t) // dt, chunk_ns)
            now = plant.t_ns
            sense((t // chunk_ns + 1) * chunk_ns, chunk_ns, motion, now)
            if now % self.record_ns == 0:
                self._record()
            if now % 1_000_000_000 == 0:
                self.max_drift = max(self.max_drift, plant.link_length_error())
        if self._delivered:
            self._apply_delivered()
        if self._down_used:
            for cmd in self.down.pop_due(plant.t_ns):
                self.apply_command(cmd)

    def _apply_delivered(self) -> None:
        for cmd in self._delivered:
            self.apply_command(cmd)
        self._delivered.clear()

    def _fault_edge(self) -> None:
        """Faults starting or ending now: servo parameters for the steps from now on, events."""
        now, plan = self.plant.t_ns, self.faults
        while self._fault_edges and self._fault_edges[0] <= now:
            self._fault_edges.pop(0)
        self.act.params.servo[0:3] = plan.servo_params(now, *self._servo_nominal)
        log = self._fault_log
        for w in plan.windows:  # the plant stops at every edge: each is logged at its own instant
            if w.start_ns <= now and w.name not in log:
                log[w.name] = {"name": w.name, "start_s": w.start_ns / 1e9, "end_s": None}
                self.events.append(Event(w.start_ns, "warning", f"fault: {w.name} starts "
                                         f"({(w.end_ns - w.start_ns) * 1e-9:g} s)"))
            if w.end_ns <= now and log[w.name]["end_s"] is None:
                log[w.name]["end_s"] = w.end_ns / 1e9
                self.events.append(Event(w.end_ns, "info", f"fault: {w.name} ends"))

    def _watchdog(self) -> None:
        now = self.plant.t_ns
        if self.failsafe or now - self._last_valid_ns <= self.command_timeout_ns:
            return
        self.failsafe = True
        self.failsafe_events += 1
        self._failsafe_ns = now
        if self.failsafe_policy == "trim":
            self.plant.command_fins(self.u_trim_rad)
        self.events.append(Event(now, "warning", f"plant: no valid fin command for "
                                 f"{(now - self._last_valid_ns) * 1e-6:.0f} ms: servo fail-safe "
                                 f"({self.failsafe_policy})"))

    def _record(self) -> None:
        plant, se = self.plant, self.series
        i = se.next_row()
        _write_record(se.rows, i, plant.t_ns * 1e-9, plant.y, self._p_at, self.act.state.angle_rad, self.act.cmd_rad)
        if self.telemetry:
            self._telemetry_record(se.rows[i, 1:4].copy())

    def _telemetry_record(self, p: np.ndarray) -> None:
        # snapshot now (cheap copies); encode later in take_outputs, off the sensor frames' path
        tr = self.plant.truth()
        env, n = self.plant.env, self.setup.model.n
        p_rx = np.full(3, np.nan)
        if env.params.on[ON_BOW]:
            receiver_position(env.params.receiver, tr.t_ns * 1e-9, p_rx)
        w_steady = env.held[n].copy() if env.params.on[ON_HELD] else np.full(3, np.nan)
        self._snapshots.append((tr, p, self.act.cmd_rad.copy(), p_rx, w_steady, float(self.failsafe)))

    def _encode_snapshot(self, snap) -> None:
        tr, p, cmd, p_rx, w_steady, failsafe = snap
        q = tr.q_TD / np.linalg.norm(tr.q_TD)
        env = self.plant.env
        self.truths.append(TruthSample(tr.t_ns, q, tr.omega_D, p, tr.v_TD_T, self._specific_force(tr),
                                       float(np.linalg.norm(tr.v_TD_T - tr.w_air_D_T))))
        w_gust = tr.w_air_D_T - env.params.w_inf_T - w_steady
        self.records.append(records.encode("plant", tr.t_ns, seq=self._record_seq, fields={
            "nodes_T": tr.nodes_T, "p_TD_T": p, "v_TD_T": tr.v_TD_T, "q_TD": q, "omega_D": tr.omega_D,
            "alpha_beta_rad": tr.alpha_beta_rad, "deviation_T": p - self.setup.p_ref_T,
            "fin_cmd_rad": cmd, "fin_rad": tr.fin_rad, "F_aero_T": tr.F_aero_T,
            "M_aero_D": tr.M_aero_D, "tension_N": tr.tension_n, "w_air_T": tr.w_air_D_T,
            "w_steady_T": w_steady, "w_gust_T": w_gust, "p_receiver_T": p_rx, "failsafe": failsafe,
        }))
        self._record_seq += 1

    def _specific_force(self, tr) -> np.ndarray:
        from plant.sensors.suite import specific_force
        return specific_force(tr.q_TD / np.linalg.norm(tr.q_TD), tr.a_TD_T, self.setup.model.g)

    def take_outputs(self) -> tuple[list[bytes], list[TruthSample], list[Event]]:
        """Telemetry records, truth samples and events produced since the last call."""
        for snap in self._snapshots:
            self._encode_snapshot(snap)
        self._snapshots = []
        out = (self.records, self.truths, self.events)
        self.records, self.truths, self.events = [], [], []
        return out

    # results -----------------------------------------------------------------------------------
    def summary(self) -> dict:
        """Run metrics (docs/design.md) from the recorded drogue positions (plus the plant's counters)."""
        cfg, s = self.cfg, self.setup
        self.max_drift = max(self.max_drift, self.plant.link_length_error())
        t, p = self.series.t_s.copy(), self.series.p_D_T.copy()
        m = deviation_metrics(t, p, s.p_ref_T, cfg.scenario.settling_s, cfg.scenario.capture_radius_m)
        self.commands.lost = self.down.stats.lost
        cmd = self.series.cmd_rad.copy()
        du = angle_diff(cmd, self.u_trim_rad)  # the short way round, rad
        sel = t >= cfg.scenario.settling_s - 1e-12
        half = t >= 0.5 * t[-1]
        return {
            **m,
            "duration_s": self.plant.t_ns * 1e-9,
            "trajectory_digest": trajectory_digest(p),
            "out_of_mesh_lookups": self.plant.out_of_mesh_lookups,
            "reference_position_m": s.p_ref_T,
            "plant_failsafe_events": self.failsafe_events,
            "commands": vars(self.commands).copy(),
            "max_link_length_error": self.max_drift,
            "segments": s.model.n,
            # injected faults (plant.faults) that started: when, and when they ended (None: not before the end)
            "faults": list(self._fault_log.values()),
            # fin command deviation from trim after settling, and over the run's second half (a
            # loop losing stability shows as growing fin activity before the drogue moves much)
            "fin_activity_rad": {"rms": np.sqrt(np.mean(du[sel] ** 2, axis=0)),
                                 "rms_second_half": np.sqrt(np.mean(du[half] ** 2, axis=0)),
                                 "max": np.max(np.abs(du[sel]), axis=0)},
        }

    def series_arrays(self) -> dict:
        se = self.series
        return {"t_s": se.t_s.copy(), "p_D_T": se.p_D_T.copy(), "fin_rad": se.fin_rad.copy(),
                "cmd_rad": se.cmd_rad.copy()}
