"""Synthetic run traffic at the bench's full signal rates, for tests and benchmarks.

The payloads are the real thing (MAVLink 2 frames from :class:`link.messages.Encoder`, records from
:func:`link.records.encode`); the values are smooth made-up signals, seeded. What was fed is kept
beside the payloads so that a test can compare what comes back out of a recording.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from link import records
from link.messages import Encoder
from link.samples import (
    CONTROLLER,
    PLANT,
    AttitudeSample,
    DgpsSample,
    FinCommand,
    FinMode,
    Heartbeat,
    ImuSample,
    State,
    TruthSample,
)
from link.signing import SigningKey

#: Full rates of the bench, Hz (docs/design.md, Messages): stream -> rate.
RATES_HZ = {"imu": 200, "attitude": 100, "dgps": 20, "fins": 100, "truth": 100, "plant": 100, "controller": 100}


@dataclass
class Traffic:
    """Payloads in publication order and what they carry.

    Attributes
    ----------
    payloads : list of (key_suffix, payload bytes, receive stamp ns)
        The receive stamp is the sample's t_ns in lockstep; in realtime the monotonic time it
        arrives: ``epoch_ns + t_ns + delay_ns[key][i]``.
    fed : dict of entity path -> (t_ns array (N,), values array (N, k)) for the scalar signals
    run_info : dict with ``reference_position_m``, ``settling_s``, ``capture_radius_m``, ``meta``
    delay_ns : dict of key suffix -> (N,) int64 one-way delay of each payload (realtime), ns
    """

    payloads: list = field(default_factory=list)
    fed: dict = field(default_factory=dict)
    run_info: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    delay_ns: dict = field(default_factory=dict)

    def feed(self, path: str, t_ns: int, value) -> None:
        ts, vs = self.fed.setdefault(path, ([], []))
        ts.append(t_ns)
        vs.append(np.atleast_1d(np.asarray(value, dtype=np.float64)).reshape(-1))


def _sender(key: str, record: bytes) -> str:
    """Who publishes ``record`` on ``key``: the key's sender, else (events) the record's source."""
    return records.SENDER_OF.get(key) or ("down" if records.decode(record).meta.get("source") == "controller"
                                          else "up")


def _quat(t: float) -> tuple[float, float, float, float]:
    a = 0.05 * np.sin(2.0 * t)  # small roll about the drogue axis, exactly unit norm
    return (float(np.cos(a / 2)), float(np.sin(a / 2)), 0.0, 0.0)


def make_traffic(duration_s: float = 1.0, *, key: SigningKey, n_links: int = 40, seed: int = 0,
                 control: bool = True, scenario: str = "synthetic", settling_s: float = 0.2,
                 capture_radius_m: float = 0.3, poweroff: bool = True, mode: str = "lockstep",
                 epoch_ns: int = 5_000_000_000) -> Traffic:
    """Traffic of one run: run_info, sensors, truth, fins, plant/controller/link records, events.

    Times step on the 1 ms grid; every stream is due where ``t_ms % (1000 / rate) == 0``.
    ``mode="realtime"`` puts ``epoch_ns`` (monotonic ns of bench time 0) into run_info and stamps
    every payload as received ``epoch_ns + t_ns`` plus a known delay of 0.1 to 3.1 ms.
    """
    rng = np.random.default_rng(seed)
    tr = Traffic()
    plant, ctrl = Encoder(PLANT, key=key), Encoder(CONTROLLER, key=key)  # every frame signed, as on the bench
    ref = np.array([-20.0, 0.0, 6.0])
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"make_traffic: mode must be 'lockstep' or 'realtime', got {mode!r}")
    info_meta = {"scenario": scenario, "seed": seed, "control": control, "mode": mode}
    if mode == "realtime":
        info_meta["epoch_monotonic_ns"] = int(epoch_ns)
    tr.run_info = {"reference_position_m": ref, "settling_s": settling_s, "capture_radius_m": capture_radius_m,
                   "meta": info_meta}
    tr.payloads.append(("telemetry/run_info", records.encode(
        "run_info", 0, {"reference_position_m": ref, "settling_s": settling_s,
                        "capture_radius_m": capture_radius_m}, **info_meta), 0))
    tr.payloads.append(("heartbeat/plant", plant.encode(Heartbeat(0, "plant", State.ACTIVE)), 0))
    tr.payloads.append(("telemetry/events", records.encode_event(0, "plant", "run started"), 0))
    phase = rng.uniform(0, 2 * np.pi, 3)
    n_ms = round(duration_s * 1000)
    for ms in range(n_ms + 1):
        t_ns = ms * 1_000_000
        t = ms * 1e-3
        p = ref + np.array([0.01 * np.sin(t + phase[0]), 0.2 * np.sin(3 * t + phase[1]),
                            0.1 * np.cos(2 * t + phase[2])])
        q = _quat(t)
        w = (0.1 * np.cos(2 * t), 0.0, 0.0)
        f = (0.0, 0.0, -9.80665 + 0.1 * np.sin(t))
        if ms % 5 == 0:
            s = ImuSample(t_ns, f, w)
            tr.payloads.append(("sensors/imu", plant.encode(s), t_ns))
            tr.feed("/sensors/imu/f_D", t_ns, np.float32(s.f_D))
        if ms % 10 == 0:
            tr.payloads.append(("sensors/attitude", plant.encode(AttitudeSample(t_ns, q, w)), t_ns))
            tr.feed("/sensors/attitude/q_TD", t_ns, np.float32(q))
            truth = TruthSample(t_ns, q, w, p, (0.0, 0.1, 0.0), f, 100.0, 95.0)
            tr.payloads.append(("truth/state", plant.encode(truth), t_ns))
            tr.feed("/sensors/truth/p_TD_T", t_ns, np.round(p * 1000) / 1000)
            u = (0.1 * np.sin(4 * t), -0.1 * np.sin(4 * t))
            cmd = FinCommand(t_ns, *u, FinMode.ACTIVE if control else FinMode.PASSIVE, True)
            tr.payloads.append(("cmd/fins", ctrl.encode(cmd), t_ns))
            tr.feed("/controller/fins/delta_fwd_rad", t_ns, np.float32(u[0]))
            fin = np.array(u) * 0.9
            nodes = np.linspace([-5.0, 0.0, 1.0], p, n_links + 1)
            fields = {"nodes_T": nodes, "p_TD_T": p, "q_TD": q, "deviation_T": p - ref,
                      "fin_cmd_rad": np.array(u), "fin_rad": fin, "tension_N": np.full(n_links, 1000.0 + t),
                      "p_receiver_T": np.array([-40.0 + t, 0.0, 7.0]), "failsafe": 0.0}
            tr.payloads.append(("telemetry/plant", records.encode("plant", t_ns, fields), t_ns))
            for name in ("p_TD_T", "deviation_T", "fin_rad", "fin_cmd_rad", "tension_N"):
                tr.feed(f"/plant/{name}", t_ns, fields[name])
            tr.feed("/world/hose", t_ns, nodes)
            c = {"x_hat": rng.standard_normal(6), "u_cmd_rad": np.array(u), "fin_mode": float(cmd.mode),
                 "watchdog_mode": 0.0,
                 "tick_lateness_ms": 0.01, "period_ms": 10.0, "compute_us": 50.0}
            tr.payloads.append(("telemetry/controller", records.encode("controller", t_ns, c), t_ns))
            tr.feed("/controller/x_hat", t_ns, c["x_hat"])
        if ms % 50 == 0:
            tr.payloads.append(("sensors/dgps", plant.encode(DgpsSample(t_ns, p, 0.02, 12)), t_ns))
            tr.feed("/sensors/dgps/p_TD_T", t_ns, np.round(p * 1000) / 1000)
        if ms % 250 == 0:
            for comp in ("plant", "controller"):
                lat = 0.3 + 0.1 * rng.random()
                rec = records.encode("link", t_ns, {"sent": [ms, ms], "received": [ms, ms], "rejected": 0.0,
                                                    "latency_ms": lat}, streams=["imu", "fins"])
                tr.payloads.append((f"telemetry/link/{comp}", rec, t_ns))
                tr.feed(f"/link/{comp}/latency_ms", t_ns, lat)
    tr.payloads.append(("telemetry/events", records.encode_event(n_ms * 1_000_000, "controller",
                                                                 "failsafe entered", "warning"), n_ms * 1_000_000))
    if poweroff:
        tr.payloads.append(("heartbeat/plant", plant.encode(Heartbeat(n_ms * 1_000_000, "plant", State.POWEROFF)),
                            n_ms * 1_000_000))
    # every record tagged as the bench tags it (link.records, Authentication), with ``key``: the
    # plant's as the up sender, the controller's (its records and events) as the down one
    signers = {s: records.RecordSigner(key, s) for s in ("up", "down")}
    tr.payloads = [(k, signers[_sender(k, p)].tag(k, p), t) if k.startswith("telemetry/") else (k, p, t)
                   for k, p, t in tr.payloads]
    if mode == "realtime":
        stamped, delays = [], {}
        for i, (k, p, t) in enumerate(tr.payloads):
            d = 100_000 + (i * 7919) % 3_000_000  # a deterministic spread, distinct per payload
            stamped.append((k, p, epoch_ns + t + d))
            delays.setdefault(k, []).append(d)
        tr.payloads = stamped
        tr.delay_ns = {k: np.asarray(v, dtype=np.int64) for k, v in delays.items()}
    tr.fed = {k: (np.asarray(ts, dtype=np.int64), np.asarray(vs)) for k, (ts, vs) in tr.fed.items()}
    tr.counts = {}
    for k, _, _ in tr.payloads:
        tr.counts[k] = tr.counts.get(k, 0) + 1
    return tr
