"""No cyclic garbage collection inside a simulation loop.

The loop allocates thousands of short-lived objects per simulated second (samples, tuples, small
arrays) and makes no reference cycles worth collecting, yet every allocation counts towards the
next collection, and each older-generation pass walks every object set-up left behind (meshes,
compiled-kernel handles, modules): measured, a third of an in-process run went into collections.
Freezing set-up's objects takes them out of the collector's view; disabling it for the loop stops
the rest. Results do not depend on it: collection only frees unreachable objects.
"""

from __future__ import annotations

import contextlib
import gc


@contextlib.contextmanager
def gc_paused():
    """Collect and freeze what exists, run the body with the collector off, then restore it.

    Re-entrant and exception-safe: the collector is re-enabled only if it was enabled on entry, and
    the frozen set is released only by the outermost user (``gc.freeze`` does not nest).
    """
    was_enabled = gc.isenabled()
    was_frozen = gc.get_freeze_count() > 0
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        if not was_frozen:
            gc.unfreeze()
