"""Post-flight review of recorded runs: metrics, plots and a short report (``drogue-hil review``).

The metrics are recomputed from the recording alone, with the functions the plant uses
(:func:`telemetry.metrics.deviation_metrics`, :func:`telemetry.metrics.trajectory_digest`), on the
``plant/p_TD_T`` rows (float64 scalars, exactly as published) at ``t_s = t_ns * 1e-9`` and with the
reference position, settling time and capture radius of the run's ``run_info`` record; so they
equal the run summary's when the recording holds the same samples (always in lockstep; a realtime
recorder may drop records under congestion). With the run's ``summary.json`` beside the recording,
the report says which metrics differ from it.

Controlled or not: from the modes of the fin commands on the wire (any ACTIVE: controlled; all
PASSIVE, fail-safe ones aside: uncontrolled); ``run_info``'s ``control`` only when they cannot tell.

Latency: in realtime, per frame, for the sensor frames and the fin commands, from the recorder's
raw monotonic receive stamp (``receive_time`` minus the offset stored in the file), run_info's
``epoch_monotonic_ns`` (bench time 0) and the frame's own ``t_ns``. In lockstep the bench runs in
sim time and wall latency means nothing: no histogram, a note (with the injected sim-time latency
from ``summary.json`` when it is there). Recordings with neither fall back to the finite values of
the processes' link records.

Plots in the manner of the paper's Figs. 17-19: lateral (y, positive right) and vertical (z,
positive down) displacement of the drogue from its reference against time (controlled against
uncontrolled when two recordings are given), fin angles commanded and achieved on one axis in
degrees, unwrapped (:mod:`telemetry.angles`; the plant reports [0, 360), the controller
(-180, 180]), and a histogram of the one-way latency per stream. The time plots shade where the
controller's watchdog was degraded or in fail-safe and where the plant held its fail-safe; each
run is named in the legends by scenario, profile, control arm and seed. The fin forces the
allocation requests and achieves are not in the records, which the report says.

A recording that ends early (the recorder killed mid-write, the disk full: the ``.rrd`` cut inside a
message, or never closed) is reviewed on what is readable up to the cut (:mod:`telemetry.rrdread`),
and the review says how much of the run it covers and why it ends early, as far as the recorder's
statistics (``recorder.json`` beside the recording: its counters, written at every flush, and how
it stopped) and the run summary tell. A missing or unfinished ``recorder.json`` is said too.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from link.samples import FinMode

from .angles import continuous_deg, fin_pair_deg
from .metrics import deviation_metrics, trajectory_digest
from .rrdread import Framing, Recording, RecordingError, read_recording

#: Per-frame one-way latency (realtime): one entity per stream whose rows carry the frame's own t_ns.
_LATENCY_ENTITIES = {"imu": "/sensors/imu/f_D", "attitude": "/sensors/attitude/q_TD",
                     "dgps": "/sensors/dgps/p_TD_T", "fins": "/controller/fins/mode"}
_FIN_MODE = "/controller/fins/mode"
_WATCHDOG = "/controller/watchdog_mode"
_PLANT_FAILSAFE = "/plant/failsafe"
_WANTED = ["/plant/p_TD_T", "/plant/fin_rad", "/plant/fin_cmd_rad", "/link/**", "/events", _WATCHDOG, _PLANT_FAILSAFE,
           *_LATENCY_ENTITIES.values()]
#: Shaded spans of the time plots: (what, face colour, hatch).
_SPAN_STYLE = {"controller degraded": ("#f0a030", None), "controller fail-safe": ("#d62728", None),
               "plant fail-safe": ("none", "////")}
#: The recorder's statistics file beside its recording (``drogue-hil record --stats``, the launcher's).
RECORDER_STATS = "recorder.json"
#: What the recorder logs about itself, per flush: not in its ``samples_logged``.
_RECORDER_OWN = "/link/recorder/"
#: How the recorder says it stopped after draining the run (``stopped_by``).
_CLEAN_STOP = "plant poweroff"
FIN_FORCE_NOTE = ("the fin forces the allocation requests and achieves are not recorded (neither the plant nor "
                  "the controller records carry them): no force plot.")


def _pct(v_ms: np.ndarray) -> dict | None:
    """p50/p99/max of the finite values (ms), or None if there are none."""
    v = v_ms[np.isfinite(v_ms)]
    if not v.size:
        return None
    p50, p99 = np.percentile(v, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(v.max()), "n": int(v.size)}


def _fmt_pct(d: dict | None) -> str:
    return "-" if d is None else "{p50:.2f} / {p99:.2f} / {max:.2f}".format(**d)


def control_from_fin_modes(modes: np.ndarray | None) -> bool | None:
    """Controlled or not, from the modes of the fin commands on the wire (:class:`FinMode`).

    ACTIVE in any command: controlled; every command PASSIVE (fail-safe ones aside): uncontrolled;
    no commands, or fail-safe only: None (cannot tell).
    """
    if modes is None:
        return None
    m = modes[np.isfinite(modes)].astype(int)
    m = m[m != FinMode.FAILSAFE]
    if not m.size:
        return None
    return bool(np.any(m == FinMode.ACTIVE))


def _sidecar_summary(rrd: Path) -> dict | None:
    """The run summary (``summary.json``) beside the recording, if it is this recording's."""
    f = rrd.parent / "summary.json"
    try:
        s = json.loads(f.read_text())
    except (OSError, ValueError):
        return None
    rec = (s.get("recording") or {}).get("rrd") if isinstance(s, dict) else None
    try:
        return s if rec is not None and Path(rec).resolve() == rrd.resolve() else None
    except OSError:
        return None


