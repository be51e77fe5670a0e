"""SafetySupervisor: S_p and v_max against hand-computed cases, modes and
their transitions, cautious handling of NaN and unconnected inputs, bad
configs, state kept in the context.

Every expected number is computed by hand in the comments from the stated
inputs (ISO/TS 15066 clause 5.5.4 for S_p, Annex A for v_max), not by the
code under test.
"""

import math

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
from pydrake.systems.analysis import Simulator

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.supervisor.safety_supervisor import (
    CONTACT_REACTION,
    FAULT_BLIND_SPOT,
    FAULT_DISTANCE,
    FAULT_LATENCY,
    FAULT_ROBOT_STATE,
    FAULT_SENSOR,
    FAULT_SKIN,
    FAULT_STOP,
    MODE_NAMES,
    PFL,
    PROTECTIVE_STOP,
    SSM_FULL,
    SSM_REDUCED,
    JointStoppingTable,
    SafetySupervisor,
    SafetySupervisorConfig,
)
from tests.fixtures.third_party_robots import (
    IIWA_PRIMITIVE_URDF,
    drake_models_parser,
)

# Region indices in the default ISO/TS 15066 table.
FACE, CHEST, LOWER_ARM, HAND = 1, 4, 8, 9


def slider_plant(mass=5.0, velocity_limit=None):
    """A 1-DoF robot: one body of ``mass`` on a prismatic joint along x
    (its effective mass along x is its mass)."""
    plant = MultibodyPlant(0.0)
    instance = plant.AddModelInstance("slider")
    body = plant.AddRigidBody(
        "slider_body",
        instance,
        SpatialInertia(mass, np.zeros(3), UnitInertia.SolidSphere(0.05)),
    )
    joint = plant.AddJoint(
        PrismaticJoint(
            "slider_x",
            plant.world_frame(),
            body.body_frame(),
            [1.0, 0.0, 0.0],
        )
    )
    if velocity_limit is not None:
        joint.set_velocity_limits([-velocity_limit], [velocity_limit])
    plant.Finalize()
    return plant, instance, body


def planar_arm_plant():
    """Two revolute joints about z, point masses m1 = 3 kg at the end of
    link 1 (l1 = 0.5 m) and m2 = 2 kg at the end of link 2 (l2 = 0.4 m)."""
    plant = MultibodyPlant(0.0)
    instance = plant.AddModelInstance("arm")
    link1 = plant.AddRigidBody("link1", instance, _point_mass(3.0, 0.5))
    link2 = plant.AddRigidBody("link2", instance, _point_mass(2.0, 0.4))
    plant.AddJoint(
        RevoluteJoint(
            "shoulder", plant.world_frame(), link1.body_frame(), [0, 0, 1]
        )
    )
    elbow_frame = plant.AddFrame(
        _fixed_offset("elbow_mount", link1, [0.5, 0.0, 0.0])
    )
    plant.AddJoint(
        RevoluteJoint("elbow", elbow_frame, link2.body_frame(), [0, 0, 1])
    )
    plant.Finalize()
    return plant, instance, link2


def _point_mass(mass, x):
    """A point mass at (x, 0, 0) of its body frame (no rotational inertia
    about its own centre)."""
    from pydrake.multibody.tree import RotationalInertia

    return SpatialInertia.MakeFromCentralInertia(
        mass, [x, 0.0, 0.0], RotationalInertia(0.0, 0.0, 0.0)
    )


def _fixed_offset(name, body, p):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), RigidTransform(p))


def base_config(**overrides):
    """The hand-computed cases' config: T_r = 0.1 (latency input) + 0.005
    (period) + 0.005 (stop response) = 0.11 s; a = 2.0 m/s²; C = 0.1 m;
    Z_d = 0.05 m (leaf only: no filter margin, no noise); Z_r = 0.01 m."""
    values = dict(
        period=0.005,
        human_speed=1.6,
        stop_response_time=0.005,
        default_deceleration=2.0,
        intrusion_distance=0.1,
        leaf_size=0.05,
        detection_margin=0.0,
        noise_sigmas=0.0,
        robot_position_uncertainty=0.01,
        restart_delay=0.1,
    )
    values.update(overrides)
    return SafetySupervisorConfig(**values)


