"""The tree kernel (systems/common/kinematics.py) against Drake on random
trees: welds, revolute and prismatic joints about random axes, a planar
mobile base and a quaternion floating joint (plus a free body, whose
floating joint Drake adds), random joint frames, branches, random inertias,
rotor inertia and gravity; and on the youBot and the OmniRob's mobile base.

References: EvalBodyPoseInWorld / EvalBodySpatialVelocityInWorld,
CalcPointsPositions, CalcJacobianTranslationalVelocity, CalcMassMatrix,
CalcGravityGeneralizedForces, and Ṁv − C(q, v)v from central differences
of CalcMassMatrix along q̇ = N(q) v minus CalcBiasTerm.

Tolerances: the kernel and Drake evaluate the same products of a handful
of rotations and translations of O(1 m) (poses, Jacobians: a few ulps, we
see ~1e-15; 1e-12 leaves room without hiding a wrong axis or sign, errors
O(1)); momenta and gravity forces are O(1–100) (1e-10); central
differences with ε = 1e-6 are exact to O(ε²·M''') plus O(1e-16·|M|/ε):
~1e-9 here, so 1e-6.
"""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BallRpyJoint,
    FixedOffsetFrame,
    JacobianWrtVariable,
    PlanarJoint,
    PrismaticJoint,
    QuaternionFloatingJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    WeldJoint,
)

from closerange.systems.common.kinematics import (
    JointKind,
    TreeKinematics,
    UnsupportedJointError,
    body_poses_and_velocities,
    momentum_terms,
    points_and_jacobians,
    random_positions,
    tree_model,
)
from closerange.systems.common.model_paths import (
    MODELS_DIR,
    add_closerange_models,
)

POSE_TOL = 1e-12
TERM_TOL = 1e-10
FD_TOL = 1e-6


def _random_inertia(rng):
    """A valid spatial inertia: a box of random size, mass and CoM, rotated
    at random (full inertia tensor)."""
    mass = rng.uniform(0.5, 3.0)
    size = rng.uniform(0.05, 0.4, 3)
    moments = mass / 12 * (size @ size - size**2)
    R = RollPitchYaw(rng.uniform(-3, 3, 3)).ToRotationMatrix().matrix()
    I_cm = RotationalInertia(
        *(R @ np.diag(moments) @ R.T)[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    )
    return SpatialInertia.MakeFromCentralInertia(
        mass, rng.normal(scale=0.1, size=3), I_cm
    )


KINDS = [
    "planar",
    "revolute",
    "prismatic",
    "weld",
    "revolute",
    "quaternion",
    "revolute",
    "prismatic",
    "revolute",
]


def random_tree(seed, kinds=KINDS):
    """A random tree: joint i of kind ``kinds[i]`` between random frames;
    body 4 hangs off body 1 (a branch); a free body too. Returns (plant,
    bodies)."""
    rng = np.random.default_rng(seed)
    plant = MultibodyPlant(0.0)

    def pose():
        return RigidTransform(
            RollPitchYaw(rng.uniform(-3, 3, 3)), rng.normal(scale=0.3, size=3)
        )

    bodies = []
    parent = plant.world_body()
    for i, kind in enumerate(kinds):
        body = plant.AddRigidBody(f"b{i}", _random_inertia(rng))
        F = plant.AddFrame(
            FixedOffsetFrame(f"F{i}", parent.body_frame(), pose())
        )
        M = plant.AddFrame(
            FixedOffsetFrame(f"M{i}", body.body_frame(), pose())
        )
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if kind == "revolute":
            joint = plant.AddJoint(
                RevoluteJoint(f"j{i}", F, M, axis, rng.uniform(0, 0.5))
            )
            actuator = plant.AddJointActuator(f"a{i}", joint)
            actuator.set_default_rotor_inertia(rng.uniform(1e-4, 1e-3))
            actuator.set_default_gear_ratio(rng.uniform(20, 100))
        elif kind == "prismatic":
            plant.AddJoint(
                PrismaticJoint(f"j{i}", F, M, axis, damping=rng.uniform(0, 1))
            )
        elif kind == "planar":
            plant.AddJoint(PlanarJoint(f"j{i}", F, M, rng.uniform(0, 1, 3)))
        elif kind == "quaternion":
            plant.AddJoint(QuaternionFloatingJoint(f"j{i}", F, M))
        elif kind == "ball":
            plant.AddJoint(BallRpyJoint(f"j{i}", F, M))
        else:
            plant.AddJoint(WeldJoint(f"j{i}", F, M, pose()))
        bodies.append(body)
        parent = bodies[1] if i == 3 else body
    bodies.append(plant.AddRigidBody("free", _random_inertia(rng)))
    plant.mutable_gravity_field().set_gravity_vector(rng.normal(size=3) * 5)
    plant.Finalize()
    return plant, bodies


def _state(plant, model, rng):
    context = plant.CreateDefaultContext()
    q = random_positions(model, plant.GetPositions(context), rng, 2.0)
    v = rng.uniform(-2.0, 2.0, plant.num_velocities())
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    return context, q, v


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_tree_poses_velocities_points_and_jacobians(seed):
    plant, bodies = random_tree(seed)
    model = tree_model(plant)
    kinds = {JointKind(k) for k in model.joints["kind"]}
    assert kinds == set(JointKind)  # every kind is exercised
    rng = np.random.default_rng(seed)
    world = plant.world_frame()
    for _ in range(5):
        context, q, v = _state(plant, model, rng)
        R, p, w, v_Bo = body_poses_and_velocities(
            model.joints, model.columns, model.bodies, q, v
        )
        for body in bodies:
            b = int(body.index())
            X = plant.EvalBodyPoseInWorld(context, body)
            V = plant.EvalBodySpatialVelocityInWorld(context, body)
            np.testing.assert_allclose(
                R[b], X.rotation().matrix(), rtol=0, atol=POSE_TOL
            )
            np.testing.assert_allclose(
                p[b], X.translation(), rtol=0, atol=POSE_TOL
            )
            np.testing.assert_allclose(
                w[b], V.rotational(), rtol=0, atol=POSE_TOL
            )
            np.testing.assert_allclose(
                v_Bo[b], V.translational(), rtol=0, atol=POSE_TOL
            )
        point_body = np.array([int(b.index()) for b in bodies])
        p_BQ = rng.normal(scale=0.5, size=(len(bodies), 3))
        want = rng.random(len(bodies)) < 0.7
        p_WQ, J = points_and_jacobians(
            model.joints,
            model.columns,
            model.bodies,
            model.num_velocities,
            q,
            point_body,
            p_BQ,
            want,
        )
        for k, body in enumerate(bodies):
            frame = body.body_frame()
            np.testing.assert_allclose(
                p_WQ[k],
                plant.CalcPointsPositions(
                    context, frame, p_BQ[k], world
                ).ravel(),
                rtol=0,
                atol=POSE_TOL,
            )
            J_ref = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, frame, p_BQ[k], world, world
            )
            np.testing.assert_allclose(
                J[k], J_ref if want[k] else 0.0, rtol=0, atol=POSE_TOL
            )


