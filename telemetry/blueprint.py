"""The default Rerun blueprint of a run, kept apart from the data.

The recorder sends it into the ``.rrd`` (``RecordingStream.send_blueprint``), so ``rerun run.rrd``
opens ready to read: the 3D scene (hose, drogue, receiver, in tanker axes), the lateral (y) and
vertical (z) deviation of the drogue, the fin angles commanded against achieved, the link latency,
and the event log. Entity paths as in :mod:`telemetry.scene`.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from .scene import SIM_TIME


def default_blueprint() -> rrb.Blueprint:
    """Blueprint: 3D view left; deviation, fins, latency stacked right; event log below."""
    deviation = rrb.TimeSeriesView(
        name="Drogue deviation y, z (m)", origin="plant/deviation_T",
        # the x component (along the hose) is not what the controller holds: hide it, keep y and z
        overrides={"plant/deviation_T": rr.SeriesLines(names=["x", "y (lateral)", "z (vertical)"],
                                                       visible_series=[False, True, True])},
    )
    fins = rrb.TimeSeriesView(
        name="Fin angles: commanded vs actual (rad)", origin="/",
        contents=["plant/fin_cmd_rad", "plant/fin_rad", "controller/fins/delta_fwd_rad",
                  "controller/fins/delta_aft_rad"],
    )
    latency = rrb.TimeSeriesView(name="Link latency (ms)", origin="link", contents=["$origin/*/latency_ms"])
    world = rrb.Spatial3DView(name="Hose and drogue (tanker axes)", origin="world")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world, rrb.Vertical(deviation, fins, latency), column_shares=[3, 2]),
            rrb.Horizontal(rrb.TextLogView(name="Events", origin="events"),
                           rrb.TextDocumentView(name="Run", origin="run_info/summary")),
            row_shares=[4, 1],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
    )
