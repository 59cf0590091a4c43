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
    """A one-line progress indicator on stderr (silent when ``quiet``)."""

    def __init__(self, total: int, label: str, quiet: bool = False):
        self.total = max(int(total), 1)
        self.label = label
        self.quiet = quiet or not sys.stderr.isatty()
        self.done = 0

    def step(self, what: str = "") -> None:
        self.done += 1
        if not self.quiet:
            sys.stderr.write(f"\r{self.label}: {self.done}/{self.total} {what}   ")
            sys.stderr.flush()
            if self.done >= self.total:
                sys.stderr.write("\n")
