"""Zenoh transport of the bench: sessions from explicit endpoints, thin publisher/subscriber wrappers.

Sessions are built from explicit endpoints only: by default a peer listens on
``tcp/127.0.0.1:<free port>`` and connects where it is told; multicast scouting and gossip are off,
so a session never finds anybody it was not pointed at. Zenoh configuration keys used (zenoh 1.10;
an unknown key raises): ``mode``, ``listen/endpoints``, ``connect/endpoints``,
``scouting/multicast/enabled``, ``scouting/gossip/enabled``.

Zenoh sessions own non-daemon threads: close every session explicitly (:func:`session` is a
context manager that does so), or the interpreter may hang at exit.

Received samples carry a ``time.monotonic_ns()`` stamp taken in the subscriber callback, i.e. when
Python first sees the sample, not when the caller gets round to reading it.

:class:`ImpairedPublisher` applies a :class:`link.impairments.LinkProfile` in wall (monotonic)
time with one small daemon thread; the identity profile bypasses it (no thread, no added latency).
"""

from __future__ import annotations

import collections
import contextlib
import ipaddress
import json
import os
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import NamedTuple, Self

import zenoh

from link.impairments import NONE, ImpairedChannel, LinkProfile
from link.keys import validate_key

MODES = ("peer", "client", "router")

#: Protocols whose address part is ``host:port``.
_HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")


class TransportError(RuntimeError):
    """A session could not be configured or opened; the message names the setting and the value."""


class EndpointError(TransportError, ValueError):
    """An endpoint string is malformed; names the role (listen/connect), the value and the rule."""


