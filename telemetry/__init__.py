"""Telemetry: the Rerun recorder process, its blueprint, the MAVLink .tlog and post-flight review.

A sink only: it reads what the plant and the controller publish and never feeds back.

* :mod:`telemetry.recorder` -- :class:`~telemetry.recorder.Recorder` and the ``drogue-hil record`` process
* :mod:`telemetry.scene` -- entity paths, timelines, the static 3D scene
* :mod:`telemetry.blueprint` -- the default viewer layout sent into each recording
* :mod:`telemetry.tlog` -- ``.tlog`` writer and reader (pymavlink's format), spec-true re-encoding
* :mod:`telemetry.angles` -- fin angles unwrapped, commanded and achieved on one turn
* :mod:`telemetry.rrdread` -- reading a recording back into numpy
* :mod:`telemetry.metrics` -- the run metrics (deviation, capture, trajectory digest) of a run's summary
* :mod:`telemetry.review` -- ``drogue-hil review``: metrics, plots, report
* :mod:`telemetry.synthetic` -- full-rate synthetic traffic for tests and benchmarks
"""