def _mass_matrix(plant, context, q):
    plant.SetPositions(context, q)
    return plant.CalcMassMatrix(context)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_tree_momentum_gravity_and_coriolis_terms(seed):
    plant, _ = random_tree(seed)
    model = tree_model(plant)
    rng = np.random.default_rng(10 + seed)
    nv = plant.num_velocities()
    for _ in range(4):
        context, q, v = _state(plant, model, rng)
        M = plant.CalcMassMatrix(context)
        # Every column of M (rotor inertia included) from p(q, e_i).
        M_kernel = np.column_stack(
            [
                momentum_terms(
                    model.joints, model.columns, model.bodies, q, e
                )[0]
                for e in np.eye(nv)
            ]
        )
        np.testing.assert_allclose(M_kernel, M, rtol=0, atol=TERM_TOL)
        p, tau_g, mdot_minus_c = momentum_terms(
            model.joints, model.columns, model.bodies, q, v
        )
        np.testing.assert_allclose(p, M @ v, rtol=0, atol=TERM_TOL)
        np.testing.assert_allclose(
            tau_g,
            plant.CalcGravityGeneralizedForces(context),
            rtol=0,
            atol=TERM_TOL,
        )
        # Ṁ along q̇ = N(q) v, by central differences (the quaternion is
        # renormalized, a second-order change).
        qdot = plant.MapVelocityToQDot(context, v)
        eps = 1e-6
        scratch = plant.CreateDefaultContext()
        M_dot = (
            _mass_matrix(
                plant, scratch, random_positions(model, q + eps * qdot, rng, 0)
            )
            - _mass_matrix(
                plant, scratch, random_positions(model, q - eps * qdot, rng, 0)
            )
        ) / (2 * eps)
        np.testing.assert_allclose(
            mdot_minus_c,
            M_dot @ v - plant.CalcBiasTerm(context),
            rtol=0,
            atol=FD_TOL,
        )


