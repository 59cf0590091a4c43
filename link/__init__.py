"""The link between the bench's processes.

Modules: :mod:`link.samples` (SI sample types, components), :mod:`link.messages` (the MAVLink 2
mapping, :class:`~link.messages.Encoder`, checking :class:`~link.messages.Decoder`),
:mod:`link.signing` (MAVLink 2 signing keys), :mod:`link.sequence` (loss and order tracking),
:mod:`link.keys` (Zenoh key names), :mod:`link.impairments` (seeded latency, jitter, loss,
reordering and duplication), :mod:`link.transport` (Zenoh sessions from explicit endpoints,
publishers, subscribers with receive stamps, impaired publishing in wall time) and
:mod:`link.router` (a Zenoh router for two-host runs, ``drogue-hil router``), :mod:`link.geodetic`
(tanker axes to latitude, longitude, altitude) and :mod:`link.gcs` (an output-only MAVLink stream
for a ground station, ``--gcs``). Nothing here imports ``plant``, ``flight_controller``, ``telemetry``
or the orchestration package.
"""
