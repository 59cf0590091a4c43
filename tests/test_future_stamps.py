"""A timestamp too far ahead of the receiver's clock is rejected, not adopted (issue 18).

One correctly signed frame stamped an hour ahead used to be adopted by the link's sequence
tracking, so the genuine frames after it came back ``late`` and were dropped, counted nowhere; a
command stamped ahead made the plant refuse every genuine command after it as stale. Here the
decoder, the controller process (lockstep, driven step by step through its own loop), the plant
process's command decoding and the plant side's command acceptance each meet such a frame: it is
counted as ``implausible_timestamp`` and the genuine frames after it are taken as if it had never
come. Frames on a key of no sensor stream, or of no sensor stream inside a lockstep payload, are
rejected (``unexpected_key``, ``malformed``) and never counted as received.

No wall clock is asserted on: the lockstep clocks are sim time; the realtime checks put the
epoch 10 s back and use stamps an hour ahead or a second behind.
"""

from __future__ import annotations

import signal
import time
from types import SimpleNamespace

import pytest

from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.plant_side import PlantSide
from drogue_hil.simulation import load_controller, setup_run
from flight_controller.measurements import MAX_AHEAD_NS as LATCH_MAX_AHEAD_NS
from flight_controller.process import ControllerLinkOptions, ControllerProcess
from flight_controller.runner import ControllerSide
from link.keys import Keys
from link.messages import MAX_AHEAD_NS, Decoder, Encoder, Stream, quantize
from link.samples import CONTROLLER, PLANT, DgpsSample, FinCommand, FinMode, StepMarker, TruthSample
from link.signing import SigningKey, signing_timestamp
from link.transport import join_frames, session
from plant.process import PlantLinkOptions, PlantProcess

HOUR_NS = 3600 * 10**9
TICK_NS = 10_000_000
STEPS = 40
FORGED_STEP = 12  # the step whose payload carries the forged frame
RUN_KEY = SigningKey(bytes(range(32))).for_run("drogue/future-stamps")
KEYS = Keys("drogue/future-stamps")


def gps(t_ns: int, y: float = 0.1) -> DgpsSample:
    return DgpsSample(t_ns, (-20.0, y, 6.0), 0.02, 12)


# --- decoder ------------------------------------------------------------------------------------------

def test_the_bound_is_one_constant():
    assert LATCH_MAX_AHEAD_NS is MAX_AHEAD_NS and MAX_AHEAD_NS == 100_000_000


def test_a_signed_frame_stamped_an_hour_ahead_is_rejected_and_the_genuine_ones_after_it_are_not_late():
    ts0 = signing_timestamp()
    genuine = Encoder(PLANT, key=RUN_KEY, signing_timestamp=ts0)
    # the same sender and link id, correctly signed, its signing timestamp far ahead as well
    forger = Encoder(PLANT, key=RUN_KEY, signing_timestamp=ts0 + 10**8)
    clock = [1_000_000_000]
    dec = Decoder(Stream.DGPS, key=RUN_KEY, signing_timestamp=ts0, period_ns=50_000_000, now_ns=lambda: clock[0])
    first = gps(clock[0])
    assert dec.decode(genuine.encode(first)) == quantize(first)
    assert dec.decode(forger.encode(gps(clock[0] + HOUR_NS, y=3.0))) is None
    assert dec.stats.implausible_timestamp == 1
    for k in range(1, 4):  # the next three genuine fixes, the receiver's clock moving on with them
        clock[0] = 1_000_000_000 + k * 50_000_000
        s = gps(clock[0], y=0.1 + 0.01 * k)
        assert dec.decode(genuine.encode(s)) == quantize(s), dec.stats
    edge = gps(clock[0] + MAX_AHEAD_NS)  # exactly at the bound: plausible
    assert dec.decode(genuine.encode(edge)) == quantize(edge)
    st = dec.stats
    assert (st.accepted, st.implausible_timestamp, st.late, st.replayed, st.lost) == (5, 1, 0, 0, 0)
    assert st.rejected == st.untrusted == 1 and st.malformed == 0
    # beyond it by the field's resolution (GPS_RTK carries whole milliseconds)
    assert dec.decode(genuine.encode(gps(clock[0] + MAX_AHEAD_NS + 1_000_000))) is None
    assert dec.stats.implausible_timestamp == 2