class Rig:
    """A supervisor alone with fixed inputs (a LeafSystem context)."""

    def __init__(self, plant, instance, config, num_sensors=1):
        self.plant = plant
        self.system = SafetySupervisor(
            plant, [instance], config, num_sensors=num_sensors
        )
        self.context = self.system.CreateDefaultContext()
        self.simulator = Simulator(self.system, self.context)
        self.simulator.Initialize()

    def fix(self, name, value):
        self.system.GetInputPort(name).FixValue(
            self.context, np.atleast_1d(np.asarray(value, float))
        )

    def out(self, name):
        value = self.system.GetOutputPort(name).Eval(self.context)
        return value[0] if len(value) == 1 else np.array(value)

    def step(self, duration=None):
        """Runs one update (or ``duration`` seconds) more."""
        t = self.context.get_time()
        self.simulator.AdvanceTo(t + (duration or 0.005) + 1e-9)

    def mode(self):
        return MODE_NAMES[int(self.out("mode"))]


def slider_rig(
    config=None,
    v=0.5,
    v_nom=0.5,
    d=1.0,
    region=HAND,
    velocity_limit=None,
    mass=5.0,
):
    """The slider at q = 0 moving at ``v`` (nominal ``v_nom``) towards an
    obstacle point ``d`` ahead of its robot point (0.1, 0, 0)."""
    plant, instance, body = slider_plant(mass, velocity_limit)
    rig = Rig(plant, instance, config or base_config())
    rig.fix("robot_state", [0.0, v])
    if v_nom is not None:
        rig.fix("nominal_velocity", [v_nom])
    rig.fix("min_distance", d)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.1 + d, 0, 0])
    rig.fix("closest_body", float(body.index()))
    rig.fix("monitor_latency", 0.1)
    rig.fix("sensor_fault", 0.0)
    rig.fix("unobserved_distance", np.inf)
    rig.fix("contact_detected", 0.0)
    rig.fix("body_region", float(region))
    rig.step()
    return rig


def test_protective_separation_of_a_slider_matches_the_hand_computation():
    # v_r = 0.5 m/s towards the person, T_r = 0.11 s, a = 2 m/s²:
    # T_s = 0.5 / 2 = 0.25 s, S_s = 0.5 * 0.25 / 2 = 0.0625 m,
    # S_h = 1.6 * (0.11 + 0.25) = 0.576 m, S_r = 0.5 * 0.11 = 0.055 m,
    # S_p = 0.576 + 0.055 + 0.0625 + 0.1 + 0.05 + 0.01 = 0.8535 m.
    rig = slider_rig()
    assert rig.out("reaction_time") == pytest.approx(0.11, abs=1e-12)
    assert rig.out("stopping_time") == pytest.approx(0.25, abs=1e-12)
    np.testing.assert_allclose(
        rig.out("s_p_terms"),
        [0.576, 0.055, 0.0625, 0.1, 0.05, 0.01],
        atol=1e-12,
    )
    assert rig.out("s_p") == pytest.approx(0.8535, abs=1e-12)
    assert rig.out("v_toward_human") == pytest.approx(0.5, abs=1e-12)
    # 1 m of separation > 0.8535 m: full speed.
    assert rig.mode() == "ssm_full" and rig.out("speed_scale") == 1.0


def test_pfl_limit_of_a_slider_matches_the_hand_computation():
    # m_R = 5 kg (the slider's mass); hand: F = 2 * 140 = 280 N,
    # k = 75 N/mm = 75000 N/m, m_H = 0.6 kg.
    # μ = 1 / (1/0.6 + 1/5) = 1 / 1.866667 = 0.535714 kg,
    # v_max = 280 / sqrt(0.535714 * 75000) = 280 / 200.4459 = 1.396886 m/s.
    rig = slider_rig(region=HAND)
    assert rig.out("effective_mass") == pytest.approx(5.0, rel=1e-12)
    assert rig.out("v_pfl_limit") == pytest.approx(1.396886, abs=2e-6)
    # Chest: F = 280 N, k = 25000 N/m, m_H = 40 kg:
    # μ = 1 / (1/40 + 1/5) = 4.444444 kg, v_max = 280 / 333.3333 = 0.84.
    rig = slider_rig(region=CHEST)
    assert rig.out("v_pfl_limit") == pytest.approx(0.84, abs=1e-9)
    # Face: Table A.2 permits no transient contact: v_max = 0.
    rig = slider_rig(region=FACE)
    assert rig.out("v_pfl_limit") == 0.0


def test_speed_scale_keeps_separation_at_s_p():
    # At scale 0.5 the slider moves at 0.25 m/s: T_s = 0.125 s,
    # S_h = 1.6 * 0.235 = 0.376, S_r = 0.25 * 0.11 = 0.0275,
    # S_s = 0.25 * 0.125 / 2 = 0.015625, S_p = 0.376 + 0.0275 + 0.015625
    # + 0.16 = 0.579125 m. With exactly that separation the scale is 0.5
    # (the face region: PFL gives nothing, so SSM alone decides).
    rig = slider_rig(d=0.579125, region=FACE)
    assert rig.out("speed_scale") == pytest.approx(0.5, abs=1e-9)
    assert rig.mode() == "ssm_reduced"


