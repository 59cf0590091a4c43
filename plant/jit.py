"""The numba decorators for physics kernels.

No fast-math: IEEE semantics, so a run is reproducible bit for bit in every process. With
fast-math flags (reassociation, FMA contraction, approximate functions) the code LLVM emits for a
kernel depended on what was compiled in the same process and what came from numba's cache: a
cold-cache process and a warm one gave different trajectories from the same seed, which broke the
lockstep-equals-in-process promise (its cost in speed: docs/status.md, Performance).
``error_model='numpy'`` drops Python's
zero-division checks from the hot loops (a zero divisor gives inf/NaN, which the callers'
finiteness checks catch).

``inline_kernel`` is ``kernel`` inlined into its numba callers (at the numba-IR level): the pieces
of the right-hand side use it, because a compiled call passes every array of its arguments by value
through the stack, which costs as much as the small loops behind it.

``borrowing_kernel`` is for an entry point that only reads and writes arrays it is given (no
allocation, no array returned, nothing kept): it is compiled without reference counting (numba's
private ``_nrt=False``, the workaround numba's developers give in numba issue #2350). With
reference counting, numba increfs and decrefs every array of every argument, an atomic operation
each; its pruning pass cannot remove them once inlined branches end the arrays' lifetimes on
different paths, and for the right-hand side they cost a quarter of its time. Anything that needs
the runtime (an allocation) fails to compile there rather than misbehaving. Numba compiles a
callee with its caller's runtime setting unless the callee sets its own, so ``kernel`` and
``inline_kernel`` set theirs: a ``kernel`` called from a ``borrowing_kernel`` (``air_velocity``
from the right-hand side) may allocate; an ``inline_kernel`` inlined into one may not.

Numba's on-disk cache does not track changes in functions called from another module: after
editing a kernel, clear the cache (``make clean-cache``) or set NUMBA_CACHE_DIR to a fresh folder.
"""

from numba import njit

FASTMATH = frozenset()  # see the module docstring: reproducibility across processes

kernel = njit(cache=True, fastmath=set(FASTMATH), error_model="numpy", _nrt=True)
inline_kernel = njit(cache=True, fastmath=set(FASTMATH), error_model="numpy", inline="always", _nrt=True)
borrowing_kernel = njit(cache=True, fastmath=set(FASTMATH), error_model="numpy", _nrt=False)
