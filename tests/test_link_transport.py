"""Zenoh transport on loopback: sessions, pub/sub, peer detection, wall-time impairments, router."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from link import transport as tr
from link.impairments import NONE, LinkProfile
from link.keys import Keys
from link.messages import Decoder, Encoder, Stream
from link.samples import PLANT, ImuSample

ROOT = Path(__file__).resolve().parents[1]
KEYS = Keys.for_run("transport-test")


def imu(i: int) -> ImuSample:
    # Exactly representable in float32, so the decoded sample equals the original bit for bit.
    return ImuSample(5_000_000 * i, (0.25 * i, -0.5, 9.75), (0.125, 0.0625 * i, -1.5))


@pytest.fixture
def pair():
    """Two peer sessions in this process: ``a`` listens, ``b`` connects to it."""
    ep = tr.free_tcp_endpoint()
    a = tr.open_session(listen=[ep])
    b = None
    try:
        b = tr.open_session(listen=[], connect=[ep])
        yield a, b
    finally:
        if b is not None:
            b.close()
        a.close()


def wait_until(pred, timeout_s: float, poll_s: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return pred()
        time.sleep(poll_s)
    return True


# configuration -------------------------------------------------------------------------------------
def test_free_tcp_endpoint_is_loopback_and_bindable():
    ep = tr.free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:")
    port = int(ep.rsplit(":", 1)[1])
    assert 0 < port < 65536
    assert tr.validate_endpoint(ep) == ep


@pytest.mark.parametrize("bad, words", [
    ("127.0.0.1:7447", "<protocol>/<address>"),
    ("tcp/", "<protocol>/<address>"),
    ("tcpx/127.0.0.1:7447", "unknown protocol 'tcpx'"),
    ("tcp/127.0.0.1", "host:port"),
    ("tcp/127.0.0.1:70000", "port '70000'"),
    ("tcp/127.0.0.1:abc", "port 'abc'"),
    ("tcp/::1:7447", "brackets"),
    ("tcp/[zz]:7447", "not an IPv6"),
    ("tcp/127.0.0.1 :7447", "whitespace"),
])
def test_malformed_endpoint_names_role_and_value(bad, words):
    with pytest.raises(tr.EndpointError) as e:
        tr.open_session(listen=[], connect=[bad])
    msg = str(e.value)
    assert "connect endpoint" in msg and repr(bad) in msg and words in msg


def test_endpoint_list_must_not_be_a_bare_string():
    with pytest.raises(tr.EndpointError, match="list of endpoints"):
        tr.make_config(listen="tcp/127.0.0.1:7447")


def test_accepted_endpoint_shapes():
    for ep in ("tcp/127.0.0.1:0", "tcp/[::1]:7447", "udp/localhost:7447", "tcp/127.0.0.1:7447?prio=6-7"):
        assert tr.validate_endpoint(ep) == ep


def test_unknown_config_key_is_a_clear_error():
    with pytest.raises(tr.TransportError) as e:
        tr.make_config(listen=[], extra={"scouting/multicast/enabeld": False})
    assert "scouting/multicast/enabeld" in str(e.value) and "rejected by zenoh" in str(e.value)


def test_bad_mode_is_a_clear_error():
    with pytest.raises(tr.TransportError, match="mode 'server'"):
        tr.make_config(mode="server")


def test_config_holds_explicit_endpoints_and_no_scouting():
    ep = tr.free_tcp_endpoint()
    c = tr.make_config(listen=[ep], connect=["tcp/127.0.0.1:1"])
    assert c.get_json("mode") == '"peer"'
    assert c.get_json("listen/endpoints") == f'["{ep}"]'
    assert c.get_json("connect/endpoints") == '["tcp/127.0.0.1:1"]'
    assert c.get_json("scouting/multicast/enabled") == "false"
    assert c.get_json("scouting/gossip/enabled") == "false"
    # the default listener is a run-time loopback port, not zenoh's tcp/[::]:0 on every interface
    default = tr.make_config().get_json("listen/endpoints")
    assert default.startswith('["tcp/127.0.0.1:')


def test_without_endpoints_nobody_is_found():
    """Scouting off: two sessions on one host that are not pointed at each other never meet."""
    with tr.session() as a, tr.session() as b:
        pub = tr.Publisher(a, KEYS.imu)
        sub = tr.Subscriber(b, KEYS.imu, fifo=8)
        assert not tr.wait_for_peer(pub, 1.0)
        assert tr.peers(a) == [] and tr.peers(b) == []
        pub.put(b"anyone?")
        assert sub.recv(0.1) is None
        sub.close()
        pub.close()


def test_scouting_on_does_find_a_neighbour():
    """The control of the test above: the same two sessions with scouting on do meet (if the host
    allows multicast at all), so "nobody found" is the flag's doing."""
    key = KEYS.telemetry(f"scout-{time.monotonic_ns()}")
    with tr.session(scouting=True) as a, tr.session(scouting=True) as b:
        pub = tr.Publisher(a, key)
        tr.Subscriber(b, key, fifo=8)
        if not tr.wait_for_peer(pub, 3.0):
            pytest.skip("multicast scouting does not work on this host")
        assert tr.peers(a)


