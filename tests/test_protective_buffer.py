"""Protective buffer: sigma (5.1)-(5.2) and the closed-form J_o (5.6)-(5.7)
against central finite differences of sigma(q) for fixed obstacle points."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)

from closerange.systems.common.config import ConfigError
from closerange.systems.proximity.ir_proximity import IrSensorSpec
from closerange.systems.proximity.protective_buffer import (
    ProtectiveBuffer,
    ProtectiveBufferConfig,
)


def small_mobile_manipulator():
    """Holonomic-ish base (x, y prismatic, yaw) + 2 revolute arm joints:
    5 DoF with q-dot = v, like the youBot's chain."""
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    names = ["bx", "by", "base", "l1", "l2"]
    bodies = [plant.AddRigidBody(n, inertia) for n in names]
    parent = plant.world_frame()
    plant.AddJoint(
        PrismaticJoint("jx", parent, bodies[0].body_frame(), [1, 0, 0])
    )
    plant.AddJoint(
        PrismaticJoint(
            "jy", bodies[0].body_frame(), bodies[1].body_frame(), [0, 1, 0]
        )
    )
    plant.AddJoint(
        RevoluteJoint(
            "jyaw", bodies[1].body_frame(), bodies[2].body_frame(), [0, 0, 1]
        )
    )
    j1 = plant.AddFrame(_offset_frame(plant, bodies[2], [0.1, 0, 0.2]))
    plant.AddJoint(RevoluteJoint("j1", j1, bodies[3].body_frame(), [0, 1, 0]))
    j2 = plant.AddFrame(_offset_frame(plant, bodies[3], [0.3, 0, 0]))
    plant.AddJoint(RevoluteJoint("j2", j2, bodies[4].body_frame(), [0, 1, 0]))
    plant.Finalize()
    return plant


def _offset_frame(plant, body, p):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(
        f"{body.name()}_offset", body.body_frame(), RigidTransform(p)
    )


SENSORS = [
    IrSensorSpec(
        name="base_front",
        body="base",
        p_BS=[0.25, -0.1, 0.05],
        axis_B=[1, 0, 0],
        type="GP2Y0A21YK",
    ),
    IrSensorSpec(
        name="base_side",
        body="base",
        p_BS=[0.0, 0.2, 0.05],
        axis_B=[0, 1, 0],
        type="GP2Y0A21YK",
    ),
    IrSensorSpec(
        name="arm1",
        body="l1",
        p_BS=[0.15, 0.0, 0.04],
        axis_B=[0, 0, 1],
        type="GP2D120XJ00F",
    ),
    IrSensorSpec(
        name="arm2",
        body="l2",
        p_BS=[0.1, 0.03, -0.02],
        axis_B=[0, 0, -1],
        type="GP2D120XJ00F",
    ),
]


def _sensor_points(plant, context, system, q):
    plant.SetPositions(context, q)
    return np.array(
        [
            plant.CalcPointsPositions(
                context, frame, p, plant.world_frame()
            ).ravel()
            for frame, p in zip(system._frames, system._p_BS)
        ]
    )


def _sigma_fixed_obstacles(plant, context, system, q, p_O):
    """Independent reference: sigma(q) with d_k = |p_ok - p_sk(q)|."""
    p_S = _sensor_points(plant, context, system, q)
    d = np.linalg.norm(p_O - p_S, axis=1)
    r = system.rest_lengths()
    return np.sum(np.where(d <= r, 0.5 * (d - r) ** 2, 0.0))  # (5.1), (5.2)


@pytest.mark.parametrize("seed", range(5))
def test_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    plant = small_mobile_manipulator()
    system = ProtectiveBuffer(plant, SENSORS, ProtectiveBufferConfig())
    plant_context = plant.CreateDefaultContext()
    q0 = rng.uniform(-1, 1, plant.num_positions())
    p_S = _sensor_points(plant, plant_context, system, q0)
    # Obstacle points: three springs compressed (d < r), one not.
    r = system.rest_lengths()
    d0 = r * np.array([0.3, 0.7, 0.5, 1.5])
    directions = rng.normal(size=(4, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    p_O = p_S + d0[:, None] * directions

    context = system.CreateDefaultContext()
    system.GetInputPort("distance").FixValue(context, d0)
    system.GetInputPort("direction_W").FixValue(context, directions.ravel())
    system.GetInputPort("positions").FixValue(context, q0)
    sigma = system.GetOutputPort("sigma").Eval(context)[0]
    J_o = system.GetOutputPort("J_o").Eval(context)

    assert sigma == pytest.approx(
        _sigma_fixed_obstacles(plant, plant_context, system, q0, p_O),
        rel=1e-12,
    )
    np.testing.assert_allclose(
        system.GetOutputPort("energies").Eval(context),
        0.5 * np.minimum(d0 - r, 0) ** 2,
        rtol=1e-12,
    )
    # Central differences, h = 1e-5: truncation O(h^2 |sigma'''|) ~ 1e-10,
    # rounding ~ 1e-16 * sigma / h ~ 1e-12: well below 1e-6 relative.
    h = 1e-5
    fd = np.empty_like(J_o)
    for i in range(len(q0)):
        dq = np.zeros_like(q0)
        dq[i] = h
        fd[i] = (
            _sigma_fixed_obstacles(plant, plant_context, system, q0 + dq, p_O)
            - _sigma_fixed_obstacles(
                plant, plant_context, system, q0 - dq, p_O
            )
        ) / (2 * h)
    assert np.linalg.norm(J_o - fd) <= 1e-6 * np.linalg.norm(fd)
    assert np.linalg.norm(fd) > 1e-3  # the test is not vacuous


def test_no_spring_touched_gives_zero_energy_and_gradient():
    plant = small_mobile_manipulator()
    system = ProtectiveBuffer(plant, SENSORS, ProtectiveBufferConfig())
    context = system.CreateDefaultContext()
    system.GetInputPort("distance").FixValue(
        context, system.rest_lengths() + 0.01
    )
    system.GetInputPort("direction_W").FixValue(
        context, np.tile([1.0, 0, 0], 4)
    )
    system.GetInputPort("positions").FixValue(context, np.zeros(5))
    assert system.GetOutputPort("sigma").Eval(context)[0] == 0.0
    assert not np.any(system.GetOutputPort("J_o").Eval(context))


def test_bad_config_fails_loudly():
    # Non-finite inputs are faults: tests/test_nsb_faults.py.
    plant = small_mobile_manipulator()
    with pytest.raises(ConfigError, match="rest_lengths"):
        ProtectiveBuffer(
            plant,
            SENSORS,
            ProtectiveBufferConfig(rest_lengths=[0.3, 0.3, 0.5, 0.1]),
        )  # 0.5 > GP2D120's 0.30 m
    with pytest.raises(ConfigError, match="one entry per sensor"):
        ProtectiveBuffer(
            plant, SENSORS, ProtectiveBufferConfig(rest_lengths=[0.3])
        )
