"""The plant process: the plant side of a run on the wire (``drogue-hil plant``).

It owns the Zenoh listen endpoint of the run. Each mode is one loop around the same plant side
(:class:`drogue_hil.plant_side.PlantSide`, built by the command and handed in):

* ``lockstep``: advance to the next controller instant, publish the sensor frames the link
  delivers by then and a step marker (TIMESYNC) in one payload (``Keys.lockstep``: one Zenoh put
  per step, the costly part of publishing), then wait for the controller's command for that
  instant. Impairments are applied inside the plant side in sim time, so the run is deterministic.
* ``realtime``: a loop paced on the monotonic clock at the integration step (400 Hz by default); commands are applied as they arrive,
  sensor frames go out through wall-time impaired publishers.

Fail-safe: the plant side's watchdog drives the fins to trim (or holds them) when no valid command
has arrived for ``plant_command_timeout_s``. When the controller stops answering (lockstep: no
command within ``peer_timeout_s``; realtime: no heartbeat), the plant flies on in fail-safe to the
end of the scenario and reports it. Every frame the plant sends (sensor frames, step markers,
lockstep payloads, heartbeats, truth) is signed with the up key of the session, each stream on its
own MAVLink link id (:data:`link.messages.LINK_IDS`), and every telemetry record (run_info included)
is tagged with it (:class:`link.records.RecordSigner`); commands and the controller's heartbeats
must be signed with the down key of the session. The session keys come from the meeting
(:mod:`link.handshake`: the meeting heartbeats are signed with the run's direction keys and carry
each side's nonce). Unsigned, wrong-key, replayed and malformed frames are counted and dropped. A command stamped more
than :data:`link.messages.MAX_AHEAD_NS` after the plant's clock (:meth:`PlantProcess._clock_ns`)
is dropped too (``implausible_timestamp``), before its stamp is adopted: one such command would
otherwise make every genuine command after it stale.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from link import records
from link.clock import Pacer, freeze_setup, gc_quiet, percentiles_ms, realtime_scheduling, thread_scheduling
from link.impairments import NONE, LinkProfile
from link.keys import Keys
from link.messages import DecodeStats, Decoder, Encoder, Stream, stream_of
from link.samples import CONTROLLER, PLANT, FinCommand, Heartbeat, State, StepMarker
from link.handshake import WRONG_KEY_HINT_S, MeetingFrames, confirmation, hello, is_hello, nonce_of, wrong_key_hint
from link.signing import LinkKeys, SigningKey, new_nonce
from link.transport import ImpairedPublisher, Publisher, Subscriber, join_frames

_SENSOR_STREAMS = (Stream.IMU, Stream.ATTITUDE, Stream.DGPS)
_HEARTBEAT_NS = 1_000_000_000
_LINK_STATS_NS = 1_000_000_000
_YIELD_S = 50e-6
# a step that starts more than this after its deadline is a deadline miss (issue 5's target),
# whatever the step length
_MISS_NS = 1_000_000
# realtime: telemetry is encoded and sent this long after the record instant, in an iteration
# without sensor frames, so its Python work never delays them
_OUTPUT_PHASE_NS = 3_000_000
# Zenoh's callback threads need the GIL to stamp and queue a sample; a shorter switch interval
# than CPython's 5 ms keeps them from waiting behind the loop's Python work
SWITCH_INTERVAL_S = 1e-4


@dataclass
class PlantLinkOptions:
    """How the plant process talks to the others.

    mode : "realtime" or "lockstep". up, down : wall-time impairments in realtime mode (in
    lockstep they live in the plant side, in sim time). peer_timeout_s : silence of the controller
    after which it counts as gone. meet_timeout_s : how long to wait for the controller (and the
    recorder, if ``wait_for_recorder``) at start. epoch_ns : monotonic time of bench time 0
    (realtime; None = when the loop starts). spin_us : pacing spin. seed : impairment seed.
    """

    mode: str = "lockstep"
    up: LinkProfile = NONE
    down: LinkProfile = NONE
    peer_timeout_s: float = 3.0
    meet_timeout_s: float = 60.0
    wait_for_recorder: bool = False
    epoch_ns: int | None = None
    spin_us: float = 300.0
    seed: int = 0
    realtime_priority: int = 50
    run_info: dict = field(default_factory=dict)


def log_line(text: str) -> None:
    """A line on stderr (the process log when launched by ``drogue-hil run``)."""
    import sys

    sys.stderr.write(f"plant: {text}\n")
    sys.stderr.flush()


class _Stop:
    """SIGTERM/SIGINT ask the loop to finish early (the run still writes its report)."""

    def __init__(self):
        self.event = threading.Event()
        self.reason = None
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests)
                pass

    def _handler(self, signum, _frame):
        self.reason = signal.Signals(signum).name
        self.event.set()


class PlantProcess:
    """The plant side wired to Zenoh: publishers, the command subscriber, the two loops."""

    def __init__(self, side, session, keys: Keys, signing_key: LinkKeys | SigningKey, options: PlantLinkOptions,
                 gcs=None):
        """``signing_key``: the run's direction keys (:class:`link.signing.LinkKeys`; a single key
        stands for both directions). The process signs with ``up`` and verifies with ``down`` until
        the meeting, with the session keys after it (:meth:`meet`)."""
        self.side = side
        self.gcs = gcs  # link.gcs.GcsStream or None: a ground station's copy of the truth (output only)
        self.keys = keys
        self.opt = options
        self.link_keys = LinkKeys.coerce(signing_key)
        self.nonce = new_nonce()  # this session's: it enters the session keys (link.handshake)
        self.controller_nonce: int | None = None
        # every frame the plant sends is signed, each stream on its own link id (link.messages.LINK_IDS)
        self.enc = Encoder(PLANT, key=self.link_keys.up)
        realtime = options.mode == "realtime"
        # Control traffic (sensor frames, commands) is never dropped by Zenoh: lockstep counts every
        # frame of a step, and realtime losses must be the injected ones only. A full queue means
        # a peer that stopped reading; the link then closes. Telemetry in realtime is dropped
        # rather than let a slow recorder hold up the loop.
        block = not realtime
        seeds = {Stream.IMU: 11, Stream.ATTITUDE: 12, Stream.DGPS: 13}
        self.pubs = {}
        self.pub_step = None
        if realtime:
            for st in _SENSOR_STREAMS:
                pub = Publisher(session, keys.of(st.value), block=True)
                # one wall-time channel per stream, each seeded from the run seed and the stream
                self.pubs[st] = ImpairedPublisher(pub, options.up, (options.seed, seeds[st]))
        else:  # a whole step (its sensor frames and marker) in one put: see link.keys
            self.pub_step = Publisher(session, keys.lockstep, block=True)
        self.sent = dict.fromkeys(_SENSOR_STREAMS, 0)  # sensor frames handed to the link, per stream
        # lockstep telemetry is not express: Zenoh batches it (sent within its 1 ms batching limit)
        # instead of one socket write per record on the shared cores (~10 % of the step rate here)
        self.pub_truth = Publisher(session, keys.truth, block=block, express=realtime)
        self.pub_hb = Publisher(session, keys.heartbeat(PLANT.name), block=True)
        # every record tagged (link.records, Authentication): with the up key of the session once
        # it exists (_start_session), the run's before
        self.rec_signer = records.RecordSigner(self.link_keys.up, "up")
        tagged = self.rec_signer.publisher
        self.pub_rec = tagged(Publisher(session, keys.telemetry("plant"), block=block, express=realtime), keys)
        self.pub_events = tagged(Publisher(session, keys.telemetry("events"), block=True), keys)
        self.pub_info = tagged(Publisher(session, keys.telemetry("run_info"), block=True), keys)
        self.pub_link = tagged(Publisher(session, keys.telemetry("link/plant"), block=block), keys)
        # lockstep waits on the command: Zenoh's own channel wakes the wait soonest (realtime needs
        # the arrival stamp of the Python-side FIFO)
        self.sub_cmd = (Subscriber(session, keys.fins, fifo=10_000) if realtime
                        else Subscriber(session, keys.fins, channel=10_000))
        # every heartbeat read and judged (a ring would let a flood of forged ones overwrite the
        # genuine one unseen); what a full FIFO drops is counted (``heartbeats_unread``)
        self.sub_hb = Subscriber(session, keys.heartbeat("controller"), fifo=10_000)
        self.epoch_ns: int | None = None  # monotonic time of bench time 0 (set when the processes meet)
        self.dec_cmd = Decoder(Stream.FINS, key=self.link_keys.down, now_ns=self._clock_ns)
        # liveness, not data: a repeated stamp (the POWEROFF beat right after the last periodic one)
        # must still count
        self.dec_hb = Decoder(Stream.HEARTBEAT, key=self.link_keys.down, senders=[CONTROLLER.address],
                              drop_stale=False)
        # the controller's meeting heartbeats (they carry its nonce); after the meeting, those still on
        # the way are set aside (meeting_late), not taken for forgeries
        self.dec_meet = Decoder(Stream.HEARTBEAT, key=self.link_keys.down, senders=[CONTROLLER.address],
                                drop_stale=False)
        self._meeting_frame = None
        self.frames_sent = 0
        self.records_sent = 0
        self.controller_alive = True
        self.controller_done = False  # its POWEROFF heartbeat has arrived
        self.controller_lost_at_ns: int | None = None  # bench time of its last accepted command
        self.controller_lost_declared_at_ns: int | None = None  # bench time the plant gave up on it
        self._last_command_ns = 0  # bench time at which the last valid command was taken in
        self.commands_after_end = 0  # commands that arrived after the last step, before its POWEROFF
        self.command_latency_ns: list[int] = []
        self.applied_t_ns: list[int] = []  # realtime: tick stamp of each applied command
        self.applied_after_ns: list[int] = []  # ... and how long after that tick it took effect
        self.events_sent = 0
        self.stop = _Stop()
        self.sched = "not requested (lockstep)"
        self.threads: dict[str, int] = {}
        self.loop_stats = None
        self._next_hb = 0
        self._next_link = _LINK_STATS_NS
        self._link_lat_mark = 0
        self._link_seq = 0
        self._last_controller_ns = time.monotonic_ns()

    # helpers -----------------------------------------------------------------------------------
    def event(self, t_ns: int, level: str, text: str) -> None:
        self.pub_events.put(records.encode_event(t_ns, "plant", text, level))
        self.events_sent += 1

    def heartbeat(self, t_ns: int, state: State) -> None:
        self.pub_hb.put(self.enc.encode(Heartbeat(t_ns, PLANT.name, state)))

    def publish_samples(self, samples) -> None:
        """Realtime: each sensor frame on its own key, through its wall-time impaired publisher."""
        for smp in samples:
            st = stream_of(smp)
            self.pubs[st].put(self.enc.encode(smp))
            self.sent[st] += 1
            self.frames_sent += 1

    def publish_step(self, samples, marker_t_ns: int, final: bool) -> None:
        """Lockstep: the step's sensor frames, then its marker counting every frame sent so far, as
        one payload (the frames are encoded exactly as :meth:`publish_samples` encodes them)."""
        enc, sent = self.enc.encode, self.sent
        frames = []
        for smp in samples:
            frames.append(enc(smp))
            sent[stream_of(smp)] += 1
        self.frames_sent += len(frames)
        frames.append(enc(StepMarker(marker_t_ns, self.frames_sent, final)))
        self.pub_step.put(join_frames(frames))

    def publish_outputs(self) -> None:
        recs, truths, events = self.side.take_outputs()
        if self.gcs is not None:
            self.gcs.offer(truths, recs)  # a time check and a queue append, never a wait
        for t in truths:
            self.pub_truth.put(self.enc.encode(t))
        for r in recs:
            self.pub_rec.put(r)
            self.records_sent += 1
        for e in events:
            self.event(e.t_ns, e.level, e.text)

    def _controller_heard(self) -> None:
        for r in self.sub_hb.drain():
            if self._meeting_frame is not None and self._meeting_frame(r.payload):
                continue
            hb = self.dec_hb.decode(r.payload)
            if hb is not None:
                self._last_controller_ns = r.receive_ns
                if hb.state is State.POWEROFF:
                    self.controller_done = True

    def _commands_after_end(self) -> None:
        """After the plant's POWEROFF: take in what the controller sent before it saw it.

        The controller stops its command publisher and then sends its own POWEROFF heartbeat on
        the same link; Zenoh hands both to this process in order on one receive thread, so once
        that heartbeat is here every command sent before it is in the command queue. Those are
        counted (``commands.after_end``) and not applied, so the link counts reconcile exactly:
        sent = received + injected lost + in flight at the controller's stop. Bounded by
        ``peer_timeout_s``; a controller already lost is not waited for.
        """
        deadline = time.monotonic() + self.opt.peer_timeout_s
        while self.controller_alive:
            self._controller_heard()
            for r in self.sub_cmd.drain():  # after the heartbeats: see above
                if self._decode_command(r.payload) is not None:
                    self.commands_after_end += 1
            if self.controller_done:
                return
            if time.monotonic() > deadline:
                self.event(self.side.t_ns, "warning", f"plant: the controller's POWEROFF did not come within "
                           f"{self.opt.peer_timeout_s:g} s of the end: commands still on the way count as lost")
                return
            time.sleep(0.002)  # polling two queues, bounded by the deadline above

    def _clock_ns(self) -> int | None:
        """The plant's clock for accepting commands, ns of bench time: the sim time in lockstep
        (a command answers the step the plant waits at), the bench time now on the monotonic clock
        in realtime (commands carry the controller's tick time on the shared epoch; the plant's
        sim time may lag it). None before the epoch is set."""
        if self.opt.mode == "lockstep":
            return self.side.t_ns
        return None if self.epoch_ns is None else time.monotonic_ns() - self.epoch_ns

    def _decode_command(self, payload: bytes) -> FinCommand | None:
        st = self.dec_cmd.stats
        security, implausible = st.rejected_security, st.implausible_timestamp
        cmd = self.dec_cmd.decode(payload)
        if cmd is None and st.rejected_security > security:
            self.event(self.side.t_ns, "warning", "plant: rejected a fin command that failed authentication")
        elif cmd is None and st.implausible_timestamp > implausible:
            self.event(self.side.t_ns, "warning", "plant: rejected a fin command stamped more than "
                       f"{self.dec_cmd.max_ahead_ns * 1e-6:g} ms ahead of the plant's clock")
        if cmd is not None:
            self._last_command_ns = self.side.t_ns
        return cmd

    def _periodic(self, t_ns: int, state: State = State.ACTIVE) -> None:
        if t_ns >= self._next_hb:
            self.heartbeat(t_ns, State.CRITICAL if self.side.failsafe else state)
            self._next_hb += _HEARTBEAT_NS
        if t_ns >= self._next_link:
            sent = [self.sent[s] for s in _SENSOR_STREAMS]
            if self.opt.mode == "lockstep":  # the link is the sim-time channel: its delays
                lat = self.side.down.stats.latency_ns[self._link_lat_mark:]
                self._link_lat_mark = len(self.side.down.stats.latency_ns)
            else:  # measured one-way, over the last window
                lat = self.command_latency_ns[self._link_lat_mark:]
                self._link_lat_mark = len(self.command_latency_ns)
            self.pub_link.put(records.encode("link", t_ns, {
                "sent": sent, "received": [self.dec_cmd.stats.accepted],
                "rejected": self.dec_cmd.stats.rejected,
                "latency_ms": float(np.median(lat)) * 1e-6 if len(lat) else float("nan"),
            }, component="plant", streams=[s.value for s in _SENSOR_STREAMS], received_streams=["fins"],
                latency_clock="sim" if self.opt.mode == "lockstep" else "wall", seq=self._link_seq))
            self._link_seq += 1
            self._next_link += _LINK_STATS_NS

    # meeting -----------------------------------------------------------------------------------
    def meet(self) -> None:
        """Meeting heartbeats (BOOT, with the plant's nonce) until the controller (and the
        recorder, if asked) is there; then the confirmation of the controller's nonce and the
        switch to the session keys (:mod:`link.handshake`)."""
        started = time.monotonic()
        deadline = started + self.opt.meet_timeout_s
        have_ctrl, hinted = False, False
        while True:
            self.pub_hb.put(self.enc.encode(hello(PLANT, self.nonce)))
            self._meeting(self.sub_hb.drain())
            have_ctrl = self.controller_nonce is not None
            hint = None if have_ctrl else wrong_key_hint(self.dec_meet.stats, "controller")
            if hint and not hinted and time.monotonic() - started > WRONG_KEY_HINT_S:
                print(f"plant: still waiting for the controller: {hint}", file=sys.stderr, flush=True)
                hinted = True
            have_rec = not self.opt.wait_for_recorder or self.pub_rec.matching
            sensors = self.pub_step if self.pub_step is not None else self.pubs[Stream.IMU].publisher
            if have_ctrl and have_rec and sensors.matching:
                break
            if self.stop.event.is_set():
                raise RuntimeError(f"plant: stopped by {self.stop.reason} while waiting for the other processes")
            if time.monotonic() > deadline:
                missing = [n for n, ok in (("controller", have_ctrl), ("recorder", have_rec)) if not ok]
                raise TimeoutError(f"plant: no {' and '.join(missing) or 'sensor subscriber'} after "
                                   f"{self.opt.meet_timeout_s:g} s" + (f" ({hint})" if hint else ""))
            time.sleep(0.05)
        # the controller's heartbeat came after its subscriptions, so it hears both of these
        self.pub_hb.put(self.enc.encode(hello(PLANT, self.nonce)))
        self.pub_hb.put(self.enc.encode(confirmation(self.controller_nonce)))
        self._start_session()
        self._last_controller_ns = time.monotonic_ns()
        # bench time 0 of a realtime run, a little ahead so the first step is not born late; the
        # controller reads it from run_info (CLOCK_MONOTONIC is system-wide on one host)
        self.epoch_ns = self.opt.epoch_ns if self.opt.epoch_ns is not None else time.monotonic_ns() + 50_000_000
        self.pub_info.put(records.encode("run_info", 0, {
            "reference_position_m": self.side.setup.p_ref_T,
            "settling_s": self.side.cfg.scenario.settling_s,
            "capture_radius_m": self.side.cfg.scenario.capture_radius_m,
        }, mode=self.opt.mode, epoch_monotonic_ns=self.epoch_ns, **self.opt.run_info))

    def _meeting(self, received) -> None:
        """The controller's meeting heartbeats: the newest one's nonce is the session's (a replayed
        old one is older, so the replay check refuses it once a newer one has come)."""
        for r in received:
            hb = self.dec_meet.decode(r.payload)
            if hb is not None and is_hello(hb):
                self.controller_nonce = nonce_of(hb)

    def _start_session(self) -> None:
        """Sign and verify everything from now on with the session keys of the two nonces."""
        down_meeting = self.link_keys.down
        k = self.link_keys.session(self.nonce, self.controller_nonce)
        self.enc = Encoder(PLANT, key=k.up)
        self.rec_signer.rekey(k.up)
        self.dec_cmd = Decoder(Stream.FINS, key=k.down, now_ns=self._clock_ns)
        self.dec_hb = Decoder(Stream.HEARTBEAT, key=k.down, senders=[CONTROLLER.address], drop_stale=False)
        self._meeting_frame = MeetingFrames(down_meeting, CONTROLLER)

    # loops ---------------------------------------------------------------------------------------
    def run(self) -> dict:
        t0 = time.perf_counter()
        freeze_setup()
        self.meet()
        log_line(f"met the controller{' and the recorder' if self.opt.wait_for_recorder else ''}: "
                 f"running {self.side.end_ns * 1e-9:g} s ({self.opt.mode})")
        loop_t0 = time.perf_counter()
        if self.opt.mode == "lockstep":
            self._lockstep()
        else:
            self._realtime()
        loop_wall = time.perf_counter() - loop_t0
        t_end = self.side.t_ns
        self.publish_outputs()
        self.heartbeat(t_end, State.POWEROFF)
        for p in self.pubs.values():
            p.stop()
        self._commands_after_end()
        return self.report(time.perf_counter() - t0, loop_wall)

    def _lockstep(self) -> None:
        import sys

        sys.setswitchinterval(SWITCH_INTERVAL_S)
        # the collector's passes cost about a quarter of a lockstep step (as in simulate)
        with gc_quiet():
            self._lockstep_loop()

    def _lockstep_loop(self) -> None:
        side, wait_s = self.side, self.opt.peer_timeout_s
        for t_k in range(side.tick_ns, side.end_ns + 1, side.tick_ns):
            samples = side.advance_to(t_k)
            final = t_k == side.end_ns or self.stop.event.is_set()
            self.publish_step(samples, t_k, final)
            # telemetry while the controller computes: the two overlap instead of queueing
            self.publish_outputs()
            self._periodic(t_k)
            if final:
                if self.stop.event.is_set():
                    self.event(t_k, "warning", f"plant: stopped early by {self.stop.reason}")
                break
            if self.controller_alive:
                self._await_command(t_k, wait_s)

    def _await_command(self, t_k: int, wait_s: float) -> None:
        deadline = time.monotonic() + wait_s
        while True:
            r = self.sub_cmd.recv(timeout_s=max(deadline - time.monotonic(), 0.0))
            if r is None:
                self.controller_alive = False
                self.controller_lost_at_ns = self._last_command_ns
                self.controller_lost_declared_at_ns = t_k
                self.event(t_k, "error", f"plant: no command from the controller for {wait_s:g} s: "
                           "controller lost, flying on in fail-safe")
                return
            cmd = self._decode_command(r.payload)
            if cmd is None or cmd.t_ns < t_k:
                continue
            self.side.push_command(cmd, t_k)
            return

    def _realtime(self) -> None:
        import sys

        side = self.side
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        with gc_quiet():
            self._realtime_loop(side)

    def _realtime_loop(self, side) -> None:
        self.sched = realtime_scheduling(self.opt.realtime_priority)
        self.threads = thread_scheduling()
        epoch = self.epoch_ns
        pacer = Pacer(side.dt_ns, epoch, spin_ns=int(self.opt.spin_us * 1e3), miss_ns=_MISS_NS)
        self.loop_stats = pacer.stats
        peer_ns = int(self.opt.peer_timeout_s * 1e9)
        next_check = 0
        # a step inside every record period (a record period of one step leaves only the instant itself)
        output_phase = (_OUTPUT_PHASE_NS % side.record_ns) // side.dt_ns * side.dt_ns
        while side.t_ns < side.end_ns and not self.stop.event.is_set():
            target = min(pacer.wait(), side.end_ns)
            if target <= side.t_ns:
                continue
            self.publish_samples(side.advance_to(target))
            # zenoh-python finishes a put only once this thread lets go of the GIL: yield at once
            # so the frames leave now, not after the rest of the iteration (0.7 ms -> 0.2 ms)
            time.sleep(_YIELD_S)
            for r in self.sub_cmd.drain():
                cmd = self._decode_command(r.payload)
                if cmd is None:
                    continue
                self.command_latency_ns.append(r.receive_ns - epoch - cmd.t_ns)
                if side.apply_command(cmd, self._clock_ns()):
                    self.applied_t_ns.append(cmd.t_ns)
                    self.applied_after_ns.append(time.monotonic_ns() - epoch - cmd.t_ns)
            if side.t_ns % side.record_ns == output_phase or side.t_ns >= side.end_ns:
                self.publish_outputs()
            self._periodic(side.t_ns)
            if side.t_ns >= next_check:
                next_check += 100_000_000
                self._controller_heard()
                if self.controller_alive and time.monotonic_ns() - self._last_controller_ns > peer_ns:
                    self.controller_alive = False
                    self.controller_lost_at_ns = self._last_command_ns
                    self.controller_lost_declared_at_ns = side.t_ns
                    self.event(side.t_ns, "error", f"plant: no heartbeat from the controller for "
                               f"{self.opt.peer_timeout_s:g} s: controller lost, flying on in fail-safe")
        if self.stop.event.is_set():
            self.event(side.t_ns, "warning", f"plant: stopped early by {self.stop.reason}")

    # report --------------------------------------------------------------------------------------
    def report(self, wall_s: float, loop_wall_s: float) -> dict:
        side = self.side
        summary = side.summary()
        up_lost_wall = sum(p.stats.lost for p in self.pubs.values())
        return {
            **summary,
            "mode": self.opt.mode,
            "wall_s": wall_s,
            "loop_wall_s": loop_wall_s,
            "realtime_factor": summary["duration_s"] / loop_wall_s if loop_wall_s > 0 else None,
            "scheduling": self.sched,
            "threads": self.threads,
            "loop": self.loop_stats.as_dict() if self.loop_stats is not None else None,
            "deadline_misses": self.loop_stats.misses if self.loop_stats is not None else 0,
            "controller_lost_at_s": None if self.controller_lost_at_ns is None else self.controller_lost_at_ns * 1e-9,
            "controller_lost_declared_at_s": (None if self.controller_lost_declared_at_ns is None
                                              else self.controller_lost_declared_at_ns * 1e-9),
            "stopped_by": self.stop.reason,
            "sensor_frames": {"offered": side.up.stats.sent,
                              "lost_injected": side.up.stats.lost + up_lost_wall,
                              "published": self.frames_sent},
            "up_injected": side.up.stats.as_dict() if self.opt.mode == "lockstep"
            else {k: sum(p.stats.as_dict()[k] for p in self.pubs.values())
                  for k in ("sent", "delivered", "lost", "duplicated", "reordered", "in_flight")},
            "down_injected": side.down.stats.as_dict(),
            "command_latency_ms": percentiles_ms(self.command_latency_ns),
            "command_applied_ms": percentiles_ms(self.applied_after_ns),
            "commands_after_end": self.commands_after_end,
            "decoder": self.dec_cmd.stats.as_dict(),
            # commands dropped though well formed: failed authentication, or stamped too far ahead
            "rejected_commands": self.dec_cmd.stats.untrusted,
            "malformed_commands": self.dec_cmd.stats.malformed,
            # every command frame dropped, by reason (the controller report's ``rejected``
            # vocabulary); ``implausible_timestamp`` includes those the plant side refused
            "rejected_commands_by_reason": self._rejected_by_reason(),
            "heartbeat_decoder": self.dec_hb.stats.as_dict(),
            "meeting_heartbeat_decoder": self.dec_meet.stats.as_dict(),
            # the controller's meeting heartbeats that came after the switch to the session keys
            "meeting_heartbeats_late": self._meeting_frame.seen if self._meeting_frame is not None else 0,
            # controller heartbeats dropped (meeting and session): unsigned, wrong key, replayed,
            # wrong sender, malformed
            "rejected_heartbeats": sum(d.stats.rejected_security + d.stats.malformed
                                       for d in (self.dec_hb, self.dec_meet)),
            "heartbeats_unread": self.sub_hb.overflowed,
            # what went out for the recorder, per key (relative to the prefix): the run summary's
            # ``telemetry_dropped`` is this less what the recorder saw
            "recorder_published": {"truth/state": self.pub_truth.sent, "telemetry/plant": self.pub_rec.sent,
                                   "telemetry/events": self.pub_events.sent, "telemetry/run_info": self.pub_info.sent,
                                   "telemetry/link/plant": self.pub_link.sent},
            "events_sent": self.events_sent,
            "pid": os.getpid(),
            "_per_command": {"t_ns": self.applied_t_ns, "applied_after_ns": self.applied_after_ns},
        }

    def _rejected_by_reason(self) -> dict[str, int]:
        """Command frames dropped: the security reasons one by one, ``implausible_timestamp`` (by the
        decoder, plus any the plant side refused: ``commands.implausible_timestamp``) and ``malformed``."""
        st = self.dec_cmd.stats
        out = {r: getattr(st, r) for r in DecodeStats.SECURITY}
        out["implausible_timestamp"] = st.implausible_timestamp + self.side.commands.implausible_timestamp
        out["malformed"] = st.malformed
        return out

    def close(self) -> None:
        for p in self.pubs.values():
            try:
                p.stop()
            except Exception:
                pass