# two sessions, one process ---------------------------------------------------------------------------
def test_frame_arrives_intact_and_matching_turns_true(pair):
    a, b = pair
    sub = tr.Subscriber(b, KEYS.imu, fifo=16)
    pub = tr.Publisher(a, KEYS.imu, block=True)
    assert tr.wait_for_peer(pub, 30.0)
    assert pub.matching is True
    frame = Encoder(PLANT).encode(imu(3))
    t0 = time.monotonic_ns()
    pub.put(frame)
    r = sub.recv(30.0)
    assert r is not None
    assert r.key == KEYS.imu and r.payload == frame
    assert t0 <= r.receive_ns <= time.monotonic_ns()
    assert Decoder(Stream.IMU).decode(r.payload) == imu(3)
    sub.close()
    assert wait_until(lambda: not pub.matching, 30.0), "matching must turn false once the subscriber is gone"


def test_matching_is_false_without_a_subscriber(pair):
    a, _ = pair
    pub = tr.Publisher(a, KEYS.attitude)
    time.sleep(0.2)
    assert pub.matching is False
    assert not tr.wait_for_peer(pub, 0.05)


def test_200_messages_in_order_without_loss(pair):
    a, b = pair
    sub = tr.Subscriber(b, KEYS.sensors_all, fifo=1000)
    # blocking congestion control: the default (drop) may shed a burst on a loaded machine
    pub = tr.Publisher(a, KEYS.imu, block=True)
    assert tr.wait_for_peer(pub, 30.0)
    enc, dec = Encoder(PLANT), Decoder(Stream.IMU)
    for i in range(200):
        pub.put(enc.encode(imu(i)))
    got = []
    while len(got) < 200 and (r := sub.recv(30.0)) is not None:
        got.append(r)
    assert len(got) == 200
    assert [dec.decode(g.payload) for g in got] == [imu(i) for i in range(200)]
    assert dec.stats.as_dict()["lost"] == 0
    stamps = [g.receive_ns for g in got]
    assert stamps == sorted(stamps)
    assert sub.try_recv() is None and sub.overflowed == 0


def test_ring_keeps_the_newest(pair):
    a, b = pair
    sub = tr.Subscriber(b, KEYS.dgps, ring=3)
    pub = tr.Publisher(a, KEYS.dgps, block=True)
    assert tr.wait_for_peer(pub, 30.0)
    for i in range(10):
        pub.put(bytes([i]))
    assert wait_until(lambda: sub.received == 10, 30.0)
    assert [r.payload for r in sub.drain()] == [b"\x07", b"\x08", b"\x09"]
    assert sub.overwritten == 7


def test_callback_subscriber(pair):
    a, b = pair
    got, done = [], threading.Event()

    def on(r):
        got.append(r)
        if len(got) == 5:
            done.set()

    sub = tr.Subscriber(b, KEYS.truth, on)
    pub = tr.Publisher(a, KEYS.truth, block=True)
    assert tr.wait_for_peer(pub, 30.0)
    for i in range(5):
        pub.put(b"x%d" % i)
    assert done.wait(30.0)
    assert [r.payload for r in got] == [b"x0", b"x1", b"x2", b"x3", b"x4"]
    with pytest.raises(RuntimeError, match="callback"):
        sub.recv(0)


def test_subscriber_needs_exactly_one_sink(pair):
    _, b = pair
    for kw in ({}, {"ring": 2, "fifo": 2}, {"ring": 0}, {"fifo": True}):
        with pytest.raises(ValueError):
            tr.Subscriber(b, KEYS.imu, **kw)


def test_publisher_key_is_validated(pair):
    a, _ = pair
    with pytest.raises(ValueError, match="wildcards"):
        tr.Publisher(a, "drogue/*/imu")


# two processes ---------------------------------------------------------------------------------------
_ECHO = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[3])
    from link import transport as tr
    ping, pong = sys.argv[2] + "/ping", sys.argv[2] + "/pong"
    with tr.session(listen=[], connect=[sys.argv[1]]) as s:
        pub = tr.Publisher(s, pong, block=True)
        sub = tr.Subscriber(s, ping, fifo=10000)
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            r = sub.recv(0.1)
            if r is None:
                continue
            if r.payload == b"stop":
                break
            pub.put(r.payload)
