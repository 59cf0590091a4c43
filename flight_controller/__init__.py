"""Embedded-style flight controller: the 100 Hz fin-control loop of the bench.

* ``law``: the LQR with a constant-gain observer and fin allocation (``allocation``: the exact
  inverse of the two-ring force map, polar for force-unit designs), as an integer-only
  fixed-point law (``fixedpoint``) and its float reference;
* ``watchdog``: freshness of the measurement groups, NORMAL / DEGRADED / FAILSAFE (hold trim);
* ``gains``: the gains file the offline design (``drogue_hil.design``) writes and the law reads;
* ``measurements``, ``runner``: sensor samples to measurement groups, one fin command per tick;
* ``process``: the controller process (``drogue-hil controller``), its link I/O over
  ``link`` (decoding sensor frames, sending signed fin commands).

It knows the drogue only through those messages and its gains file: nothing here imports
``plant``, ``telemetry`` or ``drogue_hil``.
"""
