"""MAVLink telemetry log (``.tlog``): the format pymavlink and QGroundControl read and write.

A ``.tlog`` is a plain concatenation of records, each::

    u64 big endian   receive time, microseconds since the Unix epoch
    N bytes          one raw MAVLink frame, exactly as it was on the wire

There is no file header, so a log cut short by a crash is still readable up to its last complete
record. ``pymavlink.mavutil.mavlink_connection(path)`` recognises the ``.tlog`` suffix and yields
each message with ``msg._timestamp`` set from the prefix (in seconds); it parses MAVLink 2 only when
the environment variable ``MAVLINK20=1`` is set before ``mavutil`` is first imported
(:func:`read_tlog` does that).
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from pathlib import Path
from typing import Self

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append MAVLink frames with their receive time to a ``.tlog`` file.

    Parameters
    ----------
    path : str or path-like
        File to create (truncated if it exists).

    Notes
    -----
    Not thread-safe: one writer, one thread (the recorder writes from its flush).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._f = open(self.path, "wb")  # noqa: SIM115 - held open across flushes, closed by close()
        self.frames = 0
        self.bytes = 0

    def write(self, frame: bytes | bytearray | memoryview, t_unix_us: int) -> None:
        """Append one frame received at ``t_unix_us`` (integer microseconds since the Unix epoch)."""
        if t_unix_us < 0:
            raise ValueError(f"tlog timestamp must be >= 0 us, got {t_unix_us}")
        self._f.write(_STAMP.pack(t_unix_us))
        self._f.write(frame)
        self.frames += 1
        self.bytes += _STAMP.size + len(frame)

    def flush(self) -> None:
        """Push what is buffered to the operating system (survives a crash of this process)."""
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_tlog(path: str | os.PathLike) -> list:
    """Every message of a ``.tlog`` as pymavlink parses it (``msg._timestamp`` in seconds).

    Raises
    ------
    FileNotFoundError
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tlog {path}: no such file")
    os.environ["MAVLINK20"] = "1"  # before mavutil's first import, or it speaks MAVLink 1 only
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        out = []
        while (msg := conn.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
        return out
    finally:
        conn.close()


def count_by_type(path: str | os.PathLike) -> Counter:
    """Message counts of a ``.tlog`` by MAVLink message name (e.g. ``"HIGHRES_IMU"``)."""
    return Counter(m.get_type() for m in read_tlog(path))