""")


def test_two_processes_echo_frames_in_order():
    ep = tr.free_tcp_endpoint()
    base = "drogue/transport-test-proc"
    with tr.session(listen=[ep]) as s:
        sub = tr.Subscriber(s, base + "/pong", fifo=1000)
        pub = tr.Publisher(s, base + "/ping", block=True)
        child = subprocess.Popen([sys.executable, "-c", _ECHO, ep, base, str(ROOT)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            assert tr.wait_for_peer(pub, 60.0), "the child never subscribed"
            enc, dec = Encoder(PLANT), Decoder(Stream.IMU)
            frames = [enc.encode(imu(i)) for i in range(200)]
            for f in frames:
                pub.put(f)
            got = []
            deadline = time.monotonic() + 30.0
            while len(got) < 200 and time.monotonic() < deadline:
                r = sub.recv(0.1)
                if r is not None:
                    got.append(r.payload)
            assert got == frames
            assert [dec.decode(g) for g in got] == [imu(i) for i in range(200)]
            pub.put(b"stop")
            assert child.wait(30.0) == 0, child.stderr.read().decode()
        finally:
            if child.poll() is None:
                child.kill()
            child.wait(5.0)
            child.stderr.close()


# router ------------------------------------------------------------------------------------------------
def test_router_session_routes_between_clients():
    ep = tr.free_tcp_endpoint()
    with tr.session(mode="router", listen=[ep]) as r, \
            tr.session(mode="client", connect=[ep]) as c1, tr.session(mode="client", connect=[ep]) as c2:
        sub = tr.Subscriber(c2, KEYS.fins, fifo=8)
        pub = tr.Publisher(c1, KEYS.fins, block=True)
        assert tr.wait_for_peer(pub, 30.0)
        assert tr.peers(c1) == [] and len(c1.info.routers_zid()) == 1  # the path is via the router
        pub.put(b"via router")
        assert sub.recv(30.0).payload == b"via router"
        assert r.info.routers_zid() == []


def test_router_main_runs_and_stops_on_sigterm():
    ep = tr.free_tcp_endpoint()
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); from link.router import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "--listen", ep, "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "listening on " + ep in proc.stderr.readline()
        with tr.session(mode="client", connect=[ep]) as c1, tr.session(mode="client", connect=[ep]) as c2:
            sub = tr.Subscriber(c2, KEYS.imu, fifo=8)
            pub = tr.Publisher(c1, KEYS.imu, block=True)
            assert tr.wait_for_peer(pub, 30.0)
            pub.put(b"hop")
            assert sub.recv(30.0).payload == b"hop"
        proc.terminate()
        out, err = proc.communicate(timeout=30.0)
        assert proc.returncode == 0, err
        summary = json.loads(out)
        assert summary["listen"] == [ep] and summary["uptime_s"] > 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=5.0)


def test_router_main_rejects_bad_endpoint(capsys):
    from link.router import main
    assert main(["--listen", "tcp/localhost", "--duration", "0"]) == 2
    assert "host:port" in capsys.readouterr().err


# impairments in wall time ------------------------------------------------------------------------------
def impaired_pair(pair, key, profile, seed=1):
    a, b = pair
    sub = tr.Subscriber(b, key, fifo=10000)
    # blocking: these tests count what arrives, and a dropping publisher on a loaded machine
    # would lose bursts in Zenoh's queue on top of the injected loss
    pub = tr.Publisher(a, key, block=True)
    assert tr.wait_for_peer(pub, 30.0)
    return tr.ImpairedPublisher(pub, profile, seed), sub


def test_fixed_latency_delays_every_message(pair):
    ip, sub = impaired_pair(pair, KEYS.imu, LinkProfile(latency_ms=20.0))
    try:
        assert ip.thread is not None and ip.thread.daemon
        sent = {}
        for i in range(20):
            payload = b"%03d" % i
            sent[payload] = time.monotonic_ns()
            ip.put(payload)
            time.sleep(0.002)
        got = [sub.recv(30.0) for _ in range(20)]
    finally:
        ip.stop()
    assert not ip.thread.is_alive()
    assert [g.payload for g in got] == sorted(sent)  # FIFO: order kept
    delays_ms = [(g.receive_ns - sent[g.payload]) / 1e6 for g in got]
    assert min(delays_ms) >= 20.0  # never early (how late a loaded machine delivers is no test here)
    assert ip.stats.delivered == 20 and ip.stats.lost == 0


def test_loss_half_arrives_binomially(pair):
    n = 400
    ip, sub = impaired_pair(pair, KEYS.attitude, LinkProfile(loss_prob=0.5), seed=7)
    try:
        for i in range(n):
            ip.put(i.to_bytes(2, "little"))
        assert wait_until(lambda: sub.received >= ip.stats.delivered == n - ip.stats.lost, 30.0)
        time.sleep(0.05)
        got = sub.drain()
    finally:
        ip.stop()
    k = len(got)
    assert k == n - ip.stats.lost
    assert abs(k - n / 2) <= 4.5 * math.sqrt(n * 0.25)  # 4.5 sigma of Binomial(400, 0.5): ±45
    seq = [int.from_bytes(g.payload, "little") for g in got]
    assert seq == sorted(set(seq))  # the survivors come in order, once each


def test_same_seed_same_losses(pair):
    a, _ = pair
    pub = tr.Publisher(a, KEYS.telemetry("loss"))
    lost = []
    for _run in range(2):
        ip = tr.ImpairedPublisher(pub, LinkProfile(loss_prob=0.3), seed=11)
        for _ in range(100):
            ip.put(b"p")
        ip.stop()
        lost.append(ip.stats.lost)
    assert lost[0] == lost[1] > 0


def test_none_profile_adds_no_thread(pair):
    a, b = pair
    sub = tr.Subscriber(b, KEYS.fins, fifo=8)
    pub = tr.Publisher(a, KEYS.fins)
    assert tr.wait_for_peer(pub, 30.0)
    before = threading.enumerate()
    ip = tr.ImpairedPublisher(pub, NONE, seed=3)
    assert ip.thread is None and threading.enumerate() == before
    impaired = tr.ImpairedPublisher(pub, LinkProfile(latency_ms=1.0), seed=3)
    assert impaired.thread in threading.enumerate()  # the control: a real profile does start one
    impaired.stop()
    ip.put(b"now")
    r = sub.recv(30.0)
    assert r.payload == b"now"
    assert ip.stats.sent == ip.stats.delivered == 1
    ip.stop()
    with pytest.raises(RuntimeError, match="stopped"):
        ip.put(b"late")


def test_stop_discards_in_flight(pair):
    ip, sub = impaired_pair(pair, KEYS.truth, LinkProfile(latency_ms=500.0))
    ip.put(b"never")
    ip.stop()
    assert not ip.thread.is_alive()
    assert ip.stats.in_flight == 1 and ip.stats.delivered == 0  # discarded, not delivered early
    assert sub.recv(0.7) is None  # nor later: the 500 ms delivery time passes with nothing


# one payload per lockstep step ---------------------------------------------------------------------
def test_split_frames_inverts_join_frames_and_passes_garbage_on_whole():
    enc = Encoder(PLANT)
    frames = [enc.encode(imu(i)) for i in range(5)]
    assert tr.split_frames(tr.join_frames(frames)) == frames
    assert [tr.frame_msg_id(f) for f in frames] == [105] * 5  # HIGHRES_IMU
    assert tr.split_frames(b"") == []
    # a truncated last frame and a foreign tail come back whole, for the decoder to reject
    cut = tr.join_frames(frames[:2]) + frames[2][:-3]
    assert tr.split_frames(cut) == frames[:2] + [frames[2][:-3]]
    junk = tr.join_frames(frames[:1]) + b"\x00garbage" + frames[1]
    assert tr.split_frames(junk) == [frames[0], b"\x00garbage" + frames[1]]
    dec = Decoder(Stream.IMU)
    assert [dec.decode(f) for f in tr.split_frames(junk)][1] is None
    assert tr.frame_msg_id(b"\x01\x02") is None
    assert tr.by_msg_id({Stream.IMU: "imu", Stream.DGPS: "dgps"}) == {105: "imu", 127: "dgps"}


def test_channel_subscriber_delivers_in_order_and_times_out(pair):
    a, b = pair
    sub = tr.Subscriber(b, KEYS.lockstep, channel=16)
    pub = tr.Publisher(a, KEYS.lockstep)
    assert tr.wait_for_peer(pub, 30.0)
    for i in range(3):
        pub.put(bytes([i]))
    got = [sub.recv(timeout_s=30.0) for _ in range(3)]
    assert [r.payload for r in got] == [b"\x00", b"\x01", b"\x02"]
    assert sub.try_recv() is None
    t0 = time.monotonic()
    assert sub.recv(timeout_s=0.1) is None  # the alarm wakes the blocking receive
    assert time.monotonic() - t0 >= 0.1  # not before the timeout (how long after is the machine's)
    assert sub.received == 3  # the alarm's wake-up samples are not counted as data
    pub.put(b"late")
    assert sub.recv(timeout_s=30.0).payload == b"late"
    sub.close()
