"""Seeded Gaussian noise on joint measurements (encoders, torques)."""

import dataclasses

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require_non_negative,
    validate_config,
)


@dataclasses.dataclass
class JointMeasurementNoiseConfig:
    """Standard deviations of the noise (0: none).

    Attributes:
      position_std: [rad or m] (encoder).
      velocity_std: [rad/s or m/s] (differentiated encoder).
      torque_std: [N m or N] (a disturbance on the torque read:
        unmodelled friction, torque ripple).
    """

    position_std: float = 0.0
    velocity_std: float = 0.0
    torque_std: float = 0.0

    def validate(self):
        require_non_negative(
            self, "position_std", "velocity_std", "torque_std"
        )


class JointMeasurementNoise(LeafSystem):
    """[q; v] and τ plus seeded Gaussian noise, redrawn every ``period``
    [s] (the noise of sample k = round(t / period) comes from
    ``default_rng([seed, k])``: reproducible, no state).

    .. pydrake_system::

        name: JointMeasurementNoise
        input_ports:
        - state
        - torque
        output_ports:
        - position
        - velocity
        - torque

    Ports:
      state: true [q; v] (nq + nv).
      torque: true τ (nv).
      position, velocity, torque: the noisy q (nq), v (nv), τ (nv).
    """

    def __init__(self, nq, nv, config, period, seed):
        super().__init__()
        self._config = validate_config(config)
        if not period > 0:
            raise ValueError(
                f"JointMeasurementNoise: period = {period!r} must be > 0 s"
            )
        self._nq, self._nv = nq, nv
        self._period, self._seed = float(period), int(seed)
        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        self._torque_port = self.DeclareVectorInputPort("torque", nv)
        state_deps = {self._state_port.ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort(
            "position", nq, self.CalcPosition, prerequisites_of_calc=state_deps
        )
        self.DeclareVectorOutputPort(
            "velocity", nv, self.CalcVelocity, prerequisites_of_calc=state_deps
        )
        self.DeclareVectorOutputPort(
            "torque",
            nv,
            self.CalcTorque,
            prerequisites_of_calc={
                self._torque_port.ticket(),
                self.time_ticket(),
            },
        )

    def _noise(self, context):
        k = int(round(context.get_time() / self._period))
        rng = np.random.default_rng([self._seed, k])
        return rng.standard_normal(self._nq + 2 * self._nv)

    def CalcPosition(self, context, output):
        x = self._state_port.Eval(context)[: self._nq]
        output.SetFromVector(
            x + self._config.position_std * self._noise(context)[: self._nq]
        )

    def CalcVelocity(self, context, output):
        v = self._state_port.Eval(context)[self._nq :]
        output.SetFromVector(
            v
            + self._config.velocity_std
            * self._noise(context)[self._nq : self._nq + self._nv]
        )

    def CalcTorque(self, context, output):
        output.SetFromVector(
            self._torque_port.Eval(context)
            + self._config.torque_std
            * self._noise(context)[self._nq + self._nv :]
        )
