"""The simulated plant as a component: state, time, the calls that advance it, truth outputs.

Inputs: fin shaft commands (with actuators) or fixed fin-increment coefficients (without).
Outputs: :class:`Truth`, sampled after any step. State: the ``plant.model`` vector, the shaft
angles and time in ns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drogue_hil.compiled import exact_overload

from .fins.actuators import FinActuators
from .stepping import MOTION_COLUMNS, advance_with_fins, plant_steps
from .environment import ON_GUST, ON_GUST_DROGUE_ONLY, ON_HELD, sample_steady_fields
from .fins.table import fin_coefficients
from .turbulence import gust_at
from .dynamics import link_length_error, rhs
from .model import HoseDrogueModel, StateLayout, Work, make_work, quaternion_offset, unpack_state


@dataclass(frozen=True)
class Truth:
    """Plant truth at one instant (tanker axes unless the name says otherwise).

    t_ns : int, sim time. p_TD_T : (3,) drogue (last node) position, m. v_TD_T : (3,) its velocity, m/s.
    q_TD : (4,) attitude. omega_D : (3,) body rates, rad/s. alpha_beta_rad : (2,).
    nodes_T : (n+1, 3) hose node positions incl. the tow point, m. tension_n : (n,) link tensions, N.
    F_aero_T : (3,) drogue aerodynamic force, N. M_aero_D : (3,) moment, N m.
    w_air_D_T : (3,) air velocity at the drogue, m/s. a_TD_T : (3,) drogue acceleration, m/s^2.
    fin_rad : (2,) shaft angles (forward, aft), rad. fin_coef : (6,) fin increments in use.
    """

    t_ns: int
    p_TD_T: np.ndarray
    v_TD_T: np.ndarray
    q_TD: np.ndarray
    omega_D: np.ndarray
    alpha_beta_rad: np.ndarray
    nodes_T: np.ndarray
    tension_n: np.ndarray
    F_aero_T: np.ndarray
    M_aero_D: np.ndarray
    w_air_D_T: np.ndarray
    a_TD_T: np.ndarray
    fin_rad: np.ndarray
    fin_coef: np.ndarray


class Plant:
    """Hose-drogue plant integrated by RK4 at a fixed step.

    Parameters
    ----------
    model : HoseDrogueModel.
    env : Environment.
    y0 : (6n+7,) initial state (copied).
    dt_ns : int, integration step, ns.
    """

    def __init__(self, model: HoseDrogueModel, env, y0: np.ndarray, dt_ns: int, t0_ns: int = 0,
                 actuators: FinActuators | None = None):
        self.model = model
        self.actuators = actuators
        self.env = env
        self.y = np.array(y0, dtype=float)
        self.dt_ns = int(dt_ns)
        self.t_ns = int(t0_ns)
        self.fin_coef = np.zeros(6)
        self.work: Work = make_work(model.n)
        self._ydot = np.zeros_like(self.y)
        self._stages = np.zeros((5, self.y.size))
        self._args = (model, env, self.fin_coef, self.work)
        layout = StateLayout(model.n)
        self._quat_index = quaternion_offset(model.n)
        self._advance_with_fins = advance_with_fins
        self._motion = np.zeros((1, MOTION_COLUMNS))  # rows of advance_sampled, grown when needed
        # views into the state and the last evaluation: valid for the plant's life (both arrays
        # are only ever written in place)
        self._drogue_motion = (self.y[layout.drogue_position], self.work.A[model.n], self.y[layout.quaternion],
                               self.y[layout.body_rates])
        if env.params.on[ON_HELD]:
            self.work.P[1:] = self.y[layout.positions].reshape(model.n, 3)
            self.work.P[0] = model.p0_T
            self.work.out_of_mesh[0] += sample_steady_fields(env, self.t_ns * 1e-9, self.work.P, self.work.hints)
        self._refresh()
        if actuators is not None:
            # the fin forces at the initial shaft angles and alpha/beta, as every step uses them
            fin_coefficients(actuators.params.table, self.work.alpha_beta[0], self.work.alpha_beta[1],
                             actuators.state.angle_rad[0], actuators.state.angle_rad[1], self.fin_coef)
            self._refresh()
            advance_with_fins(self.y.copy(), self.t_ns, self.dt_ns, 0, self._quat_index, model, env, self.fin_coef,
                              make_work(model.n), actuators, self._stages.copy(), _NO_SAMPLING_NS,
                              self._motion)  # compile now
            self._advance_with_fins = exact_overload(
                advance_with_fins, (self.y, self.t_ns, self.dt_ns, 1, self._quat_index, model, env, self.fin_coef,
                                    self.work, actuators, self._stages, _NO_SAMPLING_NS, self._motion))

    def _refresh(self) -> None:
        # diagnostics in ``work`` describe the current state, not the last RK stage
        rhs(self.t_ns * 1e-9, self.y, self._ydot, self.model, self.env, self.fin_coef, self.work)

    def command_fins(self, cmd_rad) -> None:
        """Set the shaft-angle command (forward, aft), rad, applied through the servos from now on."""
        if type(cmd_rad) is tuple and len(cmd_rad) == 2:  # a command's two floats: the cheaper writes
            self.actuators.cmd_rad[0], self.actuators.cmd_rad[1] = cmd_rad
        else:
            self.actuators.cmd_rad[:] = cmd_rad

    def advance(self, n_steps: int = 1) -> None:
        """Integrate ``n_steps`` steps of ``dt_ns``."""
        if self.actuators is None:
            if self.env.params.on[ON_HELD]:
                raise ValueError("steady fields held per step need the actuator path (Plant with actuators)")
            t_ns = plant_steps(self.y, self.t_ns, self.dt_ns, int(n_steps), self._quat_index,
                               self.model, self.env, self.fin_coef, self.work, self._stages)
        else:
            t_ns = self._advance_with_fins(self.y, self.t_ns, self.dt_ns, int(n_steps), self._quat_index,
                                           self.model, self.env, self.fin_coef, self.work, self.actuators,
                                           self._stages, _NO_SAMPLING_NS, self._motion)
        self._moved_to(t_ns, int(n_steps))

    def advance_sampled(self, n_steps: int, every_ns: int) -> np.ndarray:
        """:meth:`advance`, returning the drogue's motion at the step ends on the way.

        Parameters
        ----------
        n_steps : int
            Steps of ``dt_ns`` to take.
        every_ns : int
            Sampling period, ns (> 0): the motion is taken at every step end before the last
            whose time is a multiple of it.

        Returns
        -------
        ndarray, shape (K, 13)
            One row per such time, in order: p_D_T (3, m), a_D_T (3, m/s^2), q_TB (4), w_B (3,
            rad/s), the values of :meth:`drogue_motion` at that time (the same to the last bit as
            stopping there). A view, valid until the next call. The trajectory is that of
            :meth:`advance`.
        """
        if self.actuators is None:
            raise ValueError("advance_sampled needs the actuator path (Plant with actuators)")
        n_steps, every_ns = int(n_steps), int(every_ns)
        if every_ns <= 0:
            raise ValueError(f"every_ns must be > 0, got {every_ns}")
        t0, t_last = self.t_ns, self.t_ns + (n_steps - 1) * self.dt_ns
        rows = max(t_last // every_ns - t0 // every_ns, 0)
        if rows > self._motion.shape[0]:  # same dtype and layout: the compiled entry point still applies
            self._motion = np.zeros((rows, MOTION_COLUMNS))
        t_ns = self._advance_with_fins(self.y, t0, self.dt_ns, n_steps, self._quat_index, self.model,
                                       self.env, self.fin_coef, self.work, self.actuators, self._stages,
                                       every_ns, self._motion)
        self._moved_to(t_ns, n_steps)
        return self._motion[:rows]

    def _moved_to(self, t_ns: int, n_steps: int) -> None:
        """Take the stepping kernel's result: the new time, or -1 for a state no longer finite (the
        kernels check the state they leave; a flag in ``work`` instead slowed every step by 10-20 %
        while the right-hand side was still a call: one more array in the tuple it takes changed
        how LLVM compiled the loop)."""
        if t_ns < 0:
            self.t_ns += n_steps * self.dt_ns
            raise FloatingPointError(f"plant state became non-finite at t = {self.t_ns * 1e-9:.3f} s")
        self.t_ns = t_ns

    @property
    def out_of_mesh_lookups(self) -> int:
        return int(self.work.out_of_mesh.sum())

    def link_length_error(self) -> float:
        return float(link_length_error(self.y, self.model))

    def drogue_motion(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What the drogue's sensors measure: views (p_D_T (3,), a_D_T (3,), q_TB (4,), w_B (3,)).

        The same values as those fields of :meth:`truth`, without its copies of everything else;
        views into the state and the last evaluation, which follow the plant as it advances.
        """
        return self._drogue_motion

    def truth(self) -> Truth:
        n = self.model.n
        P, V, q, w = unpack_state(self.y, n)
        wk = self.work
        return Truth(
            t_ns=self.t_ns, p_TD_T=P[-1].copy(), v_TD_T=V[-1].copy(), q_TD=q.copy(), omega_D=w.copy(),
            alpha_beta_rad=wk.alpha_beta.copy(), nodes_T=wk.P.copy(), tension_n=wk.tension.copy(),
            F_aero_T=wk.F_aero_T.copy(), M_aero_D=wk.M_aero_B.copy(), w_air_D_T=self._drogue_air(),
            a_TD_T=wk.A[n].copy(),
            fin_rad=(self.actuators.state.angle_rad.copy() if self.actuators is not None else np.zeros(2)),
            fin_coef=self.fin_coef.copy(),
        )


    def _drogue_air(self) -> np.ndarray:
        """Air velocity at the drogue, tanker axes, m/s: the node's, plus the gust when the gust acts
        on the drogue alone (the hose's nodes then carry none)."""
        w = self.work.W[self.model.n].copy()
        env = self.env
        if env.params.on[ON_GUST] and env.params.on[ON_GUST_DROGUE_ONLY]:
            w += gust_at(env.params.gust, self.t_ns * 1e-9, self.work.P[self.model.n, 0])
        return w


# ``every_ns`` of a call that samples nothing on the way (no step ends at a multiple of it)
_NO_SAMPLING_NS = 1 << 62
