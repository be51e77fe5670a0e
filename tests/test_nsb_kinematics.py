"""The kinematics of the NSB pipeline (the numba kernel in the sensors, the
buffer and the controller; cone culling in the ray caster) against
independent references: the sensors' own generic fallback (every frame
posed from the QueryObject, positions input unconnected), Drake's
CalcPointsPositions / CalcJacobianTranslationalVelocity computed here,
every ray against every primitive. Inputs: the benchmark's own (the
nsb_case4 scene, the most cluttered, along a drive past the obstacles) and
a small robot, also with a joint the kernel does not model.

Tolerance 1e-12 (absolute, on outputs of O(1)): the kernel and Drake
evaluate the same kinematics in a different order of floating-point
operations (we see ~1e-15); a wrong axis, sign or index would give errors
O(0.1..1)."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    JacobianWrtVariable,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
    UniversalJoint,
)

from closerange.systems.common.model_paths import MODELS_DIR
from closerange.systems.proximity.nsb_controller import (
    NsbController,
    NsbControllerConfig,
    closest_obstacle_distance,
    nsb_command,
    weighting,
)
from closerange.systems.proximity.protective_buffer import (
    ProtectiveBuffer,
    ProtectiveBufferConfig,
)
from tests.fixtures.nsb_pipeline import drive_configurations, nsb_pipeline
from tests.test_protective_buffer import (
    SENSORS,
    _offset_frame,
    small_mobile_manipulator,
)

TOL = 1e-12
SENSOR_KEYS = (
    "distance",
    "direction_W",
    "beam_distance",
    "detected",
    "voltage",
    "adc_counts",
    "normalized_output",
    "fault",
)
needs_youbot = pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)


def _drake_points_and_jacobians(plant, context, frames, points):
    """Drake's p_WQ (m, 3) and Jv_WQ (m, 3, nv) for the context's q."""
    world = plant.world_frame()
    p = [
        plant.CalcPointsPositions(context, f, q, world).ravel()
        for f, q in zip(frames, points)
    ]
    J = [
        plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, f, q, world, world
        )
        for f, q in zip(frames, points)
    ]
    return np.array(p), np.array(J)


def _buffer_reference(plant, context, buffer, distance, direction_W):
    """sigma, J_o (5.1)-(5.7) in numpy on Drake's sensor Jacobians."""
    r = buffer.rest_lengths()
    _, J = _drake_points_and_jacobians(
        plant, context, buffer._frames, buffer._p_BS
    )
    stretch = np.minimum(distance - r, 0.0)
    v = direction_W.reshape(-1, 3)
    J_o = np.einsum("k,ki,kij->j", -stretch, v, J)
    return 0.5 * np.sum(stretch**2), J_o


def _controller_reference(plant, context, controller, inputs):
    """(qdot, x) of the controller from Drake's k(q) and J_g (the
    command itself, nsb_command, is tested against the seed's formulas in
    tests/test_nsb_controller.py)."""
    c = controller
    p, J = _drake_points_and_jacobians(
        plant, context, [c._task_frame], [c._p_EQ]
    )
    x, J_g = p[0], J[0][:, c._velocity_indices]
    d = closest_obstacle_distance(
        inputs["distance"], c._idle_threshold, c._idle_distance
    )
    config = c._config
    lam = weighting(d, config) if config.avoidance_enabled else 0.0
    qdot, _, _ = nsb_command(
        J_g,
        inputs["x_d"] - x,
        inputs["xdot_d"],
        c._weights,
        inputs["J_o"][c._velocity_indices],
        float(inputs["sigma"][0]),
        lam,
        config.gamma_g,
        config.gamma_o,
        config.damping,
        inputs["positions"][c._position_indices],
        c._lower,
        c._upper,
        c._velocity_limits,
    )
    return qdot, x


