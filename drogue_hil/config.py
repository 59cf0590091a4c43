"""The bench's configuration: typed, frozen, checked on load.

A config file is TOML with the sections below. A file may name a ``base`` file (path relative to
itself) whose tables it overrides key by key, so that scenarios restate only what they change.
Every key carries its unit in its name or in its declaration; ``drogue-hil config keys`` lists them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from plant.atmosphere import isa, true_airspeed_mps
from plant.sensors import SensorParams

from .schema import ConfigError, build, deep_merge, param, read_toml, section

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class Meta:
    name: str = param("unnamed", doc="short name of the configuration")
    description: str = param("", doc="free text")


@dataclass(frozen=True)
class Flight:
    altitude_m: float = param(6000.0, unit="m", min=-610.0, max=20_000.0, doc="ISA geopotential altitude")
    airspeed_mps: float | None = param(None, unit="m/s", min=1.0, max=400.0, doc="true airspeed")
    airspeed_kt: float | None = param(None, unit="kt", min=1.0, max=800.0, doc="true airspeed")
    mach: float | None = param(None, unit="-", min=0.01, max=0.95, doc="Mach number")
    gravity_mps2: float = param(9.80665, unit="m/s^2", min=0.0, max=20.0, doc="gravity, +Z (down)")

    def validate(self):
        given = [k for k in ("airspeed_mps", "airspeed_kt", "mach") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give only one of airspeed_mps, airspeed_kt, mach (got {given})")

    def true_airspeed_mps(self) -> float:
        """True airspeed in m/s (default Mach 0.5223 when none is given, the paper's Table 6)."""
        if self.airspeed_mps is None and self.airspeed_kt is None and self.mach is None:
            return true_airspeed_mps(self.altitude_m, mach=0.5223)
        return true_airspeed_mps(self.altitude_m, mps=self.airspeed_mps, kt=self.airspeed_kt, mach=self.mach)


@dataclass(frozen=True)
class Hose:
    length_m: float = param(20.0, unit="m", min=0.5, max=100.0, doc="trailed hose length")
    segments: int = param(40, min=2, max=400, doc="number of rigid links n (nodes 0..n)")
    linear_density_kg_per_m: float = param(2.38, unit="kg/m", min=0.01, max=50.0, doc="mass per length")
    inner_diameter_m: float = param(0.05, unit="m", min=0.0, max=0.5, doc="bore, for the second moment of area")
    outer_diameter_m: float = param(0.067, unit="m", min=0.001, max=0.5, doc="outer diameter, drag and area")
    youngs_modulus_pa: float = param(13.8e6, unit="Pa", min=0.0, max=1e12, doc="E of the hose wall")
    bending: bool = param(True, doc="bending restoring forces (paper eq. 10-13)")
    drag: bool = param(True, doc="Hoerner skin-friction and pressure drag")
    cd_normal: float | None = param(None, unit="-", min=0.0, max=5.0,
                                    doc="pressure-drag coefficient; omit for the Reynolds table")
    cf_tangential: float | None = param(None, unit="-", min=0.0, max=1.0,
                                        doc="skin-friction coefficient; omit for the Reynolds table")

    def validate(self):
        if self.inner_diameter_m >= self.outer_diameter_m:
            raise ValueError(
                f"inner_diameter_m {self.inner_diameter_m} must be less than outer_diameter_m {self.outer_diameter_m}")


@dataclass(frozen=True)
class Drogue:
    mass_kg: float = param(29.5, unit="kg", min=0.1, max=500.0, doc="drogue mass, lumped at the last node")
    aero_model: str = param("coefficients", choices=("coefficients", "drag_area"),
                            doc="'coefficients' (paper eq. 29) or 'drag_area' (Cd*S along the relative wind)")
    drag_area_m2: float = param(0.233, unit="m^2", min=0.0, max=10.0, doc="Cd*S for aero_model='drag_area'")
    reference_area_m2: float = param(0.25, unit="m^2", min=1e-4, max=10.0, doc="S of eq. 29")
    reference_length_m: float = param(0.61, unit="m", min=1e-3, max=10.0,
                                      doc="moment reference length (canopy diameter; paper silent)")
    inertia_kg_m2: tuple[float, float, float] = param([0.5, 2.0, 2.0], unit="kg m^2", min=1e-4, max=100.0,
                                                      doc="principal inertia about the CG (x, y, z body)")
    cd0: float = param(0.3695, unit="-", min=0.0, max=5.0, doc="Table 3")
    cl_alpha_per_deg: float = param(0.00226, unit="1/deg", min=-1.0, max=1.0, doc="Table 4")
    cm_alpha_per_deg: float = param(-0.00411, unit="1/deg", min=-1.0, max=1.0, doc="Table 4")
    cy_beta_per_deg: float = param(-0.00226, unit="1/deg", min=-1.0, max=1.0, doc="Table 5 (C_c beta)")
    cn_beta_per_deg: float = param(0.00411, unit="1/deg", min=-1.0, max=1.0,
                                   doc="Table 5, sign for standard body axes (see docs/physics.md)")
    cm_q_per_rad: float = param(-6.0, unit="1/rad", min=-100.0, max=0.0,
                                doc="pitch damping on q c/(2V); paper silent, estimate")
    cn_r_per_rad: float = param(-6.0, unit="1/rad", min=-100.0, max=0.0, doc="yaw damping on r c/(2V)")
    cl_p_per_rad: float = param(-1.0, unit="1/rad", min=-100.0, max=0.0, doc="roll damping on p c/(2V)")


@dataclass(frozen=True)
class Tanker:
    tow_point_m: tuple[float, float, float] = param([0.0, 0.0, 0.0], unit="m",
                                                    doc="pod tow point (hose node 0), tanker frame")


@dataclass(frozen=True)
class Integration:
    dt_ns: int = param(2_500_000, unit="ns", min=1_000, max=100_000_000,
                       doc="RK4 step; must divide the sensor, record and controller periods")
    baumgarte_omega_rad_s: float = param(40.0, unit="rad/s", min=0.0, max=1e4,
                                         doc="constraint stabilization natural frequency")
    baumgarte_zeta: float = param(1.0, unit="-", min=0.0, max=10.0, doc="constraint stabilization damping")
    steady_fields: str = param("held_per_step", choices=("held_per_step", "per_stage"),
                               doc="mesh lookups once per step (held over the RK stages) or every stage")


@dataclass(frozen=True)
class Scenario:
    duration_s: float = param(7.0, unit="s", min=0.0, max=86_400.0, doc="simulated time")
    settling_s: float = param(0.0, unit="s", min=0.0, max=3600.0,
                              doc="deviation statistics start after this time")
    capture_radius_m: float = param(0.3, unit="m", min=0.0, max=10.0, doc="Rc of the capture check")
    seed: int = param(1, min=0, max=2**63 - 1, doc="seed of every random source (turbulence, sensors)")
    record_rate_hz: float = param(100.0, unit="Hz", min=1.0, max=1000.0, doc="rate of recorded samples")
    ideal_sensors: bool = param(False, doc="noise-free, delay-free sensors (the paper's assumption)")
    controller_law: str = param("fixed", choices=("fixed", "float"), doc="fixed-point law or its float reference")


@dataclass(frozen=True)
class FlowFieldSource:
    """Where a steady CFD field comes from: a mesh file meshio reads, or a generated stand-in."""

    enabled: bool = param(False, doc="include this perturbation")
    mesh: str = param("generated", doc="'generated' (analytic stand-in, cached) or a mesh file path")
    velocity_key: str = param("velocity", doc="name of the velocity array in the mesh file")
    cells: int = param(200_000, min=1_000, max=100_000_000, doc="size of a generated stand-in mesh")
    model: dict = param({}, doc="generator parameters of the stand-in (see `drogue-hil mesh generate`)")


@dataclass(frozen=True)
class Wake(FlowFieldSource):
    pass


@dataclass(frozen=True)
class BowWave(FlowFieldSource):
    start_behind_drogue_m: float = param(10.0, unit="m", min=0.0, max=200.0,
                                         doc="probe tip this far aft of the drogue at t = 0")
    closing_speed_mps: float = param(1.5, unit="m/s", min=0.0, max=20.0, doc="approach speed")
    stop_behind_drogue_m: float = param(0.0, unit="m", min=-5.0, max=200.0,
                                        doc="the probe holds once this close (contact at 0)")
    offset_m: tuple[float, float, float] = param([0.0, 0.0, 0.0], unit="m",
                                                 doc="probe tip offset from the drogue's line, tanker axes")
    start_s: float = param(0.0, unit="s", min=0.0, max=3600.0, doc="when the bow wave appears")


@dataclass(frozen=True)
class Turbulence:
    enabled: bool = param(False, doc="Dryden turbulence")
    intensity: str = param("severe", choices=("light", "moderate", "severe"),
                           doc="MIL-F-8785C probability-of-exceedance level")
    scale_lengths: str = param("mil-f-8785c", choices=("mil-f-8785c", "mil-hdbk-1797"),
                               doc="scale-length convention")
    dt_s: float = param(0.005, unit="s", min=1e-4, max=1.0, doc="gust track sampling step")
    scope: str = param("hose_and_drogue", choices=("hose_and_drogue", "drogue"),
                       doc="where the gust acts: every hose node and the drogue (a frozen field), or the "
                           "drogue's aerodynamics only, the hose in the mean flow (docs/parameters.md)")
    filter: str = param("dryden", choices=("dryden", "paper_eq25"),
                        doc="shaping-filter normalisation: 'dryden' has the variance of eq. 22-24, "
                            "'paper_eq25' the paper's printed filter with its 1/sqrt(pi) (variance sigma^2/pi)")


@dataclass(frozen=True)
class Fins:
    table: str = param("aero/strake_fins.csv", doc="fin-increment table (CSV long format), relative to configs/")
    servo_tau_s: float = param(0.02, unit="s", min=1e-4, max=1.0, doc="servo first-order lag")
    servo_rate_max_deg_s: float = param(400.0, unit="deg/s", min=1.0, max=3600.0,
                                        doc="servo slew limit (paper: 400 deg/s); the design writes it into the "
                                            "gains file, whose law then slews at the same rate")
    encoder_bits: int = param(12, min=4, max=24, doc="shaft encoder resolution")
    trim_relative_deg: float = param(90.0, unit="deg", min=1.0, max=179.0,
                                     doc="design trim: aft minus forward ring angle, resultant vertical")
    force_scale: float = param(1.0, unit="-", min=0.0, max=20.0,
                               doc="scales the table's control-force increments (each pair's coefficients "
                                   "minus their mean over the ring angle), not the delta-independent part "
                                   "(the fins' share of the drogue's alpha/beta derivatives and drag)")
    # The synthetic fin model (plant.fins.model) that generated `table`; the table's JSON sidecar
    # must agree (checked on load). Sources in docs/parameters.md.
    incidence_deg: float = param(15.0, unit="deg", min=-45.0, max=45.0,
                                 doc="built-in plate incidence i0 (paper silent)")
    vortex_lift: bool = param(False, doc="Polhamus suction analogy: lift K_p sin cos^2 + side-edge vortex "
                                         "lift K_v sin^2 cos (Polhamus NASA TN D-3767; Lamar TN D-7921)")
    vortex_kv: float = param(3.141592653589793, unit="-", min=0.0, max=10.0,
                             doc="side-edge vortex-lift factor K_v (Lamar: pi in the slender limit)")
    body_interference: bool = param(False, doc="slender-body wing-body interference, NACA Report 1307: "
                                               "incidence lift x K_W(B), crossflow lift x (1 + a/s)^2")
    body_radius_forward_m: float = param(0.1, unit="m", min=0.0, max=1.0, doc="shell radius a at the forward pair")
    body_radius_aft_m: float = param(0.1, unit="m", min=0.0, max=1.0, doc="shell radius a at the aft pair")
    q_ratio_forward: float = param(1.0, unit="-", min=0.1, max=1.5,
                                   doc="local over freestream dynamic pressure at the forward pair (canopy blockage)")
    q_ratio_aft: float = param(1.0, unit="-", min=0.1, max=1.5,
                               doc="local over freestream dynamic pressure at the aft pair, nearer the canopy")
    cn_max: float | None = param(None, unit="-", min=0.1, max=5.0,
                                 doc="stall cap on each plate's own lift coefficient (local q; the lift it carries "
                                     "over onto the body is not capped); omit for none")


@dataclass(frozen=True)
class Design:
    """LQR design of the paper's section 3.4 (weights as printed; SI units: m, m/s, rad, rad/s; inputs rad)."""

    q_position: float = param(1.0e10, min=0.0, doc="Q weight on y, z (1/m^2)")
    q_velocity: float = param(1.0e4, min=0.0, doc="Q weight on v, w (s^2/m^2)")
    q_angle: float = param(1.0e4, min=0.0, doc="Q weight on alpha, beta (1/rad^2)")
    q_rate: float = param(1.0e4, min=0.0, doc="Q weight on omega_z, omega_y (s^2/rad^2)")
    r_input: float = param(0.0612e-7, min=1e-30, doc="R weight on both fin angles (1/rad^2)")
    reduced_order: int = param(8, min=8, max=40, doc="order of the balanced reduction (the LQR state is 8)")
    reduced_order_max: int = param(40, min=8, max=40,
                                   doc="force design: when the full-order check finds the reduced model misses a "
                                       "mode the controller excites, the reduction is raised by 4 states, up to this "
                                       "(reduced_order or less: no retry)")
    observer_state_noise: float = param(1.0e-8, min=0.0, max=1.0,
                                        doc="Kalman process noise on every reduced state, per tick (state units^2)")
    observer_input_noise_rad: float = param(0.05, unit="rad", min=0.0, max=10.0,
                                            doc="Kalman process noise as an unknown fin input, rms per tick: "
                                                "how strongly the observer attributes unexplained motion to disturbances")
    observer_input_noise_n: float = param(0.0, unit="N", min=0.0, max=1e5,
                                          doc="force design: the same in N of fin force, so that it does not grow "
                                              "with fins.force_scale; 0 = observer_input_noise_rad forward-pair "
                                              "forces")
    force_allocation: bool = param(True, doc="the law turns its commands into ring angles by the exact inverse of the "
                                             "two-ring force map (flight_controller.allocation); false: linear, "
                                             "commands clipped at 45 deg")
    allocation_relative_min_deg: float = param(10.0, unit="deg", min=1.0, max=89.0,
                                               doc="allocation: smallest |aft - forward| ring angle (rank is lost at 0)")
    allocation_relative_max_deg: float = param(170.0, unit="deg", min=91.0, max=179.0,
                                               doc="allocation: largest |aft - forward| ring angle (rank is lost at 180)")
    controller_rate_hz: float = param(100.0, unit="Hz", min=10.0, max=1000.0, doc="control loop rate")
    gains_file: str = param("gains/stabilization.toml", doc="gains file written by design, read by the controller")
    input: str = param("ring_angle", choices=("ring_angle", "force"),
                       doc="LQR input: the two ring angles (trim at fins.trim_relative_deg), or the fin force at the "
                           "drogue (trim at the rings' opposition, polar allocation; drogue_hil.design.design_force)")
    bryson_position_m: float = param(0.1, unit="m", min=1e-4, max=10.0,
                                     doc="force design: Bryson's largest acceptable position error (Q = 1/this^2 on y, z)")
    bryson_position_z_m: float = param(0.0, unit="m", min=0.0, max=10.0,
                                       doc="force design: the same for the vertical position alone; 0 = "
                                           "bryson_position_m")
    bryson_force_n: float = param(130.0, unit="N", min=0.0, max=1e5,
                                  doc="force design: Bryson's largest force (R = 1/this^2; about the Fig. 10 plates' "
                                      "authority, kept fixed so that stronger fins only widen the saturation); "
                                      "0 = the two pairs' sum at the configured fins")
    disturbance_states: bool = param(True, doc="force design: two Gauss-Markov states for the lateral and vertical "
                                                "gust at the drogue, entering the model as the gust does; the "
                                                "observer estimates them, the law answers with the LQR's response")
    disturbance_tau_s: float = param(0.0, unit="s", min=0.0, max=1000.0,
                                     doc="force design: correlation time of the disturbance states; 0 = L/V of the "
                                         "MIL-F-8785C scale length at the flight condition")
    disturbance_sigma_n: float = param(40.0, unit="N", min=0.0, max=1e5,
                                       doc="force design: rms of the gust's force on the drogue the observer "
                                           "expects (turned into m/s of gust by the linearization)")
    disturbance_feedforward: float = param(1.0, min=0.0, max=2.0,
                                           doc="force design: fraction of the LQR's response to the estimated gust "
                                               "that the law applies")
    force_trim_relative_deg: float = param(180.0, unit="deg", min=90.0, max=180.0,
                                           doc="force design: trim's aft minus forward ring angle (180: the "
                                               "rings opposed, least net force; less: a bias away from the "
                                               "pairs' dead zone at zero force, resultant vertical)")
    couple_input: bool = param(False, doc="force design: the model carries each pair at its own station (the resultant "
                                          "at the forward pair's, the aft pair's force as a couple over the stations' "
                                          "distance, fed from the applied angles); off: the aft pair counts with its "
                                          "position-equivalent force at the forward station")
    force_average_roll: bool = param(False, doc="force design: design on the mean of the plant at trim and with both "
                                                 "rings a quarter turn on (the opposed plates' stiffness turns with them)")
    allocation_hysteresis_n: float = param(6.0, unit="N", min=0.0, max=1000.0,
                                           doc="force design: below this request the forward ring holds and the aft "
                                               "ring adds the nearest force (at least allocation_hysteresis_hole x the "
                                               "pairs' difference)")
    allocation_hysteresis_hole: float = param(1.25, min=1.0, max=3.0,
                                              doc="force design: the hold rule's reach in units of the pairs' "
                                                  "difference 1 - rho (the hole no configuration reaches)")
    allocation_method: str = param("exact", choices=("exact", "line", "plan"),
                                   doc="force design: 'exact' slews the rings to the law of cosines' target (with "
                                       "the hold rule near zero force); 'line' tracks the request along the rings' "
                                       "line at once and turns the line only for the force across it "
                                       "(flight_controller.allocation, line tracking); 'plan' as 'line', but a large "
                                       "miss across the line takes the ring rates whose path comes nearest the "
                                       "request within 0.1 s")
    allocation_line_band_n: float = param(17.0, unit="N", min=0.1, max=1000.0,
                                          doc="force design, line tracking: the force across the rings' line the "
                                              "common angle leaves alone (it turns at the slew limit from twice it)")


@dataclass(frozen=True)
class Link:
    """The two-process bench (``drogue-hil run``, ``plant``, ``controller``): time mode, impairments, fail-safes."""

    mode: str = param("realtime", choices=("realtime", "lockstep"),
                      doc="realtime: paced on the monotonic clock; lockstep: the plant waits for each command")
    profile: str = param("", doc="link impairment profile: a name under configs/links/ or a TOML path; '' = none")
    plant_command_timeout_s: float = param(0.1, unit="s", min=0.01, max=10.0,
                                           doc="no valid fin command for this long: the plant's servo fail-safe")
    plant_failsafe: str = param("trim", choices=("trim", "hold"),
                                doc="plant fail-safe: drive the fins to trim, or hold the last applied command")
    peer_timeout_s: float = param(3.0, unit="s", min=0.1, max=600.0,
                                  doc="wall time without a message from the peer before it counts as gone")
    meet_timeout_s: float = param(60.0, unit="s", min=1.0, max=3600.0,
                                  doc="wall time the processes wait to find each other at start")
    signing_key_env: str = param("DROGUE_HIL_SIGNING_KEY",
                                 doc="environment variable holding the command-signing key (64 hex digits)")
    signing_key_file: str = param("", doc="file holding the signing key instead ('' = use the variable): owner-only "
                                          "(chmod 600), a relative path is relative to the folder of the config "
                                          "file that sets it (a --set value: to the current directory)")
    key_root: str = param("drogue", doc="first chunk of every Zenoh key (keys are <key_root>/<run id>/...)")
    realtime_spin_us: float = param(150.0, unit="us", min=0.0, max=5000.0,
                                    doc="realtime pacing: sleep until this long before the deadline, then spin")
    controller_phase_us: float = param(1500.0, unit="us", min=0.0, max=9000.0,
                                       doc="realtime: the controller ticks this long after the sensor instants, "
                                           "so the newest IMU frame has arrived (measured here: 0.4-0.6 ms "
                                           "typical, over 1 ms at the 10 ms instants when the plant has more to send)")
    realtime_priority: int = param(50, min=0, max=99,
                                   doc="SCHED_FIFO priority of the realtime loops (the controller one below); 0 = do not ask")


def _start(what: str):
    return param(0.0, unit="s", min=0.0, max=86_400.0, doc=f"{what}: sim time of its start")


def _duration(what: str):
    return param(0.0, unit="s", min=0.0, max=86_400.0, doc=f"{what}: how long it lasts (0 = off)")


@dataclass(frozen=True)
class Faults:
    """Fault injection, ArduPilot-SITL style (plant.faults): each fault acts from its ``*_start_s`` for
    its ``*_duration_s`` (0 = off), in sim time, the same in ``simulate``, lockstep and realtime."""

    imu_bias_start_s: float = _start("IMU bias step")
    imu_bias_duration_s: float = _duration("IMU bias step")
    imu_bias_gyro_radps: tuple[float, float, float] = param([0.0, 0.0, 0.0], unit="rad/s", min=-30.0, max=30.0,
                                                            doc="IMU bias step: gyro bias added, body axes")
    imu_bias_accel_mps2: tuple[float, float, float] = param([0.0, 0.0, 0.0], unit="m/s^2", min=-200.0, max=200.0,
                                                            doc="IMU bias step: accelerometer bias added, body axes")
    gyro_noise_start_s: float = _start("gyro noise burst")
    gyro_noise_duration_s: float = _duration("gyro noise burst")
    gyro_noise_radps: float = param(0.0, unit="rad/s", min=0.0, max=30.0,
                                    doc="gyro noise burst: extra white noise, rms per axis and sample")
    dgps_dropout_start_s: float = _start("DGPS dropout (no DGPS samples)")
    dgps_dropout_duration_s: float = _duration("DGPS dropout (no DGPS samples)")
    dgps_jump_start_s: float = _start("DGPS jump")
    dgps_jump_duration_s: float = _duration("DGPS jump")
    dgps_jump_m: tuple[float, float] = param([0.0, 0.0], unit="m", min=-1000.0, max=1000.0,
                                             doc="DGPS jump: offset (y, z) added to the measured position, tanker axes")
    fin_stuck_start_s: float = _start("fin ring stuck (holds its angle)")
    fin_stuck_duration_s: float = _duration("fin ring stuck (holds its angle)")
    fin_stuck_ring: str = param("forward", choices=("forward", "aft"), doc="fin ring stuck: which ring")
    fin_slow_start_s: float = _start("fin ring slowed")
    fin_slow_duration_s: float = _duration("fin ring slowed")
    fin_slow_ring: str = param("forward", choices=("forward", "aft"), doc="fin ring slowed: which ring")
    fin_slow_factor: float = param(0.5, min=0.0, max=1.0, min_exclusive=True,
                                   doc="fin ring slowed: its slew limit times this, in (0, 1]")
    servo_lag_start_s: float = _start("extra servo lag")
    servo_lag_duration_s: float = _duration("extra servo lag")
    servo_lag_s: float = param(0.0, unit="s", min=0.0, max=10.0,
                               doc="extra servo lag: added to both servos' first-order time constant")
    controller_pause_start_s: float = _start("controller pause")
    controller_pause_duration_s: float = _duration(
        "controller pause (drogue-hil run in realtime: SIGSTOP of the controller process; simulate and "
        "lockstep: the plant receives no command)")


@dataclass(frozen=True)
class Config:
    """A complete, validated bench configuration."""

    meta: Meta = section(Meta)
    flight: Flight = section(Flight)
    hose: Hose = section(Hose)
    drogue: Drogue = section(Drogue)
    tanker: Tanker = section(Tanker)
    integration: Integration = section(Integration)
    scenario: Scenario = section(Scenario)
    wake: Wake = section(Wake)
    bow_wave: BowWave = section(BowWave)
    turbulence: Turbulence = section(Turbulence)
    fins: Fins = section(Fins)
    design: Design = section(Design)
    sensors: SensorParams = section(SensorParams)
    link: Link = section(Link)
    faults: Faults = section(Faults)
    source: str = param("<defaults>", doc="file the configuration was read from")
    profile: str = param("", doc="profile overlay applied (configs/profiles/<name>.toml); '' = none")
    overrides: tuple[str, ...] = param([], doc="--set KEY=VALUE overrides applied, in order")


def _load_raw(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    path = path.resolve()
    if path in seen:
        raise ConfigError(path, "base", "circular base reference")
    raw = _anchor_paths(read_toml(path), path.parent)
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ConfigError(path, "base", f"expected a path string, got {base!r}")
    base_path = (path.parent / base)
    if not base_path.exists():
        raise ConfigError(path, "base", f"base file {str(base_path)!r} not found")
    return deep_merge(_load_raw(base_path, seen + (path,)), raw)


#: (section, key) of the path parameters whose relative values mean "relative to the file that sets
#: them"; made absolute as each file is read, so a base, scenario or profile each anchors its own.
_FILE_RELATIVE_PATHS = (("link", "signing_key_file"),)


def _anchor_paths(raw: dict, folder: Path) -> dict:
    """``raw`` (one file's table) with its relative :data:`_FILE_RELATIVE_PATHS` joined to ``folder``."""
    for sec, key in _FILE_RELATIVE_PATHS:
        table = raw.get(sec)
        value = table.get(key) if isinstance(table, dict) else None
        if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
            raw[sec] = dict(table, **{key: str(folder / value)})
    return raw


PROFILE_DIR = CONFIG_DIR / "profiles"
_RESERVED = ("source", "profile", "overrides")


def known_profiles() -> list[str]:
    """Names of the profile overlays under ``configs/profiles/``."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def resolve_named_toml(name_or_path: str, folder: Path, what: str, source: str, key: str = "") -> Path:
    """A TOML path as given, or ``<folder>/<name>.toml``; else a :class:`ConfigError` from
    ``source``/``key`` listing the names known in ``folder``."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    cand = folder / f"{name_or_path}.toml"
    if cand.exists():
        return cand
    known = sorted(q.stem for q in folder.glob("*.toml"))
    raise ConfigError(source, key, f"no such {what} file nor name {name_or_path!r} (known: {', '.join(known)})")


def resolve_profile_path(name_or_path: str) -> Path:
    """A profile overlay: a name under ``configs/profiles/`` or a TOML path."""
    return resolve_named_toml(name_or_path, PROFILE_DIR, "profile", "--profile")


def parse_override(text: str) -> tuple[list[str], object]:
    """``"section.key=value"`` into (dotted key parts, value); the value in TOML syntax, or a bare string.

    Raises
    ------
    ConfigError
        Naming ``--set`` and the text when it has no ``=`` or no key.
    """
    import tomllib

    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", text, "expected KEY=VALUE with a dotted config key, e.g. turbulence.intensity=light")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value  # a bare word: a string
    return key.split("."), parsed


def _check_override_key(parts: list[str], text: str) -> None:
    """Refuse a dotted key that names no parameter of :class:`Config` (free-form dict params excepted)."""
    import typing

    cls = Config
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields or part in _RESERVED:
            known = ", ".join(sorted(k for k in fields if k not in _RESERVED))
            raise ConfigError("--set", ".".join(parts[:i + 1]), f"unknown key in {text!r} (known keys here: {known})")
        if fields[part].metadata.get("section"):
            cls = typing.get_type_hints(cls)[part]
            if i == len(parts) - 1:
                raise ConfigError("--set", ".".join(parts), f"{text!r} names a whole section, not a key")
            continue
        if i != len(parts) - 1 and typing.get_type_hints(cls)[part] is not dict:
            raise ConfigError("--set", ".".join(parts), f"{'.'.join(parts[:i + 1])} is a value, not a table")
        return


def apply_overrides(raw: dict, overrides) -> dict:
    """``raw`` with each ``"section.key=value"`` of ``overrides`` set (later ones win)."""
    for text in overrides:
        parts, value = parse_override(text)
        _check_override_key(parts, text)
        table: dict = value
        for part in reversed(parts):
            table = {part: table}
        raw = deep_merge(raw, table)
    return raw


def load_config(path: str | Path, *, profile: str | None = None, overrides=()) -> Config:
    """Load and validate a configuration file, then a profile overlay, then ``--set`` overrides.

    Parameters
    ----------
    path : str or Path
        The scenario or configuration file (its ``base`` chain is merged first).
    profile : str, optional
        A profile name under ``configs/profiles/`` (or a TOML path) merged key by key over the file.
    overrides : sequence of str
        ``"section.key=value"`` settings applied last (values in TOML syntax; bare words are strings).

    Raises
    ------
    ConfigError
        Naming the file (or ``--set``/``--profile``), the key and the problem.
    """
    path = Path(path)
    raw = _load_raw(path)
    for reserved in ("source", "profile", "overrides"):
        if reserved in raw:
            raise ConfigError(path, reserved, "reserved key")
    source = str(path)
    if profile:
        ppath = resolve_profile_path(profile)
        overlay = _load_raw(ppath)
        for reserved in ("source", "profile", "overrides", "meta"):
            if reserved in overlay:
                raise ConfigError(ppath, reserved, "a profile may not set this table")
        try:
            build(Config, deep_merge(overlay, {}), ppath)  # the overlay's own keys, named by its file
        except ConfigError as exc:
            if "missing required" not in exc.problem:
                raise
        raw = deep_merge(raw, overlay)
        raw["profile"] = ppath.stem
    overrides = list(overrides)
    if overrides:
        raw = apply_overrides(raw, overrides)
        try:
            build(Config, apply_overrides({}, overrides), "--set")
        except ConfigError as exc:
            if "missing required" not in exc.problem:
                raise
        raw["overrides"] = overrides
    raw["source"] = source
    cfg = build(Config, raw, path)
    # Check the flight condition is computable here so nothing starts half-configured.
    try:
        cfg.flight.true_airspeed_mps()
        isa(cfg.flight.altitude_m)
    except ValueError as exc:
        raise ConfigError(path, "flight", str(exc)) from None
    return cfg


def config_relative(path: str) -> Path:
    """A path given in a config: absolute, or relative to the ``configs/`` folder."""
    p = Path(path)
    return p if p.is_absolute() else CONFIG_DIR / p


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path as given, or a scenario name under ``configs/scenarios/``."""
    return resolve_named_toml(name_or_path, CONFIG_DIR / "scenarios", "scenario", name_or_path)


def resolve_config_path(name_or_path: str) -> Path:
    """A path as given, or a name under ``configs/`` (``.toml`` optional)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (CONFIG_DIR / name_or_path, CONFIG_DIR / f"{name_or_path}.toml"):
        if cand.exists():
            return cand
    raise ConfigError(name_or_path, "", f"no such file, nor a config named so under {CONFIG_DIR}")


