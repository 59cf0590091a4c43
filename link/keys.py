"""Zenoh key names of the bench, defined once.

Every key lives under one prefix, by default ``drogue/<run_id>``::

    <prefix>/sensors/imu          HIGHRES_IMU          plant -> controller
    <prefix>/sensors/attitude     ATTITUDE_QUATERNION  plant -> controller
    <prefix>/sensors/dgps         GPS_RTK              plant -> controller
    <prefix>/cmd/fins             HIL_ACTUATOR_CONTROLS (signed)  controller -> plant
    <prefix>/heartbeat/<component>  HEARTBEAT          every process
    <prefix>/truth/state          HIL_STATE_QUATERNION plant -> telemetry
    <prefix>/sync/lockstep        one lockstep step: the step's sensor frames, then its
                                  TIMESYNC step marker, concatenated in one payload
                                                       plant -> controller (lockstep only)
    <prefix>/sync/step            TIMESYNC (lockstep step marker); travels inside sync/lockstep,
                                  the recorder files the markers under this key
    <prefix>/telemetry/<name>     anything a process publishes for the recorder only

In lockstep the sensor frames travel inside ``sync/lockstep``, not on ``sensors/*``; the recorder
files each of them under its sensor key, so a recording does not depend on the mode.

The prefix and every name must form a concrete Zenoh key expression: non-empty chunks separated by
``/`` (no leading, trailing or doubled slash), none of the characters ``* $ ? #`` (wildcards and the
``$*`` DSL are for subscriptions, which this module builds itself), and, stricter than Zenoh, no
whitespace or control characters and no chunk starting with ``@`` (Zenoh's verbatim/admin chunks,
which ``**`` does not match).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

ROOT = "drogue"
_FORBIDDEN = set("*$?#")


class KeyExprError(ValueError):
    """A key or key fragment breaks the rules above; the message names it and the rule."""


def validate_key(key: str, what: str = "key") -> str:
    """Check that ``key`` is a concrete (publishable) Zenoh key expression; return it.

    Parameters
    ----------
    key : str
    what : str
        How to name the value in the error message (e.g. ``"key prefix"``).
    """
    if not isinstance(key, str):
        raise KeyExprError(f"{what} must be a string, got {type(key).__name__}")
    if not key:
        raise KeyExprError(f"{what} is empty")
    for chunk in key.split("/"):
        if not chunk:
            raise KeyExprError(f"{what} {key!r}: empty chunk (leading, trailing or doubled '/')")
        bad = sorted(_FORBIDDEN.intersection(chunk))
        if bad:
            raise KeyExprError(f"{what} {key!r}: chunk {chunk!r} contains {' '.join(bad)} "
                               "(wildcards are not allowed in a publication key)")
        if any(c.isspace() or not c.isprintable() for c in chunk):
            raise KeyExprError(f"{what} {key!r}: chunk {chunk!r} contains whitespace or control characters")
        if chunk.startswith("@"):
            raise KeyExprError(f"{what} {key!r}: chunk {chunk!r} starts with '@' (reserved by Zenoh)")
    return key


def new_run_id() -> str:
    """A fresh run id: UTC time to the second plus the process id, e.g. ``20250101T120000Z-4242``."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + f"-{os.getpid()}"


@dataclass(frozen=True)
class Keys:
    """All key expressions of one run.

    Parameters
    ----------
    prefix : str
        Concrete key expression every key of the run lives under.
    """

    prefix: str

    def __post_init__(self):
        validate_key(self.prefix, "key prefix")

    @classmethod
    def for_run(cls, run_id: str, root: str = ROOT) -> Keys:
        """Keys under the default prefix ``<root>/<run_id>`` (``run_id`` may not contain '/')."""
        validate_key(root, "key root")
        if isinstance(run_id, str) and "/" in run_id:
            raise KeyExprError(f"run id {run_id!r} must be a single key chunk (no '/')")
        validate_key(run_id, "run id")
        return cls(f"{root}/{run_id}")

    def _join(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    @property
    def imu(self) -> str:
        return self._join("sensors", "imu")

    @property
    def attitude(self) -> str:
        return self._join("sensors", "attitude")

    @property
    def dgps(self) -> str:
        return self._join("sensors", "dgps")

    @property
    def fins(self) -> str:
        return self._join("cmd", "fins")

    @property
    def truth(self) -> str:
        return self._join("truth", "state")

    @property
    def step(self) -> str:
        return self._join("sync", "step")

    @property
    def lockstep(self) -> str:
        """A lockstep step in one payload: the frames the sensor keys would carry one by one, then
        the step marker (:func:`link.transport.split_frames` takes it apart). One put per step
        instead of five: a Zenoh put costs ~35 us of the publishing thread here."""
        return self._join("sync", "lockstep")

    def heartbeat(self, component: str) -> str:
        """Heartbeat key of one component (a single chunk, e.g. ``"plant"``)."""
        if isinstance(component, str) and "/" in component:
            raise KeyExprError(f"component name {component!r} must be a single key chunk (no '/')")
        return self._join("heartbeat", validate_key(component, "component name"))

    def telemetry(self, name: str) -> str:
        """Key of one telemetry channel; ``name`` may have several chunks (``"fc/estimate"``)."""
        return self._join("telemetry", validate_key(name, "telemetry name"))

    def of(self, stream: str) -> str:
        """Key of a stream by name (the values of :class:`link.messages.Stream` except heartbeat)."""
        try:
            return getattr(self, _STREAM_KEYS[stream])
        except KeyError:
            raise KeyExprError(f"no fixed key for stream {stream!r}; known: {sorted(_STREAM_KEYS)}") from None

    # subscription patterns -------------------------------------------------------------------
    @property
    def sensors_all(self) -> str:
        return self._join("sensors", "*")

    @property
    def heartbeat_all(self) -> str:
        return self._join("heartbeat", "*")

    @property
    def telemetry_all(self) -> str:
        return self._join("telemetry", "**")

    @property
    def everything(self) -> str:
        """Everything of this run (what the recorder subscribes to)."""
        return self._join("**")


_STREAM_KEYS = {"imu": "imu", "attitude": "attitude", "dgps": "dgps", "fins": "fins", "truth": "truth",
                "step": "step"}
