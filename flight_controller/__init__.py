"""Embedded-style flight controller: the fin-control loop of the bench, one fin command per period
(the gains file's ``dt_s``, 10 ms in the shipped designs).

* ``law``: the LQR with a constant-gain observer and fin allocation (``allocation``: the exact
  inverse of the two-ring force map, polar for force-unit designs), as two laws with one ``step``
  each: the integer-only fixed-point law (``law.fixed_law``, its compiled tick ``law.kernel``,
  on ``fixedpoint``) and its float reference (``law.float_law``);
* ``watchdog``: freshness of the measurement groups, NORMAL / DEGRADED / FAILSAFE (hold trim);
* ``params``: the law's tunable scalar policies (slew rate, input limits, failsafe timeout);
* ``gains``: the gains file the offline design (``drogue_hil.design``) writes and the law reads,
  written by ``toml_writer`` (deterministic TOML);
* ``measurements``, ``runner``: sensor samples to measurement groups, one fin command per tick;
* ``process``: the controller process (``drogue-hil controller``), its link I/O over
  ``link`` (decoding sensor frames, sending signed fin commands).

It knows the drogue only through those messages and its gains file: of the other packages it
imports ``link`` alone (the sample types in ``measurements`` and ``runner``, the wire in
``process``) and the parameter mechanism ``drogue_hil.schema``, never ``plant``, ``telemetry`` or
the rest of ``drogue_hil`` (``tests/test_package_graph.py``).
"""