def test_subtree_model_holds_only_the_paths():
    plant, bodies = random_tree(4)
    model = tree_model(plant, bodies=[bodies[2].index()])
    assert len(model.joints) == 3
    assert model.columns.shape[0] == 3 + 1 + 1  # planar, revolute, prismatic


def test_ball_joint_is_named_as_unsupported():
    kinds = ["revolute", "ball", "revolute"]
    plant, bodies = random_tree(5, kinds)
    with pytest.raises(UnsupportedJointError, match="'j1'.*ball_rpy"):
        tree_model(plant)
    # Points inboard of it are fine; points past it keep Drake's path.
    assert (
        TreeKinematics.create(plant, [bodies[0].body_frame()], [np.ones(3)])
        is not None
    )
    assert (
        TreeKinematics.create(plant, [bodies[2].body_frame()], [np.ones(3)])
        is None
    )


def _directives_plant(path):
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    ProcessModelDirectives(LoadModelDirectives(str(path)), plant, parser)
    plant.Finalize()
    return plant


def _check_points(plant, frames, rng):
    points = [rng.normal(scale=0.2, size=3) for _ in frames]
    kinematics = TreeKinematics.create(plant, frames, points)
    assert kinematics is not None
    # create() checked 4 configurations; check 20 more, and the mask.
    context = plant.CreateDefaultContext()
    q0 = plant.GetPositions(context).copy()
    world = plant.world_frame()
    for _ in range(20):
        q = q0 + rng.uniform(-2.0, 2.0, q0.shape)
        plant.SetPositions(context, q)
        which = rng.random(len(frames)) < 0.5
        p, J = kinematics.points_and_jacobians(q, which)
        R, p_B = kinematics.body_poses(q)
        for k, (frame, p_FQ) in enumerate(zip(frames, points)):
            np.testing.assert_allclose(
                p[k],
                plant.CalcPointsPositions(context, frame, p_FQ, world).ravel(),
                rtol=0,
                atol=POSE_TOL,
            )
            J_ref = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, frame, p_FQ, world, world
            )
            np.testing.assert_allclose(
                J[k], J_ref if which[k] else 0.0, rtol=0, atol=POSE_TOL
            )
            X = frame.body().EvalPoseInWorld(context)
            np.testing.assert_allclose(
                R[k], X.rotation().matrix(), rtol=0, atol=POSE_TOL
            )
            np.testing.assert_allclose(
                p_B[k], X.translation(), rtol=0, atol=POSE_TOL
            )
        # frame_poses: the given slots get the bodies' poses, the rest is
        # copied.
        n = len(frames) + 2
        R_base = rng.normal(size=(n, 3, 3))
        p_base = rng.normal(size=(n, 3))
        slots = rng.permutation(n)[: len(frames)]
        R_out, p_out = kinematics.frame_poses(q, slots, R_base, p_base)
        np.testing.assert_array_equal(R_out[slots], R)
        np.testing.assert_array_equal(p_out[slots], p_B)
        rest = np.setdiff1d(np.arange(n), slots)
        np.testing.assert_array_equal(R_out[rest], R_base[rest])


@pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)
def test_youbot_sensor_points_and_gripper_match_drake():
    plant = _directives_plant(MODELS_DIR / "youbot" / "youbot.dmd.yaml")
    names = [
        "base_link",
        "arm_link_1",
        "arm_link_3",
        "arm_link_5",
        "gripper_finger_left",
        "arm_link_0",
    ]
    frames = [plant.GetBodyByName(n).body_frame() for n in names]
    frames.append(plant.GetFrameByName("ir_sensor_4"))
    _check_points(plant, frames, np.random.default_rng(0))


def test_omnirob_mobile_base_and_arm_match_drake():
    """The OmniRob's base (prismatic x, y, revolute yaw) carrying the LWR."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    parser.AddModels(
        url="package://closerange_models/omnirob_lwr/omnirob_lwr.sdf"
    )
    plant.Finalize()
    frames = [
        plant.get_body(b).body_frame()
        for b in plant.GetBodyIndices(
            plant.GetModelInstanceByName("omnirob_lwr")
        )
    ]
    _check_points(plant, frames, np.random.default_rng(1))


def test_points_on_the_world_body():
    plant, bodies = random_tree(6)
    frames = [plant.world_frame(), bodies[5].body_frame()]
    _check_points(plant, frames, np.random.default_rng(2))
