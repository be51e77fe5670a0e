"""Computed-torque joint controller: with the exact model, the closed loop
has the decoupled error dynamics q̈ = K_p (q_d − q) + K_d (q̇_d − q̇)
(checked against the plant's forward dynamics), and torques are clamped."""

import numpy as np
import pytest

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.contact.joint_controller import (
    JointControllerConfig,
    JointTorqueController,
)
from tests.serial_arm_sdf import make_arm_plant, random_state


def test_closed_loop_acceleration_is_the_pd_law():
    plant = make_arm_plant(damping=0.3)
    config = JointControllerConfig(kp=400.0, kd=40.0, torque_limit_scale=0)
    controller = JointTorqueController(plant, config)
    context = controller.CreateDefaultContext()
    plant_context = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = random_state(plant, rng)
        q_d, v_d = random_state(plant, rng)
        controller.GetInputPort("state").FixValue(
            context, np.concatenate([q, v])
        )
        controller.GetInputPort("desired_state").FixValue(
            context, np.concatenate([q_d, v_d])
        )
        tau = controller.GetOutputPort("torque").Eval(context)
        # Independent reference: forward dynamics of the continuous plant
        # M q̈ + C q̇ = τ + τ_g − D q̇.
        plant.SetPositionsAndVelocities(plant_context, np.concatenate([q, v]))
        M = plant.CalcMassMatrix(plant_context)
        rhs = (
            tau
            - plant.CalcBiasTerm(plant_context)
            + plant.CalcGravityGeneralizedForces(plant_context)
            - 0.3 * v
        )
        qdd = np.linalg.solve(M, rhs)
        # Round-off of a 7×7 solve with cond(M) ~ 1e3.
        np.testing.assert_allclose(
            qdd, 400.0 * (q_d - q) + 40.0 * (v_d - v), rtol=1e-8, atol=1e-8
        )


def test_torques_are_clamped_to_effort_limits():
    plant = make_arm_plant()  # effort limits 200 N m
    controller = JointTorqueController(plant, JointControllerConfig())
    context = controller.CreateDefaultContext()
    controller.GetInputPort("state").FixValue(context, np.zeros(14))
    controller.GetInputPort("desired_state").FixValue(
        context, np.concatenate([np.full(7, 2.5), np.zeros(7)])
    )
    tau = controller.GetOutputPort("torque").Eval(context)
    assert np.max(np.abs(tau)) <= 200.0 + 1e-12
    assert np.isclose(np.max(np.abs(tau)), 200.0)


def test_config_validation():
    with pytest.raises(ConfigError, match="kp"):
        load_config(JointControllerConfig, data="{kp: -1}")
    with pytest.raises(ConfigError, match="torque_limit_scale"):
        load_config(JointControllerConfig, data="{torque_limit_scale: -1}")


def test_constructor_validates_the_config():
    plant = make_arm_plant()
    with pytest.raises(ConfigError, match="kd = 0"):
        JointTorqueController(plant, JointControllerConfig(kd=0.0))
