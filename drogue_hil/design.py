"""Offline controller design (paper section 3.4): trim, linearize, reduce, LQR, observer, margins.

Lives outside ``flight_controller`` (it needs the plant model); the controller only reads the gains
file this writes.

1. Trim: fin rings at ``fins.trim_relative_deg`` apart with a vertical resultant; the static
   equilibrium in the tanker wake with the fins there is the operating point.
2. Linearize the full model numerically (central differences of the right-hand side) in the
   coordinates z = (hose node positions and velocities, drogue pitch and yaw rotation, pitch and
   yaw rates); the drogue's roll is left out: no roll moment acts (Cl = 0, symmetric fins).
3. Reduce by balanced truncation (python-control ``balred``, SLICOT) to the order of the paper's
   LQR state and change basis so that the state *is* x = (y, z, v, w, alpha, beta, omega_z,
   omega_y): with C_x the rows of those outputs, T = C_x maps reduced states to physical ones.
4. Discretize at the controller rate (zero-order hold), LQR with the paper's Q and R
   (``control.dlqr``), steady-state Kalman gain for the measurement groups (``control.dlqe``).
5. Check the reduced-order controller on the *full* linear model: closed-loop spectral radius
   (a reduced model can miss a mode the controller then excites: spillover) and the gain, phase
   and delay margins of the observer-based loop broken at each fin input, the other loop closed.

With ``design.input = "force"`` (:func:`design_force`) the same steps run in force units: the
trim is the rings' opposition (zero-bias: the net fin force is the pairs' difference, a few N),
the LQR's input is the fin force at the drogue (normalized by the forward pair's force; the law's
polar allocation, :class:`flight_controller.allocation.PolarAllocation`, turns a request into
ring angles), Bryson weights, and optional gust states in the observer (the gust at the drogue).
:func:`design` is a function of the configuration alone, callable per campaign grid point.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control
import numpy as np

from flight_controller.allocation import Allocation, PolarAllocation
from flight_controller.gains import Gains, GroupSpec, dumps
from plant.drogue import dcm_from_quat, quat_to_euler
from plant.dynamics import rhs
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.fins.table import fin_coefficients
from plant.model import StateLayout, make_work

from .assembly import fin_function, trim
from .config import Config, config_relative
from .flight import flight_condition

STATE_NAMES = ("y", "z", "v", "w", "alpha", "beta", "omega_z", "omega_y")
STATE_UNITS = ("m", "m", "m/s", "m/s", "rad", "rad", "rad/s", "rad/s")
OUTPUT_NAMES = STATE_NAMES + ("pitch", "yaw", "f_y", "f_z")
# measurement groups: names, output rows, units, nominal rate, timeout. The accelerometer is left
# out: the fin forces reach the specific force directly (a feedthrough D du the gains file's
# y = C x has no place for), and an observer fed with it would take every fin command for a state.
GROUPS = (
    ("dgps", ("y", "z"), ("m", "m"), 20.0, 0.25),
    ("att", ("pitch", "yaw"), ("rad", "rad"), 100.0, 0.05),
    ("imu", ("omega_z", "omega_y"), ("rad/s", "rad/s"), 200.0, 0.05),
)


def measurement_sigma(sensors) -> np.ndarray:
    """(6,) rms of each measurement the observer takes, in GROUPS order (m, m, rad, rad, rad/s, rad/s),
    from the sensor suite's parameters (``sensors``: :class:`plant.sensors.SensorParams`):

    - DGPS: ``dgps.sigma_m`` per axis;
    - attitude: ``ahrs.attitude_sigma_deg``;
    - rates: the gyro's white noise at its sample rate and its turn-on bias, which the observer
      has no state for, in quadrature: sqrt(N^2 f_s / 2 + b^2) (N the density, b the bias sigma).

    A noise-free sensor keeps a floor (0.1 mm, 1e-5 rad, 1e-5 rad/s): the Kalman gain needs R > 0.
    """
    g = sensors.imu
    gyro = math.radians(math.sqrt(g.gyro_noise_dps_per_rthz ** 2 * g.rate_hz / 2.0 + g.gyro_bias_sigma_dps ** 2))
    sigma = np.array([sensors.dgps.sigma_m] * 2 + [math.radians(sensors.ahrs.attitude_sigma_deg)] * 2 + [gyro] * 2)
    return np.maximum(sigma, np.array([1e-4, 1e-4, 1e-5, 1e-5, 1e-5, 1e-5]))


def pair_force_ratio(tab) -> float:
    """rho = F_aft / F_forward: each pair's resultant (CL, CY) magnitude at alpha = beta = 0,
    averaged over its ring angle (the table's delta grid). The allocation's force model."""
    mags = pair_force_coefficients(tab)
    return mags[1] / mags[0]


def pair_force_coefficients(tab) -> tuple[float, float]:
    """Each pair's resultant (CL, CY) magnitude at alpha = beta = 0 on q S, averaged over its ring
    angle (the table's delta grid): (forward, aft)."""
    one = np.zeros(6)
    mags = []
    for fin in range(2):
        solo = tab.data.copy()
        solo[1 - fin] = 0.0
        t = tab._replace(data=solo)
        m = []
        for k in range(t.n_delta):
            d = t.delta0_rad + k * t.ddelta_rad
            fin_coefficients(t, 0.0, 0.0, d, d, one)
            m.append(math.hypot(one[1], one[2]))
        mags.append(float(np.mean(m)))
    if mags[0] <= 0.0:
        raise RuntimeError("the fin table's forward pair makes no force at alpha = beta = 0: no allocation possible")
    return mags[0], mags[1]


def _small_rotation_quat(q0: np.ndarray, dpitch: float, dyaw: float) -> np.ndarray:
    """q0 (x) exp((0, dpitch, dyaw)/2): a body-frame rotation vector applied to q0."""
    v = np.array([0.0, dpitch, dyaw])
    a = float(np.linalg.norm(v))
    if a < 1e-300:
        dq = np.array([1.0, 0.0, 0.0, 0.0])
    else:
        dq = np.concatenate([[math.cos(a / 2)], math.sin(a / 2) * v / a])
    w0, x0, y0, z0 = q0
    w1, x1, y1, z1 = dq
    return np.array([
        w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
        w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
        w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
    ])


@dataclass(frozen=True)
class Linearization:
    """Full linear model dz/dt = A z + B du, y = C z + D du around the trim (SI units)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    y_trim: np.ndarray  # (12,) outputs at trim (OUTPUT_NAMES order)


def linearize(model, env, tab, u0: np.ndarray, eq: Equilibrium, eps: float = 1e-6, *,
              fin_fn=None, u_nominal=None, du_eps: float = 1e-5, pre_fn=None) -> Linearization:
    """Central-difference Jacobians of the right-hand side and of the outputs at the trim.

    The inputs are the ring angles ``u0`` (rad) unless ``fin_fn(alpha, beta, u) -> (6,)`` gives
    the fin increments of another input vector ``u`` (linearized about ``u_nominal``, steps ``du_eps``);
    ``pre_fn(u)``, if given, is called first at every evaluation (to set inputs that act through
    the environment, such as a gust).
    """
    n = model.n
    if fin_fn is None:
        ring = fin_function(tab)
        fin_fn = lambda a, b, u: ring(a, b, u[0], u[1])  # noqa: E731
        u_nominal = u0
    u_nominal = np.asarray(u_nominal, dtype=float)
    fins = fin_fn
    work = make_work(n)
    y_eq = eq.state()
    q_eq = eq.q_TB.copy()
    C_TB = np.zeros((3, 3))
    _, pitch0, yaw0 = quat_to_euler(q_eq)
    lay = StateLayout(n)
    h = lay.hose.stop  # z: the hose's positions and velocities (6n), then the drogue's pitch and yaw
    nz = h + 4         # rotations from the equilibrium and its pitch and yaw rates

    def to_state(z):
        y = y_eq.copy()
        y[lay.hose] += z[:h]
        y[lay.quaternion] = _small_rotation_quat(q_eq, z[h], z[h + 1])
        y[lay.body_rates] = (0.0, z[h + 2], z[h + 3])
        return y

    def evaluate(z, u):
        if pre_fn is not None:
            pre_fn(u)
        y = to_state(z)
        ydot = np.zeros_like(y)
        rhs(0.0, y, ydot, model, env, np.zeros(6), work)  # alpha, beta of this state
        fin = fins(work.alpha_beta[0], work.alpha_beta[1], u)
        rhs(0.0, y, ydot, model, env, fin, work)
        w, wdot = y[lay.body_rates], ydot[lay.body_rates]
        zdot = np.empty(nz)
        zdot[:h] = ydot[lay.hose]
        zdot[h] = w[1]      # d(pitch rotation)/dt = q at first order
        zdot[h + 1] = w[2]  # d(yaw rotation)/dt = r
        zdot[h + 2] = wdot[1]
        zdot[h + 3] = wdot[2]
        dcm_from_quat(y[lay.quaternion], C_TB)
        a_T = ydot[lay.drogue_velocity]
        f_B = C_TB.T @ (a_T - np.array([0.0, 0.0, model.g]))
        _, pitch, yaw = quat_to_euler(y[lay.quaternion])
        P_n = y[lay.drogue_position]
        V_n = y[lay.drogue_velocity]
        out = np.array([P_n[1], P_n[2], V_n[1], V_n[2], work.alpha_beta[0], work.alpha_beta[1],
                        w[2], w[1], pitch, yaw, f_B[1], f_B[2]])
        return zdot, out

    z0 = np.zeros(nz)
    un = u_nominal
    f0, y0 = evaluate(z0, un)
    A = np.zeros((nz, nz))
    C = np.zeros((len(OUTPUT_NAMES), nz))
    for j in range(nz):
        dz = np.zeros(nz)
        dz[j] = eps
        fp, yp = evaluate(z0 + dz, un)
        fm, ym = evaluate(z0 - dz, un)
        A[:, j] = (fp - fm) / (2 * eps)
        C[:, j] = (yp - ym) / (2 * eps)
    nu = un.shape[0]
    B = np.zeros((nz, nu))
    D = np.zeros((len(OUTPUT_NAMES), nu))
    for j in range(nu):
        du = np.zeros(nu)
        du[j] = du_eps
        fp, yp = evaluate(z0, un + du)
        fm, ym = evaluate(z0, un - du)
        B[:, j] = (fp - fm) / (2 * du_eps)
        D[:, j] = (yp - ym) / (2 * du_eps)
    return Linearization(A, B, C, D, y0)


def reduce_to_physical_state(lin: Linearization, order: int = 8, output_scale=None) -> control.StateSpace:
    """Balanced truncation, then the basis in which the state is the paper's LQR state.

    ``output_scale`` (len(OUTPUT_NAMES),): each output's unit for the balancing (e.g. its sensor's
    noise), so that metres and radians per second weigh alike; None: SI units as they are.
    Returns a continuous StateSpace with states STATE_NAMES and outputs OUTPUT_NAMES.
    """
    w = np.ones(lin.C.shape[0]) if output_scale is None else 1.0 / np.asarray(output_scale, dtype=float)
    full = control.ss(lin.A, lin.B, w[:, None] * lin.C, w[:, None] * lin.D)
    red = control.balred(full, order, method="matchdc")
    red = control.ss(red.A, red.B, np.asarray(red.C) / w[:, None], np.asarray(red.D) / w[:, None])
    if order == len(STATE_NAMES):
        T = red.C[: len(STATE_NAMES)]
        if np.linalg.cond(T) > 1e10:
            raise RuntimeError(f"the reduced model's LQR outputs are not a basis (cond {np.linalg.cond(T):.3g})")
        Ti = np.linalg.inv(T)
        red = control.ss(T @ red.A @ Ti, T @ red.B, red.C @ Ti, red.D)
    return red


@dataclass
class DesignResult:
    gains: Gains
    continuous: control.StateSpace
    discrete: control.StateSpace
    closed_loop_eigenvalues: np.ndarray
    margins: list[dict]
    trim_eq: Equilibrium
    u_trim: np.ndarray
    full_linear: Linearization
    checks: dict


def with_servo_lag(lin: Linearization, rows, tau_s: float) -> control.StateSpace:
    """The full linear plant behind first-order servos (lag ``tau_s``, s), outputs ``rows``.

    The gains are computed without the servos (paper section 3.4); the check runs with them, as
    the plant flies. Inputs: shaft commands, rad. States: the plant's, then the two shaft angles.
    """
    n = lin.A.shape[0]
    A = np.block([[lin.A, lin.B], [np.zeros((2, n)), -np.eye(2) / tau_s]])
    B = np.vstack([np.zeros((n, 2)), np.eye(2) / tau_s])
    C = np.hstack([lin.C[rows], lin.D[rows]])
    return control.ss(A, B, C, 0.0)


def observer_controller(A, B, C, K, L, dt_s: float) -> control.StateSpace:
    """The flight-controller law as a discrete system from the measurements to the fin commands.

    Per tick (predictor form, as the law runs it): correct x_c = x_p + L (y - C x_p), command
    u = -K x_c, predict x_p+ = A x_c + B u. Hence
    x_p+ = (A - B K)(I - L C) x_p + (A - B K) L y,  u = -K (I - L C) x_p - K L y.
    """
    n = A.shape[0]
    M = np.eye(n) - L @ C
    ABK = A - B @ K
    return control.ss(ABK @ M, ABK @ L, -K @ M, -K @ L, dt_s)


def full_order_radius(plant: control.StateSpace, ctrl: control.StateSpace) -> float:
    """Spectral radius of the full-order plant with the reduced-order controller (positive feedback
    of the controller's output, which already carries the minus sign of u = -K x)."""
    cl = control.feedback(plant, ctrl, sign=+1)
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A)))))


