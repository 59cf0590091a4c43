"""Post-flight review of recorded runs: metrics, plots and a short report (``drogue-hil review``).

The metrics are recomputed from the recording alone, with the functions the plant uses
(:func:`drogue_hil.metrics.deviation_metrics`, :func:`drogue_hil.metrics.trajectory_digest`), on the
``plant/p_TD_T`` rows (float64 scalars, exactly as published) at ``t_s = t_ns * 1e-9`` and with the
reference position, settling time and capture radius of the run's ``run_info`` record; so they
equal the run summary's when the recording holds the same samples.

Plots in the manner of the paper's Figs. 17-19: lateral (y) and vertical (z) displacement of the
drogue from its reference against time (controlled against uncontrolled when two recordings are
given; the ``control`` entry of each run's ``run_info`` says which is which), fin angles commanded
and achieved, and a histogram of the link latency.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from drogue_hil.metrics import deviation_metrics, trajectory_digest

from .rrdread import Recording, RecordingError, read_recording

_WANTED = ["/plant/p_TD_T", "/plant/fin_rad", "/plant/fin_cmd_rad", "/link/**", "/events"]


class Run:
    """What the review needs of one recording."""

    def __init__(self, rec: Recording):
        self.path = rec.path
        info = rec.run_info()
        if info is None:
            raise RecordingError(f"{rec.path}: no run_info record (reference position, settling time, "
                                 "capture radius) in the recording")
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
            raise RecordingError(f"{rec.path}: no plant data (plant/p_TD_T) in the recording")
        self.t_ns = p.t_ns
        self.p = p.scalars()
        if self.p.shape[1] != 3:
            raise RecordingError(f"{rec.path}: plant/p_TD_T rows have {self.p.shape[1]} values, expected 3")
        self.fin = self._series(rec, "/plant/fin_rad")
        self.fin_cmd = self._series(rec, "/plant/fin_cmd_rad")
        self.latency = {e.split("/")[2]: ent.scalars()[:, 0] for e, ent in rec.entities.items()
                        if e.startswith("/link/") and e.endswith("/latency_ms") and len(ent)}
        ev = rec.entities.get("/events")
        self.events = [] if ev is None else [(int(t), lv[0], tx[0]) for t, lv, tx in
                                             zip(ev.t_ns, ev.components["TextLog:level"], ev.components["TextLog:text"])]

    @staticmethod
    def _series(rec: Recording, path: str):
        e = rec.entities.get(path)
        return None if e is None or not len(e) else (e.t_ns * 1e-9, e.scalars())

    @property
    def control(self):
        return self.meta.get("control")

    @property
    def label(self) -> str:
        c = self.control
        return {True: "controlled", False: "uncontrolled"}.get(c, self.path.stem)

    def metrics(self) -> dict:
        t_s = self.t_ns * 1e-9  # as the plant's summary: sample time in ns times 1e-9
        m = deviation_metrics(t_s, self.p, self.reference, self.settling_s, self.capture_radius_m)
        lat = np.concatenate(list(self.latency.values())) if self.latency else np.zeros(0)
        return {
            "file": str(self.path),
            "scenario": self.meta.get("scenario"),
            "seed": self.meta.get("seed"),
            "control": self.control,
            **m,
            "trajectory_digest": trajectory_digest(self.p),
            "samples": len(self.t_ns),
            "duration_s": float((self.t_ns[-1] - self.t_ns[0]) * 1e-9),
            "latency_ms": ({"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                            "max": float(lat.max())} if lat.size else None),
            "warnings": sum(1 for _, lv, _ in self.events if lv in ("WARN", "ERROR")),
        }


# plots --------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_displacement(runs: list[Run], path: Path) -> Path:
    """Figs. 17-19 style: y and z displacement from the reference against time, one line per run."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    for run in runs:
        d = run.p - run.reference
        style = "-" if run.control is not False else "--"
        for ax, i in zip(axes, (1, 2)):
            ax.plot(run.t_ns * 1e-9, d[:, i], style, lw=1.2, label=run.label)
    for ax, name in zip(axes, ("lateral y", "vertical z")):
        ax.set_ylabel(f"{name} displacement (m)")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title("Drogue displacement from the reference position")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fins(runs: list[Run], path: Path) -> Path | None:
    """Fin shaft angles, commanded (dashed) and achieved (solid), forward and aft, per run."""
    have = [r for r in runs if r.fin is not None or r.fin_cmd is not None]
    if not have:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    for run in have:
        for ax, i in zip(axes, (0, 1)):
            if run.fin is not None:
                ax.plot(run.fin[0], np.degrees(run.fin[1][:, i]), "-", lw=1.1, label=f"{run.label} actual")
            if run.fin_cmd is not None:
                ax.plot(run.fin_cmd[0], np.degrees(run.fin_cmd[1][:, i]), "--", lw=0.9,
                        label=f"{run.label} commanded")
    for ax, name in zip(axes, ("forward", "aft")):
        ax.set_ylabel(f"{name} fin (deg)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_latency(runs: list[Run], path: Path) -> Path | None:
    """Histogram of the one-way link latency the processes reported."""
    series = [(f"{r.label} {comp}", v) for r in runs for comp, v in sorted(r.latency.items())]
    if not series:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, v in series:
        ax.hist(v, bins=40, alpha=0.55, label=f"{name} (n={len(v)})")
    ax.set_xlabel("latency (ms)")
    ax.set_ylabel("count")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _report(metrics: list[dict], plots: dict[str, Path | None], out: Path) -> Path:
    lines = ["# Post-flight review", ""]
    lines += ["| | " + " | ".join(Path(m["file"]).name for m in metrics) + " |",
              "|---|" + "---|" * len(metrics)]
    rows = [("scenario", lambda m: m["scenario"]), ("control", lambda m: m["control"]),
            ("samples", lambda m: m["samples"]), ("duration (s)", lambda m: f"{m['duration_s']:.2f}"),
            ("peak y / z / radial (m)", lambda m: "{y:.4f} / {z:.4f} / {radial:.4f}".format(**m["peak_deviation_m"])),
            ("RMS y / z (m)", lambda m: "{y:.4f} / {z:.4f}".format(**m["rms_deviation_m"])),
            ("final y / z (m)", lambda m: "{y:+.4f} / {z:+.4f}".format(**m["final_deviation_m"])),
            ("within capture radius", lambda m: f"{m['within_capture_radius']} (Rc {m['capture_radius_m']} m)"),
            ("latency p50 / p99 / max (ms)", lambda m: "-" if m["latency_ms"] is None else
             "{p50:.2f} / {p99:.2f} / {max:.2f}".format(**m["latency_ms"])),
            ("warnings in the event log", lambda m: m["warnings"]),
            ("trajectory digest", lambda m: f"`{m['trajectory_digest']}`")]
    lines += [f"| {name} | " + " | ".join(str(f(m)) for m in metrics) + " |" for name, f in rows]
    lines.append("")
    titles = {"displacement": "Displacement (y, z) against time", "fins": "Fin angles",
              "latency": "Link latency"}
    for name, p in plots.items():
        if p is not None:
            lines += [f"## {titles[name]}", "", f"![{titles[name]}]({p.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# command ------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drogue-hil review", description="Metrics, plots and a report of recorded flights.")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE.rrd",
                   help="one recording, or two (controlled and uncontrolled) to compare")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: review/ beside the first file)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    return p


