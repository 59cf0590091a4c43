"""MAVLink 2 message signing: keys, and wiring pymavlink's own signing into a MAVLink object.

Fin commands travel signed (MAVLink 2 signing: a 32-byte secret key, a link id, and a 48-bit
timestamp in units of 10 us since 2015-01-01 UTC that must increase on every frame of a stream).
The arithmetic is pymavlink's (``MAVLink_message.sign_packet``, ``MAVLink.check_signature``); this
module only manages keys and the signing state.

Key sources
-----------
* a file holding either the 32 raw key bytes, or 64 hexadecimal digits (surrounding whitespace
  allowed, e.g. a trailing newline): :meth:`SigningKey.from_file`. The file must be a non-empty
  regular file that neither group nor others may read or write (``chmod 600 FILE``), as ssh
  demands of a private key: a key others can read lets them forge commands;
* an environment variable holding 64 hexadecimal digits, its name given in the configuration
  (default :data:`DEFAULT_KEY_ENV`): :meth:`SigningKey.from_env`;
* a fresh random key per run: :func:`generate_key` (the launcher hands it to its children through
  the environment variable).

Whatever the source, that key is the run's *secret*. Every key used on the wire is derived from
it with HKDF-SHA256 (:func:`hkdf_sha256`, salt :data:`RUN_KEY_SALT`), in three steps:

1. the run key, info the run's key prefix (:meth:`SigningKey.for_run`): frames captured under one
   prefix are refused under every other;
2. one key per direction of the link, info ``b"up"`` / ``b"down"`` (:meth:`SigningKey.for_direction`,
   :class:`LinkKeys`): the plant signs with the up key, the controller with the down key, and the
   recorder, given the up key alone, verifies the plant's frames without being able to forge a
   command;
3. one key per direction and session, info ``b"session"`` and the nonces the plant and the
   controller drew at start and exchanged when they met (:meth:`SigningKey.for_session`; the
   handshake is :mod:`link.handshake`): frames captured in one session are refused in every
   other, even on the same prefix with the same secret. Only the meeting heartbeats are signed
   with the direction keys of step 2.

pymavlink behaviour worth knowing (measured, see docs/physics.md): a receiver *without* a key accepts
signed frames without checking them, so the command receiver must always be given the key.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

KEY_LEN = 32
#: Environment variable the launcher uses to pass the per-run key to its child processes.
DEFAULT_KEY_ENV = "DROGUE_HIL_SIGNING_KEY"
#: MAVLink signing epoch, 2015-01-01T00:00:00Z, in Unix seconds.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
#: A new stream is accepted if its timestamp is at most this far behind the receiver's (pymavlink's
#: rule, in 10 us units): 60 s.
NEW_STREAM_WINDOW = 6000 * 1000


#: HKDF salt of the per-run link keys (:meth:`SigningKey.for_run`, :meth:`SigningKey.for_direction`)
RUN_KEY_SALT = b"drogue-hil link key v1"
#: The two directions of a run's link, each with a key of its own (:meth:`SigningKey.for_direction`):
#: plant to controller and recorder, controller to plant.
DIRECTIONS = ("up", "down")


def hkdf_sha256(ikm: bytes, salt: bytes, info: bytes, length: int) -> bytes:
    """HKDF (RFC 5869) with HMAC-SHA256: extract ``PRK = HMAC(salt, ikm)``, then expand
    ``T(i) = HMAC(PRK, T(i-1) | info | i)`` to ``length`` bytes (at most 255 * 32)."""
    if not 0 < length <= 255 * 32:
        raise ValueError(f"HKDF-SHA256 gives 1 to {255 * 32} bytes, asked for {length}")
    prk = hmac.new(salt or bytes(32), ikm, hashlib.sha256).digest()
    out, block = b"", b""
    for i in range(1, -(-length // 32) + 1):
        block = hmac.new(prk, block + info + bytes([i]), hashlib.sha256).digest()
        out += block
    return out[:length]


#: Bits of a session nonce: the HEARTBEAT field that carries it (``custom_mode``) is a uint32.
NONCE_BITS = 32


def new_nonce() -> int:
    """A fresh session nonce from the OS's cryptographic random source (0 .. 2**32 - 1)."""
    return secrets.randbits(NONCE_BITS)


