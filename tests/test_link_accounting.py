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


def _launcher(tmp_path, reports: dict, children: dict | None = None):
    """A launcher whose children left ``reports`` (name -> report or None) and are ``children``."""
    from drogue_hil.launcher import Launcher, RunOptions

    cfg = load_config(resolve_scenario_path("wake"))
    launcher = Launcher(cfg, RunOptions(scenario="wake", mode="lockstep", out_dir=tmp_path, record=False, quiet=True))
    launcher._report = lambda name: reports.get(name)
    launcher.children = dict(children or {})
    return launcher


def _killed_child(tmp_path, name: str, report_text: str | None = None):
    """A launcher child whose process really died of SIGKILL (its report, if any, left behind)."""
    import subprocess
    import sys

    from drogue_hil.launcher import Child

    proc = subprocess.Popen([sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"])
    proc.wait(timeout=60)
    report = tmp_path / f"{name}.json"
    if report_text is not None:
        report.write_text(report_text)
    return Child(name=name, argv=[], report=report, log=tmp_path / f"{name}.log", proc=proc)


def test_a_missing_controller_report_leaves_its_counts_unknown_not_zero(reports, tmp_path):
    """A killed controller writes no report: what only it could count is null, what the plant saw
    stays counted, and the summary keeps every key of a complete one."""
    plant = dict(reports["plant"], seed=1)
    full = _launcher(tmp_path, {"plant": plant, "controller": reports["controller"]}).summary(1.0, None)
    killed = {"controller": _killed_child(tmp_path, "controller")}
    s = _launcher(tmp_path, {"plant": plant}, killed).summary(1.0, None)
    assert set(s) == set(full)
    up, down = s["link"]["up"], s["link"]["down"]
    assert up["sent"] == full["link"]["up"]["sent"] > 0 and up["received"] is None and up["lost"] is None
    assert down["sent"] is None and down["lost"] is None
    assert down["received"] == full["link"]["down"]["received"] > 0
    assert s["failsafe"]["controller_entries"] is None and s["failsafe_events"] is None
    assert s["failsafe"]["plant_events"] == full["failsafe"]["plant_events"]
    assert s["malformed_frames"] == {"commands": full["malformed_frames"]["commands"], "sensors": None}
    assert s["rejected_sensor_frames"] is None and full["rejected_sensor_frames"] == 0
    assert s["failed"] and any("controller ended (killed by SIGKILL)" in f for f in s["failures"])
    assert not full["failed"] and full["failures"] == [] and full["error"] is None


def test_a_missing_plant_report_still_gives_every_key(reports, tmp_path):
    plant = dict(reports["plant"], seed=1)
    full = _launcher(tmp_path, {"plant": plant, "controller": reports["controller"]}).summary(1.0, None)
    s = _launcher(tmp_path, {"controller": reports["controller"]}).summary(1.0, None)
    assert set(s) == set(full)
    assert s["peak_deviation_m"] is None and s["trajectory_digest"] is None and s["rejected_commands"] is None
    assert s["link"]["up"]["sent"] is None and s["link"]["down"]["received"] is None
    assert s["link"]["down"]["sent"] == reports["controller"]["commands_sent"]
    assert s["failed"] and s["failures"] == ["the plant wrote no report (see its log)"]


def test_a_killed_recorder_is_named_with_how_it_ended(reports, tmp_path):
    """The recorder's statistics of its last flush survive it, without a ``stopped_by``: the
    failure says how the process ended, not "stopped (None)"."""
    rec = _killed_child(tmp_path, "recorder", '{"keys": {}}')
    s = _launcher(tmp_path, {"plant": dict(reports["plant"], seed=1), "controller": reports["controller"],
                             "recorder": {"keys": {"telemetry/plant": {"seq_lost": 3}}}}, {"recorder": rec}).summary(1.0, None)
    published = sum(reports["plant"]["recorder_published"].values()) + sum(
        reports["controller"]["recorder_published"].values())
    assert published > 0 and s["telemetry_dropped"] == published  # the recorder saw none of them
    (cause,) = s["failures"]
    assert "recording incomplete: the recorder ended (killed by SIGKILL) without a word" in cause
    assert "None" not in cause


def test_the_human_summary_says_what_is_unknown_and_what_was_rejected(reports, tmp_path):
    from drogue_hil.commands.run import human

    plant = dict(reports["plant"], seed=1)
    ctrl = dict(reports["controller"], rejected={"unsigned": 2, "bad_signature": 0, "replayed": 1})
    text = human(_launcher(tmp_path, {"plant": plant, "controller": ctrl}).summary(1.0, None))
    assert "rejected frames from the plant 3 (unsigned 2, replayed 1)" in text
    assert "telemetry records dropped unknown" in text  # no recorder ran
    text = human(_launcher(tmp_path, {"plant": plant}).summary(1.0, None))
    assert "received unknown, lost unknown" in text and "fail-safe events unknown" in text


def test_dropped_telemetry_is_what_was_published_less_what_the_recorder_saw():
    from drogue_hil.launcher import _dropped_by_key

    plant = {"recorder_published": {"truth/state": 10, "telemetry/events": 3}}
    ctrl = {"recorder_published": {"telemetry/controller": 4, "telemetry/events": 2}}
    rec = {"keys": {"truth/state": {"frames": 9}, "telemetry/events": {"frames": 5},
                    "telemetry/controller": {"frames": 4}, "telemetry/other": {"frames": 7, "seq_lost": 2}}}
    assert _dropped_by_key(plant, ctrl, rec) == {"truth/state": 1, "telemetry/events": 0,
                                                 "telemetry/controller": 0, "telemetry/other": 2}
    # without the controller's report the shared events key is unknown, its own keys unreported
    assert _dropped_by_key(plant, None, rec) == {"truth/state": 1, "telemetry/other": 2}
    # records past the last one the recorder saw count too: nothing seen at all is all lost
    assert _dropped_by_key(plant, ctrl, {"keys": {}}) == {"truth/state": 10, "telemetry/events": 5,
                                                          "telemetry/controller": 4}