def loop_margins(plant: control.StateSpace, ctrl: control.StateSpace,
                 input_names=("delta_f", "delta_a")) -> list[dict]:
    """Gain (dB), phase (deg), delay (ms) and stability (disk) margins of the loop broken at each fin input.

    The plant is the full-order linear model (not the reduced one the gains were computed on) and
    the controller the observer-based law, so the margins are those of the loop that will fly;
    the other fin loop stays closed. ``L_i = -(u_i out of the controller) / (u_i into the plant)``.
    The delay margin is the smallest phase margin over crossover frequency among all gain
    crossovers; the stability margin the smallest distance of the Nyquist curve from -1.
    """
    out = []
    dt_s = plant.dt
    Ap, Bp, Cp = (np.asarray(x) for x in (plant.A, plant.B, plant.C))
    Ac, Bc, Cc, Dc = (np.asarray(x) for x in (ctrl.A, ctrl.B, ctrl.C, ctrl.D))
    nc, nu = Ac.shape[0], Bp.shape[1]
    for i in range(nu):
        j = [k for k in range(nu) if k != i]
        # states (x_plant, x_ctrl); input: u_i into the plant; output: the controller's u_i
        A = np.block([[Ap + Bp[:, j] @ Dc[j] @ Cp, Bp[:, j] @ Cc[j]], [Bc @ Cp, Ac]])
        B = np.vstack([Bp[:, [i]], np.zeros((nc, 1))])
        C = -np.hstack([Dc[[i]] @ Cp, Cc[[i]]])
        loop = control.ss(A, B, C, 0.0, dt_s)
        # on a dense frequency grid: with 250 states and lightly damped hose modes the polynomial
        # method is ill-conditioned (its answer flipped with the last bits of the linearization)
        omega = np.logspace(-2.0, math.log10(0.999 * math.pi / dt_s), 4000)
        gms, pms, sms, _, wgcs, _ = control.stability_margins(control.frd(loop, omega), returnall=True)
        gms_db = 20 * np.log10(np.asarray(gms, dtype=float)) if len(gms) else np.array([])
        up = gms_db[gms_db > 0]
        down = gms_db[gms_db < 0]
        pms, wgcs = np.asarray(pms, dtype=float), np.asarray(wgcs, dtype=float)
        delays = np.where(wgcs > 0, np.radians(np.mod(pms, 360.0)) / np.where(wgcs > 0, wgcs, 1.0), np.inf)
        k = int(np.argmin(delays)) if delays.size else None
        out.append({
            "input": input_names[i],
            # the loop may be conditionally stable (the other fin loop closed leaves unstable poles
            # in this one): then a gain *reduction* also destabilizes it
            "open_loop_unstable_poles": int(np.sum(np.abs(np.linalg.eigvals(A)) > 1.0)),
            "gain_margin_db": float(up.min()) if up.size else math.inf,
            "gain_reduction_margin_db": float(down.max()) if down.size else -math.inf,
            "phase_margin_deg": float(pms.min()) if pms.size else math.inf,
            "crossover_rad_s": float(wgcs[k]) if k is not None else float("nan"),
            "delay_margin_ms": float(delays[k]) * 1e3 if k is not None else math.inf,
            "stability_margin": float(np.min(sms)) if len(sms) else math.inf,
        })
    return out


