"""A robot path slowed by a speed scale: the supervisor's scale becomes the
rate of the path's own time.

The path is a trajectory q(s) over path time s ∈ [0, T] (any Drake
``Trajectory``, e.g. a ``PiecewisePolynomial`` of the robot's positions).
Each period h the path time advances by ṡ h with ṡ the applied scale:
the scale input, raised by at most ``max_scale_rate`` per second (a
smooth restart) and lowered at once (a stop is never delayed). The robot's
velocity is then v = q'(s) ṡ, and q'(s) is the nominal velocity the
supervisor needs (its velocity at scale 1). With ``loop`` the path repeats
(a cyclic task: q(T) must equal q(0)).
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    require_positive,
    validate_config,
)


@dataclasses.dataclass
class TimeScaledPathConfig:
    """period: update period h [s]; max_scale_rate: largest rise of the
    applied scale [1/s] (1 / max_scale_rate is the time from stop to full
    speed); loop: repeat the path (q(T) = q(0))."""

    period: float = 0.005
    max_scale_rate: float = 2.0
    loop: bool = False

    def validate(self):
        require_positive(self, "period", "max_scale_rate")


class TimeScaledPath(LeafSystem):
    """Positions and velocities along q(s) at the rate of a speed scale.

    .. pydrake_system::

        name: TimeScaledPath
        input_ports:
        - speed_scale
        output_ports:
        - state
        - position
        - velocity
        - nominal_velocity
        - path_time
        - applied_scale
        - cycles

    Inputs:
      speed_scale: [1] in [0, 1] (values outside are clamped; NaN or
        unconnected: 0, the path stops).
    Outputs (from the state of the last update):
      state: [q; v] [rad, m, rad/s, m/s] (the supervisor's robot_state).
      position: q(s); velocity: v = q'(s) ṡ; nominal_velocity: q'(s).
      path_time: [1] s ∈ [0, T]; applied_scale: [1] ṡ.
      cycles: [1] completed passes of the path (``loop``).

    Args:
      trajectory: q(s), a Drake Trajectory with rows = positions; its
        first derivative gives q'(s).
      config: TimeScaledPathConfig.
    """

    def __init__(self, trajectory, config=None):
        super().__init__()
        config = validate_config(config or TimeScaledPathConfig())
        self._config = config
        self._q = trajectory
        self._qdot = trajectory.MakeDerivative()
        self._t0 = trajectory.start_time()
        self._duration = trajectory.end_time() - self._t0
        if not self._duration > 0:
            raise ConfigError(
                f"TimeScaledPath: the trajectory lasts {self._duration} s; "
                "it must last > 0 s"
            )
        n = trajectory.rows()
        q_start = trajectory.value(self._t0).ravel()
        q_end = trajectory.value(trajectory.end_time()).ravel()
        if config.loop and not np.allclose(q_start, q_end, atol=1e-9):
            raise ConfigError(
                "TimeScaledPathConfig.loop = True: the trajectory must end "
                f"where it starts (max |q(T) - q(0)| = "
                f"{np.abs(q_end - q_start).max():.3g})"
            )
        self._n = n
        self._scale_port = self.DeclareVectorInputPort("speed_scale", 1)
        # State: [s, applied scale, cycles].
        self._state = self.DeclareDiscreteState(np.zeros(3))
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Update
        )
        ticket = {self.discrete_state_ticket(self._state)}
        for name, size, calc in (
            ("state", 2 * n, self._CalcState),
            ("position", n, self._CalcPosition),
            ("velocity", n, self._CalcVelocity),
            ("nominal_velocity", n, self._CalcNominalVelocity),
            ("path_time", 1, self._make_state_output(0)),
            ("applied_scale", 1, self._make_state_output(1)),
            ("cycles", 1, self._make_state_output(2)),
        ):
            self.DeclareVectorOutputPort(
                name, size, calc, prerequisites_of_calc=ticket
            )

    @property
    def duration(self):
        """T [s], the path's duration at scale 1."""
        return self._duration

    def _Update(self, context, discrete_state):
        s, applied, cycles = context.get_discrete_state(self._state).value()
        scale = (
            self._scale_port.Eval(context)[0]
            if self._scale_port.HasValue(context)
            else 0.0
        )
        scale = min(max(scale, 0.0), 1.0) if math.isfinite(scale) else 0.0
        h = self._config.period
        applied = min(scale, applied + self._config.max_scale_rate * h)
        s += applied * h
        if s >= self._duration:
            if self._config.loop:
                s -= self._duration
                cycles += 1
            else:
                s, applied = self._duration, 0.0
        discrete_state.set_value(self._state, [s, applied, cycles])

    def _path(self, context):
        s, applied, _ = context.get_discrete_state(self._state).value()
        return self._t0 + s, applied

    def _make_state_output(self, index):
        def calc(context, output):
            output.SetAtIndex(
                0, context.get_discrete_state(self._state).value()[index]
            )

        return calc

    def _CalcPosition(self, context, output):
        t, _ = self._path(context)
        output.SetFromVector(self._q.value(t).ravel())

    def _CalcNominalVelocity(self, context, output):
        t, _ = self._path(context)
        output.SetFromVector(self._qdot.value(t).ravel())

    def _CalcVelocity(self, context, output):
        t, applied = self._path(context)
        output.SetFromVector(self._qdot.value(t).ravel() * applied)

    def _CalcState(self, context, output):
        t, applied = self._path(context)
        output.SetFromVector(
            np.concatenate(
                [
                    self._q.value(t).ravel(),
                    self._qdot.value(t).ravel() * applied,
                ]
            )
        )