class SigningKeyError(ValueError):
    """A signing key could not be loaded; the message names the source."""


@dataclass(frozen=True, repr=False)
class SigningKey:
    """A 32-byte MAVLink 2 secret key. Its ``repr`` never shows the key."""

    secret: bytes = field(repr=False)

    def __post_init__(self):
        if not isinstance(self.secret, bytes | bytearray) or len(self.secret) != KEY_LEN:
            n = len(self.secret) if isinstance(self.secret, bytes | bytearray) else type(self.secret).__name__
            raise SigningKeyError(f"a MAVLink signing key is {KEY_LEN} bytes, got {n}")
        object.__setattr__(self, "secret", bytes(self.secret))

    def __repr__(self) -> str:
        return "SigningKey(<32 bytes hidden>)"

    @classmethod
    def generate(cls) -> SigningKey:
        """A fresh key from the OS's cryptographic random source."""
        return cls(secrets.token_bytes(KEY_LEN))

    @classmethod
    def from_hex(cls, text: str, source: str = "<string>") -> SigningKey:
        """Parse 64 hexadecimal digits (surrounding whitespace ignored)."""
        digits = text.strip()
        if len(digits) != 2 * KEY_LEN:
            raise SigningKeyError(f"{source}: expected {2 * KEY_LEN} hex digits, got {len(digits)} characters")
        try:
            return cls(bytes.fromhex(digits))
        except ValueError:
            raise SigningKeyError(f"{source}: not a hexadecimal key") from None

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> SigningKey:
        """Read a key file: exactly 32 raw bytes, or 64 hex digits (whitespace allowed).

        Raises
        ------
        SigningKeyError
            Naming the file, when it does not exist or cannot be opened, is not a regular file, is
            readable or writable by group or others (``mode & 0o077``; the message gives the mode in
            octal and the fix, ``chmod 600 FILE``), is empty, or holds neither form of a key.
        """
        path = Path(path)
        try:
            # O_NONBLOCK: opening a FIFO must not wait for a writer; fstat on the open file, not a
            # stat of the name, so the checks and the read see the same file
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        except FileNotFoundError:
            raise SigningKeyError(f"signing key file {path} does not exist") from None
        except OSError as e:
            raise SigningKeyError(f"signing key file {path}: {e.strerror or e}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise SigningKeyError(f"signing key file {path} is not a regular file "
                                      f"(it is {_file_kind(st.st_mode)})")
            if st.st_mode & 0o077:
                raise SigningKeyError(f"signing key file {path} has mode {stat.S_IMODE(st.st_mode):04o}: "
                                      f"group or others may read or write it; make it private to its "
                                      f"owner: chmod 600 {path}")
            with os.fdopen(os.dup(fd), "rb") as f:
                data = f.read()
        except OSError as e:
            raise SigningKeyError(f"signing key file {path}: {e.strerror or e}") from None
        finally:
            os.close(fd)
        if not data:
            raise SigningKeyError(f"signing key file {path} is empty (expected {KEY_LEN} raw bytes "
                                  f"or {2 * KEY_LEN} hex digits)")
        if len(data) == KEY_LEN:
            return cls(data)
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            text = None
        if text is None or len(text.strip()) != 2 * KEY_LEN:
            raise SigningKeyError(f"signing key file {path}: {len(data)} bytes is neither {KEY_LEN} raw bytes "
                                  f"nor {2 * KEY_LEN} hex digits")
        return cls.from_hex(text, source=f"signing key file {path}")

    @classmethod
    def from_env(cls, var: str = DEFAULT_KEY_ENV, environ: dict[str, str] | None = None) -> SigningKey:
        """Read a hex key from environment variable ``var``."""
        env = os.environ if environ is None else environ
        if var not in env:
            raise SigningKeyError(f"environment variable {var} (signing key) is not set")
        return cls.from_hex(env[var], source=f"environment variable {var}")

    def hex(self) -> str:
        """The key as 64 hex digits (for passing to a child process)."""
        return self.secret.hex()

    def for_run(self, run_prefix: str) -> SigningKey:
        """The link key of one run: HKDF-SHA256 (RFC 5869) of this secret, salt
        :data:`RUN_KEY_SALT`, info the run's key prefix (``<key_root>/<run id>``), 32 bytes.

        Every process of a run derives it from the same secret and the prefix it is given, so
        the workflow stays one secret and one prefix; a frame signed in another run (another
        prefix) never verifies, whatever secret both runs share.
        """
        if not isinstance(run_prefix, str) or not run_prefix:
            raise SigningKeyError(f"a run's key needs its key prefix, got {run_prefix!r}")
        return SigningKey(hkdf_sha256(self.secret, RUN_KEY_SALT, run_prefix.encode(), KEY_LEN))

    def for_direction(self, direction: str) -> SigningKey:
        """The key of one direction of a run's link, from the run's key (:meth:`for_run`):
        HKDF-SHA256 with info ``direction``, one of :data:`DIRECTIONS`.

        ``"up"`` signs what the plant sends (sensor frames, step markers, its heartbeats, truth),
        ``"down"`` what the controller sends (fin commands, its heartbeats). A process given only
        the up key (the recorder) verifies the plant's frames and cannot forge a command.
        """
        if direction not in DIRECTIONS:
            raise SigningKeyError(f"a link direction is one of {DIRECTIONS}, got {direction!r}")
        return SigningKey(hkdf_sha256(self.secret, RUN_KEY_SALT, direction.encode(), KEY_LEN))

    def for_session(self, plant_nonce: int, controller_nonce: int) -> SigningKey:
        """The key of one direction for one session (one meeting of a plant and a controller):
        HKDF-SHA256 of this direction key (:meth:`for_direction`), info ``b"session"`` and the two
        nonces as big-endian uint32, the plant's first (:mod:`link.handshake`).

        Each side draws its own nonce at start, so a frame signed in another session never
        verifies in this one, on the same prefix with the same secret.
        """
        for name, n in (("plant", plant_nonce), ("controller", controller_nonce)):
            if type(n) is not int or not 0 <= n < 1 << NONCE_BITS:
                raise SigningKeyError(f"a session nonce is an int in 0..2**{NONCE_BITS}-1, got {name} {n!r}")
        info = b"session" + plant_nonce.to_bytes(4, "big") + controller_nonce.to_bytes(4, "big")
        return SigningKey(hkdf_sha256(self.secret, RUN_KEY_SALT, info, KEY_LEN))

    def write(self, path: str | os.PathLike) -> Path:
        """Write the key as hex to a new file readable by the owner only (mode 0600)."""
        path = Path(path)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.fchmod(fd, 0o600)  # O_CREAT's mode does not apply to a file that already exists
        with os.fdopen(fd, "w") as f:
            f.write(self.hex() + "\n")
        return path