def drogue_qs_n(model, env, eq) -> float:
    """q S at the drogue at trim, N per unit fin coefficient (the local dynamic pressure in the wake)."""
    work = make_work(model.n)
    y = eq.state()
    ydot = np.zeros_like(y)
    fin = np.zeros(6)
    rhs(0.0, y, ydot, model, env, fin, work)
    f0 = work.F_aero_T.copy()
    fin[2] = 1e-3
    rhs(0.0, y, ydot, model, env, fin, work)
    return float(np.linalg.norm(work.F_aero_T - f0) / 1e-3)


@dataclass(frozen=True)
class ForceInput:
    """The force-unit design's input: the fin force at the drogue (F_y starboard, F_z down, body
    axes), N, with the moments it brings at the fins' stations.

    Attributes
    ----------
    qs_n : q S at the drogue at trim, N.
    pair_force_n : (forward, aft) pair force at trim, N (the disc's radii).
    x_station_m : body x of the force's point of action, m (the pairs' stations weighted by their force).
    coefficients_per_n : (6, 2) fin increments [CD, CL, CY, Cl, Cm, Cn] per N of (F_y, F_z).
    couple_per_n : (6, 2) or None
        The increments per N of the aft pair's (F_y, F_z) from moving it from the forward to the
        aft station (a pure couple, :math:`(x_a - x_f) \\times F`), when the model carries it.
    """

    qs_n: float
    pair_force_n: tuple[float, float]
    x_station_m: float
    coefficients_per_n: np.ndarray
    couple_per_n: np.ndarray | None = None

    @property
    def unit_n(self) -> float:
        """The law's force unit: the forward pair's force, N."""
        return self.pair_force_n[0]

    @property
    def force_ratio(self) -> float:
        return self.pair_force_n[1] / self.pair_force_n[0]


