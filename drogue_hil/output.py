"""Console output: a human summary on stdout, or with ``--json`` exactly one JSON object there.

Progress goes to stderr and is silent under ``--json``.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _clean(float(obj.real)), "im": _clean(float(obj.imag))}
    if isinstance(obj, (np.floating,)):
        obj = float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit_json(obj: dict) -> None:
    sys.stdout.write(json.dumps(_clean(obj), indent=None, separators=(",", ":")) + "\n")
    sys.stdout.flush()


class Progress:
    """Progress of a long command: a tqdm bar on stderr for work of ``total`` units, with a line
    of status text (never on stdout, so ``--json`` stays one object).

    ``quiet`` turns it off. On a terminal it redraws in place; in a log file it writes a line at
    most every ``log_interval_s`` seconds. ``message(text)`` sets the status text (set-up stages,
    simulated time); ``advance(n)`` moves the bar by ``n`` units.
    """

    def __init__(self, total: float, desc: str, *, unit: str = "it", quiet: bool = False,
                 log_interval_s: float = 5.0):
        from tqdm import tqdm

        tty = sys.stderr.isatty()
        self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=quiet, leave=tty,
                         mininterval=0.2 if tty else log_interval_s, dynamic_ncols=tty,
                         bar_format=None if tty else "{desc}: {n:.1f}/{total:.1f} {unit} [{elapsed}] {postfix}")

    def message(self, text: str) -> None:
        self._bar.set_postfix_str(text, refresh=True)

    def advance(self, n: float = 1.0) -> None:
        self._bar.update(n)

    def step(self, what: str = "") -> None:
        """One unit done; ``what`` is the status text."""
        self._bar.update(1)
        if what:
            self._bar.set_postfix_str(what, refresh=False)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
