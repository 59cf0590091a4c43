"""What both laws share: the command they return, the measurement mapping they take, the watchdog
they build from the gains."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numpy as np

from flight_controller.gains import Gains
from flight_controller.watchdog import Mode, Watchdog

#: group name -> (sample stamp, int ns; measurement vector (m_g,) in the group's units)
Measurements = Mapping[str, tuple[int, np.ndarray]]


@dataclass(frozen=True, eq=False)
class Command:
    """The law's output for one tick.

    Attributes
    ----------
    t_ns : int
        Tick time the command was computed for (the caller's ``now_ns``).
    u_rad : ndarray, shape (p,)
        Shaft angle commands in [0, 2*pi) rad (for telemetry).
    u_bam : ndarray of int64, shape (p,)
        The same as binary angles in [0, 2**32) (for the wire).
    mode : Mode
    x_hat : ndarray, shape (n,)
        State estimate after this tick's corrections (deviation from trim, state units).
    used, stale, rejected : tuple of str
        Groups fused this tick; groups whose newest valid sample is older than their timeout;
        groups whose sample this tick was invalid.
    """

    t_ns: int
    u_rad: np.ndarray
    u_bam: np.ndarray
    mode: Mode
    x_hat: np.ndarray
    used: tuple[str, ...]
    stale: tuple[str, ...]
    rejected: tuple[str, ...]


def fast_command(**fields) -> Command:
    """A :class:`Command` from all its fields, without the frozen dataclass's ``__init__`` (one
    ``object.__setattr__`` per field): the fixed law builds one every tick."""
    command = object.__new__(Command)
    command.__dict__.update(fields)
    return command


class RawCommand(NamedTuple):
    """Integer result of :meth:`flight_controller.law.FixedCore.step` (state in the core's Q format)."""

    t_ns: int
    u_bam: np.ndarray
    mode: Mode
    x_raw: np.ndarray
    used: tuple[str, ...]
    stale: tuple[str, ...]
    rejected: tuple[str, ...]


def unknown_groups(measurements: Mapping, names: tuple[str, ...]) -> None:
    """Raise ValueError if ``measurements`` names a group the gains do not define."""
    unknown = sorted(set(measurements) - set(names))
    if unknown:
        raise ValueError(f"unknown measurement group(s) {unknown}; the gains define {list(names)}")


def make_watchdog(gains: Gains, failsafe_timeout_s: float) -> Watchdog:
    """The watchdog of ``gains``'s groups, FAILSAFE when the failsafe group is older than
    ``failsafe_timeout_s`` (s; not shorter than that group's own timeout)."""
    fs = gains.group(gains.failsafe_group)
    if failsafe_timeout_s < fs.timeout_s:
        raise ValueError(f"failsafe_timeout_s = {failsafe_timeout_s} s is shorter than the timeout "
                         f"of the failsafe group {fs.name!r} ({fs.timeout_s} s)")
    return Watchdog(gains.group_names, [round(g.timeout_s * 1e9) for g in gains.groups],
                    gains.failsafe_index, round(failsafe_timeout_s * 1e9))