def _station_coefficients(x_m: float, c_ref_m: float, qs_n: float) -> np.ndarray:
    """(6, 2) fin increments per N of (F_y, F_z) applied at body x ``x_m``."""
    M = np.zeros((6, 2))
    M[2, 0] = 1.0 / qs_n                # CY
    M[5, 0] = x_m / (c_ref_m * qs_n)    # Cn = x f_y / c
    M[1, 1] = -1.0 / qs_n               # CL (F_z down)
    M[4, 1] = -x_m / (c_ref_m * qs_n)   # Cm = -x f_z / c
    return M


def force_input(cfg: Config, model, env, tab, eq, u0, *, equivalent: bool = True) -> ForceInput:
    """:class:`ForceInput` at the trim ``eq``.

    The two pairs push at different stations, so near the rings' opposition they also make a
    couple that turns with them; through the drogue's attitude it changes the force that reaches
    the drogue's position. The input is therefore the force at the *forward* pair's station, and
    the aft pair counts with its quasi-static equivalent there: rho_eff = rho * s, s the ratio of
    the position DC gains of a force at the aft and at the forward station (geometric mean of the
    lateral and vertical ratios, from the full linear model). ``equivalent=False``: the aft pair's
    own force (rho), for a model that carries its couple as an input of its own.
    """
    from .fins_config import fin_model_params

    qs = drogue_qs_n(model, env, eq)
    c_f, c_a = pair_force_coefficients(tab)
    fm = fin_model_params(cfg)
    c_ref = cfg.drogue.reference_length_m
    x_f, x_a = fm.x_cp_m(0), fm.x_cp_m(1)
    couple = _station_coefficients(x_a, c_ref, qs) - _station_coefficients(x_f, c_ref, qs)
    if not equivalent:
        return ForceInput(qs, (qs * c_f, qs * c_a), x_f, _station_coefficients(x_f, c_ref, qs), couple)
    ring = fin_function(tab)
    M4 = np.hstack([_station_coefficients(x_f, c_ref, qs), _station_coefficients(x_a, c_ref, qs)])
    lin4 = linearize(model, env, tab, u0, eq, fin_fn=lambda a, b, u: ring(a, b, u0[0], u0[1]) + M4 @ u,
                     u_nominal=np.zeros(4), du_eps=1e-2)
    G = np.asarray(control.dcgain(control.ss(lin4.A, lin4.B, lin4.C[:2], lin4.D[:2])))
    ratio = math.sqrt(max(G[0, 2] / G[0, 0], 1e-3) * max(G[1, 3] / G[1, 1], 1e-3))
    return ForceInput(qs, (qs * c_f, qs * c_a * ratio), x_f, _station_coefficients(x_f, c_ref, qs))


def bryson_state_weights(d) -> np.ndarray:
    """(8, 8) Q on :data:`STATE_NAMES` for the force design: 1/p^2 on y and z (p = ``bryson_position_m``,
    vertically ``bryson_position_z_m`` when > 0), the paper's ``q_velocity``, ``q_angle``, ``q_rate``."""
    p_z = d.bryson_position_z_m if d.bryson_position_z_m > 0 else d.bryson_position_m
    return np.diag([1.0 / d.bryson_position_m ** 2, 1.0 / p_z ** 2] + [d.q_velocity] * 2 + [d.q_angle] * 2
                   + [d.q_rate] * 2)


