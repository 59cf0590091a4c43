"""Seeded, reproducible link impairments in an abstract integer-nanosecond time.

The same :class:`ImpairedChannel` serves both time modes: under lockstep the caller pushes and pops
with sim time, under realtime with the monotonic clock. One channel models one direction of one
link; give each direction its own seed.

Model, per pushed message, in this order (each mechanism draws from its own random stream, spawned
from the seed, so enabling one never changes the draws of another):

1. **Loss.** Independent Bernoulli loss with ``loss_prob``, and a Gilbert-Elliott chain (good/bad
   state, starting good): before each message the chain moves good -> bad with ``ge_p_gb`` and
   bad -> good with ``ge_p_bg``; the message is then lost with ``ge_loss_prob_good`` or
   ``ge_loss_prob_bad`` depending on the state. A message is lost if either mechanism drops it.
   Stationary GE loss: ``(p_bg * loss_good + p_gb * loss_bad) / (p_gb + p_bg)``; with loss_good = 0
   and loss_bad = 1 (Gilbert's model) loss bursts are geometric with mean length ``1 / p_bg``.
2. **Delay.** ``latency_ms`` plus jitter of standard deviation ``jitter_ms``:

   * ``jitter_distribution = "normal"``: delay ~ Normal(latency_ms, jitter_ms) truncated to delay >= 0
     (by redrawing), so ``latency_ms`` is the mean as long as ``jitter_ms << latency_ms`` (the
     convention of ``tc netem delay X Y``);
   * ``"gamma"``: delay = latency_ms + Gamma(k, jitter_ms / sqrt(k)) with k =
     ``jitter_gamma_shape``, i.e. ``latency_ms`` is the floor of a right-skewed delay whose extra
     part has mean ``sqrt(k) * jitter_ms`` and standard deviation ``jitter_ms``.
3. **Order.** By default the link is FIFO, like the TCP transport it stands for: jitter never
   reorders, a message that would overtake waits for its predecessor (delivery = max(own time,
   previous delivery)), so the realised delays are the drawn ones only while the jitter is small
   against the message spacing. With ``jitter_reorders = true`` every message keeps its own drawn
   delay and jitter reorders freely (UDP-like). Independently, with ``reorder_prob`` a message is
   held back ``reorder_hold_ms`` beyond its delay and outside the FIFO, so later messages overtake
   it. A delivered message counts as *reordered* when a message pushed after it was delivered
   first (RFC 4737).
4. **Duplication.** With ``duplicate_prob`` a surviving message is delivered twice; the copy draws
   its own delay and follows the same ordering rule.

``pop_due(now)`` returns what is due at ``now`` in delivery-time order; equal times come out in
push order (the original before its copy). :data:`NONE` is the identity: nothing is drawn, every
message is due at its push time.
"""

from __future__ import annotations

import heapq
import math
import operator
import threading
from array import array
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np

_MAX_MS = 60_000.0


def _ns(value, name: str) -> int:
    if type(value) is int:  # the common case first: every push and pop passes here
        return value
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer number of nanoseconds, got {value!r}") from None


class LinkProfileError(ValueError):
    """A link profile value is out of its domain; names the source, the key and the value."""

    def __init__(self, key: str, value, problem: str, source: str = "LinkProfile"):
        self.key, self.value, self.problem, self.source = key, value, problem, source
        super().__init__(f"{source}: key '{key}' = {value!r}: {problem}")


