"""The default Rerun blueprint of a run, kept apart from the data.

The recorder sends it into the ``.rrd`` (``RecordingStream.send_blueprint``), so ``rerun run.rrd``
opens ready to read: the 3D scene (hose, drogue, receiver, in tanker axes), the lateral (y, positive
right) and vertical (z, positive down) deviation of the drogue, the fin angles commanded against
achieved in degrees, unwrapped (the recorder's ``fins/*``, :mod:`telemetry.angles`), the
controller's and the plant's modes, the link latency, and the event log. Entity paths as in
:mod:`telemetry.scene`.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from .scene import FIN_ENTITIES, SIM_TIME

#: Mode signals drawn in the modes view (0/1/2 levels, see link.records).
MODE_ENTITIES = ["controller/watchdog_mode", "controller/fin_mode", "plant/failsafe"]


def default_blueprint() -> rrb.Blueprint:
    """Blueprint: 3D view left; deviation, fins, modes, latency stacked right; event log below."""
    deviation = rrb.TimeSeriesView(
        name="Drogue deviation (m): y + right, z + down", origin="plant/deviation_T",
        # the x component (along the hose) is not what the controller holds: hide it, keep y and z
        overrides={"plant/deviation_T": rr.SeriesLines(names=["x", "y (lateral, + right)", "z (vertical, + down)"],
                                                       visible_series=[False, True, True])},
    )
    fins = rrb.TimeSeriesView(name="Fin angles (deg, unwrapped): commanded vs achieved", origin="fins",
                              contents=[f"/{p}" for p in FIN_ENTITIES])
    modes = rrb.TimeSeriesView(
        name="Modes: watchdog 0 ok / 1 degraded / 2 fail-safe; fins 0 passive / 1 active / 2 fail-safe; "
             "plant fail-safe 1",
        origin="/", contents=MODE_ENTITIES)
    latency = rrb.TimeSeriesView(name="Link latency (ms)", origin="link", contents=["$origin/*/latency_ms"])
    world = rrb.Spatial3DView(name="Hose and drogue (tanker axes)", origin="world")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world, rrb.Vertical(deviation, fins, modes, latency, row_shares=[3, 3, 2, 2]),
                           column_shares=[3, 2]),
            rrb.Horizontal(rrb.TextLogView(name="Events", origin="events"),
                           rrb.TextDocumentView(name="Run", origin="run_info/summary")),
            row_shares=[4, 1],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
    )
