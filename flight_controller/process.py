"""The flight-controller process (``drogue-hil controller``): the controller side on the wire.

Embedded-style: a fixed loop that reads the newest sensor frames, runs the law and sends one
signed fin command per tick. It knows the plant only through these messages and its gains file.
Every frame from the plant (sensor frames, step markers, heartbeats) must be signed with the up
key of the session; unsigned, wrong-key, replayed and malformed frames are dropped and counted by
reason (``rejected`` in the report). Its own commands and heartbeats are signed with the down key
of the session. The session keys come from the meeting (:mod:`link.handshake`): the controller
sends meeting heartbeats with its nonce, signed with the run's down key, until the plant has
confirmed that nonce in a heartbeat signed with the run's up key. Its telemetry records are tagged
with the down key of the session (:class:`link.records.RecordSigner`); the one record of the
plant it acts on, run_info (the realtime epoch), must carry a valid tag of the plant's up key of
the session and a fresh number (:class:`link.records.RecordVerifier`), else it is counted by
reason in ``rejected`` and passed over.

Nothing stamped in the future is adopted: the sensor and step-marker decoders hold the controller's
clock (:meth:`ControllerProcess._clock_ns`) and reject a frame stamped more than
:data:`link.messages.MAX_AHEAD_NS` after it (``implausible_timestamp``) before the link's sequence
tracking could take its stamp as the newest (heartbeats are liveness only: their decoder keeps
no newest stamp, so theirs are not checked). A frame on a key that carries no sensor stream
(realtime ``sensors/<other>``) is rejected as ``unexpected_key``; a frame inside a lockstep payload
that is neither a sensor frame nor the step marker is rejected by the step decoder as malformed
(``unexpected_msgid``, or ``not_mavlink2``/``truncated`` for a piece that is no frame). Neither is
counted as received, so neither can make up for a missing sensor frame of a step.

* ``lockstep``: tick when the plant's step marker has arrived together with every sensor frame
  the marker counts; the command carries the step's instant.
* ``realtime``: a 100 Hz loop paced on the monotonic clock, ``phase`` after the sensor instants so
  that the newest IMU sample is in; the command carries the tick's bench time. The report lists,
  per command, the age of the newest IMU sample it used; the plant lists when each command was
  applied; the launcher joins the two into the sensor -> command -> applied round trip.

The controller stops cleanly when the plant powers off (heartbeat POWEROFF, or the final step
marker) or goes silent for ``peer_timeout_s``; it never outlives its plant.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from link import records
from link.clock import Pacer, freeze_setup, gc_quiet, percentiles_ms, realtime_scheduling, thread_scheduling
from link.impairments import NONE, LinkProfile
from link.keys import Keys
from link.messages import DecodeStats, Decoder, Encoder, Stream
from link.samples import CONTROLLER, PLANT, AttitudeSample, Heartbeat, ImuSample, State
from link.handshake import WRONG_KEY_HINT_S, MeetingFrames, hello, is_confirmation, is_hello, nonce_of, wrong_key_hint
from link.signing import LinkKeys, SigningKey, new_nonce
from link.transport import ImpairedPublisher, Publisher, Subscriber, by_msg_id, frame_msg_id, split_frames

from .runner import ControllerSide
from .watchdog import Mode

_SENSOR_STREAMS = (Stream.IMU, Stream.ATTITUDE, Stream.DGPS)


@dataclass
class ControllerLinkOptions:
    """mode : "realtime" or "lockstep". down : wall-time impairment of the commands (realtime).
    tick_ns : control period. phase_ns : realtime tick offset after the sensor instants.
    epoch_ns : monotonic time of bench time 0 (realtime; None = the plant's first sample sets it).
    """

    mode: str = "lockstep"
    down: LinkProfile = NONE
    tick_ns: int = 10_000_000
    phase_ns: int = 600_000
    peer_timeout_s: float = 3.0
    meet_timeout_s: float = 60.0
    epoch_ns: int | None = None
    spin_us: float = 300.0
    seed: int = 0
    realtime_priority: int = 49


#: how long before each realtime tick the sensor frames that have arrived are decoded (and the
#: law's caches warmed)
_EARLY_INGEST_NS = 500_000


class ControllerProcess:
    def __init__(self, side: ControllerSide, session, keys: Keys, signing_key: LinkKeys | SigningKey,
                 options: ControllerLinkOptions):
        """``signing_key``: the run's direction keys (:class:`link.signing.LinkKeys`; a single key
        stands for both directions). The process signs with ``down`` and verifies with ``up`` until
        the meeting, with the session keys after it (:meth:`meet`)."""
        self.side = side
        self.opt = options
        self.link_keys = LinkKeys.coerce(signing_key)
        self.nonce = new_nonce()  # this session's: it enters the session keys (link.handshake)
        self.plant_nonce: int | None = None
        self.enc = Encoder(CONTROLLER, key=self.link_keys.down)
        realtime = options.mode == "realtime"
        block = not realtime  # telemetry as in plant.process; commands are never dropped by Zenoh
        self.pub_cmd = ImpairedPublisher(Publisher(session, keys.fins, block=True),
                                         options.down if realtime else NONE, (options.seed, 21))
        self.pub_hb = Publisher(session, keys.heartbeat(CONTROLLER.name), block=True)
        # every record tagged with the down key (link.records, Authentication); the plant's
        # run_info verified with the up key (_plant_epoch); both the session's once it exists
        self.rec_signer = records.RecordSigner(self.link_keys.down, "down")
        self.rec_in = records.RecordVerifier({"up": self.link_keys.up})
        tagged = self.rec_signer.publisher
        # lockstep: batched by Zenoh, not one socket write per record (see plant.process)
        self.pub_rec = tagged(Publisher(session, keys.telemetry("controller"), block=block, express=realtime), keys)
        self.pub_events = tagged(Publisher(session, keys.telemetry("events"), block=True), keys)
        self.pub_link = tagged(Publisher(session, keys.telemetry("link/controller"), block=block), keys)
        if realtime:
            self.sub_sensors = Subscriber(session, keys.sensors_all, fifo=100_000)
        else:  # one payload per step: the step's sensor frames, then its marker (see link.keys)
            self.sub_step = Subscriber(session, keys.lockstep, channel=100_000)
        self.sub_hb = Subscriber(session, keys.heartbeat("plant"), fifo=1000)
        # every record read and judged (a ring would let a forged run_info overwrite the genuine one)
        self.sub_info = Subscriber(session, keys.telemetry("run_info"), fifo=10_000)
        self._info_name = keys.telemetry("run_info")[len(keys.prefix) + 1:]
        self.keys = keys
        self._use_keys(self.link_keys)
        # the plant's meeting heartbeats (its nonce, the confirmation of ours); after the meeting,
        # any still on the way are set aside (meeting_late), not taken for forgeries
        self.dec_meet = Decoder(Stream.HEARTBEAT, key=self.link_keys.up, senders=[PLANT.address], drop_stale=False)
        self._meeting_frame = None
        # the key each frame of a lockstep payload would have travelled on alone
        self._key_of_msg = by_msg_id({s: keys.of(s.value) for s in _SENSOR_STREAMS})
        self._step_msg = next(iter(by_msg_id({Stream.STEP: None})))
        self.frames_received = 0
        self.unexpected_key = 0  # frames on a key of no sensor stream: rejected, not received
        self.sensor_latency_ns: list[int] = []
        self.sensor_to_command_ns: list[int] = []
        self.command_ticks_ns: list[int] = []
        self.compute_ns: list[int] = []
        self.commands_sent = 0
        self.plant_lost = False
        self.plant_done = False
        self.sched = "not requested (lockstep)"
        self.threads: dict[str, int] = {}
        self.loop_stats = None
        self.stop_reason = None
        self._stop = threading.Event()
        self._epoch = options.epoch_ns
        self._last_tick_wall: int | None = None
        self._next_hb_ns = 0
        self._next_link_ns = 0
        self._lat_mark = 0
        self._link_seq = 0
        self._last_tick_ns = 0
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                signal.signal(sig, self._on_signal)
            except ValueError:
                pass

    def _use_keys(self, k: LinkKeys) -> None:
        """Sign with ``k.down``; verify everything from the plant with ``k.up``."""
        self.enc = Encoder(CONTROLLER, key=k.down)
        self.rec_signer.rekey(k.down)
        self.rec_in.rekey("up", k.up)
        # everything from the plant must be signed (link.messages: signing), and stamped no later
        # than the controller's clock allows
        self.decoders = {self.keys.of(s.value): Decoder(s, key=k.up, now_ns=self._clock_ns)
                         for s in _SENSOR_STREAMS}
        self.dec_step = Decoder(Stream.STEP, key=k.up, now_ns=self._clock_ns)
        # liveness, not data: a repeated stamp (the POWEROFF beat right after the last periodic one)
        # must still count
        self.dec_hb = Decoder(Stream.HEARTBEAT, key=k.up, senders=[PLANT.address], drop_stale=False)

    def _on_signal(self, signum, _frame):
        self.stop_reason = signal.Signals(signum).name
        self._stop.set()

    def event(self, t_ns: int, level: str, text: str) -> None:
        self.pub_events.put(records.encode_event(max(t_ns, 0), "controller", text, level))

    def heartbeat(self, t_ns: int, state: State) -> None:
        self.pub_hb.put(self.enc.encode(Heartbeat(max(t_ns, 0), CONTROLLER.name, state)))

    # input -------------------------------------------------------------------------------------
    def _clock_ns(self) -> int | None:
        """The controller's clock for the decoders' far-future check, ns of bench time.

        Lockstep: the instant of the step whose payload is being read (the last tick plus one
        period); every genuine frame of it is stamped at or before it. Realtime: the bench time
        now on the monotonic clock shared with the plant (None until the epoch is known: a
        standalone controller takes it from the first sample)."""
        if self.opt.mode == "lockstep":
            return self._last_tick_ns + self.opt.tick_ns
        return None if self._epoch is None else time.monotonic_ns() - self._epoch

    def _ingest(self, key: str, payload: bytes, receive_ns: int) -> None:
        """One sensor frame as received on ``key`` (in lockstep: the key it stands for)."""
        dec = self.decoders.get(key)
        if dec is None:
            self.unexpected_key += 1
            return
        untrusted = dec.stats.untrusted
        sample = dec.decode(payload)
        if dec.stats.untrusted != untrusted:
            # not the plant's (forged, replayed) or stamped implausibly far ahead: counted by
            # reason, and not as received
            return
        self.frames_received += 1
        if sample is None:
            return
        if self._epoch is None:  # standalone realtime controller: first sample fixes the epoch
            self._epoch = receive_ns - sample.t_ns
        if isinstance(sample, (ImuSample, AttitudeSample)) and self.opt.mode == "realtime":
            self.sensor_latency_ns.append(receive_ns - self._epoch - sample.t_ns)
        self.side.offer(sample)

    def _plant_epoch(self) -> int | None:
        """The plant's bench-time epoch (monotonic ns) from its run_info record, if one verified
        under the plant's up key of the session comes (:class:`link.records.RecordVerifier`);
        what fails the check is counted by reason (``rejected``) and passed over."""
        deadline = time.monotonic() + min(self.opt.peer_timeout_s, 2.0)
        while True:
            r = self.sub_info.recv(timeout_s=max(deadline - time.monotonic(), 0.0))
            if r is None:
                return None
            rec = self.rec_in.check(self._info_name, r.payload)
            if rec is None or rec.kind != "run_info":
                continue
            epoch = rec.meta.get("epoch_monotonic_ns")
            return int(epoch) if isinstance(epoch, int) and not isinstance(epoch, bool) else None

    def _plant_heartbeats(self, received=None) -> None:
        """The plant's heartbeats received since the last look (or ``received``)."""
        for r in self.sub_hb.drain() if received is None else received:
            if self._meeting_frame is not None and self._meeting_frame(r.payload):
                continue
            hb = self.dec_hb.decode(r.payload)
            if hb is not None:
                self._last_plant_ns = r.receive_ns
                if hb.state is State.POWEROFF:
                    self.plant_done = True

    # output ------------------------------------------------------------------------------------
    def _send(self, now_ns: int, data_ns: int | None, lateness_ns: int = 0) -> None:
        c0 = time.perf_counter_ns()
        cmd = self.side.tick(now_ns)
        compute = time.perf_counter_ns() - c0
        self.pub_cmd.put(self.enc.encode(cmd))
        wall = time.monotonic_ns()  # the command has left: its data age counts to here
        self.commands_sent += 1
        if self.opt.mode == "realtime":
            time.sleep(50e-6)  # let the put leave before the bookkeeping below (zenoh needs the GIL)
        self.compute_ns.append(compute)
        period = None if self._last_tick_wall is None else wall - self._last_tick_wall
        self._last_tick_wall = wall
        if self.opt.mode == "realtime" and data_ns is not None and self._epoch is not None:
            self.sensor_to_command_ns.append(wall - self._epoch - data_ns)
            self.command_ticks_ns.append(now_ns)
        last = self.side.last
        groups = self.side.groups
        fields = {
            "u_cmd_rad": [cmd.delta_fwd_rad, cmd.delta_aft_rad], "fin_mode": float(cmd.mode),
            "watchdog_mode": float(last.mode) if last else float("nan"),
            "tick_lateness_ms": lateness_ns * 1e-6, "period_ms": float("nan") if period is None else period * 1e-6,
            "compute_us": compute * 1e-3,
        }
        if last is not None:
            fields["x_hat"] = last.x_hat
            fields["groups_used"] = [float(g in last.used) for g in groups] if groups else []
        self.pub_rec.put(records.encode("controller", now_ns, fields, seq=self.commands_sent - 1))
        self._last_tick_ns = now_ns
        if now_ns >= self._next_link_ns:
            self._link_record(now_ns)
            self._next_link_ns += 1_000_000_000
        if now_ns >= self._next_hb_ns:
            self.heartbeat(now_ns, State.CRITICAL if last is not None and last.mode is Mode.FAILSAFE else State.ACTIVE)
            self._next_hb_ns += 1_000_000_000

    def _link_record(self, now_ns: int) -> None:
        dec = [self.decoders[self.keys.of(s.value)].stats for s in _SENSOR_STREAMS]
        lat = self.sensor_latency_ns[self._lat_mark:]
        self._lat_mark = len(self.sensor_latency_ns)
        self.pub_link.put(records.encode("link", now_ns, {
            "sent": [self.commands_sent], "received": [d.accepted for d in dec],
            "rejected": sum(d.rejected for d in dec) + self.unexpected_key,
            "latency_ms": float(np.median(lat)) * 1e-6 if lat else float("nan"),
        }, component="controller", streams=["fins"], received_streams=[s.value for s in _SENSOR_STREAMS],
            latency_clock="wall" if self.opt.mode == "realtime" else "none (lockstep)", seq=self._link_seq))
        self._link_seq += 1

    # meeting -----------------------------------------------------------------------------------
    def meet(self) -> None:
        """Meeting heartbeats (BOOT, with the controller's nonce) until the plant has sent its
        nonce and confirmed ours; then the switch to the session keys (:mod:`link.handshake`)."""
        started = time.monotonic()
        deadline = started + self.opt.meet_timeout_s
        hinted = False
        while True:
            hint = None if self.plant_nonce is not None else wrong_key_hint(self.dec_meet.stats, "plant")
            if hint and not hinted and time.monotonic() - started > WRONG_KEY_HINT_S:
                print(f"controller: still waiting for the plant: {hint}", file=sys.stderr, flush=True)
                hinted = True
            if self._meeting_frame is None:  # not confirmed yet
                self.pub_hb.put(self.enc.encode(hello(CONTROLLER, self.nonce)))
                self._meeting(self.sub_hb.drain())
            else:
                self._plant_heartbeats()
            if self._meeting_frame is not None and self.pub_cmd.publisher.matching:
                return
            if self._stop.is_set():
                raise RuntimeError(f"controller: stopped by {self.stop_reason} while waiting for the plant")
            if time.monotonic() > deadline:
                raise TimeoutError(f"controller: no plant after {self.opt.meet_timeout_s:g} s"
                                   + (f" ({hint})" if hint else ""))
            time.sleep(0.05)

    def _meeting(self, received) -> None:
        """The plant's meeting heartbeats: its nonce, then the confirmation of ours, which starts
        the session; what came after the confirmation is of the session already."""
        for i, r in enumerate(received):
            hb = self.dec_meet.decode(r.payload)
            if hb is None:
                continue
            if is_hello(hb):
                self.plant_nonce = nonce_of(hb)  # the newest: a replayed old one is older
            elif is_confirmation(hb) and nonce_of(hb) == self.nonce and self.plant_nonce is not None:
                self._use_keys(self.link_keys.session(self.plant_nonce, self.nonce))
                self._meeting_frame = MeetingFrames(self.link_keys.up, PLANT)
                self._last_plant_ns = r.receive_ns
                self._plant_heartbeats(received[i + 1:])
                return

    # loops -------------------------------------------------------------------------------------
    def run(self) -> dict:
        t0 = time.perf_counter()
        self._last_plant_ns = None
        self.side.warm_up()
        freeze_setup()  # before the plant's clock starts
        self.meet()
        sys.stderr.write(f"controller: met the plant: running ({self.opt.mode})\n")
        sys.stderr.flush()
        if self.opt.mode == "lockstep":
            self._lockstep()
        else:
            self._realtime()
        # no command may follow the POWEROFF beat: the plant counts what came before it
        # (plant.process.PlantProcess._commands_after_end)
        self.pub_cmd.stop()
        self.heartbeat(self._last_tick_ns, State.POWEROFF)
        self._plant_heartbeats()  # what came since the last look, so every frame received is counted
        return self.report(time.perf_counter() - t0)

    def _lost(self, t_ns: int, what: str) -> None:
        self.plant_lost = True
        self.event(t_ns, "error", f"controller: {what} for {self.opt.peer_timeout_s:g} s: plant lost, stopping")

    def _lockstep(self) -> None:
        import sys

        sys.setswitchinterval(1e-4)  # Zenoh's callback threads get the GIL without waiting 5 ms
        with gc_quiet():
            self._lockstep_loop()

    def _lockstep_loop(self) -> None:
        wait = self.opt.peer_timeout_s
        t_k = 0
        key_of_msg, step_msg = self._key_of_msg, self._step_msg
        while not self._stop.is_set():
            r = self.sub_step.recv(timeout_s=wait)
            if r is None:
                self._lost(t_k, "no step marker")
                return
            m = None
            for frame in split_frames(r.payload):
                msg = frame_msg_id(frame)
                key = key_of_msg.get(msg)
                if key is not None:
                    self._ingest(key, frame, r.receive_ns)
                elif msg == step_msg:
                    m = self.dec_step.decode(frame)
                else:  # no frame of this payload's streams: the step decoder counts it as malformed
                    self.dec_step.decode(frame)
            if m is None:
                continue
            t_k = m.t_ns
            if self.frames_received < m.frames_sent:  # a step's frames all come with its marker
                self._lost(t_k, f"{m.frames_sent - self.frames_received} sensor frame(s) missing")
                return
            if m.final:
                self.plant_done = True
                return
            self._send(t_k, None)

    def _realtime(self) -> None:
        import sys

        sys.setswitchinterval(1e-4)  # see plant.process: let Zenoh's threads have the GIL promptly
        with gc_quiet():
            self._realtime_loop()

    def _realtime_loop(self) -> None:
        self.sched = realtime_scheduling(self.opt.realtime_priority)
        self.threads = thread_scheduling()
        if self._epoch is not None:
            self.clock = "epoch given on the command line"
        else:
            self._epoch = self._plant_epoch()
            self.clock = "plant's epoch (run_info)" if self._epoch is not None else \
                "first sample (no run_info): latencies relative to the first frame's"
        if self._epoch is None:  # no epoch announced: the first sample fixes the plant's clock
            r = self.sub_sensors.recv(timeout_s=self.opt.peer_timeout_s)
            if r is None:
                self._lost(0, "no sensor data")
                return
            self._ingest(r.key, r.payload, r.receive_ns)
        pacer = Pacer(self.opt.tick_ns, self._epoch, spin_ns=int(self.opt.spin_us * 1e3),
                      phase_ns=self.opt.phase_ns, miss_ns=self.opt.tick_ns // 10)
        self.loop_stats = pacer.stats
        peer_ns = int(self.opt.peer_timeout_s * 1e9)
        self._last_plant_ns = time.monotonic_ns()
        last_data_ns = time.monotonic_ns()
        ingested = [False]

        def ingest_arrived():
            # decode what has arrived ahead of the tick: the tick then only decodes late frames
            batch = self.sub_sensors.drain()
            for r in batch:
                self._ingest(r.key, r.payload, r.receive_ns)
            ingested[0] = ingested[0] or bool(batch)

        def ahead_of_the_tick():
            ingest_arrived()
            self.side.warm()  # after a period asleep the law runs cold: several times slower

        while not self._stop.is_set():
            ingested[0] = False
            now = pacer.wait(early=ahead_of_the_tick, early_ns=_EARLY_INGEST_NS)
            lateness = pacer.stats.lateness_ns[-1]
            ingest_arrived()
            if ingested[0]:
                last_data_ns = time.monotonic_ns()
            self._plant_heartbeats()
            if self.plant_done:
                return
            if time.monotonic_ns() - max(last_data_ns, self._last_plant_ns) > peer_ns:
                self._lost(now, "no sensor data and no heartbeat")
                return
            imu = self.side.latch.latest.get("imu")
            self._send(now, imu[0] if imu is not None else None, lateness)

    # report --------------------------------------------------------------------------------------
    def _implausible(self) -> int:
        """Frames stamped too far ahead: those the decoders rejected, plus samples they let through
        that the latch refused (its clock is the last tick, the decoders' up to a tick later;
        :class:`flight_controller.measurements.MeasurementLatch`). Each frame counts once."""
        stats = [d.stats for d in self.decoders.values()] + [self.dec_step.stats, self.dec_hb.stats]
        return sum(s.implausible_timestamp for s in stats) + self.side.latch.rejected_future

    def _rejected_by_reason(self) -> dict[str, int]:
        """Frames from the plant dropped: the security reasons of :class:`link.messages.DecodeStats`
        one by one, ``implausible_timestamp`` (stamped too far ahead of the controller's clock),
        ``malformed`` and ``unexpected_key`` (on a key of no sensor stream). Each frame counts once.
        The plant's records refused (run_info, realtime: :meth:`_plant_epoch`) count under the same
        reasons (:data:`link.records.REJECTIONS`)."""
        stats = [d.stats for d in self.decoders.values()] + [self.dec_step.stats, self.dec_hb.stats,
                                                            self.dec_meet.stats]
        out = {r: sum(getattr(s, r) for s in stats) for r in DecodeStats.SECURITY}
        out["implausible_timestamp"] = self._implausible()
        out["malformed"] = sum(s.malformed for s in stats)
        out["unexpected_key"] = self.unexpected_key
        # the plant's records refused (link.records.REJECTIONS), under the same reasons
        for reason in records.REJECTIONS:
            out[reason] += getattr(self.rec_in.stats, reason)
        return out

    def report(self, wall_s: float) -> dict:
        dec = {k.rsplit("/", 1)[-1]: d.stats for k, d in self.decoders.items()}
        return {
            # what went out for the recorder, per key (relative to the prefix; see the plant's)
            "recorder_published": {"telemetry/controller": self.pub_rec.sent, "telemetry/events": self.pub_events.sent,
                                   "telemetry/link/controller": self.pub_link.sent},
            "mode": self.opt.mode,
            "wall_s": wall_s,
            "scheduling": self.sched,
            "threads": self.threads,
            "clock": getattr(self, "clock", "sim time (lockstep)"),
            "loop": self.loop_stats.as_dict() if self.loop_stats is not None else None,
            "commands_sent": self.commands_sent,
            "down_injected": self.pub_cmd.stats.as_dict(),
            "frames_received": self.frames_received,
            "accepted": {k: s.accepted for k, s in dec.items()},
            "rejected_frames": sum(s.malformed + s.rejected_security for s in dec.values()),
            # stamped implausibly far ahead of the controller's clock: dropped
            "implausible_timestamp": self._implausible(),
            "lost_frames": {k: s.lost for k, s in dec.items()},
            # every frame from the plant (sensor frames, step markers, heartbeats) dropped, by reason
            "rejected": self._rejected_by_reason(),
            # by the decoder of each stream (the latch's implausible samples are not per stream)
            "rejected_by_stream": {**{k: s.rejected for k, s in dec.items()},
                                   "step": self.dec_step.stats.rejected, "heartbeat": self.dec_hb.stats.rejected,
                                   "meeting_heartbeat": self.dec_meet.stats.rejected,
                                   "unexpected_key": self.unexpected_key},
            # the plant's meeting heartbeats that came after the switch to the session keys
            "meeting_heartbeats_late": self._meeting_frame.seen if self._meeting_frame is not None else 0,
            "sensor_latency_ms": percentiles_ms(self.sensor_latency_ns),
            "sensor_to_command_ms": percentiles_ms(self.sensor_to_command_ns),
            # median: the first ticks of a fresh process include loading the compiled law
            "controller_tick_us": float(np.median(self.compute_ns) / 1e3) if self.compute_ns else None,
            "controller_modes": dict(sorted(self.side.mode_ticks.items())),
            "failsafe_events": self.side.failsafe_entries,
            "plant_lost": self.plant_lost,
            "plant_done": self.plant_done,
            "stopped_by": self.stop_reason,
            "pid": os.getpid(),
            "_per_command": {"t_ns": self.command_ticks_ns, "data_age_ns": self.sensor_to_command_ns},
        }