@dataclass(frozen=True)
class LinkProfile:
    """Impairments of one link direction (see the module docstring for the model).

    Attributes
    ----------
    latency_ms : float
        Fixed latency (normal jitter: the mean delay; gamma jitter: the minimum delay), ms, 0..60000.
    jitter_ms : float
        Standard deviation of the jitter, ms, 0..60000.
    jitter_distribution : {"normal", "gamma"}
    jitter_gamma_shape : float
        Shape k of the gamma jitter, > 0 (k = 1 exponential; large k approaches the normal).
    jitter_reorders : bool
        False: FIFO link (jitter never reorders). True: each message keeps its drawn delay.
    loss_prob : float
        Independent (Bernoulli) loss probability, 0..1.
    ge_p_gb, ge_p_bg : float
        Gilbert-Elliott transition probabilities per message, good -> bad and bad -> good, 0..1
        (``ge_p_bg > 0`` whenever ``ge_p_gb > 0``). ``ge_p_gb = 0`` disables the bad state.
    ge_loss_prob_good, ge_loss_prob_bad : float
        Loss probability in the good and in the bad state, 0..1.
    reorder_prob : float
        Probability that a message is held back and overtaken, 0..1.
    reorder_hold_ms : float
        Extra delay of a held-back message, ms (> 0 when ``reorder_prob > 0``).
    duplicate_prob : float
        Probability that a delivered message arrives twice, 0..1.
    """

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    jitter_distribution: str = "normal"
    jitter_gamma_shape: float = 2.0
    jitter_reorders: bool = False
    loss_prob: float = 0.0
    ge_p_gb: float = 0.0
    ge_p_bg: float = 1.0
    ge_loss_prob_good: float = 0.0
    ge_loss_prob_bad: float = 1.0
    reorder_prob: float = 0.0
    reorder_hold_ms: float = 0.0
    duplicate_prob: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool":
                if not isinstance(v, bool | np.bool_):
                    raise LinkProfileError(f.name, v, "must be true or false")
                object.__setattr__(self, f.name, bool(v))
            elif f.type == "str":
                if v not in ("normal", "gamma"):
                    raise LinkProfileError(f.name, v, "must be 'normal' or 'gamma'")
            else:
                if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                    raise LinkProfileError(f.name, v, "must be a number")
                v = float(v)
                if not math.isfinite(v):
                    raise LinkProfileError(f.name, v, "must be finite")
                object.__setattr__(self, f.name, v)
                if f.name.endswith("_ms") and not 0.0 <= v <= _MAX_MS:
                    raise LinkProfileError(f.name, v, f"must be in [0, {_MAX_MS:g}] ms")
                if f.name.endswith("_prob") or f.name in ("ge_p_gb", "ge_p_bg"):
                    if not 0.0 <= v <= 1.0:
                        raise LinkProfileError(f.name, v, "must be a probability in [0, 1]")
        if not 0.0 < self.jitter_gamma_shape <= 1e6:
            raise LinkProfileError("jitter_gamma_shape", self.jitter_gamma_shape, "must be in (0, 1e6]")
        if self.ge_p_gb > 0.0 and self.ge_p_bg == 0.0:
            raise LinkProfileError("ge_p_bg", self.ge_p_bg,
                                   "must be > 0 when ge_p_gb > 0 (the bad state would never end)")
        if self.reorder_prob > 0.0 and self.reorder_hold_ms == 0.0:
            raise LinkProfileError("reorder_hold_ms", self.reorder_hold_ms, "must be > 0 when reorder_prob > 0")

    @classmethod
    def from_dict(cls, d: Mapping, source: str = "<dict>") -> LinkProfile:
        """Build from a table (e.g. a TOML ``[link.up]`` section); errors name ``source``, key, value."""
        if not isinstance(d, Mapping):
            raise LinkProfileError("<table>", d, "a link profile must be a table", source)
        known = {f.name for f in fields(cls)}
        for k in d:
            if k not in known:
                raise LinkProfileError(k, d[k], f"unknown key; known keys: {', '.join(sorted(known))}", source)
        try:
            return cls(**d)
        except LinkProfileError as e:
            raise LinkProfileError(e.key, e.value, e.problem, source) from None

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def ge_stationary_loss(self) -> float:
        """Long-run loss probability of the Gilbert-Elliott part alone."""
        if self.ge_p_gb == 0.0:
            return self.ge_loss_prob_good
        return (self.ge_p_bg * self.ge_loss_prob_good + self.ge_p_gb * self.ge_loss_prob_bad) / (
            self.ge_p_gb + self.ge_p_bg)

    @property
    def is_identity(self) -> bool:
        """True when the profile changes nothing (delivery at push time, no loss, no copies)."""
        return (self.latency_ms == 0.0 and self.jitter_ms == 0.0 and self.loss_prob == 0.0
                and self.ge_p_gb == 0.0 and self.ge_loss_prob_good == 0.0
                and self.reorder_prob == 0.0 and self.duplicate_prob == 0.0)


#: The identity profile.
NONE = LinkProfile()


@dataclass
class ChannelStats:
    """Counters of one :class:`ImpairedChannel`.

    ``latency_ns`` holds the delay of every delivered copy (delivery time minus push time, as
    scheduled by the channel; how late the caller then pops is not included).
    """

    sent: int = 0
    delivered: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    latency_ns: array = field(default_factory=lambda: array("q"))

    @property
    def in_flight(self) -> int:
        return self.sent - self.lost + self.duplicated - self.delivered

    def latency_ms(self) -> dict[str, float | None]:
        """``{"p50", "p99", "max"}`` of the delivered latencies, ms (None when nothing arrived)."""
        if not self.latency_ns:
            return {"p50": None, "p99": None, "max": None}
        a = np.frombuffer(self.latency_ns, dtype=np.int64) / 1e6
        p50, p99 = np.percentile(a, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}

    def as_dict(self) -> dict:
        return {"sent": self.sent, "delivered": self.delivered, "lost": self.lost,
                "duplicated": self.duplicated, "reordered": self.reordered, "in_flight": self.in_flight,
                "latency_ms": self.latency_ms()}