def test_pfl_mode_inside_s_p_and_its_speed():
    # d = 0.3 m < S_p of the stopped slider (1.6 * 0.11 + 0.16 = 0.336 m):
    # SSM allows nothing. Hand region, nominal 0.5 m/s <= 1.396886 m/s:
    # PFL allows the full nominal speed.
    rig = slider_rig(d=0.3, region=HAND)
    assert rig.mode() == "pfl" and rig.out("speed_scale") == 1.0
    # Nominal 2.0 m/s towards the chest (v_max 0.84): scale 0.84 / 2.
    rig = slider_rig(d=0.3, v=2.0, v_nom=2.0, region=CHEST)
    assert rig.mode() == "pfl"
    assert rig.out("speed_scale") == pytest.approx(0.42, abs=1e-9)
    # Unknown region: the most restrictive (the face, 0 m/s): stop.
    rig = slider_rig(d=0.3, region=-1)
    assert rig.out("body_region") == FACE
    assert rig.mode() == "protective_stop" and rig.out("speed_scale") == 0


def test_pfl_bounds_the_full_speed_not_its_part_along_the_pair():
    # The obstacle point 0.3 m beside the slider's point (along y), the
    # slider moving at 0.5 m/s along x: no speed towards the person, but
    # an impact's direction is not the pair's, so PFL bounds |v| = 0.5 m/s.
    # Across its rail the slider is rigid (m_R = inf along y): chest
    # v_max = 280 / sqrt(40 * 25000) = 0.28 m/s, scale 0.28 / 0.5 = 0.56.
    # SSM: S_p of the stopped slider is 1.6 * 0.11 + 0.16 = 0.336 > 0.3 m.
    rig = slider_rig(d=0.3, region=CHEST)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.1, 0.3, 0])
    rig.step()
    assert rig.out("v_toward_human") == pytest.approx(0.0, abs=1e-12)
    assert rig.out("v_pfl_limit") == pytest.approx(0.28, abs=1e-9)
    assert rig.mode() == "pfl"
    assert rig.out("speed_scale") == pytest.approx(0.56, abs=1e-9)


def test_pfl_is_off_without_a_contact_detector():
    # PFL relies on the contact staying transient (the robot reacts to
    # it); with no contact_detected input the slider stops inside S_p.
    plant, instance, body = slider_plant()
    rig = Rig(plant, instance, base_config())
    for name, value in (
        ("robot_state", [0.0, 0.5]),
        ("nominal_velocity", [0.5]),
        ("min_distance", 0.3),
        ("closest_points_W", [0.1, 0, 0, 0.4, 0, 0]),
        ("closest_body", float(body.index())),
        ("monitor_latency", 0.1),
        ("sensor_fault", 0.0),
        ("unobserved_distance", np.inf),
        ("body_region", float(HAND)),
    ):
        rig.fix(name, value)
    rig.step()
    assert rig.mode() == "protective_stop"


def test_moving_away_counts_as_zero_speed_towards_the_person():
    # v = -0.5 m/s: S_r = S_s = 0, T_s = 0.25 s still adds to S_h:
    # S_p = 1.6 * 0.36 + 0.16 = 0.736 m.
    rig = slider_rig(v=-0.5, v_nom=-0.5, d=1.0)
    assert rig.out("v_toward_human") == pytest.approx(-0.5)
    assert rig.out("s_p") == pytest.approx(0.736, abs=1e-12)


def test_touching_points_take_the_worst_direction():
    # d = 0 and the points coincide: no direction. The speed towards the
    # person is the point's full speed |v| = 0.5 m/s; the effective mass
    # is the largest over directions: across its rail the slider is rigid
    # (m_R = inf), so μ = m_H and the hand's v_max = 280 / sqrt(0.6 *
    # 75000) = 280 / 212.132 = 1.319933 m/s.
    plant, instance, body = slider_plant()
    rig = Rig(plant, instance, base_config())
    _fix_slider_inputs(rig, body, d=0.0)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.1, 0, 0])
    rig.fix("monitor_latency", 0.1)
    rig.fix("body_region", float(HAND))
    rig.step()
    assert rig.out("v_toward_human") == pytest.approx(0.5, abs=1e-12)
    assert rig.out("effective_mass") == math.inf
    assert rig.out("v_pfl_limit") == pytest.approx(1.319933, abs=1e-6)
    assert rig.mode() == "pfl"