@dataclass(frozen=True, repr=False)
class LinkKeys:
    """The keys of both directions of a link: ``up`` signs what the plant sends, ``down`` what the
    controller sends. The plant signs with ``up`` and verifies with ``down``; the controller the
    reverse; a recorder holds ``up`` alone."""

    up: SigningKey
    down: SigningKey

    def __repr__(self) -> str:
        return "LinkKeys(<hidden>)"

    @classmethod
    def of_run(cls, run_key: SigningKey) -> LinkKeys:
        """The two direction keys of a run (:meth:`SigningKey.for_direction` of its run key)."""
        return cls(run_key.for_direction("up"), run_key.for_direction("down"))

    @classmethod
    def single(cls, key: SigningKey) -> LinkKeys:
        """One key for both directions (a link whose ends hold the same key, e.g. a test's)."""
        return cls(key, key)

    @classmethod
    def coerce(cls, keys: LinkKeys | SigningKey) -> LinkKeys:
        """``keys`` itself, or a single :class:`SigningKey` as :meth:`single`."""
        if isinstance(keys, LinkKeys):
            return keys
        if isinstance(keys, SigningKey):
            return cls.single(keys)
        raise TypeError(f"expected LinkKeys or SigningKey, got {type(keys).__name__}")

    def session(self, plant_nonce: int, controller_nonce: int) -> LinkKeys:
        """Both keys for the session of these nonces (:meth:`SigningKey.for_session`)."""
        return LinkKeys(self.up.for_session(plant_nonce, controller_nonce),
                        self.down.for_session(plant_nonce, controller_nonce))


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return f"file type {stat.S_IFMT(mode):o}"


