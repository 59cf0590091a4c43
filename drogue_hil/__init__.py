

import os as _os

# One BLAS thread, set before numpy loads: the real-time processes must not spin OpenBLAS threads
# on two cores (docs/physics.md), and the controller design (balanced reduction of a 246-state model,
# Riccati solutions) comes out measurably different with threaded BLAS: one setting everywhere.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

