"""Per-run link keys (issue 18): each run signs with HKDF-SHA256 of the user's secret and the
run's key prefix, so a frame captured in one run never verifies in another that shares the secret."""

from __future__ import annotations

import argparse

import pytest

from link.messages import Decoder, Encoder, Stream
from link.signing import LinkKeys, SignatureChecker, SigningKeyError, generate_key, hkdf_sha256

from test_link_messages import CONTROLLER, TS0, cmd

# RFC 5869, appendix A: test cases 1 and 3 (SHA-256)
RFC5869 = [
    (bytes([0x0B] * 22), bytes(range(13)), bytes(range(0xF0, 0xFA)), 42,
     "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865"),
    (bytes([0x0B] * 22), b"", b"", 42,
     "8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8"),
]


@pytest.mark.parametrize("ikm, salt, info, n, okm", RFC5869)
def test_hkdf_matches_rfc_5869(ikm, salt, info, n, okm):
    assert hkdf_sha256(ikm, salt, info, n).hex() == okm


def test_a_runs_key_depends_on_the_secret_and_the_prefix_only():
    secret = generate_key()
    a = secret.for_run("drogue/run-a")
    assert a == secret.for_run("drogue/run-a") and a != secret
    assert a != secret.for_run("drogue/run-b")
    assert a != generate_key().for_run("drogue/run-a")
    with pytest.raises(SigningKeyError, match="prefix"):
        secret.for_run("")


def test_a_command_signed_in_one_run_is_refused_in_the_next():
    secret = generate_key()  # the README's exported key, reused across runs
    run_a, run_b = secret.for_run("drogue/run-a"), secret.for_run("drogue/run-b")
    frame = Encoder(CONTROLLER, key=run_a, signing_timestamp=TS0).encode(cmd(0))
    assert SignatureChecker(run_a).authentic(frame, *CONTROLLER.address)
    assert not SignatureChecker(run_b).authentic(frame, *CONTROLLER.address)
    dec = Decoder(Stream.FINS, key=run_b, signing_timestamp=TS0)
    assert dec.decode(frame) is None


def test_the_process_commands_sign_with_the_runs_key(monkeypatch):
    from drogue_hil.commands._process_args import process_link
    from drogue_hil.config import load_config, resolve_scenario_path

    secret = generate_key()
    monkeypatch.setenv("DROGUE_HIL_SIGNING_KEY", secret.hex())
    cfg = load_config(resolve_scenario_path("wake"))
    args = argparse.Namespace(link_profile=None, latency_ms=None, jitter_ms=None, loss=None, prefix="drogue/run-x")
    key, _, _, keys = process_link(args, cfg)
    run_key = secret.for_run("drogue/run-x")
    assert keys.prefix == "drogue/run-x" and isinstance(key, LinkKeys)
    # the run's two direction keys, each other than the run key and the secret
    assert key.up == run_key.for_direction("up") and key.down == run_key.for_direction("down")
    assert len({key.up, key.down, run_key, secret}) == 4