def observer_input_noise(d, unit_n: float) -> float:
    """rms of the observer's unknown fin input per tick, in the law's force unit (``unit_n`` N):
    ``observer_input_noise_n / unit_n`` when that key is > 0, else ``observer_input_noise_rad``."""
    return d.observer_input_noise_n / unit_n if d.observer_input_noise_n > 0 else d.observer_input_noise_rad


def design_force(cfg: Config, progress=None) -> DesignResult:
    """The force-unit design (``design.input = "force"``), see the module docstring.

    1. Trim at the rings' opposition (Delta = pi, the net fin force their difference).
    2. Linearize with the fin force at the drogue as the input (:class:`ForceInput`), normalized
       by the forward pair's force (the law's unit; the polar allocation inverts force -> rings).
    3. Balanced reduction, LQR with Bryson weights: position ``bryson_position_m`` (vertically
       ``bryson_position_z_m`` when set), force
       ``bryson_force_n`` (0: the pairs' sum), the paper's other variables ``q_velocity``,
       ``q_angle``, ``q_rate``.
    4. Two gust states d (``design.disturbance_states``; Gauss-Markov, tau ``disturbance_tau_s``,
       sigma ``disturbance_sigma_n`` of the gust's force on the drogue, in m/s of gust): the
       lateral and vertical gust at the drogue, entering the model as the gust does (linearized
       as two more inputs), the balanced reduction then weighting each output by its sensor's
       noise. The observer estimates them; the law answers with the LQR's optimal response to
       them (``disturbance_feedforward`` x the K columns of the plant with the stable,
       uncontrollable gust states appended).
    """
    d = cfg.design
    say = progress or (lambda m: None)
    say("trimming at the rings' opposition")
    model, env, tab, u0, eq = trim(cfg)
    couple = d.couple_input
    fi = force_input(cfg, model, env, tab, eq, u0, equivalent=not couple)
    ring = fin_function(tab)
    M = fi.coefficients_per_n * fi.unit_n  # per normalized force
    n_fin = 4 if couple else 2  # model inputs of the fins: the resultant (y, z) [, the aft pair's couple (y, z)]
    if couple:
        M = np.hstack([M, fi.couple_per_n * fi.unit_n])

    say("linearizing the full model (force input)")
    gust_inputs = d.disturbance_states
    if gust_inputs:
        # the gust at the drogue (v, w in tanker axes, m/s) as two more inputs: it acts through the
        # drogue's (and the fins') angles of attack, not where a fin force does, and turns the
        # drogue into the wind (per metre of displacement ~3x the yaw a fin force gives)
        env_g, track = _gust_environment(env)
        gust_force = _gust_force_per_mps(model, env_g, track, eq)

        def set_gust(u):
            track[:, 1] = u[n_fin]
            track[:, 2] = u[n_fin + 1]

    def linearize_at(uc, eqc) -> Linearization:
        """The full model at rings ``uc``, inputs: the resultant, the couple, the gust (as configured)."""
        if gust_inputs:
            return linearize(model, env_g, tab, uc, eqc, fin_fn=lambda a, b, u: ring(a, b, uc[0], uc[1]) + M @ u[:n_fin],
                             u_nominal=np.zeros(n_fin + 2), du_eps=1e-3, pre_fn=set_gust)
        return linearize(model, env, tab, uc, eqc, fin_fn=lambda a, b, u: ring(a, b, uc[0], uc[1]) + M @ u,
                         u_nominal=np.zeros(n_fin), du_eps=1e-3)

    def force_columns(x: Linearization) -> Linearization:
        return Linearization(x.A, x.B[:, :2], x.C, x.D[:, :2], x.y_trim)

    lin_all = linearize_at(u0, eq)  # inputs: the resultant, the couple (couple_input), the gust (disturbance_states)
    lin = force_columns(lin_all)
    if np.max(np.linalg.eigvals(lin.A).real) >= 0:
        raise RuntimeError("the linearized plant at trim is not stable; balanced reduction needs a stable model")
    checked = [lin_all]
    lin_design = lin
    if d.force_average_roll:
        # the opposed plates' crossflow stiffness and couple lie in the plane of the rings and turn
        # with their common angle: design on the mean of the plant at trim and with both rings a
        # quarter turn on (that mean is isotropic), check on both
        say("linearizing with the rings a quarter turn on")
        u90 = u0 + 0.5 * math.pi
        eq90 = solve_equilibrium(model, env, fin_coef_fn=lambda a, b: ring(a, b, u90[0], u90[1]))
        lin90_all = linearize_at(u90, eq90)
        checked.append(lin90_all)
        lin_all = Linearization(*(0.5 * (getattr(lin_all, k) + getattr(lin90_all, k)) for k in ("A", "B", "C", "D")),
                                lin.y_trim)
        lin_design = force_columns(lin_all)
    say("reducing")
    if gust_inputs or couple:
        # balanced on the outputs in units of their sensors' noise: in SI units the truncation keeps
        # the metres and drops what the gyros and the attitude see of the gust (yaw 38 %, yaw rate
        # 75 % rms error at 24-40 states), and the observer, trusting those sensors most, then
        # reads the position wrongly (2-3x laterally, 0.19 m rms with the fins at trim)
        lin_red = Linearization(lin_design.A, np.hstack([lin_design.B, lin_all.B[:, 2:]]), lin_design.C,
                                np.hstack([lin_design.D, lin_all.D[:, 2:]]), lin.y_trim)
        red = reduce_to_physical_state(lin_red, d.reduced_order, BALANCE_SCALE if gust_inputs else None)
    else:
        red = reduce_to_physical_state(lin_design, d.reduced_order)
    dt = 1.0 / d.controller_rate_hz
    disc = control.sample_system(red, dt, method="zoh")
    Ad, Bd, Cd = np.asarray(disc.A), np.asarray(disc.B), np.asarray(disc.C)
    Bc = Bd[:, 2:n_fin]  # where the aft pair's couple enters (empty without it)
    Bw = Bd[:, n_fin:n_fin + 2]  # where the gust states enter (empty without them)
    Bd = Bd[:, :2]
    if gust_inputs or couple:
        red = control.ss(red.A, red.B[:, :2], red.C, red.D[:, :2])
    order = Ad.shape[0]
    f_ref = d.bryson_force_n if d.bryson_force_n > 0 else fi.pair_force_n[0] + fi.pair_force_n[1]
    Q8 = bryson_state_weights(d)
    Cx = Cd[: len(STATE_NAMES)]
    Q = Cx.T @ Q8 @ Cx
    Q = 0.5 * (Q + Q.T) + 1e-12 * np.trace(Q) * np.eye(order)
    R = np.eye(2) * (fi.unit_n / f_ref) ** 2
    say("LQR")
    K, _, cl_eig = control.dlqr(Ad, Bd, Q, R)
    K = np.asarray(K)
    tau = d.disturbance_tau_s if d.disturbance_tau_s > 0 else _gust_time_constant_s(cfg)
    n_d = 2 if d.disturbance_states else 0
    a_d = math.exp(-dt / tau)
    A = np.block([[Ad, Bw[:, :n_d]], [np.zeros((n_d, order)), a_d * np.eye(n_d)]])
    B = np.vstack([Bd, np.zeros((n_d, 2))])
    if gust_inputs:
        # the optimal response to the Gauss-Markov gust: the LQR on the plant with the (stable,
        # uncontrollable) gust states appended, the same Q on the plant and none on the gust
        Qg = np.zeros((order + n_d, order + n_d))
        Qg[:order, :order] = Q
        Kg, _, _ = control.dlqr(A, B, Qg + 1e-12 * np.trace(Q) * np.eye(order + n_d), R)
        Kf = np.hstack([K, d.disturbance_feedforward * np.asarray(Kg)[:, order:]])
    else:
        Kf = K
    rows = {name: i for i, name in enumerate(OUTPUT_NAMES)}
    sel = [rows[m] for _, ms, _, _, _ in GROUPS for m in ms]
    Cm = np.hstack([Cd[sel], np.zeros((len(sel), n_d))])
    meas_sigma = measurement_sigma(cfg.sensors)
    # the gust states in m/s: disturbance_sigma_n is the rms of the gust's force on the drogue
    sigma_d = d.disturbance_sigma_n / gust_force if gust_inputs else np.zeros(0)
    q_d = sigma_d ** 2 * (1.0 - a_d * a_d)
    G = np.hstack([np.eye(order + n_d), B])
    input_noise = observer_input_noise(d, fi.unit_n)
    process = np.diag(np.concatenate([np.full(order, d.observer_state_noise), q_d,
                                      np.full(2, input_noise ** 2)]))
    say("observer")
    Lall, _, obs_eig = control.dlqe(A, G, Cm, process, np.diag(meas_sigma ** 2))
    Lall = np.asarray(Lall)
    groups, k = [], 0
    for name, ms, units, rate, timeout in GROUPS:
        m = len(ms)
        idx = [rows[x] for x in ms]
        groups.append(GroupSpec(
            name=name, measurement_names=ms, units=units, rate_hz=rate, timeout_s=timeout,
            y_trim=np.asarray(lin.y_trim)[idx],
            y_dev_max=np.array([5.0 if u == "m" else 1.0 if u == "rad" else 5.0 for u in units]),
            C=Cm[k:k + m], L=Lall[:, k:k + m]))
        k += m
    scale = np.array([5.0, 5.0, 10.0, 10.0, 0.5, 0.5, 5.0, 5.0])
    x_dev_max = np.array([float(np.max(scale / np.maximum(np.abs(Cx[:, j]), 1e-12))) for j in range(order)])
    x_dev_max = np.concatenate([np.minimum(x_dev_max, 1e4), np.full(n_d, 40.0)])
    names = tuple(f"balanced_{i + 1}" for i in range(order)) + ("gust_v", "gust_w")[:n_d]
    Qa = np.zeros((order + n_d, order + n_d))
    Qa[:order, :order] = Q
    hyst = max(d.allocation_hysteresis_n / fi.unit_n, d.allocation_hysteresis_hole * abs(1.0 - fi.force_ratio))
    gains = Gains(
        dt_s=dt, state_names=names, state_units=("-",) * (order + n_d), input_names=("f_y", "f_z"),
        x_trim=np.zeros(order + n_d), x_dev_max=x_dev_max, u_trim_rad=u0, A=A, B=B, K=Kf, groups=tuple(groups),
        failsafe_group="dgps", slew_rate_dps=cfg.fins.servo_rate_max_deg_s, lqr_Q=Qa, lqr_R=R,
        created_by="drogue-hil design 2 (force input)",
        allocation=PolarAllocation(fi.force_ratio, tuple(float(v) for v in u0),
                                   min(hyst if d.allocation_method == "exact" else d.allocation_line_band_n / fi.unit_n,
                                       1.0), d.allocation_method),
        B_couple=np.vstack([Bc, np.zeros((n_d, 2))]) if couple else None,
    )
    B_check = B
    if couple:
        # the linear checks take the couple as the along-line split of the resultant: moving the
        # rings' half-difference, the aft pair makes rho / (1 + rho) of the force change
        share = fi.force_ratio / (1.0 + fi.force_ratio)
        checked = [Linearization(x.A, x.B[:, :2] + share * x.B[:, 2:4], x.C, x.D[:, :2] + share * x.D[:, 2:4],
                                 x.y_trim) for x in checked]
        lin = checked[0]
        B_check = B + share * gains.B_couple
    else:
        checked = [force_columns(x) for x in checked]
    full = control.sample_system(with_servo_lag(lin, sel, cfg.fins.servo_tau_s), dt, method="zoh")
    ctrl = observer_controller(A, B_check, Cm, Kf, Lall, dt)
    say("full-order check")
    margins = loop_margins(full, ctrl, input_names=("f_y", "f_z"))
    rho_full = max(full_order_radius(control.sample_system(with_servo_lag(x, sel, cfg.fins.servo_tau_s), dt,
                                                           method="zoh"), ctrl) for x in checked)
    checks = {"reduced_dc_gain_error": _dc_check(lin_design, red),
              "observer_spectral_radius": float(np.max(np.abs(obs_eig))),
              "full_order_closed_loop_radius": rho_full, "full_order_state_count": int(lin.A.shape[0]) + 2,
              "force_unit_n": fi.unit_n, "pair_force_n": list(fi.pair_force_n), "force_station_m": fi.x_station_m,
              "bryson_force_n": f_ref, "disturbance_tau_s": tau, "trim_fin_force_n": float(np.linalg.norm(
                  gains.allocation.trim_force) * fi.unit_n)}
    if rho_full >= 1.0:
        raise SpilloverError(f"the controller destabilizes the full {lin.A.shape[0] + 2}-state linear plant with its "
                           f"servos (closed-loop spectral radius {rho_full:.4f} >= 1). Raise design.reduced_order "
                           f"or design.observer_input_noise_rad, or soften the weights")
    return DesignResult(gains, red, disc, np.asarray(cl_eig), margins, eq, u0, lin, checks)


