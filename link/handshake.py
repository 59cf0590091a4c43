"""The meeting handshake: per-session nonces in the heartbeats, and the session keys they give.

Each process draws a nonce at start (:func:`link.signing.new_nonce`, 32 random bits) and the keys
of a session (one meeting of a plant and a controller) are
``LinkKeys.session(plant_nonce, controller_nonce)`` (:meth:`link.signing.SigningKey.for_session`
of each direction key). Until they meet, each side sends *meeting heartbeats*, signed with its
direction key of the run (:class:`link.signing.LinkKeys`); every frame after the meeting is
signed with the session keys.

The nonce travels in HEARTBEAT's uint32 ``custom_mode``, the field that otherwise carries the
sender's bench time in ms (:mod:`link.messages`): a meeting heartbeat is sent before bench time
starts, so its ``t_ns`` is the nonce in ms (:func:`hello`, :func:`nonce_of`). The meeting:

1. plant and controller each send ``BOOT`` heartbeats carrying their own nonce (:func:`hello`);
2. the plant, having a controller ``BOOT`` heartbeat (the newest one's nonce) and whoever else it
   waits for, sends one more ``BOOT`` heartbeat, then a ``STANDBY`` heartbeat carrying the
   controller's nonce it took (:func:`confirmation`), and switches to the session keys;
3. the controller, having the plant's nonce and a confirmation of its *own* nonce, switches to
   the session keys. The recorder, holding the up key only, reads both nonces from the plant's two
   heartbeats of step 2, both verified under that key.

A replayed old heartbeat (an old nonce) cannot make either side accept old frames: each side's
own fresh nonce enters the session key. At worst it spoils the meeting (the sides disagree on the
key and the run fails to start), which anyone on the network could do by flooding anyway. The
chance that a nonce repeats is 2**-32 per session.
"""

from __future__ import annotations

from .samples import PLANT, Component, Heartbeat, State
from .signing import NONCE_BITS, SignatureChecker, SigningKey

_MS = 1_000_000


def hello(component: Component, nonce: int) -> Heartbeat:
    """A meeting heartbeat (``BOOT``) of ``component`` carrying its ``nonce``."""
    return Heartbeat(_checked(nonce) * _MS, component.name, State.BOOT)


def confirmation(controller_nonce: int) -> Heartbeat:
    """The plant's last meeting heartbeat (``STANDBY``): the controller nonce the session uses."""
    return Heartbeat(_checked(controller_nonce) * _MS, PLANT.name, State.STANDBY)


def is_hello(hb: Heartbeat) -> bool:
    return hb.state is State.BOOT


def is_confirmation(hb: Heartbeat) -> bool:
    return hb.state is State.STANDBY and hb.component == PLANT.name


def nonce_of(hb: Heartbeat) -> int:
    """The nonce a meeting heartbeat carries (its ``custom_mode``)."""
    return hb.t_ns // _MS


def _checked(nonce: int) -> int:
    if type(nonce) is not int or not 0 <= nonce < 1 << NONCE_BITS:
        raise ValueError(f"a session nonce is an int in 0..2**{NONCE_BITS}-1, got {nonce!r}")
    return nonce


class MeetingFrames:
    """Tells a peer's meeting heartbeat (signed with its direction key of the run) from a session
    frame, without touching any decoder's replay state: meeting heartbeats still on the way when a
    side has switched to the session keys are set aside, not counted as forged."""

    def __init__(self, key: SigningKey, sender: Component):
        self._checker = SignatureChecker(key)
        self._address = sender.address
        self.seen = 0

    def __call__(self, frame: bytes) -> bool:
        """True (and counted in :attr:`seen`) when ``frame`` is signed with the meeting key."""
        try:
            ok = self._checker.authentic(frame, *self._address)
        except Exception:  # noqa: BLE001 - garbage is simply no meeting frame (the decoder counts it)
            ok = False
        self.seen += ok
        return ok


#: Meeting this long with the peer's heartbeats arriving but none verifying, a process says so (s).
WRONG_KEY_HINT_S = 5.0


def wrong_key_hint(stats, peer: str) -> str | None:
    """Why a meeting may not happen, from the meeting decoder's ``stats`` (:class:`link.messages.DecodeStats`)
    when heartbeats claiming to be ``peer``'s came but none verified; None when one did or none came.

    The usual cause is a different secret or key prefix on the two sides (a forger on the network
    gives the same picture, which is why this is said, not acted on: the meeting goes on until its
    timeout)."""
    failed = stats.bad_signature + stats.unsigned
    if stats.accepted or not failed:
        return None
    return (f"{failed} meeting heartbeats from the {peer} failed their signature check ({stats.bad_signature} "
            f"signed with another key, {stats.unsigned} unsigned) and none verified: do both sides use the same "
            f"signing key (the environment variable or link.signing_key_file) and the same --prefix?")
