"""What the recording looks like: entity paths, series names, the static 3D scene.

Entity tree (mirrors the physical one)::

    world                      ViewCoordinates FRD (tanker axes: X forward, Y right, Z down)
    world/tanker               static: axes arrows at the tanker CG
    world/hose                 LineStrips3D: every node of the hose per plant record
    world/drogue               Transform3D from p_TD_T and q_TD (+ static axes and canopy)
    world/receiver             Transform3D from p_receiver_T (+ static nose marker)
    plant/<field>              Scalars: every field of the plant records (nodes_T only as world/hose)
    fins/forward_deg, fins/aft_deg   Scalars (commanded, achieved): the plant records' fin_cmd_rad
                               and fin_rad in degrees, unwrapped, on one turn (telemetry.angles)
    controller/<field>         Scalars: controller records
    controller/fins/<field>    Scalars: decoded HIL_ACTUATOR_CONTROLS (delta_fwd_rad, delta_aft_rad, mode, lockstep)
    sensors/imu|attitude|dgps|truth/<field>   Scalars: decoded MAVLink samples
    link/<component>/<field>   Scalars: link statistics records (sent, received, rejected, latency_ms)
    link/heartbeat/<component>/state          Scalars: HEARTBEAT system_status (MAV_STATE)
    link/step/<field>          Scalars: lockstep step markers
    link/recorder/<key>        Scalars per flush: frames seen, decoded, rejected, lost (MAVLink seq gaps)
    events                     TextLog: records of kind "event", state changes, rejections
    run_info                   static: the run_info record (AnyValues + full JSON)
    recorder                   static: the recorder's receive clock (JSON: wall_offset_ns)
    telemetry/<name>/<field>   Scalars: records of any other kind

Timelines: ``sim_time`` (duration, the sample's own ``t_ns``) and ``receive_time`` (timestamp: the
recorder's monotonic receive stamp shifted onto the wall clock by one fixed offset per recording).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

SIM_TIME = "sim_time"
RECEIVE_TIME = "receive_time"
RECORDER_INFO = "recorder"

#: MAVLink keys (suffix under the run prefix) -> entity base path.
MAVLINK_ENTITIES = {
    "sensors/imu": "sensors/imu",
    "sensors/attitude": "sensors/attitude",
    "sensors/dgps": "sensors/dgps",
    "truth/state": "sensors/truth",
    "cmd/fins": "controller/fins",
    "sync/step": "link/step",
}
HEARTBEAT_PREFIX = "heartbeat/"
TELEMETRY_PREFIX = "telemetry/"

#: Plant record fields with a place in the 3D scene.
HOSE_FIELD = "nodes_T"
DROGUE_POSITION = "p_TD_T"
DROGUE_ATTITUDE = "q_TD"
RECEIVER_POSITION = "p_receiver_T"
FIN_COMMAND = "fin_cmd_rad"
FIN_ANGLE = "fin_rad"
#: Derived fin entities (degrees, unwrapped) -> series names (commanded, achieved).
FIN_ENTITIES = {"fins/forward_deg": ["forward commanded", "forward achieved"],
                "fins/aft_deg": ["aft commanded", "aft achieved"]}

HOSE_RADIUS_M = 0.035
DROGUE_HALF_SIZES_M = (0.3, 0.32, 0.32)  # a basket about 0.64 m across


def series_names(field: str, n: int, streams: list[str] | None = None) -> list[str]:
    """Legend names of the ``n`` components of a field.

    Stream names from a link record's header for per-stream counters; ``w x y z`` for
    quaternions; ``x y z`` for frame-tagged 3-vectors; ``fwd aft`` for fin pairs; indices else.
    """
    if streams is not None and len(streams) == n:
        return [f"{field}/{s}" for s in streams]
    if n == 1:
        return [field]
    if n == 4 and field.startswith("q"):
        comps = ["w", "x", "y", "z"]
    elif n == 3:
        comps = ["x", "y", "z"]
    elif n == 2 and ("fin" in field or field == "u_cmd_rad"):
        comps = ["fwd", "aft"]
    elif n == 2 and field == "alpha_beta_rad":
        comps = ["alpha", "beta"]
    else:
        comps = [str(i) for i in range(n)]
    return [f"{field}.{c}" for c in comps]


def log_static_scene(rec: rr.RecordingStream) -> None:
    """Coordinates and the geometry that never moves (tanker axes, drogue and receiver markers)."""
    rec.log("world", rr.ViewCoordinates.FRD, static=True)
    axes = np.eye(3) * 3.0
    rec.log("world/tanker", rr.Arrows3D(origins=np.zeros((3, 3)), vectors=axes,
                                        colors=[(230, 60, 60), (60, 200, 60), (60, 100, 230)],
                                        labels=["X forward", "Y right", "Z down"]), static=True)
    rec.log("world/hose", rr.LineStrips3D.from_fields(radii=HOSE_RADIUS_M, colors=(90, 90, 90)), static=True)
    rec.log("world/drogue", rr.TransformAxes3D(0.6), static=True)
    rec.log("world/drogue/canopy", rr.Ellipsoids3D(half_sizes=[DROGUE_HALF_SIZES_M], colors=[(250, 170, 30)],
                                                   fill_mode="MajorWireframe"), static=True)
    rec.log("world/receiver/nose", rr.Points3D([[0.0, 0.0, 0.0]], radii=0.25, colors=[(60, 120, 230)],
                                               labels=["receiver probe"]), static=True)