def review(files: list[Path], out: Path, progress=lambda msg: None) -> dict:
    """Read the recordings, write plots and ``report.md`` into ``out``; return the metrics."""
    runs = []
    for f in files:
        progress(f"reading {f}")
        runs.append(Run(read_recording(f, _WANTED)))
    out.mkdir(parents=True, exist_ok=True)
    metrics = [r.metrics() for r in runs]
    progress(f"plotting into {out}")
    plots = {"displacement": plot_displacement(runs, out / "displacement.png"),
             "fins": plot_fins(runs, out / "fins.png"),
             "latency": plot_latency(runs, out / "latency.png")}
    report = _report(metrics, plots, out)
    return {"recordings": metrics, "out_dir": str(out), "report": str(report),
            "plots": {k: str(v) for k, v in plots.items() if v is not None}}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if len(args.files) > 2:
        print("drogue-hil review: give one recording, or two to compare", file=sys.stderr)
        return 2
    out = args.out or args.files[0].parent / "review"
    progress = (lambda msg: None) if args.json else (lambda msg: print(f"review: {msg}", file=sys.stderr))
    try:
        result = review(args.files, out, progress)
    except RecordingError as e:
        print(f"drogue-hil review: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"drogue-hil review: output folder {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        for m in result["recordings"]:
            print(f"{m['file']}: {m['scenario']} control={m['control']}: peak y {m['peak_deviation_m']['y']:.3f} m, "
                  f"z {m['peak_deviation_m']['z']:.3f} m, radial {m['peak_deviation_m']['radial']:.3f} m; "
                  f"within Rc: {m['within_capture_radius']}; digest {m['trajectory_digest']}")
        print(f"report: {result['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