def _drive(sensor_positions, steps=60):
    """Per drive configuration: the sensor outputs, the buffer's and the
    controller's outputs, and the Drake references of the latter two."""
    diagram, plant, robot, sensors, buffer, controller, _ = nsb_pipeline(
        sensor_positions=sensor_positions
    )
    assert buffer.uses_kinematics_kernel()
    assert controller.uses_kinematics_kernel()
    context = diagram.CreateDefaultContext()
    x_d, xdot_d = np.array([1.0, 0.0, 0.3]), np.array([0.1, 0.0, 0.0])
    diagram.GetInputPort("x_d").FixValue(context, x_d)
    diagram.GetInputPort("xdot_d").FixValue(context, xdot_d)
    sensors_context = sensors.GetMyMutableContextFromRoot(context)
    buffer_context = buffer.GetMyContextFromRoot(context)
    controller_context = controller.GetMyContextFromRoot(context)
    drake_context = plant.CreateDefaultContext()
    out = {}

    def keep(key, value):
        out.setdefault(key, []).append(np.array(value, copy=True))

    for q_robot in drive_configurations(plant, robot, steps):
        diagram.GetInputPort("q").FixValue(context, q_robot)
        assert (
            sensors.uses_kinematics_kernel(sensors_context) == sensor_positions
        )
        sensors_context.SetDiscreteState(
            sensors.EvalUniquePeriodicDiscreteUpdate(sensors_context)
        )
        for key in SENSOR_KEYS:
            keep(key, sensors.GetOutputPort(key).Eval(sensors_context))
        for key in ("sigma", "J_o"):
            keep(key, buffer.GetOutputPort(key).Eval(buffer_context))
        for key in ("qdot", "x", "lambda"):
            keep(key, controller.GetOutputPort(key).Eval(controller_context))
        q = buffer.GetInputPort("positions").Eval(buffer_context)
        plant.SetPositions(drake_context, q)
        distance = out["distance"][-1]
        sigma, J_o = _buffer_reference(
            plant, drake_context, buffer, distance, out["direction_W"][-1]
        )
        keep("sigma_ref", [sigma])
        keep("J_o_ref", J_o)
        inputs = dict(
            positions=q,
            x_d=x_d,
            xdot_d=xdot_d,
            sigma=out["sigma"][-1],
            J_o=out["J_o"][-1],
            distance=distance,
        )
        qdot, x = _controller_reference(
            plant, drake_context, controller, inputs
        )
        keep("qdot_ref", qdot)
        keep("x_ref", x)
    return {key: np.array(v) for key, v in out.items()}


@needs_youbot
def test_cone_culling_gives_the_same_hits_as_casting_every_ray():
    """cast_beams (cone and bounding-sphere culling) == every ray against
    every primitive, bit for bit: culling only skips primitives that cannot
    be hit, and the surviving ones are tested in the same order."""
    from closerange.systems.proximity.ir_proximity import (
        cast_beams,
        compose_poses,
    )
    from tests.reference.ir_beams import cast_beams_brute_force

    diagram, plant, robot, s, _, _, _ = nsb_pipeline(sensor_positions=False)
    context = diagram.CreateDefaultContext()
    s_context = s.GetMyContextFromRoot(context)
    hits = 0
    for q in drive_configurations(plant, robot, 100):
        diagram.GetInputPort("q").FixValue(context, q)
        R_WF, p_WF = s.frame_poses(
            s.GetInputPort("geometry_query").Eval(s_context)
        )
        R_WG, p_WG, R_WS, p_WS = compose_poses(
            R_WF,
            p_WF,
            s._frame_slot,
            s._R_FG,
            s._p_FG,
            s._sensor_slot,
            s._R_BS,
            s._p_BS,
        )
        args = (
            p_WS,
            R_WS,
            s._ray_dirs_S,
            s._max_range,
            s._kinds,
            s._params,
            R_WG,
            p_WG,
            s._geometry_body,
            s._sensor_body_ids,
            s._bounding_radius,
            s._cone_half_angle,
        )
        d, v = cast_beams(*args)
        d_ref, v_ref = cast_beams_brute_force(*args[:10])
        np.testing.assert_array_equal(d, d_ref)
        np.testing.assert_array_equal(v, v_ref)
        hits += np.isfinite(d_ref).sum()
    assert hits > 100  # the drive sees obstacles: not vacuous


@needs_youbot
def test_pipeline_kernel_equals_drake_on_the_benchmark_drive():
    kernel, fallback = _drive(True), _drive(False)
    # The drive must exercise the buffer (some springs compressed) and the
    # avoidance (lambda > 0), else the comparison would be vacuous.
    assert kernel["sigma"].max() > 0
    assert np.abs(kernel["J_o_ref"]).max() > 1e-4
    assert kernel["lambda"].max() > 0.1
    assert kernel["detected"].sum() > 50
    assert not kernel["fault"].any()
    # Sensors: kernel poses vs every frame from the QueryObject.
    for key in SENSOR_KEYS:
        np.testing.assert_allclose(
            kernel[key], fallback[key], rtol=0, atol=TOL, err_msg=key
        )
    # Buffer and controller vs Drake's kinematics on the same readings.
    for run in (kernel, fallback):
        for key in ("sigma", "J_o", "qdot", "x"):
            np.testing.assert_allclose(
                run[key].reshape(run[f"{key}_ref"].shape),
                run[f"{key}_ref"],
                rtol=0,
                atol=TOL,
                err_msg=key,
            )


