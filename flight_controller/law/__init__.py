"""The control law (paper section 3.4) as plain classes without middleware, PX4 style.

Every tick (``dt_s``, 100 Hz), on deviations from trim:

1. predict the estimate with the model: ``x = A x + B du`` (``du`` the input deviation applied
   since the last tick);
2. for each measurement group, in the gains file's order, with a new valid sample this tick:
   ``x = x + L_g (y_g - y_trim_g - C_g x)`` (constant-gain observer);
3. LQR: ``du* = -K x`` saturated to ``+-du_max_rad`` per shaft (``du* = 0`` in FAILSAFE: hold
   trim), target angle ``u_trim + du*`` wrapped to one turn;
4. rate limiter: move each shaft towards its target the short way round by at most
   ``slew_rate_dps * dt_s`` (4 deg per tick at 400 deg/s); the new ``du`` is the signed angle
   from trim to the new command.

With force allocation (the gains file's ``[allocation]``, :mod:`flight_controller.allocation`),
step 3 limits ``du*`` to ``+-allocation_du_max_rad`` and turns it into the ring angles that
produce the force ``F_0 + J du*`` exactly; step 4's ``du`` is then the equivalent linear input of
the applied angles, ``J^-1 (F(u) - F_0)``, so the prediction sees the force the fins made.
With the polar allocation of a force-unit design (:class:`flight_controller.allocation.PolarAllocation`, ``[allocation] kind = "polar"``) ``du`` *is*
the fin force (over the forward pair's), step 3 limits it to +-2 per axis and allocates it from
the applied angles (both branches, least travel), and step 4 moves both rings together
(:func:`flight_controller.allocation.coordinated_step_bam`) instead of each the short way.

Two laws, one public ``step`` each: :class:`FloatLaw` (:mod:`.float_law`, float64, the
reference) and :class:`FixedLaw` (:mod:`.fixed_law`), the same law on integers: its
:class:`FixedCore` holds only integers and uses no floating point (Q formats from
:func:`flight_controller.gains.quantize`, exact 64-bit accumulators, round to nearest,
saturation, binary angles), one compiled call per tick (:mod:`.kernel`); :class:`FixedLaw` is its
boundary, quantizing the float measurements once on ingest as a sensor driver would and
converting the result to floats for telemetry. :func:`step_error_bound` states how far the two
laws can be apart after one step.

The law is called once per period; it does not re-discretize for late or missed ticks.
"""

from flight_controller.law.common import Command, Measurements, RawCommand
from flight_controller.law.fixed_law import FixedCore, FixedLaw, StepErrorBound, step_error_bound
from flight_controller.law.float_law import FloatLaw, angle_diff, rate_limit_angle, wrap_angle
from flight_controller.watchdog import Mode

__all__ = ["Command", "FixedCore", "FixedLaw", "FloatLaw", "Measurements", "Mode", "RawCommand",
           "StepErrorBound", "angle_diff", "rate_limit_angle", "step_error_bound", "wrap_angle"]