def test_stopping_table_braking_matches_the_hand_computation():
    # Velocity limit 1 m/s, table at 33/66/100 %: 0.1/0.2/0.3 s and
    # 0.01/0.04/0.09 m. v = 0.5 m/s is f = 0.5, w = (0.5 - 0.33) / 0.33
    # = 0.515152 of the way from 0.33 to 0.66: T_s = 0.1 + 0.1 w =
    # 0.151515 s, θ = 0.01 + 0.03 w = 0.025455 m = S_s (|n·J| = 1).
    # S_p = 1.6 * (0.11 + 0.151515) + 0.5 * 0.11 + 0.025455 + 0.16
    #     = 0.418424 + 0.055 + 0.025455 + 0.16 = 0.658879 m.
    table = JointStoppingTable(
        joint="slider_x",
        speed_fractions=[0.33, 0.66, 1.0],
        stopping_times=[0.1, 0.2, 0.3],
        stopping_distances=[0.01, 0.04, 0.09],
    )
    config = base_config(braking="stopping_table", stopping_tables=[table])
    rig = slider_rig(config, velocity_limit=1.0)
    assert rig.out("stopping_time") == pytest.approx(0.151515, abs=1e-6)
    assert rig.out("s_p_terms")[2] == pytest.approx(0.025455, abs=1e-6)
    assert rig.out("s_p") == pytest.approx(0.658879, abs=2e-6)
    # Above the table's last entry: times linear, distances quadratic in
    # speed: v = 1.5 m/s → T_s = 0.3 * 1.5 = 0.45 s, S_s = 0.09 * 2.25.
    rig = slider_rig(config, v=1.5, v_nom=1.5, velocity_limit=1.0)
    assert rig.out("stopping_time") == pytest.approx(0.45, abs=1e-9)
    assert rig.out("s_p_terms")[2] == pytest.approx(0.2025, abs=1e-9)


def test_stopping_table_scale_is_a_grid_value_that_fits():
    table = JointStoppingTable(
        joint="slider_x",
        speed_fractions=[0.33, 0.66, 1.0],
        stopping_times=[0.1, 0.2, 0.3],
        stopping_distances=[0.01, 0.04, 0.09],
    )
    config = base_config(braking="stopping_table", stopping_tables=[table])
    # The same separation as the hand-computed S_p at 0.5 m/s: nominal
    # 1 m/s, so scale 0.5 fits exactly (0.5 = 32/64 is a grid value).
    rig = slider_rig(
        config,
        v=1.0,
        v_nom=1.0,
        d=0.658879 + 1e-7,
        velocity_limit=1.0,
        region=FACE,
    )
    assert rig.out("speed_scale") == pytest.approx(0.5)
    rig = slider_rig(
        config,
        v=1.0,
        v_nom=1.0,
        d=0.658879 - 1e-4,
        velocity_limit=1.0,
        region=FACE,
    )
    assert rig.out("speed_scale") == pytest.approx(31 / 64)


@pytest.mark.parametrize(
    "direction, expected_mass",
    [
        # Closed form at q = (0, 90°), tip at (0.5, 0.4): the columns of
        # J are z × p_tip = (-0.4, 0.5) and z × (p_tip - p_elbow) =
        # (-0.4, 0); M11 = m1 l1² + m2 (l1² + l2²) = 0.75 + 0.82 = 1.57,
        # M12 = M22 = m2 l2² = 0.32 (cos q2 = 0), det M = 0.4,
        # M⁻¹ = [[0.8, -0.8], [-0.8, 3.925]], M⁻¹ Jᵀ = [[0, 0.4],
        # [-1.25, -0.4]], J M⁻¹ Jᵀ = diag(0.5, 0.2). Along x: 1/0.5 = 2 kg
        # (m2 swinging about the elbow); along y: 1/0.2 = 5 kg (m1 and m2
        # move together); diagonal: 1 / ((0.5 + 0.2) / 2) = 2.857143 kg.
        ([1.0, 0.0, 0.0], 2.0),
        ([0.0, 1.0, 0.0], 5.0),
        ([1.0, 1.0, 0.0], 1.0 / 0.35),
    ],
)
def test_effective_mass_of_a_planar_arm_matches_the_closed_form(
    direction, expected_mass
):
    plant, instance, link2 = planar_arm_plant()
    rig = Rig(plant, instance, base_config())
    n = np.asarray(direction) / np.linalg.norm(direction)
    p_tip = np.array([0.5, 0.4, 0.0])
    _fix_all(rig, [0.0, math.pi / 2, 1.0, 0.0], p_tip, p_tip + 0.8 * n, link2)
    rig.step()
    assert rig.out("effective_mass") == pytest.approx(expected_mass, 1e-9)
    # Tip velocity at q̇ = (1, 0): ∂p/∂q1 = z × p_tip = (-0.4, 0.5, 0).
    assert rig.out("v_toward_human") == pytest.approx(
        float(n @ [-0.4, 0.5, 0.0]), abs=1e-12
    )