def recording_path(path: Path) -> Path:
    """The recording a command-line argument names: the file itself, or a run folder's ``run.rrd``
    (else the folder's only ``.rrd``)."""
    path = Path(path)
    if not path.is_dir():
        return path
    if (path / "run.rrd").is_file():
        return path / "run.rrd"
    found = sorted(path.glob("*.rrd"))
    if len(found) != 1:
        raise RecordingError(f"{path}: a run folder without run.rrd and with {len(found)} other .rrd files: "
                             "name the recording")
    return found[0]


def _recorder_stats(rrd: Path) -> tuple[dict | None, str | None]:
    """The recorder's statistics beside ``rrd`` (``recorder.json`` naming a file of this name), or
    None and a sentence saying why there are none."""
    f = rrd.parent / RECORDER_STATS
    if not f.exists():
        return None, (f"no {RECORDER_STATS} beside {rrd.name}: the recorder's statistics are missing (it ended "
                      "before its first flush, or the recording was copied alone), so how much of the run it "
                      "logged and how it stopped are unknown")
    try:
        s = json.loads(f.read_text())
    except (OSError, ValueError) as e:
        return None, f"{f} is unreadable ({e}): how much of the run the recorder logged is unknown"
    if not isinstance(s, dict):
        return None, f"{f} holds no statistics object: how much of the run the recorder logged is unknown"
    named = s.get("rrd")
    if named is not None and Path(str(named)).name != rrd.name:
        return None, f"{f} describes another recording ({named}): not used"
    return s, None


def _stop_words(stats: dict) -> str | None:
    """How the recorder stopped, as a clause; None if it stopped cleanly (after the plant's poweroff)."""
    if "stopped_by" not in stats:
        return f"{RECORDER_STATS} does not say how the recorder stopped"
    why = stats["stopped_by"]
    if why is None:
        return (f"the recorder did not finish: {RECORDER_STATS} is from one of its flushes (stopped_by null), "
                "so it was killed, or is still recording")
    if why != _CLEAN_STOP:
        return f"the recorder was stopped by {why} before the plant's poweroff"
    return None


def _cut_words(name: str, fr: Framing) -> str:
    """Where the file ends early, as a clause."""
    if fr.cut == "message":
        _, declared, written = fr.cut_message
        return (f"{name} is cut inside a message at byte {fr.size:,}: readable up to byte {fr.readable:,} of "
                f"{fr.size:,} (the cut message has {written:,} of its {declared:,} bytes)")
    if fr.cut == "message header":
        return (f"{name} is cut inside a message header at byte {fr.size:,}: readable up to byte {fr.readable:,} "
                f"of {fr.size:,}")
    return (f"{name} ends at byte {fr.size:,} between two messages, without the closing message the recorder "
            "writes last (all of it is readable)")