def test_without_a_clock_or_before_it_is_known_nothing_is_checked():
    enc = Encoder(PLANT, key=RUN_KEY)
    far = gps(HOUR_NS)
    assert Decoder(Stream.DGPS, key=RUN_KEY).decode(enc.encode(far)) == quantize(far)
    assert Decoder(Stream.DGPS, key=RUN_KEY, now_ns=lambda: None).decode(enc.encode(gps(HOUR_NS + 1))) is not None
    with pytest.raises(ValueError, match="max_ahead_ns"):
        Decoder(Stream.DGPS, key=RUN_KEY, max_ahead_ns=-1)


# --- shared set-up: the shipped wake scenario in lockstep -----------------------------------------------

@pytest.fixture(scope="module", autouse=True)
def _signal_handlers():
    """The processes take over SIGTERM/SIGINT when built in the main thread: give them back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.fixture(scope="module")
def wake():
    cfg = load_config(resolve_scenario_path("wake"), overrides=["scenario.duration_s=1.0", "link.mode=lockstep"])
    gains, _law = load_controller(cfg)
    return SimpleNamespace(cfg=cfg, gains=gains, setup=setup_run(cfg, u_trim_rad=gains.u_trim_rad))


@pytest.fixture(scope="module")
def zenoh_session():
    with session("peer", listen=[]) as z:  # on no network: the tests drive the processes' own methods
        yield z


@pytest.fixture(scope="module")
def samples(wake):
    """The sensor samples of each step of an uncontrolled plant run, steps 1..STEPS."""
    side = PlantSide(wake.cfg, wake.setup)
    out = [side.advance_to(k * TICK_NS) for k in range(1, STEPS + 1)]
    assert any(isinstance(s, DgpsSample) for step in out[FORGED_STEP:] for s in step)
    return out


def genuine_steps(samples):
    """Each step as the plant sends it (``PlantProcess.publish_step``): (its sensor frames, its
    marker), from a fresh encoder (its signing timestamps start now)."""
    enc, sent, out = Encoder(PLANT, key=RUN_KEY), 0, []
    for k, step in enumerate(samples, start=1):
        frames = [enc.encode(s) for s in step]
        sent += len(frames)
        out.append((frames, enc.encode(StepMarker(k * TICK_NS, sent, k == STEPS))))
    return out


class _Payloads:
    """Stands in for the controller's lockstep subscriber: hands out the given payloads in order."""

    def __init__(self, payloads):
        self._it = iter(payloads)

    def recv(self, timeout_s=None):
        payload = next(self._it, None)
        return None if payload is None else SimpleNamespace(key=KEYS.lockstep, payload=payload, receive_ns=0)


class _Recording(ControllerSide):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.commands, self.used = [], []

    def tick(self, now_ns):
        cmd = super().tick(now_ns)
        self.commands.append(cmd)
        self.used.append(self.last.used)
        return cmd


def fly_lockstep(wake, z, payloads):
    """The controller process's lockstep loop over ``payloads``; the process (its side records)."""
    _, law = load_controller(wake.cfg)  # a fresh law per run
    side = _Recording(law, wake.gains.u_trim_rad, lockstep=True, groups=wake.gains.group_names)
    proc = ControllerProcess(side, z, KEYS, RUN_KEY, ControllerLinkOptions(mode="lockstep", tick_ns=TICK_NS))
    proc.sub_step = _Payloads(payloads)
    proc._lockstep_loop()
    return proc


@pytest.fixture(scope="module")
def plain_flight(wake, zenoh_session, samples):
    return fly_lockstep(wake, zenoh_session, [join_frames(f + [m]) for f, m in genuine_steps(samples)])


# --- controller ------------------------------------------------------------------------------------------

