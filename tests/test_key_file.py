"""The command-signing key file: refused unless a private, non-empty regular file; a relative
``link.signing_key_file`` is relative to the config file that sets it; ``run`` checks it first."""

import os
import stat
from pathlib import Path

import pytest

from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.linkconfig import signing_key
from drogue_hil.schema import ConfigError
from link.signing import SigningKey, SigningKeyError

KEY = SigningKey(bytes(range(32)))
OTHER = SigningKey(bytes(range(100, 132)))
WAKE = resolve_scenario_path("wake").resolve()


def key_file(path: Path, key: SigningKey = KEY, mode: int = 0o600, raw: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(key.secret if raw else (key.hex() + "\n").encode())
    path.chmod(mode)
    return path


def scenario(path: Path, link_key_file: str, base: Path = WAKE) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'base = "{base}"\n\n[link]\nsigning_key_file = "{link_key_file}"\n')
    return path


def cfg_with_file(path: Path):
    return load_config(WAKE, overrides=[f"link.signing_key_file={str(path)!r}"])


# --- the file itself ---------------------------------------------------------------------------

@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602, 0o666, 0o700 | 0o070])
def test_group_or_other_access_is_refused_naming_file_mode_and_fix(tmp_path, mode):
    p = key_file(tmp_path / "run.key", mode=mode)
    with pytest.raises(SigningKeyError) as e:
        SigningKey.from_file(p)
    msg = str(e.value)
    assert str(p) in msg and f"mode {mode:04o}" in msg and f"chmod 600 {p}" in msg


@pytest.mark.parametrize("mode", [0o600, 0o400, 0o700])
@pytest.mark.parametrize("raw", [False, True])
def test_owner_only_file_is_accepted(tmp_path, mode, raw):
    assert SigningKey.from_file(key_file(tmp_path / "run.key", mode=mode, raw=raw)) == KEY


def test_write_makes_an_existing_world_readable_file_private(tmp_path):
    p = key_file(tmp_path / "run.key", OTHER, mode=0o644)
    KEY.write(p)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600 and SigningKey.from_file(p) == KEY


def test_missing_empty_and_non_regular_files_are_refused(tmp_path):
    missing = tmp_path / "no_such.key"
    with pytest.raises(SigningKeyError, match="does not exist") as e:
        SigningKey.from_file(missing)
    assert str(missing) in str(e.value)

    empty = tmp_path / "empty.key"
    empty.write_bytes(b"")
    empty.chmod(0o600)
    with pytest.raises(SigningKeyError, match="is empty") as e:
        SigningKey.from_file(empty)
    assert str(empty) in str(e.value)

    folder = tmp_path / "dir.key"
    folder.mkdir(mode=0o700)
    with pytest.raises(SigningKeyError, match="not a regular file.*a directory") as e:
        SigningKey.from_file(folder)
    assert str(folder) in str(e.value)

    fifo = tmp_path / "fifo.key"
    os.mkfifo(fifo, 0o600)  # opened without a writer: must be refused, not wait
    with pytest.raises(SigningKeyError, match="not a regular file.*a FIFO"):
        SigningKey.from_file(fifo)


# --- through the configuration -----------------------------------------------------------------

@pytest.mark.parametrize("make, problem", [
    (lambda p: key_file(p, mode=0o644), "mode 0644"),
    (lambda p: p, "does not exist"),
    (lambda p: key_file(p, SigningKey(b"\0" * 32), mode=0o600).write_bytes(b"") or p, "is empty"),
    (lambda p: p.mkdir(mode=0o700) or p, "not a regular file"),
])
def test_config_errors_name_the_key_the_file_and_the_problem(tmp_path, make, problem):
    p = make(tmp_path / "run.key")
    cfg = cfg_with_file(p)
    with pytest.raises(ConfigError) as e:
        signing_key(cfg)
    assert e.value.key == "link.signing_key_file"
    assert "link.signing_key_file" in str(e.value) and str(p) in str(e.value) and problem in str(e.value)


def test_relative_path_is_relative_to_the_scenario_file(tmp_path, monkeypatch):
    key_file(tmp_path / "scen" / "keys" / "run.key", KEY)
    key_file(tmp_path / "cwd" / "keys" / "run.key", OTHER)  # what a cwd-relative reading would find
    monkeypatch.chdir(tmp_path / "cwd")
    cfg = load_config(scenario(tmp_path / "scen" / "s.toml", "keys/run.key"))
    assert cfg.link.signing_key_file == str(tmp_path / "scen" / "keys" / "run.key")
    assert signing_key(cfg) == KEY


def test_relative_path_in_a_base_file_is_relative_to_the_base(tmp_path, monkeypatch):
    key_file(tmp_path / "base" / "run.key", KEY)
    key_file(tmp_path / "scen" / "run.key", OTHER)
    monkeypatch.chdir(tmp_path)
    scenario(tmp_path / "base" / "b.toml", "run.key")
    s = tmp_path / "scen" / "s.toml"
    s.write_text('base = "../base/b.toml"\n[scenario]\nseed = 3\n')
    assert signing_key(load_config(s)) == KEY


def test_relative_path_in_a_profile_is_relative_to_the_profile(tmp_path, monkeypatch):
    key_file(tmp_path / "prof" / "run.key", KEY)
    key_file(tmp_path / "run.key", OTHER)
    monkeypatch.chdir(tmp_path)
    prof = tmp_path / "prof" / "p.toml"
    prof.write_text('[link]\nsigning_key_file = "run.key"\n')
    cfg = load_config(WAKE, profile=str(prof))
    assert cfg.link.signing_key_file == str(tmp_path / "prof" / "run.key") and signing_key(cfg) == KEY


def test_relative_set_value_is_relative_to_the_current_directory(tmp_path, monkeypatch):
    key_file(tmp_path / "keys" / "run.key", KEY)
    monkeypatch.chdir(tmp_path)
    cfg = load_config(scenario(tmp_path / "elsewhere" / "s.toml", "nothing/here.key"),
                      overrides=["link.signing_key_file=keys/run.key"])
    assert signing_key(cfg) == KEY


# --- the launcher ------------------------------------------------------------------------------

def test_launcher_refuses_a_bad_key_file_before_anything_exists(tmp_path):
    from drogue_hil.launcher import Launcher, RunOptions

    p = key_file(tmp_path / "run.key", mode=0o644)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="chmod 600"):
        Launcher(cfg_with_file(p), RunOptions(scenario=str(WAKE), mode="lockstep", out_dir=out, quiet=True))
    assert not out.exists()  # no output folder, so certainly no child


def test_launcher_hands_the_file_key_to_its_children(tmp_path):
    from drogue_hil.launcher import Launcher, RunOptions

    p = key_file(tmp_path / "run.key", KEY)
    opt = RunOptions(scenario=str(WAKE), mode="lockstep", out_dir=tmp_path / "out", quiet=True)
    assert Launcher(cfg_with_file(p), opt).signing_key == KEY
    a, b = (Launcher(load_config(WAKE), opt).signing_key for _ in range(2))
    assert a != b and KEY not in (a, b)  # without a file: a fresh key per run
