"""The link counts reconcile exactly under the interleaving that used to break them.

A controller ticks on until it hears the plant's POWEROFF, so a command can leave it after the
plant's last step: the plant counted it nowhere and `run` reported one command "lost" that no
impairment had dropped. Here plant and controller run in one process over two Zenoh sessions on
loopback (lockstep, the shipped wake scenario), and a controller subclass forces that interleaving
deterministically: after the final step marker it sends two more commands before its POWEROFF.
"""

from __future__ import annotations

import threading

import pytest

from drogue_hil.config import load_config, resolve_scenario_path
from drogue_hil.plant_side import PlantSide
from drogue_hil.simulation import load_controller, setup_run
from flight_controller.process import ControllerLinkOptions, ControllerProcess
from flight_controller.runner import ControllerSide
from link.keys import Keys
from link.signing import SigningKey
from link.transport import free_tcp_endpoint, session
from plant.process import PlantLinkOptions, PlantProcess

DURATION_S = 0.3
EXTRA_COMMANDS = 2


class LateController(ControllerProcess):
    """A controller that is still ticking when the plant has finished: after the final step marker
    it sends ``EXTRA_COMMANDS`` more commands, then stops as usual (publisher, then POWEROFF)."""

    def _lockstep_loop(self) -> None:
        super()._lockstep_loop()
        for k in range(EXTRA_COMMANDS):
            self._send(self._last_tick_ns + (k + 1) * self.opt.tick_ns, None)


@pytest.fixture(scope="module")
def reports():
    cfg = load_config(resolve_scenario_path("wake"), overrides=[f"scenario.duration_s={DURATION_S}",
                                                               "link.mode=lockstep", "link.peer_timeout_s=30"])
    gains, law = load_controller(cfg)
    setup = setup_run(cfg, u_trim_rad=gains.u_trim_rad)
    key, keys, endpoint = SigningKey.generate(), Keys("drogue/accounting"), free_tcp_endpoint()
    out: dict = {}
    with session("peer", listen=[endpoint]) as zp, session("peer", listen=[], connect=[endpoint]) as zc:
        plant = PlantProcess(PlantSide(cfg, setup, telemetry=True), zp, keys, key,
                             PlantLinkOptions(mode="lockstep", peer_timeout_s=30.0, meet_timeout_s=60.0))
        ctrl = LateController(ControllerSide(law, gains.u_trim_rad, lockstep=True, groups=gains.group_names),
                              zc, keys, key, ControllerLinkOptions(mode="lockstep", peer_timeout_s=30.0,
                                                                   meet_timeout_s=60.0))

        def run_controller():
            out["controller"] = ctrl.run()

        th = threading.Thread(target=run_controller, daemon=True)
        th.start()
        try:
            out["plant"] = plant.run()
        finally:
            plant.close()
        th.join(60)
        assert not th.is_alive(), "the controller did not stop after the plant's POWEROFF"
    return out


def test_commands_sent_after_the_plants_end_are_received_not_lost(reports):
    plant, ctrl = reports["plant"], reports["controller"]
    steps = round(DURATION_S / 0.01)
    # one command per step but the final one, then the forced extra ones
    assert ctrl["commands_sent"] == steps - 1 + EXTRA_COMMANDS
    assert plant["commands_after_end"] == EXTRA_COMMANDS
    received = plant["commands"]["applied"] + plant["commands"]["stale"] + plant["commands_after_end"]
    injected = ctrl["down_injected"]
    assert injected["lost"] == 0 and injected["in_flight"] == 0
    assert ctrl["commands_sent"] - received == injected["lost"] + injected["in_flight"] == 0


def test_the_launcher_counts_them_as_received(reports, tmp_path):
    """`run`'s link summary from the same two reports: nothing lost."""
    from drogue_hil.launcher import Launcher, RunOptions

    cfg = load_config(resolve_scenario_path("wake"))
    launcher = Launcher(cfg, RunOptions(scenario="wake", mode="lockstep", out_dir=tmp_path, record=False, quiet=True))
    launcher._report = lambda name: {"plant": dict(reports["plant"], seed=1),
                                     "controller": reports["controller"]}.get(name)
    down = launcher.summary(1.0, None)["link"]["down"]
    assert down["sent"] == reports["controller"]["commands_sent"]
    assert down["received"] == down["sent"] and down["lost"] == 0