def _run_length(run: Run) -> tuple[float | None, str | None]:
    """The run's length (s) and where it comes from: the run summary's, else the one run_info planned."""
    for value, source in (((run.summary or {}).get("duration_s"), "summary.json"),
                          (run.meta.get("duration_s"), "planned, run_info")):
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value), source
    return None, None


def recording_coverage(run: Run, rec: Recording) -> dict:
    """How much of the run the recording holds and, when it ends early, why (as far as known).

    Returns a JSON-ready dict: the file's framing (``closed``, ``bytes``, ``readable_bytes``,
    ``cut``), ``covers_s`` (the last plant sample's sim time, s) against ``run_s`` (the run's
    length, s: :func:`_run_length`), the samples readable against those ``recorder.json`` counts as
    logged (``samples`` / ``samples_logged`` / ``samples_lost``; the same for the plant records),
    how the recorder stopped, ``complete`` (True: closed, whole, nothing lost, stopped after the
    plant's poweroff; False: it ends early or the recorder says it stopped early; None: cannot
    tell) and ``notes``, the sentences the review prints.
    """
    fr = rec.framing or Framing(0, 0, 0, True)
    stats, missing = _recorder_stats(run.path)
    samples = sum(n for p, n in rec.rows.items() if not p.startswith(_RECORDER_OWN))
    plant = len(run.t_ns)
    covers_s = float(run.t_ns[-1] * 1e-9)
    run_s, run_s_from = _run_length(run)
    logged = stats.get("samples_logged") if stats else None
    plant_logged = (((stats or {}).get("keys") or {}).get("telemetry/plant") or {}).get("decoded")
    lost = max(logged - samples, 0) if isinstance(logged, int) else None
    plant_lost = max(plant_logged - plant, 0) if isinstance(plant_logged, int) else None
    stop = _stop_words(stats) if stats else None
    out = {"closed": fr.closed, "bytes": fr.size, "readable_bytes": fr.readable, "messages": fr.messages,
           "cut": None if fr.cut is None else {
               "inside": fr.cut, "at_byte": fr.size, "readable_to_byte": fr.readable,
               "message_bytes": fr.cut_message[1] if fr.cut_message else None,
               "message_written": fr.cut_message[2] if fr.cut_message else None,
               "closing_message": bool(fr.cut_message and fr.data_whole)},
           "covers_s": covers_s, "run_s": run_s, "run_s_from": run_s_from,
           "samples": samples, "samples_logged": logged, "samples_lost": lost,
           "plant_records": plant, "plant_records_logged": plant_logged, "plant_records_lost": plant_lost,
           "recorder_stats": str(run.path.parent / RECORDER_STATS) if stats else None,
           "stopped_by": (stats or {}).get("stopped_by"), "notes": []}
    notes = out["notes"]
    span = (f"after t = {covers_s:.3f} s of the run's {run_s:.3f} s ({run_s_from})" if run_s is not None else
            f"after t = {covers_s:.3f} s (the run's length is unknown)")
    if lost:
        counted = (f"{lost:,} samples lost at the cut ({RECORDER_STATS} counts {logged:,} logged, {samples:,} are "
                   "readable" + (f"; plant records: {plant_lost:,} of {plant_logged:,} lost)" if plant_lost is not None
                                 else ")"))
    elif lost is not None and "stopped_by" in stats and stats["stopped_by"] is None:
        counted = (f"all {logged:,} samples {RECORDER_STATS} counts (as of the recorder's last flush) are readable: "
                   "what it wrote after that flush is lost, how much is unknown")
    elif lost is not None:
        counted = f"none of the {logged:,} samples {RECORDER_STATS} counts is lost"
    else:
        counted = "how many samples were lost is unknown"
    if not fr.data_whole:
        if stats is None:
            why = "why is unknown"
        elif stop is not None:
            why = "why: " + stop
        else:
            why = (f"why: the recorder closed the file after the plant's poweroff, so the file was cut afterwards "
                   "(a copy cut short) or the disk filled up while it was written")
        notes.append(f"recording ends early: {_cut_words(run.path.name, fr)}, {span}; {counted}; {why}.")
        out["complete"] = False
    else:
        if fr.cut is not None:
            notes.append(f"{run.path.name}'s closing message (its manifest) is cut at byte {fr.size:,}: every data "
                         "message is whole.")
        if stop is not None:
            notes.append(f"recording incomplete: {stop}; the recording holds the run up to t = {covers_s:.3f} s"
                         + (f" of its {run_s:.3f} s ({run_s_from})" if run_s is not None else "") + f"; {counted}.")
        elif lost:
            notes.append(f"recording incomplete: {counted}.")
        out["complete"] = None if stats is None or "stopped_by" not in stats else (stop is None and not lost)
    if missing is not None:
        notes.append(missing + ".")
    if out["complete"] is not True:
        for f in (run.summary or {}).get("failures") or []:
            if isinstance(f, str) and f.startswith("recording incomplete"):
                notes.append(f"the run summary says: {f}.")
    return out