class ImpairedChannel:
    """One impaired link direction: ``push`` messages in, ``pop_due`` them out when due.

    Parameters
    ----------
    profile : LinkProfile
    seed : int or sequence of int
        Seeds :class:`numpy.random.SeedSequence`; e.g. ``(run_seed, 0)`` up and ``(run_seed, 1)`` down.

    Notes
    -----
    ``push`` and ``pop_due`` may be called from different threads.
    """

    def __init__(self, profile: LinkProfile = NONE, seed: int | Sequence[int] = 0):
        if not isinstance(profile, LinkProfile):
            raise TypeError(f"profile must be a LinkProfile, got {type(profile).__name__}")
        self.profile = profile
        self.stats = ChannelStats()
        self._identity = profile.is_identity
        rngs = [np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(seed).spawn(5)]
        self._rng_loss, self._rng_ge, self._rng_delay, self._rng_reorder, self._rng_dup = rngs
        self._ge_bad = False
        self._heap: list[tuple] = []
        self._counter = 0          # tie-break: insertion order
        self._index = 0            # push order of originals
        self._fifo_ns = -(1 << 63)
        self._max_delivered_index = -1
        self._hold_ns = round(profile.reorder_hold_ms * 1e6)
        self._lock = threading.Lock()

    def push(self, t_ns: int, payload) -> None:
        """Offer ``payload`` to the link at time ``t_ns`` (int ns)."""
        t_ns = _ns(t_ns, "t_ns")
        with self._lock:
            self.stats.sent += 1
            index = self._index
            self._index += 1
            if self._identity:
                self._schedule(t_ns, index, False, t_ns, payload)
                return
            if self._lost():
                self.stats.lost += 1
                return
            p = self.profile
            delay = self._delay_ns(self._rng_delay)
            if p.reorder_prob > 0.0 and self._rng_reorder.random() < p.reorder_prob:
                self._schedule(t_ns + delay + self._hold_ns, index, False, t_ns, payload)
            else:
                self._schedule(self._ordered(t_ns + delay), index, False, t_ns, payload)
            if p.duplicate_prob > 0.0 and self._rng_dup.random() < p.duplicate_prob:
                self.stats.duplicated += 1
                self._schedule(self._ordered(t_ns + self._delay_ns(self._rng_dup)), index, True, t_ns, payload)

    def pop_due(self, now_ns: int) -> list:
        """Payloads due at or before ``now_ns``, in delivery order (ties in push order)."""
        now_ns = _ns(now_ns, "now_ns")
        out = []
        with self._lock:
            heap, st = self._heap, self.stats
            if not heap or heap[0][0] > now_ns:  # nothing due: most calls of a simulation loop
                return out
            while heap and heap[0][0] <= now_ns:
                t_del, _, index, is_copy, t_push, payload = heapq.heappop(heap)
                st.delivered += 1
                st.latency_ns.append(t_del - t_push)
                if index < self._max_delivered_index:
                    if not is_copy:
                        st.reordered += 1
                else:
                    self._max_delivered_index = index
                out.append(payload)
        return out

    def next_due_ns(self) -> int | None:
        """Delivery time of the next message in flight, or None."""
        with self._lock:
            return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        """Copies in flight."""
        return len(self._heap)

    # internals ---------------------------------------------------------------------------------
    def _schedule(self, t_del: int, index: int, is_copy: bool, t_push: int, payload) -> None:
        heapq.heappush(self._heap, (t_del, self._counter, index, is_copy, t_push, payload))
        self._counter += 1

    def _ordered(self, t_del: int) -> int:
        if self.profile.jitter_reorders:
            return t_del
        self._fifo_ns = max(self._fifo_ns, t_del)
        return self._fifo_ns

    def _lost(self) -> bool:
        p = self.profile
        lost = p.loss_prob > 0.0 and self._rng_loss.random() < p.loss_prob
        if p.ge_p_gb > 0.0 or p.ge_loss_prob_good > 0.0:
            u_move, u_loss = self._rng_ge.random(2)
            if self._ge_bad:
                self._ge_bad = not (u_move < p.ge_p_bg)
            else:
                self._ge_bad = u_move < p.ge_p_gb
            lost |= u_loss < (p.ge_loss_prob_bad if self._ge_bad else p.ge_loss_prob_good)
        return bool(lost)

    def _delay_ns(self, rng: np.random.Generator) -> int:
        p = self.profile
        if p.jitter_ms == 0.0:
            d = p.latency_ms
        elif p.jitter_distribution == "normal":
            d = -1.0
            while d < 0.0:  # latency_ms >= 0, so each draw is kept with probability >= 1/2
                d = p.latency_ms + p.jitter_ms * rng.standard_normal()
        else:
            k = p.jitter_gamma_shape
            d = p.latency_ms + rng.gamma(k, p.jitter_ms / math.sqrt(k))
        return round(d * 1e6)