def test_after_an_hour_ahead_gps_frame_the_genuine_fixes_still_fuse(wake, zenoh_session, samples, plain_flight):
    forger = Encoder(PLANT, key=RUN_KEY, signing_timestamp=signing_timestamp() + 10**8)  # holds the key
    t_forged = FORGED_STEP * TICK_NS + HOUR_NS
    payloads = []
    for k, (frames, marker) in enumerate(genuine_steps(samples), start=1):
        extra = [forger.encode(gps(t_forged, y=3.0))] if k == FORGED_STEP else []
        payloads.append(join_frames(extra + frames + [marker]))
    proc = fly_lockstep(wake, zenoh_session, payloads)
    assert proc.plant_done and not proc.plant_lost
    dgps = proc.decoders[KEYS.of("dgps")].stats
    assert dgps.implausible_timestamp == 1 and dgps.late == 0 and dgps.replayed == 0
    n_dgps = sum(isinstance(s, DgpsSample) for step in samples for s in step)
    assert dgps.accepted == n_dgps and proc.frames_received == plain_flight.frames_received
    # the genuine fixes after the forged frame are fused: the law sees exactly the plain run's data
    assert any("dgps" in u for u in proc.side.used[FORGED_STEP:])
    assert proc.side.used == plain_flight.side.used
    assert proc.side.commands == plain_flight.side.commands
    report = proc.report(0.0)
    assert report["rejected"]["implausible_timestamp"] == report["implausible_timestamp"] == 1
    assert sum(report["rejected"].values()) == 1 and report["rejected_by_stream"]["dgps"] == 1
    assert proc.side.latch.rejected_future == 0  # the decoder caught it: it never reached the latch


def test_a_step_marker_stamped_ahead_is_rejected_and_the_run_goes_on(wake, zenoh_session, samples, plain_flight):
    forger = Encoder(PLANT, key=RUN_KEY, signing_timestamp=signing_timestamp() + 10**8)
    payloads = [join_frames(f + [m]) for f, m in genuine_steps(samples)]
    bogus = forger.encode(StepMarker(FORGED_STEP * TICK_NS + HOUR_NS, 0, True))  # an hour on, "final"
    payloads.insert(FORGED_STEP, bogus)
    proc = fly_lockstep(wake, zenoh_session, payloads)
    assert proc.plant_done and not proc.plant_lost
    assert proc.dec_step.stats.implausible_timestamp == 1 and proc.dec_step.stats.late == 0
    assert proc.side.commands == plain_flight.side.commands
    assert proc.report(0.0)["rejected"]["implausible_timestamp"] == 1


def test_a_frame_of_no_sensor_stream_in_a_lockstep_payload_is_malformed_not_received(wake, zenoh_session, samples):
    """A signed plant frame of another stream (truth) in a step payload is rejected, and cannot stand
    in for a sensor frame the step lacks: the controller finds the frame missing."""
    truth = Encoder(PLANT, key=RUN_KEY).encode(TruthSample(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                           (-20.0, 0.0, 6.0), (0.0, 0.0, 0.0), (0.0, 0.0, -9.8),
                                                           100.0, 100.0))
    steps = genuine_steps(samples)
    payloads = [join_frames(f + [m]) for f, m in steps]
    payloads[0] = join_frames([truth] + steps[0][0] + [steps[0][1]])  # an extra frame: counted, run unharmed
    frames, marker = steps[FORGED_STEP - 1]
    assert frames
    payloads[FORGED_STEP - 1] = join_frames([truth] + frames[1:] + [marker])  # one sensor frame swapped for it
    proc = fly_lockstep(wake, zenoh_session, payloads)
    assert proc.plant_lost and not proc.plant_done  # detected, not padded over by the truth frame
    assert len(proc.side.commands) == FORGED_STEP - 1
    assert proc.frames_received == marker_count(marker) - 1
    rejected = proc.report(0.0)["rejected"]
    assert rejected["malformed"] == 2 and proc.dec_step.stats.unexpected_msgid == 2
    assert sum(rejected.values()) == 2


def marker_count(marker_frame: bytes) -> int:
    """Frames the plant had sent by a step marker (its ``frames_sent``)."""
    return Decoder(Stream.STEP).decode(marker_frame).frames_sent  # no key: signature not checked