def _ends_early(rec: Recording) -> str:
    """`` (...)`` saying where the file ends, for an error about what is missing from it; or ``""``."""
    fr = rec.framing
    if fr is None or fr.data_whole:
        return ""
    return f" ({_cut_words('the file', fr)})"


class Run:
    """What the review needs of one recording."""

    def __init__(self, rec: Recording):
        self.path = rec.path
        info = rec.run_info()
        if info is None:
            raise RecordingError(f"{rec.path}: no run_info record (reference position, settling time, "
                                 f"capture radius) in the recording{_ends_early(rec)}")
        self.meta = info.get("meta", {})
        fields = info.get("fields", {})
        try:
            self.reference = np.asarray(fields["reference_position_m"], dtype=float).reshape(3)
            self.settling_s = float(np.asarray(fields["settling_s"], dtype=float).reshape(-1)[0])
            self.capture_radius_m = float(np.asarray(fields["capture_radius_m"], dtype=float).reshape(-1)[0])
        except (KeyError, ValueError, IndexError) as e:
            raise RecordingError(f"{rec.path}: run_info lacks or mangles {e}: needs reference_position_m (3,), "
                                 "settling_s, capture_radius_m") from None
        p = rec.entities.get("/plant/p_TD_T")
        if p is None or len(p) == 0:
            raise RecordingError(f"{rec.path}: no plant data (plant/p_TD_T) in the recording{_ends_early(rec)}")
        self.t_ns = p.t_ns
        self.p = p.scalars()
        if self.p.shape[1] != 3:
            raise RecordingError(f"{rec.path}: plant/p_TD_T rows have {self.p.shape[1]} values, expected 3")
        self.fin = self._series(rec, "/plant/fin_rad")
        self.fin_cmd = self._series(rec, "/plant/fin_cmd_rad")
        self.spans = self._spans(rec)
        modes = rec.entities.get(_FIN_MODE)
        self.fin_modes = modes.scalars()[:, 0] if modes is not None and len(modes) else None
        self.summary = _sidecar_summary(self.path)
        self.notes: list[str] = []
        self.control = self._control()
        self.latency = self._latency(rec)
        ev = rec.entities.get("/events")
        self.events = [] if ev is None else [(int(t), lv[0], tx[0]) for t, lv, tx in
                                             zip(ev.t_ns, ev.components["TextLog:level"], ev.components["TextLog:text"])]
        self.coverage = recording_coverage(self, rec)

    @staticmethod
    def _series(rec: Recording, path: str):
        e = rec.entities.get(path)
        return None if e is None or not len(e) else (e.t_ns * 1e-9, e.scalars())

    def _spans(self, rec: Recording) -> dict[str, list[tuple[float, float]]]:
        """Time spans (s) of the controller's degraded and fail-safe watchdog modes and of the
        plant's fail-safe, from their records."""
        out = {}
        for name, path, level in (("controller degraded", _WATCHDOG, 1), ("controller fail-safe", _WATCHDOG, 2),
                                  ("plant fail-safe", _PLANT_FAILSAFE, 1)):
            s = self._series(rec, path)
            if s is not None:
                out[name] = mode_spans(s[0], s[1][:, 0] == level)
        return out

    @property
    def profile(self) -> str | None:
        return self.meta.get("profile") or (self.summary or {}).get("profile")

    @property
    def mode(self) -> str | None:
        return self.meta.get("mode")

    def _control(self) -> bool | None:
        """The fin command modes on the wire decide; run_info's ``control`` is the fallback."""
        declared = self.meta.get("control")
        declared = declared if isinstance(declared, bool) else None
        seen = control_from_fin_modes(self.fin_modes)
        if seen is not None and declared is not None and seen != declared:
            self.notes.append(f"run_info says control={declared} but the fin commands say control={seen}: "
                              "going by the fin commands")
        return seen if seen is not None else declared

    def _latency(self, rec: Recording) -> dict[str, np.ndarray]:
        """One-way latency (ms) per stream: per frame in realtime, none in lockstep."""
        if self.mode == "lockstep":
            note = "lockstep: the bench runs in sim time, so wall-clock latency means nothing; no histogram."
            link = (self.summary or {}).get("link")
            if link:
                note += (" Injected latency (sim time, summary.json) p50 / p99 / max ms: up "
                         f"{_fmt_pct((link.get('up') or {}).get('latency_ms'))}, down "
                         f"{_fmt_pct((link.get('down') or {}).get('latency_ms'))}.")
            self.notes.append(note)
            return {}
        epoch, offset = self.meta.get("epoch_monotonic_ns"), rec.wall_offset_ns()
        if self.mode == "realtime" and isinstance(epoch, int) and offset is not None:
            out = {}
            for name, path in _LATENCY_ENTITIES.items():
                e = rec.entities.get(path)
                if e is None or not len(e):
                    continue
                ok = e.recv_ns >= 0
                # integer ns to the end: receive (raw monotonic) - bench time 0 - the sample's own time
                out[name] = ((e.recv_ns[ok] - offset) - epoch - e.t_ns[ok]) * 1e-6
            self.notes.append("realtime: one-way latency per frame at the recorder, receive - epoch - t_ns "
                              "(fin commands pass through the plant's Zenoh peer on the way; a DGPS fix is "
                              "stamped with its measurement time, so its modelled sensor latency is included).")
            return out
        # no mode or no clock: what the processes' link records reported (newest frame, once a second)
        out = {}
        for path, ent in rec.entities.items():
            if path.startswith("/link/") and path.endswith("/latency_ms") and len(ent):
                v = ent.scalars()[:, 0]
                if np.isfinite(v).any():
                    out[path.split("/")[2]] = v[np.isfinite(v)]
        if out:
            self.notes.append("latency as the processes' link records reported it (newest frame per record).")
        return out

    @property
    def arm(self) -> str:
        return {True: "controlled", False: "uncontrolled"}.get(self.control, "control unknown")

    @property
    def label(self) -> str:
        """What the legends call the run: scenario, profile, control arm, seed."""
        seed = self.meta.get("seed")
        parts = [self.meta.get("scenario") or self.path.stem, self.profile or "profile ?", self.arm,
                 f"seed {seed}" if seed is not None else "seed ?"]
        return " · ".join(str(p) for p in parts)

    def metrics(self) -> dict:
        t_s = self.t_ns * 1e-9  # as the plant's summary: sample time in ns times 1e-9
        m = deviation_metrics(t_s, self.p, self.reference, self.settling_s, self.capture_radius_m)
        lat = {k: _pct(v) for k, v in sorted(self.latency.items())}
        out = {
            "file": str(self.path),
            "label": self.label,
            "scenario": self.meta.get("scenario"),
            "profile": self.profile,
            "seed": self.meta.get("seed"),
            "mode": self.mode,
            "control": self.control,
            **m,
            "trajectory_digest": trajectory_digest(self.p),
            "samples": len(self.t_ns),
            "duration_s": float((self.t_ns[-1] - self.t_ns[0]) * 1e-9),
            "latency_ms": {k: v for k, v in lat.items() if v is not None} or None,
            "warnings": sum(1 for _, lv, _ in self.events if lv in ("WARN", "ERROR")),
            "notes": list(self.notes),
            "recording": self.coverage,
        }
        if self.summary is not None:
            keys = ("peak_deviation_m", "rms_deviation_m", "final_deviation_m", "within_capture_radius",
                    "trajectory_digest")
            out["differs_from_summary"] = [k for k in keys if k in self.summary and self.summary[k] != out[k]]
        return out