def test_locked_joint_raises_the_effective_mass():
    # Shoulder locked: only the elbow moves m2; along x the tip still has
    # 2 kg (m2 about the elbow), along y (the link's own axis) the elbow
    # cannot move it at all: m_R = inf.
    plant, instance, link2 = planar_arm_plant()
    rig = Rig(plant, instance, base_config(locked_joints=["shoulder"]))
    p_tip = np.array([0.5, 0.4, 0.0])
    _fix_all(rig, [0.0, math.pi / 2, 1.0, 0.0], p_tip, p_tip + [0.8, 0, 0])
    rig.step()
    assert rig.out("effective_mass") == pytest.approx(2.0, 1e-9)
    rig.fix("closest_points_W", np.r_[p_tip, p_tip + [0, 0.8, 0]])
    rig.step()
    assert rig.out("effective_mass") == math.inf


def _fix_all(rig, state, p_robot, p_obstacle, body=None):
    body = body or rig.plant.GetBodyByName("link2")
    rig.fix("robot_state", state)
    rig.fix("nominal_velocity", state[len(state) // 2 :])
    rig.fix("min_distance", float(np.linalg.norm(p_obstacle - p_robot)))
    rig.fix("closest_points_W", np.r_[p_robot, p_obstacle])
    rig.fix("closest_body", float(body.index()))
    rig.fix("monitor_latency", 0.1)
    rig.fix("sensor_fault", 0.0)
    rig.fix("unobserved_distance", np.inf)
    rig.fix("contact_detected", 0.0)
    rig.fix("body_region", float(HAND))


def test_effective_mass_of_the_iiwa_matches_forward_dynamics():
    # A third-party robot: the iiwa 14 of drake_models. The reference is
    # the point's acceleration under a unit force along n from Drake's
    # forward dynamics (articulated bodies, no mass matrix inverse) at
    # rest without gravity: a = J M⁻¹ Jᵀ n, so m_R = 1 / (n · a).
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce

    plant = MultibodyPlant(0.0)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    (iiwa,) = drake_models_parser(plant).AddModels(url=IIWA_PRIMITIVE_URDF)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    rig = Rig(plant, iiwa, base_config())
    body = plant.GetBodyByName("iiwa_link_5")
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, 7)
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q)
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        p_BQ = np.array([0.02, -0.03, 0.05])
        p_WQ = X_WB @ p_BQ
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        force = ExternallyAppliedSpatialForce()
        force.body_index = body.index()
        force.p_BoBq_B = p_BQ
        force.F_Bq_W = SpatialForce(np.zeros(3), n)
        plant.get_applied_spatial_force_input_port().FixValue(context, [force])
        vdot = plant.get_generalized_acceleration_output_port().Eval(context)
        a_WQ = _point_jacobian(plant, context, body, p_BQ) @ vdot
        _fix_all(rig, np.r_[q, np.zeros(7)], p_WQ, p_WQ + 0.5 * n, body)
        rig.step()
        # 1e-9 relative: two exact algorithms in double precision.
        assert rig.out("effective_mass") == pytest.approx(
            1.0 / float(n @ a_WQ), rel=1e-8
        )


def _point_jacobian(plant, context, body, p_BQ):
    from pydrake.multibody.tree import JacobianWrtVariable

    return plant.CalcJacobianTranslationalVelocity(
        context,
        JacobianWrtVariable.kV,
        body.body_frame(),
        p_BQ,
        plant.world_frame(),
        plant.world_frame(),
    )


