"""The robot's inner joint controller: computed-torque tracking of a joint
reference (q_d, q̇_d) with the nominal model,

    τ = M(q) (K_p (q_d − q) + K_d (q̇_d − q̇)) + C(q, q̇) q̇ + g(q) + D q̇,

evaluated at the plant's step (the control period when the plant is discrete
with that step). Its output is the *commanded* torque the momentum observer
reads.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.plant_scratch import declare_plant_scratch


@dataclasses.dataclass
class JointControllerConfig:
    """Attributes:
    kp: K_p [1/s²] (ω_n² of the decoupled error dynamics).
    kd: K_d [1/s] (2 ζ ω_n).
    torque_limit_scale: commands are clamped to this × each joint's
      effort limit (if the model has one); 0 disables clamping.
    """

    kp: float = 400.0
    kd: float = 40.0
    torque_limit_scale: float = 1.0

    def validate(self):
        require_positive(self, "kp", "kd")
        require_non_negative(self, "torque_limit_scale")


def joint_damping_vector(plant):
    """(nv,) default viscous damping of every joint of ``plant``
    [N m s/rad or N s/m]."""
    damping = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        n = joint.num_velocities()
        if n:
            start = joint.velocity_start()
            damping[start : start + n] = joint.default_damping_vector()
    return damping


class JointTorqueController(LeafSystem):
    """Computed-torque joint controller for all of ``plant``'s joints.

    .. pydrake_system::

        name: JointTorqueController
        input_ports:
        - state
        - desired_state
        output_ports:
        - torque

    Ports:
      state: measured [q; v] (nq + nv) [rad, rad/s].
      desired_state: [q_d; q̇_d] (nq + nv).
      torque: τ [N m] (nv), clamped to the effort limits.
    """

    def __init__(self, plant, config=None):
        super().__init__()
        self._config = validate_config(config or JointControllerConfig())
        self._plant = plant
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._nq = nq
        self._damping = joint_damping_vector(plant)
        limits = (
            plant.GetEffortUpperLimits()
            if plant.num_actuators()
            else np.full(nv, np.inf)
        )
        self._limit = (
            np.where(
                np.isfinite(limits) & (limits > 0),
                limits * self._config.torque_limit_scale,
                np.inf,
            )
            if self._config.torque_limit_scale > 0
            else np.full(nv, np.inf)
        )
        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        self._desired_port = self.DeclareVectorInputPort(
            "desired_state", nq + nv
        )
        self._context_cache = declare_plant_scratch(self, plant)
        self.DeclareVectorOutputPort(
            "torque",
            nv,
            self.CalcTorque,
            prerequisites_of_calc={
                self._state_port.ticket(),
                self._desired_port.ticket(),
            },
        )

    def CalcTorque(self, context, output):
        x = self._state_port.Eval(context)
        x_d = self._desired_port.Eval(context)
        nq = self._nq
        plant = self._plant
        plant_context = self._context_cache.Eval(context).context
        plant.SetPositionsAndVelocities(plant_context, x)
        M = plant.CalcMassMatrix(plant_context)
        bias = plant.CalcBiasTerm(
            plant_context
        ) - plant.CalcGravityGeneralizedForces(plant_context)
        a = self._config.kp * (x_d[:nq] - x[:nq]) + self._config.kd * (
            x_d[nq:] - x[nq:]
        )
        tau = M @ a + bias + self._damping * x[nq:]
        output.SetFromVector(np.clip(tau, -self._limit, self._limit))
