"""Tests of closerange's robot and scene models (``models/``).

The forward-kinematics reference below is an independent numpy standard-DH
implementation (A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)); it deliberately does
not import anything from ``models/generate_models.py``. Tolerances: the model files
store poses as 15-significant-digit roll-pitch-yaw, so chained transforms agree with
the exact DH product to ~1e-14; 1e-9 leaves ample margin while catching any real
error (a wrong sign or offset is > 1e-3).
"""


import numpy as np
import pytest
from pydrake.multibody.parsing import LoadModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from systems.model_paths import MODELS_DIR, add_closerange_models, model_url

DEG = np.pi / 180.0
FK_TOLERANCE = 1e-9
N_RANDOM_CONFIGURATIONS = 20


# --------------------------------------------------------------------------- #
# Independent reference kinematics
# --------------------------------------------------------------------------- #
def dh_matrix(theta, d, a, alpha):
    """Standard DH homogeneous transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def dh_chain(q, d, a, alpha, offset):
    """[T_01, T_02, ..., T_0n] for joint values q."""
    T = np.eye(4)
    poses = []
    for k in range(len(q)):
        T = T @ dh_matrix(q[k] + offset[k], d[k], a[k], alpha[k])
        poses.append(T.copy())
    return poses


LWR = dict(
    d=[0.3105, 0.0, 0.40, 0.0, 0.39, 0.0, 0.078],
    a=[0.0] * 7,
    alpha=np.array([90, -90, -90, 90, 90, -90, 0]) * DEG,
    offset=[0.0] * 7,
)
LWR_LIMITS = np.array([170, 120, 170, 120, 170, 120, 170]) * DEG
LWR_SPEEDS = np.array([110, 110, 128, 128, 204, 184, 184]) * DEG
LWR_JOINTS = [f"lwr_joint_{i}" for i in range(1, 8)]


# --------------------------------------------------------------------------- #
# Helpers
# --------------------------------------------------------------------------- #
def make_plant():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    return plant, parser


def load_model(relative_path, weld_body=None):
    """Parses one model; optionally welds ``weld_body`` to the world. Finalized."""
    plant, parser = make_plant()
    (instance,) = parser.AddModels(url=model_url(relative_path))
    if weld_body is not None:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(weld_body, instance))
    plant.Finalize()
    return plant, instance


def load_directives(relative_path):
    plant, parser = make_plant()
    directives = LoadModelDirectives(str(MODELS_DIR / relative_path))
    ProcessModelDirectives(directives, plant, parser)
    plant.Finalize()
    return plant


def random_positions(plant, joint_names, instance, rng):
    """A full position vector with the named joints uniform within their limits."""
    q = plant.GetDefaultPositions()
    values = []
    for name in joint_names:
        joint = plant.GetJointByName(name, instance)
        lower = max(joint.position_lower_limits()[0], -2 * np.pi)
        upper = min(joint.position_upper_limits()[0], 2 * np.pi)
        value = rng.uniform(lower, upper)
        q[joint.position_start()] = value
        values.append(value)
    return q, np.array(values)


def assert_joint(plant, instance, name, lower, upper, velocity, kind=None):
    joint = plant.GetJointByName(name, instance)
    if kind is not None:
        assert joint.type_name() == kind, name
    np.testing.assert_allclose(joint.position_lower_limits(), [lower], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(joint.position_upper_limits(), [upper], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(joint.velocity_upper_limits(), [velocity], atol=1e-12,
                               err_msg=name)
    np.testing.assert_allclose(joint.velocity_lower_limits(), [-velocity], atol=1e-12,
                               err_msg=name)


def check_dh_fk(plant, instance, base_body, link_names, joint_names, dh, extra_joints=()):
    """Plant FK of each link relative to base_body == the numpy DH chain."""
    rng = np.random.default_rng(20240611)
    context = plant.CreateDefaultContext()
    base = plant.GetBodyByName(base_body, instance).body_frame()
    links = [plant.GetBodyByName(n, instance).body_frame() for n in link_names]
    for _ in range(N_RANDOM_CONFIGURATIONS):
        q, q_arm = random_positions(plant, list(joint_names), instance, rng)
        q_other, _ = random_positions(plant, list(extra_joints), instance, rng)
        for name in extra_joints:  # platform etc.: must not change link poses in base
            start = plant.GetJointByName(name, instance).position_start()
            q[start] = q_other[start]
        plant.SetPositions(context, q)
        expected = dh_chain(q_arm, dh["d"], dh["a"], dh["alpha"], dh["offset"])
        for frame, T in zip(links, expected):
            X = plant.CalcRelativeTransform(context, base, frame).GetAsMatrix4()
            np.testing.assert_allclose(X, T, atol=FK_TOLERANCE, err_msg=frame.name())


def frame_pose(plant, instance, frame_name, body_name):
    """X_BF of frame F in body B at the default configuration (fixed frames)."""
    context = plant.CreateDefaultContext()
    return plant.CalcRelativeTransform(
        context, plant.GetBodyByName(body_name, instance).body_frame(),
        plant.GetFrameByName(frame_name, instance))


# --------------------------------------------------------------------------- #
# KUKA LWR IV
# --------------------------------------------------------------------------- #
def test_lwr_dof_and_limits():
    plant, instance = load_model("kuka_lwr4/kuka_lwr4.sdf", weld_body="lwr_link_0")
    assert plant.num_positions() == 7
    assert plant.num_velocities() == 7
    for k, name in enumerate(LWR_JOINTS):
        assert_joint(plant, instance, name, -LWR_LIMITS[k], LWR_LIMITS[k], LWR_SPEEDS[k],
                     "revolute")
    mass = sum(plant.GetBodyByName(f"lwr_link_{i}", instance).default_mass()
               for i in range(8))
    assert 14.0 <= mass <= 17.0


def test_lwr_fk_matches_dh():
    plant, instance = load_model("kuka_lwr4/kuka_lwr4.sdf", weld_body="lwr_link_0")
    check_dh_fk(plant, instance, "lwr_link_0", [f"lwr_link_{i}" for i in range(1, 8)],
                LWR_JOINTS, LWR)


def test_lwr_is_floating_when_not_welded():
    # The file does not weld the base: directives/scenes do.
    plant, _ = load_model("kuka_lwr4/kuka_lwr4.sdf")
    assert plant.num_positions() == 7 + 7


# --------------------------------------------------------------------------- #
# OmniRob + LWR
# --------------------------------------------------------------------------- #
OMNIROB_PLATFORM_JOINTS = ["omnirob_x", "omnirob_y", "omnirob_yaw"]


def test_omnirob_directives_dof_and_limits():
    plant = load_directives("omnirob_lwr/omnirob_lwr.dmd.yaml")
    instance = plant.GetModelInstanceByName("omnirob_lwr")
    assert plant.num_positions() == 10
    assert plant.num_positions(instance) == 10
    assert_joint(plant, instance, "omnirob_x", -20, 20, 0.8, "prismatic")
    assert_joint(plant, instance, "omnirob_y", -20, 20, 0.8, "prismatic")
    assert_joint(plant, instance, "omnirob_yaw", -1e3, 1e3, 1.0, "revolute")
    for k, name in enumerate(LWR_JOINTS):
        assert_joint(plant, instance, name, -LWR_LIMITS[k], LWR_LIMITS[k], LWR_SPEEDS[k],
                     "revolute")
    # Prismatic axes: x then y in the platform's starting frame.
    context = plant.CreateDefaultContext()
    plant.GetJointByName("omnirob_x", instance).set_translation(context, 1.5)
    plant.GetJointByName("omnirob_y", instance).set_translation(context, -0.5)
    plant.GetJointByName("omnirob_yaw", instance).set_angle(context, 0.3)
    X_WB = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("omnirob_base", instance))
    np.testing.assert_allclose(X_WB.translation(), [1.5, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(X_WB.rotation().ToRollPitchYaw().vector(), [0, 0, 0.3],
                               atol=1e-12)


def test_omnirob_lwr_fk_matches_dh():
    plant = load_directives("omnirob_lwr/omnirob_lwr.dmd.yaml")
    instance = plant.GetModelInstanceByName("omnirob_lwr")
    check_dh_fk(plant, instance, "lwr_link_0", [f"lwr_link_{i}" for i in range(1, 8)],
                LWR_JOINTS, LWR, extra_joints=OMNIROB_PLATFORM_JOINTS)
    # The arm base sits on top of the platform, near the front.
    X_BA = frame_pose(plant, instance, "lwr_link_0", "omnirob_base")
    x, y, z = X_BA.translation()
    assert 0.2 <= x <= 0.55 and abs(y) < 1e-12 and abs(z - 0.6) < 1e-12


def test_omnirob_sensor_mounts():
    plant = load_directives("omnirob_lwr/omnirob_lwr.dmd.yaml")
    instance = plant.GetModelInstanceByName("omnirob_lwr")
    workspace_point = np.array([0.8, 0.0, 0.6])  # in front of the arm, in omnirob_base
    for side, sign in (("left", 1), ("right", -1)):
        X_BC = frame_pose(plant, instance, f"camera_{side}_mount", "omnirob_base")
        p, R = X_BC.translation(), X_BC.rotation().matrix()
        assert p[0] < -0.4 and sign * p[1] > 0.2 and 1.3 <= p[2] <= 1.5, p
        optical_axis = R[:, 2]
        assert optical_axis[0] > 0.6 and optical_axis[2] < -0.2  # forward and down
        assert R[2, 0] == pytest.approx(0.0, abs=1e-12)  # image x (right) is horizontal
        assert R[2, 1] < 0.0  # image y points down
        # The workspace point lies within ~25 deg of the optical axis.
        to_point = (workspace_point - p) / np.linalg.norm(workspace_point - p)
        assert to_point @ optical_axis > np.cos(25 * DEG)
    for name, corner in (("laser_front_mount", (1, -1)), ("laser_rear_mount", (-1, 1))):
        X_BL = frame_pose(plant, instance, name, "omnirob_base")
        p, R = X_BL.translation(), X_BL.rotation().matrix()
        assert p[2] == pytest.approx(0.15)
        assert corner[0] * p[0] >= 0.6 and corner[1] * p[1] >= 0.3  # at/outside the corner
        np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(R[:, 0], np.array([corner[0], corner[1], 0]) / np.sqrt(2),
                                   atol=1e-12)


# --------------------------------------------------------------------------- #
# All models: physically valid inertias, collision geometry on massive bodies
# --------------------------------------------------------------------------- #
ALL_MODELS = sorted(str(p.relative_to(MODELS_DIR)) for p in MODELS_DIR.glob("*/*.sdf"))


@pytest.mark.parametrize("relative_path", ALL_MODELS)
def test_inertia_valid_and_collision_geometry(relative_path):
    plant, instance = load_model(relative_path)
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(instance)]
    assert bodies
    for body in bodies:
        M = body.default_spatial_inertia()
        assert M.IsPhysicallyValid(), body.name()
        if body.default_mass() > 0.0:
            assert plant.GetCollisionGeometriesForBody(body), body.name()
            assert plant.GetVisualGeometriesForBody(body), body.name()


def test_generated_files_are_up_to_date():
    # The committed files must be what the generator writes (cheap: no pydrake plant).
    import subprocess
    import sys
    import tempfile

    generator = MODELS_DIR / "generate_models.py"
    assert generator.exists()
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, str(generator), "--check"], capture_output=True,
                             text=True, cwd=tmp)
    assert out.returncode == 0, out.stdout + out.stderr