# plots --------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mode_spans(t_s: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """Spans ``(start, end)`` (s) where ``on`` holds, each from its first sample to the next sample
    after it (or the last sample's time)."""
    on = np.asarray(on, dtype=bool)
    if not on.any():
        return []
    edges = np.diff(np.concatenate([[False], on, [False]]).astype(np.int8))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    t = np.asarray(t_s, dtype=float)
    return [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in zip(starts, ends)]


def _labels(runs: list[Run]) -> list[str]:
    """Legend names: each run's label, with its folder where two would read alike."""
    labels = [r.label for r in runs]
    if len(set(labels)) < len(labels):
        labels = [f"{lab} ({r.path.parent.name}/{r.path.name})" for lab, r in zip(labels, runs)]
    return labels


def _shade(ax, runs: list[Run], labels: list[str]) -> None:
    """The runs' mode spans on ``ax``, each kind once in the legend per run: the full height for
    one run; for several, a strip per run along the top (run k the k-th strip from the top), so
    that whose span it is stays readable."""
    strip = 0.07
    if len(runs) > 1 and any(any(v) for r in runs for v in r.spans.values()):  # headroom: strips above the data
        y0, y1 = ax.get_ylim()
        top = strip * len(runs)
        ax.set_ylim(y0, y1 + (y1 - y0) * top / (1.0 - top))
    for k, (run, lab) in enumerate(zip(runs, labels)):
        many = len(runs) > 1
        lo, hi = (1.0 - strip * (k + 1), 1.0 - strip * k) if many else (0.0, 1.0)
        prefix = f"{lab}: " if many else ""
        for kind, spans in run.spans.items():
            face, hatch = _SPAN_STYLE[kind]
            for i, (a, b) in enumerate(spans):
                ax.axvspan(a, b, ymin=lo, ymax=hi, facecolor=face, hatch=hatch,
                           alpha=(0.6 if many else 0.18) if hatch is None else 0.6,
                           edgecolor=f"C{k}" if hatch else "none", lw=0, zorder=0,
                           label=f"{prefix}{kind}" if i == 0 else None)


def _finish(fig, axes, path: Path, title: str) -> Path:
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, frameon=False)
    axes[0].set_title(title, fontsize=10)
    axes[-1].set_xlabel("sim time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_displacement(runs: list[Run], path: Path) -> Path:
    """Figs. 17-19 style: y and z displacement from the reference against time, one line per run."""
    plt = _plt()
    labels = _labels(runs)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(10, 5.5))
    for k, (run, lab) in enumerate(zip(runs, labels)):
        d = run.p - run.reference
        style = "-" if run.control is not False else "--"
        for ax, i in zip(axes, (1, 2)):
            ax.plot(run.t_ns * 1e-9, d[:, i], style, color=f"C{k}", lw=1.2, label=lab)
    for ax in axes:
        _shade(ax, runs, labels)
        ax.axhline(0.0, color="0.6", lw=0.6)
    axes[0].set_ylabel("lateral y (m)\npositive right")
    axes[1].set_ylabel("vertical z (m)\npositive down")
    _finish(fig, axes, path, "Drogue displacement from the reference (tanker axes: y right, z down)")
    plt.close(fig)
    return path


