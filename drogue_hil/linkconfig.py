"""The link settings of a run: impairment profiles (files and flags) and the command-signing key."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from link.impairments import NONE, LinkProfile, LinkProfileError
from link.signing import SigningKey, SigningKeyError

from .config import CONFIG_DIR, Config, resolve_named_toml
from .schema import ConfigError, read_toml

PROFILE_DIR = CONFIG_DIR / "links"
_DIRECTIONS = ("up", "down")


def resolve_profile_path(name_or_path: str) -> Path:
    """A profile file: a path as given, or a name under ``configs/links/``."""
    return resolve_named_toml(name_or_path, PROFILE_DIR, "link profile", name_or_path, "link.profile")


def load_profiles(name_or_path: str) -> tuple[LinkProfile, LinkProfile]:
    """``(up, down)`` from a profile file with ``[up]`` and/or ``[down]`` tables ('' = no impairment).

    ``up`` is plant -> controller (sensor frames), ``down`` controller -> plant (fin commands); a
    missing table means that direction is unimpaired.
    """
    if not name_or_path:
        return NONE, NONE
    path = resolve_profile_path(name_or_path)
    raw = read_toml(path)
    unknown = sorted(set(raw) - set(_DIRECTIONS))
    if unknown:
        raise ConfigError(path, unknown[0], "unknown table; a link profile has [up] and [down]")
    out = []
    for d in _DIRECTIONS:
        try:
            out.append(LinkProfile.from_dict(raw.get(d, {}), f"{path} [{d}]"))
        except LinkProfileError as e:
            raise ConfigError(path, f"{d}.{e.key}", f"{e.value!r}: {e.problem}") from None
    return out[0], out[1]


def with_flags(profile: LinkProfile, latency_ms: float | None, jitter_ms: float | None,
               loss: float | None) -> LinkProfile:
    """``profile`` with the command-line overrides that were given (applied to both directions)."""
    changes = {k: v for k, v in (("latency_ms", latency_ms), ("jitter_ms", jitter_ms), ("loss_prob", loss))
               if v is not None}
    if not changes:
        return profile
    try:
        return dataclasses.replace(profile, **changes)
    except LinkProfileError as e:
        flag = {"latency_ms": "--latency-ms", "jitter_ms": "--jitter-ms", "loss_prob": "--loss"}[e.key]
        raise ValueError(f"{flag} {e.value!r}: {e.problem}") from None


def run_profiles(cfg: Config, profile: str | None = None, latency_ms=None, jitter_ms=None, loss=None):
    """``(up, down)`` of a run: the named profile (default the config's ``link.profile``) plus flags."""
    up, down = load_profiles(cfg.link.profile if profile is None else profile)
    return with_flags(up, latency_ms, jitter_ms, loss), with_flags(down, latency_ms, jitter_ms, loss)


def signing_key(cfg: Config) -> SigningKey:
    """The command-signing key: from ``link.signing_key_file`` if set, else from the variable it names.

    The config loader has made a file's relative ``signing_key_file`` absolute (relative to the
    file that set it); one still relative here came from ``--set`` and is taken from the current
    directory.

    Raises
    ------
    ConfigError
        Naming ``cfg.source``, ``link.signing_key_file`` and the key file when the file is missing,
        empty, not a regular file, readable or writable by group or others, or holds no key.
    ValueError
        When the variable is not set or holds no key.
    """
    if cfg.link.signing_key_file:
        try:
            return SigningKey.from_file(Path(cfg.link.signing_key_file).expanduser())
        except SigningKeyError as e:
            raise ConfigError(cfg.source, "link.signing_key_file", str(e)) from None
    try:
        var = cfg.link.signing_key_env
        if var not in os.environ:
            raise ValueError(f"no command-signing key: set ${var} to 64 hex digits (e.g. "
                             f"`export {var}=$(python -c 'import secrets; print(secrets.token_hex(32))')`) "
                             f"or give link.signing_key_file in {cfg.source}; `drogue-hil run` makes one per run")
        return SigningKey.from_env(var)
    except SigningKeyError as e:
        raise ValueError(f"{cfg.source}: signing key: {e}") from None
