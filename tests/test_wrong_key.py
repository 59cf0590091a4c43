"""Plant and controller started by hand with different secrets (two terminals, one key mistyped):
neither meets the other, and each says why when its meeting times out, instead of a bare "no
controller" or "no plant"."""

from __future__ import annotations

import os
import subprocess
import sys

from link.signing import SigningKey
from link.transport import free_tcp_endpoint

#: long enough that each side's meeting overlaps the other's however slowly a busy machine starts
#: them (the plant's set-up takes seconds more than the controller's); both wait it out
MEET_TIMEOUT_S = 15.0


def test_a_wrong_key_is_named_when_the_meeting_times_out(tmp_path):
    endpoint = free_tcp_endpoint()
    cli = [sys.executable, "-m", "drogue_hil.cli"]
    common = ["wake", "--mode", "lockstep", "--duration", "0.2", "--prefix", "drogue/wrong-key",
              "--set", f"link.meet_timeout_s={MEET_TIMEOUT_S:g}"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    procs = {}
    try:
        procs["plant"] = subprocess.Popen(cli + ["plant", *common, "--zenoh-listen", endpoint], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE, text=True,
                                          env=dict(env, DROGUE_HIL_SIGNING_KEY=SigningKey.generate().hex()))
        procs["controller"] = subprocess.Popen(cli + ["controller", *common, "--zenoh-connect", endpoint],
                                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                               env=dict(env, DROGUE_HIL_SIGNING_KEY=SigningKey.generate().hex()))
        out = {name: p.communicate(timeout=180) for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    for name, peer in (("plant", "controller"), ("controller", "plant")):
        assert procs[name].returncode != 0, out[name][1][-2000:]
        err = out[name][1]
        assert f"meeting heartbeats from the {peer} failed their signature check" in err, err[-2000:]
        assert "same signing key" in err and "--prefix" in err