def plot_fins(runs: list[Run], path: Path) -> Path | None:
    """Fin shaft angles, commanded (dashed) and achieved (solid) on one axis per fin, in degrees,
    unwrapped (:func:`telemetry.angles.fin_pair_deg`), per run."""
    have = [(r, lab) for r, lab in zip(runs, _labels(runs)) if r.fin is not None or r.fin_cmd is not None]
    if not have:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(10, 5.5))
    for k, (run, lab) in enumerate(have):
        for t, deg, style, what in _fin_traces(run):
            for ax, i in zip(axes, (0, 1)):
                ax.plot(t, deg[:, i], style, color=f"C{k}", lw=1.1 if style == "-" else 0.9, label=f"{lab}: {what}")
    for ax in axes:
        _shade(ax, [r for r, _ in have], [lab for _, lab in have])
    axes[0].set_ylabel("forward fin (deg)\nshaft angle, unwrapped")
    axes[1].set_ylabel("aft fin (deg)\nshaft angle, unwrapped")
    _finish(fig, axes, path, "Fin shaft angles: commanded (dashed, as the servos apply it) and achieved (solid)")
    plt.close(fig)
    return path


def _fin_traces(run: Run) -> list[tuple[np.ndarray, np.ndarray, str, str]]:
    """(t_s, (N, 2) deg, line style, name) of the achieved and commanded angles, on one convention."""
    if run.fin is not None and run.fin_cmd is not None and np.array_equal(run.fin[0], run.fin_cmd[0]):
        cmd, ach = fin_pair_deg(run.fin_cmd[1], run.fin[1])  # one record each: sampled together
        return [(run.fin[0], ach, "-", "achieved"), (run.fin_cmd[0], cmd, "--", "commanded")]
    return [(s[0], continuous_deg(s[1]), style, what) for s, style, what in
            ((run.fin, "-", "achieved"), (run.fin_cmd, "--", "commanded")) if s is not None]