def test_mode_transitions_and_restart_delay():
    rig = slider_rig(d=2.0, region=FACE)
    assert rig.mode() == "ssm_full"
    # Closer: reduced speed.
    rig.fix("min_distance", 0.7)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.8, 0, 0])
    rig.step()
    assert rig.mode() == "ssm_reduced" and 0 < rig.out("speed_scale") < 1
    # Inside the stopped slider's S_p (0.336 m), face: protective stop.
    rig.fix("min_distance", 0.2)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.3, 0, 0])
    rig.step()
    assert rig.mode() == "protective_stop" and rig.out("speed_scale") == 0
    # The person leaves: the stop is held for restart_delay = 0.1 s.
    rig.fix("min_distance", 2.0)
    rig.fix("closest_points_W", [0.1, 0, 0, 2.1, 0, 0])
    t_clear = rig.context.get_time()
    rig.step(0.09)
    assert rig.mode() == "protective_stop"
    rig.step(0.02)
    assert rig.mode() == "ssm_full" and rig.out("speed_scale") == 1.0
    assert rig.context.get_time() - t_clear <= 0.1 + 0.02
    # A contact: contact_reaction, held after the contact ends.
    rig.fix("contact_detected", 1.0)
    rig.step()
    assert rig.mode() == "contact_reaction" and rig.out("speed_scale") == 0
    assert rig.out("admittance_enable") == 0  # reaction: stop
    rig.fix("contact_detected", 0.0)
    rig.step(0.05)
    assert rig.mode() == "contact_reaction"
    rig.step(0.06)
    assert rig.mode() == "ssm_full"


def test_admittance_reaction_and_its_force_limit():
    rig = slider_rig(base_config(contact_reaction="admittance"), d=0.3)
    rig.fix("contact_detected", 1.0)
    rig.fix("contact_force_W", [30.0, 0.0, 40.0])  # 50 N < hand's 140 N
    rig.step()
    assert rig.mode() == "contact_reaction"
    assert rig.out("admittance_enable") == 1
    # 200 N > the hand's quasi-static 140 N: stop instead of admitting.
    rig.fix("contact_force_W", [0.0, 0.0, 200.0])
    rig.step()
    assert rig.out("admittance_enable") == 0
    assert rig.out("speed_scale") == 0


@pytest.mark.parametrize(
    "name, value, bit",
    [
        ("min_distance", np.nan, FAULT_DISTANCE),
        ("min_distance", -0.1, FAULT_DISTANCE),
        ("closest_points_W", [np.nan] * 6, FAULT_DISTANCE),
        ("closest_body", -1.0, FAULT_DISTANCE),
        ("closest_body", np.nan, FAULT_DISTANCE),
        ("robot_state", [np.nan, 0.5], FAULT_ROBOT_STATE),
        ("robot_state", [0.0, np.inf], FAULT_ROBOT_STATE),
        ("nominal_velocity", [np.nan], FAULT_ROBOT_STATE),
        ("sensor_fault", 2.0, FAULT_SENSOR),
        ("sensor_fault", np.nan, FAULT_SENSOR),
        ("monitor_latency", np.nan, FAULT_LATENCY),
        ("monitor_latency", -0.01, FAULT_LATENCY),
        ("monitor_latency", 2.0, FAULT_LATENCY),
        ("unobserved_distance", 0.5, FAULT_BLIND_SPOT),
        ("unobserved_distance", np.nan, FAULT_BLIND_SPOT),
        ("skin_level", np.nan, FAULT_SKIN),
        ("skin_level", 9.0, FAULT_SKIN),
    ],
)
def test_bad_inputs_stop_with_a_named_fault(name, value, bit):
    rig = slider_rig(d=2.0)
    assert rig.mode() == "ssm_full"
    rig.fix(name, value)
    rig.step()
    assert rig.mode() == "fault_stop"
    assert int(rig.out("fault")) & bit
    assert rig.out("speed_scale") == 0.0


@pytest.mark.parametrize(
    "name, bit",
    [
        ("min_distance", FAULT_DISTANCE),
        ("robot_state", FAULT_ROBOT_STATE),
        ("sensor_fault", FAULT_SENSOR),
        # Unconnected unobserved space reads as 0 m: a blind spot.
        ("unobserved_distance", FAULT_BLIND_SPOT),
    ],
)
def test_unconnected_safety_inputs_stop(name, bit):
    plant, instance, body = slider_plant()
    rig = Rig(plant, instance, base_config())
    values = dict(
        robot_state=[0.0, 0.5],
        min_distance=2.0,
        closest_points_W=[0.1, 0, 0, 2.1, 0, 0],
        closest_body=float(body.index()),
        sensor_fault=0.0,
        unobserved_distance=np.inf,
        contact_detected=0.0,
    )
    del values[name]
    for key, value in values.items():
        rig.fix(key, value)
    rig.step()
    assert rig.mode() == "fault_stop" and int(rig.out("fault")) & bit