def generate_key() -> SigningKey:
    """A fresh per-run key (alias of :meth:`SigningKey.generate`)."""
    return SigningKey.generate()


def load_key(*, path: str | os.PathLike | None = None, env: str | None = None) -> SigningKey:
    """Load the key from exactly one of a file ``path`` or an environment variable ``env``."""
    if (path is None) == (env is None):
        raise SigningKeyError("give exactly one signing key source: a key file or an environment variable")
    return SigningKey.from_file(path) if path is not None else SigningKey.from_env(env)


def signing_timestamp(unix_time_s: float | None = None) -> int:
    """MAVLink signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time (default: now)."""
    t = time.time() if unix_time_s is None else unix_time_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * 100_000))


def configure_sender(m: mav.MAVLink, key: SigningKey, *, link_id: int = 0, timestamp: int | None = None) -> None:
    """Make ``m`` sign every frame it packs.

    Parameters
    ----------
    m : MAVLink
        The sender's protocol object.
    key : SigningKey
    link_id : int
        0..255, identifies the link; replay state is kept per (link_id, system, component).
    timestamp : int, optional
        First signing timestamp (10 us units since 2015); default: the wall clock now. pymavlink
        then adds one per frame, so the stream's timestamps strictly increase.
    """
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id must be in 0..255, got {link_id}")
    m.signing.secret_key = key.secret
    m.signing.link_id = link_id
    m.signing.timestamp = signing_timestamp() if timestamp is None else int(timestamp)
    m.signing.sign_outgoing = True


def configure_receiver(m: mav.MAVLink, key: SigningKey, *, timestamp: int | None = None) -> None:
    """Make ``m`` verify signatures and reject unsigned frames.

    ``timestamp`` (default: now) is the receiver's own clock: a stream it has not seen is accepted
    only if its first timestamp is at most 60 s older, so old recordings cannot be replayed into a
    fresh receiver.
    """
    m.signing.secret_key = key.secret
    m.signing.sign_outgoing = False
    m.signing.allow_unsigned_callback = None
    m.signing.timestamp = signing_timestamp() if timestamp is None else int(timestamp)


class SignatureChecker:
    """Tells a forged signature from a genuine but replayed one, with pymavlink's own check.

    pymavlink rejects a stale timestamp before it looks at the hash, so its counters cannot say
    why a frame failed. This runs ``check_signature`` on a scratch object with empty replay state.
    """

    def __init__(self, key: SigningKey):
        self._m = mav.MAVLink(None)
        self._m.signing.secret_key = key.secret

    def authentic(self, frame: bytes | bytearray, system_id: int, component_id: int) -> bool:
        """True when ``frame`` (a complete signed frame) carries a valid signature for the key."""
        self._m.signing.stream_timestamps.clear()
        self._m.signing.timestamp = 0
        return bool(self._m.check_signature(bytearray(frame), system_id, component_id))