def _random_buffer_inputs(rng, r):
    d = r * rng.uniform(0.2, 1.5, len(r))
    v = rng.normal(size=(len(r), 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return d, v.ravel()


def small_robot_with_universal_wrist():
    """small_mobile_manipulator with a universal joint before l2: a joint
    the kernel does not model (6 DoF, q-dot = v)."""
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    bodies = [
        plant.AddRigidBody(n, inertia) for n in ["bx", "by", "base", "l1"]
    ]
    bodies.append(plant.AddRigidBody("l2", inertia))
    world = plant.world_frame()
    frames = [b.body_frame() for b in bodies]
    plant.AddJoint(PrismaticJoint("jx", world, frames[0], [1, 0, 0]))
    plant.AddJoint(PrismaticJoint("jy", frames[0], frames[1], [0, 1, 0]))
    plant.AddJoint(RevoluteJoint("jyaw", frames[1], frames[2], [0, 0, 1]))
    j1 = plant.AddFrame(_offset_frame(plant, bodies[2], [0.1, 0, 0.2]))
    plant.AddJoint(RevoluteJoint("j1", j1, frames[3], [0, 1, 0]))
    j2 = plant.AddFrame(_offset_frame(plant, bodies[3], [0.3, 0, 0]))
    plant.AddJoint(UniversalJoint("wrist", j2, frames[4]))
    plant.Finalize()
    return plant


@pytest.mark.parametrize(
    "make_plant, kernel",
    [
        (small_mobile_manipulator, True),
        (small_robot_with_universal_wrist, False),
    ],
)
def test_buffer_equals_drake_on_a_small_robot(make_plant, kernel):
    rng = np.random.default_rng(3)
    plant = make_plant()
    buffer = ProtectiveBuffer(plant, SENSORS, ProtectiveBufferConfig())
    assert buffer.uses_kinematics_kernel() == kernel
    context = buffer.CreateDefaultContext()
    drake_context = plant.CreateDefaultContext()
    r = buffer.rest_lengths()
    for _ in range(10):
        q = rng.uniform(-2, 2, plant.num_positions())
        d, v = _random_buffer_inputs(rng, r)
        buffer.GetInputPort("distance").FixValue(context, d)
        buffer.GetInputPort("direction_W").FixValue(context, v)
        buffer.GetInputPort("positions").FixValue(context, q)
        plant.SetPositions(drake_context, q)
        sigma, J_o = _buffer_reference(plant, drake_context, buffer, d, v)
        assert np.abs(J_o).max() > 1e-3  # springs compressed: not vacuous
        np.testing.assert_allclose(
            buffer.GetOutputPort("sigma").Eval(context), [sigma], atol=TOL
        )
        np.testing.assert_allclose(
            buffer.GetOutputPort("J_o").Eval(context), J_o, atol=TOL
        )


@pytest.mark.parametrize(
    "make_plant, kernel",
    [
        (small_mobile_manipulator, True),
        (small_robot_with_universal_wrist, False),
    ],
)
def test_controller_equals_drake_on_a_small_robot(make_plant, kernel):
    rng = np.random.default_rng(4)
    plant = make_plant()
    config = NsbControllerConfig(
        joints=["jx", "jy", "jyaw", "j1"],
        task_frame="l2",
        p_EQ=[0.3, 0.05, -0.1],
    )
    controller = NsbController(plant, config, 2)
    assert controller.uses_kinematics_kernel() == kernel
    context = controller.CreateDefaultContext()
    drake_context = plant.CreateDefaultContext()
    nq = plant.num_positions()
    for _ in range(10):
        inputs = dict(
            positions=rng.uniform(-2, 2, nq),
            x_d=rng.normal(size=3),
            xdot_d=rng.normal(size=3),
            sigma=np.array([0.01]),
            J_o=rng.normal(size=nq),
            distance=rng.uniform(0.05, 0.5, 2),
        )
        for name, value in inputs.items():
            controller.GetInputPort(name).FixValue(context, value)
        plant.SetPositions(drake_context, inputs["positions"])
        qdot, x = _controller_reference(
            plant, drake_context, controller, inputs
        )
        assert np.abs(qdot).max() > 1e-3  # a real command: not vacuous
        np.testing.assert_allclose(
            controller.GetOutputPort("qdot").Eval(context), qdot, atol=TOL
        )
        np.testing.assert_allclose(
            controller.GetOutputPort("x").Eval(context), x, atol=TOL
        )