def test_blind_spot_rule_accept_needs_and_uses_a_reason():
    config = base_config(
        blind_spot_rule="accept",
        blind_spot_reason="seed §3.2: no overhangs beside the platform",
    )
    rig = slider_rig(config, d=2.0)
    rig.fix("unobserved_distance", 0.0)
    rig.step()
    assert rig.mode() == "ssm_full" and rig.out("fault") == 0
    # Far unobserved space (beyond S_p) is no blind spot under "stop".
    rig = slider_rig(d=2.0)
    rig.fix("unobserved_distance", 1.5)
    rig.step()
    assert rig.mode() == "ssm_full"


def test_unconnected_latency_uses_the_fallback():
    plant, instance, body = slider_plant()
    rig = Rig(plant, instance, base_config(fallback_latency=0.3))
    _fix_slider_inputs(rig, body)
    rig.step()
    # T_r = 0.3 + 0.005 + 0.005 = 0.31 s.
    assert rig.out("reaction_time") == pytest.approx(0.31, abs=1e-12)


def _fix_slider_inputs(rig, body, d=1.0):
    rig.fix("robot_state", [0.0, 0.5])
    rig.fix("nominal_velocity", [0.5])
    rig.fix("min_distance", d)
    rig.fix("closest_points_W", [0.1, 0, 0, 0.1 + d, 0, 0])
    rig.fix("closest_body", float(body.index()))
    rig.fix("sensor_fault", 0.0)
    rig.fix("unobserved_distance", np.inf)
    rig.fix("contact_detected", 0.0)


def test_unconnected_nominal_velocity_assumes_the_velocity_limit():
    # Without the nominal velocity the joint is taken at its 1 m/s limit
    # towards the person: the same scale as a nominal velocity of 1 m/s.
    worst = slider_rig(d=0.6, v_nom=None, velocity_limit=1.0, region=FACE)
    same = slider_rig(d=0.6, v_nom=1.0, velocity_limit=1.0, region=FACE)
    slower = slider_rig(d=0.6, v_nom=0.5, velocity_limit=1.0, region=FACE)
    assert worst.out("speed_scale") == same.out("speed_scale")
    assert 0 < worst.out("speed_scale") < 1
    assert worst.out("speed_scale") < slower.out("speed_scale")


def test_nan_contact_flag_is_a_contact():
    rig = slider_rig(d=2.0)
    rig.fix("contact_detected", np.nan)
    rig.step()
    assert rig.mode() == "contact_reaction"


def test_no_obstacle_is_full_speed_with_undefined_pair_values():
    rig = slider_rig(d=2.0)
    rig.fix("min_distance", np.inf)
    rig.fix("closest_points_W", [np.nan] * 6)
    rig.fix("closest_body", -1.0)
    rig.step()
    assert rig.mode() == "ssm_full" and rig.out("speed_scale") == 1.0
    assert np.isnan(rig.out("s_p")) and np.isnan(rig.out("v_toward_human"))


def skin_rig(config=None):
    plant, instance, _ = slider_plant()
    rig = Rig(
        plant,
        instance,
        config or SafetySupervisorConfig(policy="skin_table", period=0.001),
    )
    return rig


def test_skin_table_policy_reproduces_table_1():
    # Seed Table 1: 400, 320, 260, 200, 140, 80, 10, 0 mm/s; the scale is
    # the level's speed over level 0's 400 mm/s.
    rig = skin_rig()
    expected = [1.0, 0.8, 0.65, 0.5, 0.35, 0.2, 0.025]
    for level, scale in enumerate(expected):
        rig.fix("skin_level", float(level))
        rig.step(0.001)
        assert rig.out("speed_scale") == pytest.approx(scale, abs=1e-12)
        assert rig.mode() == ("ssm_full" if level == 0 else "ssm_reduced")


def test_skin_table_contact_resumes_at_the_resume_level():
    config = SafetySupervisorConfig(
        policy="skin_table", period=0.001, restart_delay=0.3
    )
    rig = skin_rig(config)
    rig.fix("skin_level", 7.0)
    rig.step(0.001)
    assert rig.mode() == "contact_reaction" and rig.out("speed_scale") == 0
    # Level 6 (above skin_resume_level 5) does not count as clear.
    rig.fix("skin_level", 6.0)
    rig.step(0.5)
    assert rig.mode() == "contact_reaction"
    rig.fix("skin_level", 5.0)
    rig.step(0.29)
    assert rig.mode() == "contact_reaction"
    rig.step(0.02)
    assert rig.mode() == "ssm_reduced"
    assert rig.out("speed_scale") == pytest.approx(80 / 400)


def test_skin_table_needs_its_level():
    rig = skin_rig()
    rig.step(0.001)
    assert rig.mode() == "fault_stop" and rig.out("fault") == FAULT_SKIN