# endpoints ----------------------------------------------------------------------------------------
def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` with a port the kernel just reported free.

    Binds port 0, reads the port, closes the socket. Another process could take the port before
    Zenoh binds it; on loopback in a test that race is negligible.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    return f"tcp/{host}:{port}"


def validate_endpoint(endpoint: str, role: str = "endpoint") -> str:
    """Check the shape ``<protocol>/<address>[?<metadata>][#<config>]``; return ``endpoint``.

    For tcp, udp, tls, quic and ws the address must be ``host:port`` with a port in 0..65535
    (IPv6 hosts in brackets, ``[::1]:7447``). Zenoh re-checks everything when the session opens.

    Raises
    ------
    EndpointError
    """
    if not isinstance(endpoint, str):
        raise EndpointError(f"{role} endpoint must be a string, got {type(endpoint).__name__}: {endpoint!r}")
    proto, sep, rest = endpoint.partition("/")
    if not sep or not proto or not rest:
        raise EndpointError(f"{role} endpoint {endpoint!r}: expected <protocol>/<address>, "
                            "e.g. 'tcp/127.0.0.1:7447'")
    if any(c.isspace() for c in endpoint):
        raise EndpointError(f"{role} endpoint {endpoint!r}: contains whitespace")
    if proto not in _HOST_PORT_PROTOCOLS + _OTHER_PROTOCOLS:
        raise EndpointError(f"{role} endpoint {endpoint!r}: unknown protocol {proto!r}; known: "
                            f"{', '.join(_HOST_PORT_PROTOCOLS + _OTHER_PROTOCOLS)}")
    if proto in _HOST_PORT_PROTOCOLS:
        address = rest.split("?", 1)[0].split("#", 1)[0]
        host, colon, port = address.rpartition(":")
        if not colon or not host:
            raise EndpointError(f"{role} endpoint {endpoint!r}: address {address!r} must be host:port")
        if host.startswith("["):
            if not host.endswith("]"):
                raise EndpointError(f"{role} endpoint {endpoint!r}: unterminated IPv6 bracket in {host!r}")
            try:
                ipaddress.IPv6Address(host[1:-1])
            except ValueError:
                raise EndpointError(f"{role} endpoint {endpoint!r}: {host!r} is not an IPv6 address") from None
        elif ":" in host:
            raise EndpointError(f"{role} endpoint {endpoint!r}: IPv6 hosts go in brackets, e.g. [::1]:7447")
        if not port.isdigit() or not 0 <= int(port) <= 65535:
            raise EndpointError(f"{role} endpoint {endpoint!r}: port {port!r} must be an integer in 0..65535")
    return endpoint


def _endpoints(values: Iterable[str] | str, role: str) -> list[str]:
    if isinstance(values, str):  # a bare string would otherwise be split into characters
        raise EndpointError(f"{role} must be a list of endpoints, got the string {values!r}")
    return [validate_endpoint(e, role) for e in values]


# sessions -----------------------------------------------------------------------------------------
#: Batches queued per link at data priority (Zenoh's largest, 16; its default is 2).
TX_QUEUE_DATA_BATCHES = 16


def make_config(mode: str = "peer", listen: Sequence[str] | None = None, connect: Sequence[str] = (),
                scouting: bool = False, extra: dict | None = None) -> zenoh.Config:
    """The :class:`zenoh.Config` that :func:`open_session` opens (arguments as there).

    ``extra`` maps further Zenoh config keys (``"a/b/c"``) to JSON-serialisable values; a key Zenoh
    does not know raises :class:`TransportError`.
    """
    if mode not in MODES:
        raise TransportError(f"session mode {mode!r}: must be one of {', '.join(MODES)}")
    if not isinstance(scouting, bool):
        raise TransportError(f"scouting must be true or false, got {scouting!r}")
    if listen is None:
        listen = [] if mode == "client" else [free_tcp_endpoint()]
    else:
        listen = _endpoints(listen, "listen")
    connect = _endpoints(connect, "connect")
    settings = {
        "mode": mode,
        "listen/endpoints": listen,
        "connect/endpoints": connect,
        "scouting/multicast/enabled": scouting,
        "scouting/gossip/enabled": scouting,
        # batches queued per link at data priority (Zenoh's default 2): a telemetry publisher that
        # drops rather than blocks (realtime) found the queue full after a VM stall of a few ms
        "transport/link/tx/queue/size/data": TX_QUEUE_DATA_BATCHES,
        **(extra or {}),
    }
    config = zenoh.Config()
    for key, value in settings.items():
        try:
            text = json.dumps(value)
        except TypeError as e:
            raise TransportError(f"zenoh config key {key!r}: value {value!r} is not JSON-serialisable ({e})") from None
        try:
            config.insert_json5(key, text)
        except zenoh.ZError as e:
            raise TransportError(f"zenoh config key {key!r} = {text}: rejected by zenoh: {e}") from None
    return config


def open_session(mode: str = "peer", listen: Sequence[str] | None = None, connect: Sequence[str] = (),
                 scouting: bool = False, extra: dict | None = None) -> zenoh.Session:
    """Open a Zenoh session on explicit endpoints.

    Parameters
    ----------
    mode : {"peer", "client", "router"}
    listen : list of str, optional
        Endpoints to listen on. Default: one ``tcp/127.0.0.1:<free port>`` for a peer or router,
        none for a client; ``[]`` listens nowhere.
        Zenoh does not report the listening endpoints back: when the other side must connect here,
        pick the endpoint with :func:`free_tcp_endpoint` and pass it.
    connect : list of str
        Endpoints to connect to (a client: its router). A connector whose listener is absent still opens (Zenoh retries).
    scouting : bool
        Multicast scouting and gossip; off by default (only explicit endpoints are used).
    extra : dict, optional
        Further Zenoh config keys (see :func:`make_config`).

    Returns
    -------
    zenoh.Session
        Close it (``session.close()``) or use :func:`session` instead.

    Raises
    ------
    EndpointError, TransportError
    """
    config = make_config(mode, listen, connect, scouting, extra)
    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        raise TransportError(f"cannot open zenoh {mode} session (listen {config.get_json('listen/endpoints')}, "
                             f"connect {config.get_json('connect/endpoints')}): {e}") from None


@contextlib.contextmanager
def session(mode: str = "peer", listen: Sequence[str] | None = None, connect: Sequence[str] = (),
            scouting: bool = False, extra: dict | None = None) -> Iterator[zenoh.Session]:
    """:func:`open_session` as a context manager that always closes the session."""
    s = open_session(mode, listen, connect, scouting, extra)
    try:
        yield s
    finally:
        s.close()


def peers(s: zenoh.Session) -> list[str]:
    """Zenoh ids of the peers ``s`` is connected to (routers not included)."""
    return [str(z) for z in s.info.peers_zid()]


# publish / subscribe ------------------------------------------------------------------------------
class Received(NamedTuple):
    """One received sample."""

    key: str
    payload: bytes
    receive_ns: int  #: ``time.monotonic_ns()`` when the subscriber callback ran


class Publisher:
    """Publish byte payloads on one concrete key.

    Parameters
    ----------
    session : zenoh.Session
    key : str
        Concrete key (e.g. ``Keys(...).imu``); validated with :func:`link.keys.validate_key`.
    express : bool
        Send each message at once instead of letting Zenoh batch it (lower latency for small,
        rate-limited sensor frames).
    block : bool
        Congestion control: block the caller when the transmit queue is full (True) or drop the
        message (False, Zenoh's default for puts).
    """

    def __init__(self, session: zenoh.Session, key: str, *, express: bool = True, block: bool = False):
        self.key = validate_key(key, "publisher key")
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(self.key, express=express, congestion_control=cc)
        self.sent = 0

    def put(self, payload: bytes | bytearray | memoryview) -> None:
        """Publish ``payload`` (one MAVLink frame by the bench's convention; several, joined with
        :func:`join_frames`, on the lockstep key)."""
        self._pub.put(bytes(payload))
        self.sent += 1

    @property
    def matching(self) -> bool:
        """True when at least one subscriber matches the key ("the other side is there")."""
        # The status object itself is always truthy; the boolean is its .matching.
        return bool(self._pub.matching_status.matching)

    def close(self) -> None:
        self._pub.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_for_peer(publisher: Publisher, timeout_s: float, poll_s: float = 0.005) -> bool:
    """Poll ``publisher.matching`` until it is true or ``timeout_s`` passed; return the last value."""
    if not timeout_s >= 0:
        raise ValueError(f"timeout_s must be >= 0, got {timeout_s!r}")
    deadline = time.monotonic() + timeout_s
    while not publisher.matching:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return publisher.matching
        time.sleep(min(poll_s, remaining))
    return True


class Subscriber:
    """Receive ``(key, payload, receive_ns)`` on a key expression (wildcards allowed).

    Give exactly one of:

    * ``callback(received: Received)`` -- called on Zenoh's callback thread; keep it short;
    * ``ring=n`` -- keep only the newest ``n`` samples (older ones are overwritten, counted in
      :attr:`overwritten`), like ``zenoh.handlers.RingChannel``: for "latest value" streams;
    * ``fifo=n`` -- keep up to ``n`` samples in arrival order; when full, new samples are dropped
      (counted in :attr:`overflowed`) rather than stalling Zenoh's thread;
    * ``channel=n`` -- Zenoh's own FIFO of ``n`` samples (``zenoh.handlers.FifoChannel``), read
      by a blocking receive in Rust that lets go of the GIL: no Python callback thread, so a
      sample reaches a waiting reader ~50 us sooner than through ``fifo`` (measured here). For
      request/response loops that wait on one key. ``receive_ns`` is then when :meth:`recv`
      returned the sample, not when it arrived; when the FIFO is full, Zenoh's thread waits.
      Concrete keys only (see :class:`_Alarm`).

    Except with ``channel``, the buffering lives on the Python side so that each sample is
    stamped on arrival. Read with :meth:`recv` / :meth:`try_recv` / :meth:`drain`.
    """

    def __init__(self, session: zenoh.Session, key_expr: str,
                 callback: Callable[[Received], object] | None = None, *,
                 ring: int | None = None, fifo: int | None = None, channel: int | None = None):
        chosen = [x is not None for x in (callback, ring, fifo, channel)]
        if sum(chosen) != 1:
            raise ValueError("Subscriber needs exactly one of callback, ring=n, fifo=n, channel=n")
        for name, n in (("ring", ring), ("fifo", fifo), ("channel", channel)):
            if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
                raise ValueError(f"Subscriber {name} capacity must be a positive integer, got {n!r}")
        self.key_expr = key_expr
        self.received = 0
        self.overwritten = 0
        self.overflowed = 0
        self._callback = callback
        self._cond = threading.Condition()
        self._ring = collections.deque(maxlen=ring) if ring is not None else None
        self._fifo: queue.Queue | None = queue.Queue(fifo) if fifo is not None else None
        self._alarm: _Alarm | None = None
        try:
            if channel is not None:
                validate_key(key_expr, "channel subscription key (its timeout puts on it)")
                self._sub = session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(channel))
                self._alarm = _Alarm(session, key_expr)
            else:
                self._sub = session.declare_subscriber(key_expr, self._on_sample)
        except zenoh.ZError as e:
            raise TransportError(f"cannot subscribe to {key_expr!r}: {e}") from None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        r = Received(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic_ns())
        self.received += 1
        if self._callback is not None:
            self._callback(r)
        elif self._ring is not None:
            with self._cond:
                if len(self._ring) == self._ring.maxlen:
                    self.overwritten += 1
                self._ring.append(r)
                self._cond.notify()
        else:
            try:
                self._fifo.put_nowait(r)
            except queue.Full:
                self.overflowed += 1

    def _from_channel(self, timeout_s: float | None) -> Received | None:
        alarm = self._alarm
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                if deadline is not None and time.monotonic() >= deadline:
                    return None
                alarm.deadline = deadline
                try:
                    sample = self._sub.recv()
                finally:
                    alarm.deadline = None
            if alarm.is_wake(sample):  # the alarm: look at the clock again
                continue
            self.received += 1
            return Received(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic_ns())

    def recv(self, timeout_s: float | None = None) -> Received | None:
        """Oldest buffered sample, waiting up to ``timeout_s`` (None: forever); None on timeout.

        With ``channel=n`` the timeout is kept to within :data:`_Alarm.POLL_S`."""
        if self._callback is not None:
            raise RuntimeError("this Subscriber delivers to its callback; recv needs ring=, fifo= or channel=")
        if self._alarm is not None:
            return self._from_channel(timeout_s)
        if self._fifo is not None:
            try:
                return self._fifo.get(timeout=timeout_s)
            except queue.Empty:
                return None
        with self._cond:
            if not self._cond.wait_for(lambda: self._ring, timeout_s):
                return None
            return self._ring.popleft()

    def try_recv(self) -> Received | None:
        """Oldest buffered sample or None, without waiting."""
        if self._alarm is not None:
            return self._from_channel(0.0)
        if self._fifo is not None:
            try:
                return self._fifo.get_nowait()
            except queue.Empty:
                return None
        return self.recv(0.0)

    def drain(self) -> list[Received]:
        """Everything buffered now, oldest first."""
        out = []
        while (r := self.try_recv()) is not None:
            out.append(r)
        return out

    def close(self) -> None:
        if self._alarm is not None:
            self._alarm.stop()
        self._sub.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Alarm:
    """The timeout of a blocking channel receive, which Zenoh's ``recv()`` does not have.

    A daemon thread looks every :data:`POLL_S` whether the reader is past its deadline and, if so,
    puts an empty sample on the reader's key that only its own session sees
    (``Locality.SESSION_LOCAL``), tagged with a random token in the attachment; the reader takes
    it as "look at the clock", so a sample that merely looks like it can never cause a timeout.
    """

    POLL_S = 0.02

    def __init__(self, session: zenoh.Session, key_expr: str):
        self.deadline: float | None = None  # set by the reader while it blocks
        self._token = os.urandom(16)
        self._session = session
        self._key = key_expr
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"alarm:{key_expr}", daemon=True)
        self._thread.start()

    def is_wake(self, sample: zenoh.Sample) -> bool:
        a = sample.attachment
        return a is not None and a.to_bytes() == self._token

    def _run(self) -> None:
        while not self._stop.wait(self.POLL_S):
            d = self.deadline
            if d is not None and time.monotonic() >= d:
                try:
                    self._session.put(self._key, b"", attachment=self._token,
                                      allowed_destination=zenoh.Locality.SESSION_LOCAL)
                except zenoh.ZError:  # the session is closing
                    return
                self._stop.wait(self.POLL_S)  # one alarm per poll at most

    def stop(self) -> None:
        self._stop.set()


# several frames in one payload --------------------------------------------------------------------
_MAV2_MARKER = 0xFD
_MAV2_OVERHEAD = 12  # header 10 + checksum 2
_MAV2_SIGNATURE = 13


def join_frames(frames: Iterable[bytes]) -> bytes:
    """One payload holding ``frames`` (complete MAVLink 2 frames) back to back, in order."""
    return b"".join(frames)


def split_frames(payload: bytes) -> list[bytes]:
    """The MAVLink 2 frames of a :func:`join_frames` payload, in order, cut at their own lengths.

    Only the framing is read here (marker, payload length, signed flag); checking each frame is the
    decoder's job. A piece that does not start with a MAVLink 2 marker, or is shorter than its
    header says, comes back whole with everything after it, so the decoder rejects (and counts)
    it instead of this function inventing frame boundaries.
    """
    out, i, n = [], 0, len(payload)
    while i < n:
        end = i + _MAV2_OVERHEAD
        if payload[i] == _MAV2_MARKER and i + 3 <= n:
            end += payload[i + 1] + (_MAV2_SIGNATURE if payload[i + 2] & 1 else 0)
        if payload[i] != _MAV2_MARKER or end > n:
            out.append(payload[i:])
            break
        out.append(payload[i:end])
        i = end
    return out


def frame_msg_id(frame: bytes) -> int | None:
    """The message id in a MAVLink 2 header (None when ``frame`` is too short or not MAVLink 2)."""
    if len(frame) < 10 or frame[0] != _MAV2_MARKER:
        return None
    return frame[7] | frame[8] << 8 | frame[9] << 16


def by_msg_id(targets: dict) -> dict:
    """``{Stream: target}`` re-keyed by the message id each stream travels as, so that a consumer
    of :func:`split_frames` finds the decoder (or key) of a frame from :func:`frame_msg_id`."""
    from link.messages import msg_id_of

    return {msg_id_of(s): t for s, t in targets.items()}


# impairment in wall time ------------------------------------------------------------------------
class ImpairedPublisher:
    """A :class:`Publisher` behind an :class:`~link.impairments.ImpairedChannel` run in wall time.

    ``put`` pushes the payload into the channel at ``time.monotonic_ns()``; a daemon thread sleeps
    until the next delivery is due and publishes what is due. With the identity profile ``put``
    publishes directly: no thread, no added latency (the channel still counts what is sent).

    Parameters
    ----------
    publisher : Publisher
    profile : LinkProfile
    seed : int or sequence of int
        Seed of the channel (one per link direction).
    max_in_flight : int
        Bound of the delay queue; a ``put`` beyond it is dropped and counted in :attr:`overflowed`.
    """

    def __init__(self, publisher: Publisher, profile: LinkProfile = NONE, seed: int | Sequence[int] = 0,
                 *, max_in_flight: int = 100_000):
        self.publisher = publisher
        self.channel = ImpairedChannel(profile, seed)
        self.max_in_flight = max_in_flight
        self.overflowed = 0
        self._bypass = profile.is_identity
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if not self._bypass:
            self._thread = threading.Thread(target=self._run, name=f"impaired:{publisher.key}", daemon=True)
            self._thread.start()

    @property
    def thread(self) -> threading.Thread | None:
        """The delivery thread (None for the identity profile)."""
        return self._thread

    @property
    def stats(self):
        return self.channel.stats

    def put(self, payload: bytes | bytearray | memoryview) -> None:
        if self._stop.is_set():
            raise RuntimeError(f"ImpairedPublisher on {self.publisher.key!r} is stopped")
        if self._bypass:
            self.channel.stats.sent += 1
            self.channel.stats.delivered += 1
            self.channel.stats.latency_ns.append(0)
            self.publisher.put(payload)
            return
        if len(self.channel) >= self.max_in_flight:
            self.overflowed += 1
            return
        self.channel.push(time.monotonic_ns(), bytes(payload))
        self._wake.set()

    def _run(self) -> None:
        ch = self.channel
        while not self._stop.is_set():
            self._wake.clear()  # before looking, so a push from now on wakes the wait below
            for payload in ch.pop_due(time.monotonic_ns()):
                self.publisher.put(payload)
            due = ch.next_due_ns()
            # Sleep until the next delivery or a new push, whichever comes first; the cap keeps the
            # loop responsive to stop() even if an event were missed.
            timeout = 0.1 if due is None else min(0.1, max(0.0, (due - time.monotonic_ns()) * 1e-9))
            if timeout > 0.0:
                self._wake.wait(timeout)

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop delivering (what is still in flight is discarded) and join the thread."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise TransportError(f"impairment thread of {self.publisher.key!r} did not stop in {timeout_s} s")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
