"""Sensor emulation on the drogue: strapdown IMU (200 Hz), AHRS attitude (100 Hz), DGPS baseline (20 Hz).

The plant calls :meth:`SensorSuite.step` every integration step with the :class:`SensorTruth`; the
suite returns the :mod:`link.samples` objects due for delivery, ready for the wire.

Modules: :mod:`.params` (parameter table), :mod:`.kernels` (numba measurement kernels),
:mod:`.channels` (one emulator per sensor), :mod:`.suite` (scheduling and delivery).
"""

from .params import G0_MPS2, AhrsParams, DgpsParams, ImuParams, SensorParams
from .suite import SensorSuite, SensorTruth, specific_force

__all__ = [
    "G0_MPS2", "AhrsParams", "DgpsParams", "ImuParams", "SensorParams", "SensorSuite", "SensorTruth",
    "specific_force",
]