def test_two_simulators_side_by_side_match_each_alone():
    # The latch and its timer live in the context: a stop in one
    # simulator must not hold the other, interleaved or not.
    def schedule(rig, k):
        # Rig A: a protective stop from 20 to 40 ms; rig B: always clear.
        near = rig is rigs[0] and 4 <= k < 8
        d = 0.2 if near else 2.0
        rig.fix("min_distance", d)
        rig.fix("closest_points_W", [0.1, 0, 0, 0.1 + d, 0, 0])

    def run(sequence):
        out = {id(r): [] for r in rigs}
        for k in range(60):
            for rig in sequence:
                schedule(rig, k)
                rig.step()
                out[id(rig)].append((rig.out("mode"), rig.out("speed_scale")))
        return [out[id(r)] for r in rigs]

    rigs = [slider_rig(d=2.0, region=FACE), slider_rig(d=2.0, region=FACE)]
    together = run(rigs)
    rigs = [slider_rig(d=2.0, region=FACE), slider_rig(d=2.0, region=FACE)]
    alone = [run([rigs[0]])[0], run([rigs[1]])[1]]
    assert together == alone
    modes_a = [m for m, _ in together[0]]
    assert PROTECTIVE_STOP in modes_a and SSM_FULL in modes_a
    assert all(m == SSM_FULL for m, _ in together[1])


def test_mode_constants_index_the_names():
    assert [MODE_NAMES[i] for i in (SSM_FULL, SSM_REDUCED, PFL)] == [
        "ssm_full",
        "ssm_reduced",
        "pfl",
    ]
    assert MODE_NAMES[FAULT_STOP] == "fault_stop"
    assert MODE_NAMES[CONTACT_REACTION] == "contact_reaction"
    assert SafetySupervisor.mode_names == MODE_NAMES


@pytest.mark.parametrize(
    "overrides, field, value",
    [
        (dict(period=-1.0), "SafetySupervisorConfig.period", "-1.0"),
        (dict(policy="fast"), "SafetySupervisorConfig.policy", "fast"),
        (
            dict(human_speed=float("nan")),
            "SafetySupervisorConfig.human_speed",
            "nan",
        ),
        (
            dict(blind_spot_rule="accept"),
            "SafetySupervisorConfig.blind_spot_reason",
            "''",
        ),
        (
            dict(unknown_body_region="elbow"),
            "SafetySupervisorConfig.unknown_body_region",
            "elbow",
        ),
        (
            dict(skin_level_speeds_mm_s=[400.0] * 8),
            "SafetySupervisorConfig.skin_level_speeds_mm_s",
            "400.0",
        ),
        (
            dict(braking="stopping_table"),
            "SafetySupervisorConfig.stopping_tables",
            "[]",
        ),
        (
            dict(
                stopping_tables=[
                    JointStoppingTable(
                        joint="slider_x",
                        speed_fractions=[0.5, 1.0],
                        stopping_times=[0.2, 0.1],
                        stopping_distances=[0.0, 0.1],
                    )
                ]
            ),
            "JointStoppingTable.stopping_times",
            "[0.2, 0.1]",
        ),
    ],
)
def test_bad_config_names_the_field_and_value(overrides, field, value):
    plant, instance, _ = slider_plant()
    with pytest.raises(ConfigError) as error:
        SafetySupervisor(plant, [instance], base_config(**overrides))
    assert field in str(error.value) and value in str(error.value)


def test_bad_joint_names_are_named():
    plant, instance, _ = slider_plant()
    for overrides, field in (
        (dict(joint_decelerations={"elbow": 1.0}), "joint_decelerations"),
        (dict(locked_joints=["wrist"]), "locked_joints"),
        (dict(sensor_frames=["kinect::mount"]), "sensor_frames"),
    ):
        with pytest.raises(ConfigError) as error:
            SafetySupervisor(plant, [instance], base_config(**overrides))
        assert field in str(error.value)
        assert "slider_x" in str(error.value) or "kinect" in str(error.value)


def test_config_loads_from_yaml():
    config = load_config(
        SafetySupervisorConfig,
        data="""
policy: ssm_pfl
human_speed: 2.0
joint_decelerations: {slider_x: 3.0}
contact_reaction: admittance
body_regions:
- {name: hand_finger, quasi_static_force: 140, transient_force: 280,
   spring_constant: 75000, effective_mass: 0.6}
""",
    )
    assert config.human_speed == 2.0
    assert config.joint_decelerations == {"slider_x": 3.0}
    assert [r.name for r in config.body_regions] == ["hand_finger"]
    with pytest.raises(ConfigError, match="human_sped"):
        load_config(SafetySupervisorConfig, data="human_sped: 2.0")
