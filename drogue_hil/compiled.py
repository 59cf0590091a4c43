"""Calling a numba kernel without its per-call type resolution, where the argument types never change.

A leaf module (it imports nothing of the project's): the plant and the flight controller use it.
"""

from __future__ import annotations


def exact_overload(dispatcher, args: tuple):
    """``dispatcher``'s compiled entry point for exactly the numba types of ``args``, else ``dispatcher``.

    The same machine code the dispatcher would run for these arguments, called without its
    per-call type resolution, which for nested tuples of arrays costs several microseconds a call
    (named tuples go through numba's Python-level ``typeof``). Only for arguments whose types
    never change: arrays mutated in place, the same named tuples, Python ints. ``dispatcher`` must
    have been called with such arguments before (compiled or loaded from its cache).
    """
    try:  # numba's dispatcher internals: any change there only costs the shortcut
        overloads = dispatcher.overloads
        cres = overloads.get(tuple(dispatcher.typeof_pyval(a) for a in args)) if overloads else None
        return dispatcher if cres is None else cres.entry_point
    except AttributeError:  # e.g. NUMBA_DISABLE_JIT: a plain function
        return dispatcher