# the outputs' units for the balanced reduction (OUTPUT_NAMES order): the sensors' noise where
# measured, 5 cm/s on v, w, 0.1 deg on alpha, beta, 1 m/s^2 on the specific force
BALANCE_SCALE = np.array([0.02, 0.02, 0.05, 0.05, math.radians(0.1), math.radians(0.1), 1e-3, 1e-3,
                          math.radians(0.1), math.radians(0.1), 1.0, 1.0])
def _gust_force_per_mps(model, env_g, track, eq) -> np.ndarray:
    """(2,) aerodynamic force on the drogue at trim per m/s of gust at it, (lateral, vertical), N s/m."""
    work = make_work(model.n)
    y = eq.state()
    ydot = np.zeros_like(y)
    out = []
    for axis in (1, 2):
        f = []
        for v in (1.0, -1.0):
            track[:] = 0.0
            track[:, axis] = v
            rhs(0.0, y, ydot, model, env_g, np.zeros(6), work)
            f.append(work.F_aero_T[axis])
        out.append(abs(f[0] - f[1]) / 2.0)
    track[:] = 0.0
    return np.array(out)


def _gust_environment(env):
    """``env`` with a uniform, steady gust on the drogue alone, and the (2, 3) array that sets it (m/s)."""
    from plant.environment import ON_GUST, ON_GUST_DROGUE_ONLY
    from plant.turbulence.track import GustTrack

    on = env.params.on.copy()
    on[ON_GUST] = 1
    on[ON_GUST_DROGUE_ONLY] = 1
    track = np.zeros((2, 3))
    return env._replace(params=env.params._replace(on=on, gust=GustTrack(0.0, 1.0, track, 1.0, 0.0))), track