def test_a_frame_on_an_unknown_sensor_key_is_rejected_not_received_and_realtime_checks_stamps(wake, zenoh_session):
    side = ControllerSide(None, wake.gains.u_trim_rad)
    proc = ControllerProcess(side, zenoh_session, KEYS, RUN_KEY, ControllerLinkOptions(mode="realtime"))
    enc = Encoder(PLANT, key=RUN_KEY)
    bogus_key = KEYS.sensors_all.replace("*", "bogus")
    proc._ingest(bogus_key, enc.encode(gps(0)), 0)
    assert proc.frames_received == 0 and proc.unexpected_key == 1
    # realtime: the controller's clock is the bench time on the shared monotonic epoch
    proc._epoch = time.monotonic_ns() - 10 * 10**9  # bench time now: 10 s and counting
    side.tick(9 * 10**9)  # the latch's clock: the last tick
    dgps_key = KEYS.of("dgps")
    proc._ingest(dgps_key, enc.encode(gps(9 * 10**9 + HOUR_NS, y=3.0)), 0)
    for k in range(3):
        proc._ingest(dgps_key, enc.encode(gps(9 * 10**9 + k * 50_000_000)), 0)
    dec = proc.decoders[dgps_key].stats
    assert (dec.accepted, dec.implausible_timestamp, dec.late) == (3, 1, 0)
    assert proc.frames_received == 3 and side.latch.latest["dgps"][0] == 9 * 10**9 + 100_000_000
    r = proc.report(0.0)
    assert r["rejected"]["unexpected_key"] == 1 and r["rejected"]["implausible_timestamp"] == 1
    assert sum(r["rejected"].values()) == 2 and r["frames_received"] == 3


# --- plant -----------------------------------------------------------------------------------------------

def command(t_ns: int, fwd: float = 0.1) -> FinCommand:
    return FinCommand(t_ns, fwd, -0.1, FinMode.ACTIVE, True)


def test_the_plant_side_refuses_a_command_stamped_ahead_and_applies_the_genuine_ones_after_it(wake):
    side = PlantSide(wake.cfg, wake.setup)
    side.advance_to(5 * TICK_NS)
    assert not side.apply_command(command(side.t_ns + HOUR_NS, fwd=0.5))
    assert side.apply_command(command(side.t_ns + MAX_AHEAD_NS))  # at the bound: plausible
    assert not side.apply_command(command(side.t_ns + 1 + 2 * MAX_AHEAD_NS))  # beyond it
    side.advance_to(6 * TICK_NS)
    assert not side.apply_command(command(side.t_ns))  # older than the one at the bound: stale
    side.advance_to(16 * TICK_NS)
    assert side.apply_command(command(side.t_ns, fwd=0.2))
    assert side.act.cmd_rad[0] == pytest.approx(0.2)
    # the receiver's clock can be given (realtime: the bench time, ahead of a lagging sim time)
    assert side.apply_command(command(side.t_ns + 2 * MAX_AHEAD_NS, fwd=0.3), now_ns=side.t_ns + MAX_AHEAD_NS)
    c = side.commands
    assert (c.received, c.applied, c.stale, c.implausible_timestamp) == (6, 3, 1, 2)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_plant_process_rejects_a_signed_command_stamped_ahead(wake, zenoh_session, mode):
    side = PlantSide(wake.cfg, wake.setup)
    proc = PlantProcess(side, zenoh_session, KEYS, RUN_KEY, PlantLinkOptions(mode=mode))
    side.advance_to(5 * TICK_NS)
    if mode == "realtime":
        proc.epoch_ns = time.monotonic_ns() - 10 * 10**9  # bench time now: 10 s and counting
        base = 10 * 10**9 - 10**9  # a second behind the bench time: genuine commands of the past second
    else:
        base = side.t_ns  # the step the plant waits at
    ctrl = Encoder(CONTROLLER, key=RUN_KEY)
    forger = Encoder(CONTROLLER, key=RUN_KEY, signing_timestamp=signing_timestamp() + 10**8)
    assert proc._decode_command(forger.encode(command(base + HOUR_NS, fwd=0.5))) is None
    for k in range(3):
        cmd = proc._decode_command(ctrl.encode(command(base + k * TICK_NS)))
        assert cmd is not None and side.apply_command(cmd, proc._clock_ns()), proc.dec_cmd.stats
    st = proc.dec_cmd.stats
    assert (st.accepted, st.implausible_timestamp, st.replayed, st.late) == (3, 1, 0, 0)
    report = proc.report(1.0, 1.0)
    assert report["rejected_commands"] == 1 and report["malformed_commands"] == 0
    assert report["rejected_commands_by_reason"]["implausible_timestamp"] == 1
    assert sum(report["rejected_commands_by_reason"].values()) == 1
    assert report["commands"]["applied"] == 3 and report["commands"]["stale"] == 0
    assert proc.events_sent == 1  # the warning that names the reason
    proc.close()
