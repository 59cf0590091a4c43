"""A campaign's results on disk: ``campaign.sqlite`` (one row per finished run) and ``runs.csv``.

Each finished run is one ``INSERT`` in its own transaction, in WAL mode: a process killed at any
moment (SIGKILL included) leaves every committed row whole and no partial one, and the next open
rolls the unfinished transaction back. ``synchronous=NORMAL`` is durable against a crash of the
process; only a power cut may lose the last commits (never corrupting the file).

The ``meta`` table holds the hash of the campaign's normalized specification; a results directory
refuses a different specification.
"""

from __future__ import annotations

import csv
import json
import os
import sqlite3
from pathlib import Path

DB_NAME = "campaign.sqlite"
CSV_NAME = "runs.csv"

#: run columns before the grid parameters
HEAD = (("run_id", "TEXT PRIMARY KEY"), ("status", "TEXT NOT NULL"), ("point", "INTEGER NOT NULL"))
#: run columns after the grid parameters
TAIL = (
    ("seed", "INTEGER NOT NULL"), ("control", "INTEGER NOT NULL"), ("profile", "TEXT"), ("scenario", "TEXT"),
    ("mode", "TEXT"), ("duration_s", "REAL"),
    ("peak_y_m", "REAL"), ("peak_z_m", "REAL"), ("peak_radial_m", "REAL"),
    ("rms_y_m", "REAL"), ("rms_z_m", "REAL"), ("final_y_m", "REAL"), ("final_z_m", "REAL"),
    ("captured", "INTEGER"), ("capture_radial_m", "REAL"), ("capture_t_s", "REAL"), ("capture_basis", "TEXT"),
    ("capture_radius_m", "REAL"), ("within_capture_radius", "INTEGER"), ("out_of_mesh_lookups", "INTEGER"),
    ("realtime_factor", "REAL"), ("wall_s", "REAL"), ("trajectory_digest", "TEXT"),
    ("error", "TEXT"), ("worker", "TEXT"), ("finished_utc", "TEXT"),
)
_BOOLS = ("control", "captured", "within_capture_radius")


class SpecMismatch(ValueError):
    """The results directory belongs to another campaign specification."""


def _ident(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _sql_value(v):
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return v


class Store:
    """``DIR/campaign.sqlite`` of one campaign.

    Parameters
    ----------
    out_dir : Path
        The results directory (created).
    spec_hash : str
        Hash of the normalized specification (:meth:`drogue_hil.campaign.spec.Plan.spec_hash`).
    spec : dict
        The normalized specification, kept for the refusal message.
    grid_keys : list of str
        Config keys of the grid, one column each.

    Raises
    ------
    SpecMismatch
        When the directory holds another specification's results.
    """

    def __init__(self, out_dir: Path, spec_hash: str, spec: dict, grid_keys: list[str]):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / DB_NAME
        self.grid_keys = list(grid_keys)
        self.columns = [c for c, _ in HEAD] + self.grid_keys + [c for c, _ in TAIL]
        self.db = sqlite3.connect(self.path, timeout=30.0)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        with self.db:
            self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            held = dict(self.db.execute("SELECT key, value FROM meta"))
        if held.get("spec_hash", spec_hash) != spec_hash:
            old = json.loads(held.get("spec", "{}"))
            differ = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
            self.db.close()
            raise SpecMismatch(
                f"{self.dir} holds the results of another campaign specification "
                f"({old.get('name', '?')!r}, spec {held['spec_hash'][:12]}; this one is {spec_hash[:12]}, "
                f"differing in: {', '.join(differ) or 'nothing visible'}): give another --out, "
                f"or remove {self.path} to start afresh")
        with self.db:
            if "spec_hash" not in held:
                self.db.executemany("INSERT INTO meta (key, value) VALUES (?, ?)",
                                    [("spec_hash", spec_hash), ("spec", json.dumps(spec, sort_keys=True)),
                                     ("grid_keys", json.dumps(self.grid_keys))])
            cols = [f"{_ident(c)} {t}" for c, t in HEAD] + [_ident(k) for k in self.grid_keys] + \
                   [f"{_ident(c)} {t}" for c, t in TAIL]
            self.db.execute(f"CREATE TABLE IF NOT EXISTS runs ({', '.join(cols)})")
        self._insert = (f"INSERT OR REPLACE INTO runs ({', '.join(map(_ident, self.columns))}) "
                        f"VALUES ({', '.join('?' * len(self.columns))})")

    def finished(self) -> dict[str, str]:
        """``{run_id: status}`` of every committed run."""
        return dict(self.db.execute("SELECT run_id, status FROM runs"))

    def commit(self, row: dict) -> None:
        """Write one run's row in its own transaction (replacing an earlier row of that run)."""
        with self.db:
            self.db.execute(self._insert, [_sql_value(row.get(c)) for c in self.columns])

    def rows(self) -> list[dict]:
        """Every committed row, by run id; booleans decoded (``captured`` may be None)."""
        cur = self.db.execute(f"SELECT {', '.join(map(_ident, self.columns))} FROM runs ORDER BY point, seed, "
                              f"control DESC")
        out = []
        for values in cur:
            r = dict(zip(self.columns, values))
            for k in _BOOLS:
                if r[k] is not None:
                    r[k] = bool(r[k])
            out.append(r)
        return out

    def export_csv(self) -> Path:
        """``runs.csv`` beside the database, same columns, written whole or not at all."""
        path = self.dir / CSV_NAME
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for values in self.db.execute(f"SELECT {', '.join(map(_ident, self.columns))} FROM runs "
                                          f"ORDER BY point, seed, control DESC"):
                w.writerow(["" if v is None else v for v in values])
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        self.db.close()