def plot_latency(runs: list[Run], path: Path) -> Path | None:
    """Histogram of the one-way link latency per stream (finite values only); None if there is none."""
    series = [(f"{lab}: {name}", v[np.isfinite(v)]) for r, lab in zip(runs, _labels(runs))
              for name, v in sorted(r.latency.items())]
    series = [(n, v) for n, v in series if v.size]
    if not series:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    hi = max(float(np.percentile(v, 99.5)) for _, v in series)
    lo = min(float(v.min()) for _, v in series)
    bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 41)  # one grid for all; the far tail is in the table
    for name, v in series:
        ax.hist(np.clip(v, bins[0], bins[-1]), bins=bins, alpha=0.55, label=f"{name} (n={len(v)})")
    ax.set_xlabel("one-way latency (ms; last bin holds everything beyond)")
    ax.set_ylabel("frames")
    ax.set_title("One-way link latency per stream (wall clock)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _recording_cell(c: dict) -> str:
    """The report's one-word account of the recording (the notes say the rest)."""
    if c["complete"] is True:
        return "complete"
    if not c["closed"] and not (c["cut"] or {}).get("closing_message"):
        return f"ends early (t = {c['covers_s']:.3f} s)"
    return "incomplete" if c["complete"] is False else "cannot tell (see notes)"


def _report(metrics: list[dict], plots: dict[str, Path | None], out: Path, notes: list[str]) -> Path:
    lines = ["# Post-flight review", ""]
    lines += ["| | " + " | ".join(m["label"] for m in metrics) + " |",
              "|---|" + "---|" * len(metrics)]
    rows = [("file", lambda m: f"`{m['file']}`"), ("scenario", lambda m: m["scenario"]),
            ("profile", lambda m: m["profile"] or "-"), ("seed", lambda m: m["seed"]), ("control", lambda m: m["control"]),
            ("recording", lambda m: _recording_cell(m["recording"])),
            ("samples", lambda m: m["samples"]), ("duration (s)", lambda m: f"{m['duration_s']:.2f}"),
            ("peak y / z / radial (m)", lambda m: "{y:.4f} / {z:.4f} / {radial:.4f}".format(**m["peak_deviation_m"])),
            ("RMS y / z (m)", lambda m: "{y:.4f} / {z:.4f}".format(**m["rms_deviation_m"])),
            ("final y / z (m)", lambda m: "{y:+.4f} / {z:+.4f}".format(**m["final_deviation_m"])),
            ("within capture radius", lambda m: f"{m['within_capture_radius']} (Rc {m['capture_radius_m']} m)"),
            ("mode", lambda m: m["mode"]),
            ("latency p50 / p99 / max (ms)", lambda m: "-" if m["latency_ms"] is None else
             "<br>".join(f"{k}: {_fmt_pct(v)}" for k, v in m["latency_ms"].items())),
            ("differs from summary.json", lambda m: ", ".join(m["differs_from_summary"]) or "nothing"
             if "differs_from_summary" in m else "-"),
            ("warnings in the event log", lambda m: m["warnings"]),
            ("trajectory digest", lambda m: f"`{m['trajectory_digest']}`")]
    lines += [f"| {name} | " + " | ".join(str(f(m)) for m in metrics) + " |" for name, f in rows]
    lines.append("")
    for m in metrics:
        for n in m["recording"]["notes"] + m["notes"]:
            lines.append(f"- {m['label']}: {n}")
    lines += [f"- {n}" for n in notes]
    lines.append("")
    titles = {"displacement": "Displacement (y positive right, z positive down) against time",
              "fins": "Fin angles (degrees, unwrapped: commanded and achieved on one turn)", "latency": "Link latency"}
    for name, p in plots.items():
        if p is not None:
            lines += [f"## {titles[name]}", "", f"![{name}]({p.name})", ""]
    lines += ["Shaded in the time plots: the controller's watchdog degraded (orange) or in fail-safe (red), the "
              "plant holding its fail-safe fin command (hatched), from the controller and plant records (with two "
              "runs: a strip per run along the top, the first run's topmost).", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# command ------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drogue-hil review", description="Metrics, plots and a report of recorded flights.")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE.rrd",
                   help="one recording, or two (controlled and uncontrolled) to compare; a run folder stands "
                        "for its run.rrd. A recording cut short is reviewed up to the cut, and the review "
                        "says so")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: review/ beside the first file)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr (shown only on a terminal)")
    return p