def _gust_time_constant_s(cfg: Config) -> float:
    """L/V of the lateral/vertical Dryden scale at the flight condition, s."""
    fc = flight_condition(cfg)
    h_ft = cfg.flight.altitude_m / 0.3048
    L_m = (1750.0 if h_ft >= 2000.0 else max(h_ft, 10.0)) * 0.3048  # MIL-F-8785C, above 2000 ft
    return L_m / fc.airspeed_mps


class SpilloverError(RuntimeError):
    """The reduced-order controller destabilizes the full linear plant (closed-loop spectral radius >= 1)."""


def design(cfg: Config, progress=None) -> DesignResult:
    """The design for ``cfg`` (a function of the config alone: campaigns may call it per grid point).

    The force design retries a spillover (:class:`SpilloverError`) with the reduction raised by 4
    states, up to ``design.reduced_order_max``; ``checks["reduced_order"]`` is the order used.
    """
    d = cfg.design
    if d.input == "force":
        order = d.reduced_order
        while True:
            try:
                r = design_force(dataclasses.replace(cfg, design=dataclasses.replace(d, reduced_order=order)),
                                 progress)
            except SpilloverError as e:
                if order + 4 > d.reduced_order_max:
                    raise
                (progress or (lambda m: None))(f"{e}; retrying with design.reduced_order = {order + 4}")
                order += 4
                continue
            r.checks["reduced_order"] = order
            return r
    say = progress or (lambda m: None)
    say("trimming")
    model, env, tab, u0, eq = trim(cfg)
    say("linearizing the full model")
    lin = linearize(model, env, tab, u0, eq)
    if np.max(np.linalg.eigvals(lin.A).real) >= 0:
        raise RuntimeError("the linearized plant at trim is not stable; balanced reduction needs a stable model")
    say("reducing")
    red = reduce_to_physical_state(lin, d.reduced_order)
    dt = 1.0 / d.controller_rate_hz
    disc = control.sample_system(red, dt, method="zoh")
    Ad, Bd = np.asarray(disc.A), np.asarray(disc.B)
    Q = np.diag([d.q_position] * 2 + [d.q_velocity] * 2 + [d.q_angle] * 2 + [d.q_rate] * 2)
    R = np.eye(2) * d.r_input
    say("LQR")
    order = Ad.shape[0]
    if order != len(STATE_NAMES):
        # a larger reduced model keeps the attitude dynamics the observer needs; the paper's cost
        # is then put on the same physical variables, now outputs: Q_z = C_x^T Q C_x
        Cx = np.asarray(disc.C)[: len(STATE_NAMES)]
        Q = Cx.T @ Q @ Cx
        Q = 0.5 * (Q + Q.T) + 1e-12 * np.trace(Q) * np.eye(order)
    K, _, cl_eig = control.dlqr(Ad, Bd, Q, R)
    K = np.asarray(K)
    # observer: steady-state Kalman gain on all measurement rows, split per group
    rows = {name: i for i, name in enumerate(OUTPUT_NAMES)}
    sel = [rows[m] for _, ms, _, _, _ in GROUPS for m in ms]
    Cm = np.asarray(disc.C)[sel]
    meas_sigma = measurement_sigma(cfg.sensors)
    # process noise: the disturbances act like an unknown fin input (0.05 rad rms per tick) plus a
    # little on every state
    G = np.hstack([np.eye(order), Bd])
    process = np.diag(np.concatenate([np.full(order, d.observer_state_noise),
                                      np.full(2, d.observer_input_noise_rad**2)]))
    say("observer")
    Lall, _, obs_eig = control.dlqe(Ad, G, Cm, process, np.diag(meas_sigma**2))
    Lall = np.asarray(Lall)
    physical = order == len(STATE_NAMES)
    x_trim = np.asarray(lin.y_trim[:8]) if physical else np.zeros(order)
    groups, k = [], 0
    for name, ms, units, rate, timeout in GROUPS:
        m = len(ms)
        idx = [rows[x] for x in ms]
        y_trim = np.asarray(lin.y_trim)[idx]
        groups.append(GroupSpec(
            name=name, measurement_names=ms, units=units, rate_hz=rate, timeout_s=timeout,
            y_trim=y_trim, y_dev_max=np.array([5.0 if u == "m" else 1.0 if u == "rad" else 5.0 if u == "rad/s" else 100.0
                                               for u in units]),
            C=Cm[k:k + m], L=Lall[:, k:k + m]))
        k += m
    if physical:
        names, units, x_dev_max = STATE_NAMES, STATE_UNITS, np.array([5.0, 5.0, 10.0, 10.0, 0.5, 0.5, 5.0, 5.0])
    else:
        # balanced states have no unit of their own; bound them by their reach into the outputs
        names = tuple(f"balanced_{i + 1}" for i in range(order))
        units = ("-",) * order
        Cx = np.asarray(disc.C)[:8]
        scale = np.array([5.0, 5.0, 10.0, 10.0, 0.5, 0.5, 5.0, 5.0])
        x_dev_max = np.array([float(np.max(scale / np.maximum(np.abs(Cx[:, j]), 1e-12))) for j in range(order)])
        x_dev_max = np.minimum(x_dev_max, 1e4)
    gains = Gains(
        dt_s=dt, state_names=names, state_units=units, input_names=("delta_f", "delta_a"),
        x_trim=x_trim, x_dev_max=x_dev_max,
        u_trim_rad=u0, A=Ad, B=Bd, K=K, groups=tuple(groups), failsafe_group="dgps",
        slew_rate_dps=cfg.fins.servo_rate_max_deg_s, lqr_Q=Q, lqr_R=R, created_by="drogue-hil design 1",
        allocation=Allocation(pair_force_ratio(tab), tuple(float(v) for v in u0),
                              math.radians(d.allocation_relative_min_deg),
                              math.radians(d.allocation_relative_max_deg)) if d.force_allocation else None,
    )
    full = control.sample_system(with_servo_lag(lin, sel, cfg.fins.servo_tau_s), dt, method="zoh")
    ctrl = observer_controller(Ad, Bd, Cm, K, Lall, dt)
    say("full-order check")
    margins = loop_margins(full, ctrl)
    rho_full = full_order_radius(full, ctrl)
    checks = {"reduced_dc_gain_error": _dc_check(lin, red), "observer_spectral_radius": float(np.max(np.abs(obs_eig))),
              "full_order_closed_loop_radius": rho_full,
              "full_order_state_count": int(lin.A.shape[0]) + 2}
    if rho_full >= 1.0:
        raise RuntimeError(f"the controller destabilizes the full {lin.A.shape[0] + 2}-state linear plant with its servos (closed-loop "
                           f"spectral radius {rho_full:.4f} >= 1): the {order}-state model misses a mode it excites. "
                           f"Raise design.reduced_order or design.observer_input_noise_rad, or soften the weights")
    return DesignResult(gains, red, disc, np.asarray(cl_eig), margins, eq, u0, lin, checks)


def _dc_check(lin: Linearization, red: control.StateSpace) -> float:
    """Largest relative difference of the position DC gains (fin angle -> y, z), reduced vs full."""
    full = control.ss(lin.A, lin.B, lin.C[:2], lin.D[:2])
    g_full = np.asarray(control.dcgain(full))
    g_red = np.asarray(control.dcgain(control.ss(red.A, red.B, red.C[:2], red.D[:2])))
    return float(np.max(np.abs(g_red - g_full)) / np.max(np.abs(g_full)))


def write_gains(result: DesignResult, cfg: Config):
    path = config_relative(cfg.design.gains_file)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(result.gains))
    return path