class _NoProgress:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str) -> None:
        pass


def review(files: list[Path], out: Path, progress=None) -> dict:
    """Read the recordings, write plots and ``report.md`` into ``out``; return the metrics.

    ``progress``: a ``tqdm`` bar of ``len(files) + 5`` steps to advance, or None.
    """
    bar = progress if progress is not None else _NoProgress()
    runs = []
    for f in files:
        bar.set_postfix_str(f"reading {f}")
        runs.append(Run(read_recording(recording_path(f), _WANTED)))
        bar.update()
    out.mkdir(parents=True, exist_ok=True)
    metrics = [r.metrics() for r in runs]
    bar.update()
    plots = {}
    for name, plot in (("displacement", plot_displacement), ("fins", plot_fins), ("latency", plot_latency)):
        bar.set_postfix_str(f"plotting {name}")
        plots[name] = plot(runs, out / f"{name}.png")
        bar.update()
    notes = [FIN_FORCE_NOTE]
    report = _report(metrics, plots, out, notes)
    bar.update()
    return {"recordings": metrics, "out_dir": str(out), "report": str(report),
            "plots": {k: str(v) for k, v in plots.items() if v is not None}, "notes": notes}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if len(args.files) > 2:
        print("drogue-hil review: give one recording, or two to compare", file=sys.stderr)
        return 2
    try:
        files = [recording_path(f) for f in args.files]
    except RecordingError as e:
        print(f"drogue-hil review: {e}", file=sys.stderr)
        return 2
    out = args.out or files[0].parent / "review"
    from tqdm import tqdm

    # stderr only, and only on a terminal (disable=None) unless --quiet: stdout stays the result's
    with tqdm(total=len(args.files) + 5, desc="review", unit="step", file=sys.stderr, leave=False,
              disable=True if args.quiet else None) as bar:
        try:
            result = review(files, out, bar)
        except RecordingError as e:
            bar.close()
            print(f"drogue-hil review: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            bar.close()
            print(f"drogue-hil review: output folder {out}: {e.strerror or e}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(result))
    else:
        for m in result["recordings"]:
            print(f"{m['file']} ({m['label']}): peak y {m['peak_deviation_m']['y']:.3f} m, "
                  f"z {m['peak_deviation_m']['z']:.3f} m, radial {m['peak_deviation_m']['radial']:.3f} m; "
                  f"within Rc: {m['within_capture_radius']}; digest {m['trajectory_digest']}")
            for n in m["recording"]["notes"]:
                print(f"  {n}")
        print(f"report: {result['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
