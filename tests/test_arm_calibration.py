"""Arm-as-target calibration (seed §3.3) against a rendered ground truth: the
clouds come from Drake's RenderEngineVtk at a known camera pose, the model from
our surface sampler, so the registration is checked against the renderer."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.calibration.arm_calibration import (
    ArmCalibrationConfig,
    ArmCalibratorSystemConfig,
    CalibrationError,
    pose_errors,
    register_camera_to_arm,
    resolve_base_frame,
    sample_arm_surface,
)
from closerange.systems.common.config import ConfigError, load_config
from tests.calibration_fixture import (
    ARM_POSES,
    RenderedArmScene,
    build_stepping_diagram,
    perturb,
)


@pytest.fixture(scope="module")
def scene():
    return RenderedArmScene()


def _config(**kwargs):
    return ArmCalibrationConfig(
        arm_model_instances=["test_arm"], base_frame="base", **kwargs
    )


def _model_and_clouds(scene, config, poses, rng, sigma=0.0015, outliers=0.1):
    surface = sample_arm_surface(
        scene.plant, scene.scene_graph.model_inspector(), config
    )
    frame_B = resolve_base_frame(scene.plant, config)
    plant_context = scene.plant.CreateDefaultContext()
    model_p, model_n, clouds = [], [], []
    for q in poses:
        scene.plant.SetPositions(plant_context, q)
        p, n = surface.posed_in(scene.plant, plant_context, frame_B)
        model_p.append(p)
        model_n.append(n)
        clouds.append(scene.cloud_S(q, rng, sigma, outliers))
    return model_p, model_n, clouds


@pytest.fixture(scope="module")
def noisy_data(scene):
    # Kinect-like axial noise (1.5 mm at 1 m, ~2.7 mm at the arm's 1.35 m),
    # 10 % uniformly scattered outliers, and a clutter box beside the arm.
    return _model_and_clouds(
        scene, _config(), ARM_POSES, np.random.default_rng(0)
    )


def test_recovers_true_pose_from_5cm_5deg_initial_errors(scene, noisy_data):
    model_p, model_n, clouds = noisy_data
    rng = np.random.default_rng(42)
    for _ in range(3):
        X_BS_initial = perturb(scene.X_BS, 0.05, np.radians(5.0), rng)
        result = register_camera_to_arm(
            model_p, model_n, clouds, X_BS_initial, _config()
        )
        errors = pose_errors(result.X_BS, scene.X_BS)
        # ~4500 inliers with ~2.7 mm noise: the statistical error is well
        # below a millimetre; the spec is 5 mm / 0.5 deg. 2 mm / 0.15 deg
        # leaves margin for the 13 mm pixel footprint at 160x120 while still
        # failing for any wrong local minimum (those are > 1 cm / 1 deg off).
        assert errors["translation_m"] < 2e-3, errors
        assert np.degrees(errors["rotation_rad"]) < 0.15, errors
        # The residual is at the noise level, not at the outliers' level.
        assert result.rms_residual < 4e-3
        assert np.all(result.inliers_per_pose >= 300)


def test_single_start_icp_fails_where_multi_start_succeeds(scene, noisy_data):
    """The multi-start is not decoration: from this 5 deg error the plain
    coarse-to-fine ICP converges to a wrong minimum."""
    model_p, model_n, clouds = noisy_data
    rng = np.random.default_rng(1)
    found_failure = False
    for _ in range(12):
        X_BS_initial = perturb(scene.X_BS, 0.05, np.radians(5.0), rng)
        single = register_camera_to_arm(
            model_p,
            model_n,
            clouds,
            X_BS_initial,
            _config(num_starts=0, min_points_per_pose=6, min_information=0),
        )
        if pose_errors(single.X_BS, scene.X_BS)["translation_m"] > 0.01:
            found_failure = True
            multi = register_camera_to_arm(
                model_p, model_n, clouds, X_BS_initial, _config()
            )
            assert pose_errors(multi.X_BS, scene.X_BS)["translation_m"] < 2e-3
            break
    assert found_failure, "expected at least one single-start failure"


def test_too_few_poses_is_an_error(scene, noisy_data):
    model_p, model_n, clouds = noisy_data
    with pytest.raises(CalibrationError, match=r"only 2 calibration pose"):
        register_camera_to_arm(
            model_p[:2], model_n[:2], clouds[:2], scene.X_BS, _config()
        )


def test_pose_without_arm_points_is_named(scene, noisy_data):
    model_p, model_n, clouds = noisy_data
    # At pose 2 the arm is "occluded": drop every measured point within 6 cm
    # of the arm's true surface (ground truth via the true X_BS).
    from scipy.spatial import cKDTree

    X = scene.X_BS
    p_B = clouds[2] @ X.rotation().matrix().T + X.translation()
    distance, _ = cKDTree(model_p[2]).query(p_B)
    occluded = list(clouds)
    occluded[2] = clouds[2][distance > 0.06]
    with pytest.raises(CalibrationError, match=r"^pose 2: only \d+ measured"):
        register_camera_to_arm(
            model_p, model_n, occluded, scene.X_BS, _config(crop_margin=0.05)
        )


def test_symmetric_target_is_reported_unconstrained(scene):
    """One pose of one cylinder link: rotation about its axis is invisible."""
    config = _config(
        arm_body_names=["link1"], min_poses=1, min_points_per_pose=20
    )
    rng = np.random.default_rng(3)
    model_p, model_n, clouds = _model_and_clouds(
        scene, config, ARM_POSES[:1], rng, sigma=0.0, outliers=0.0
    )
    # Measured: only the rendered points on link1 (ground-truth selection).
    from scipy.spatial import cKDTree

    X = scene.X_BS
    p_B = clouds[0] @ X.rotation().matrix().T + X.translation()
    distance, _ = cKDTree(model_p[0]).query(p_B)
    clouds = [clouds[0][distance < 0.01]]
    with pytest.raises(CalibrationError, match="unconstrained") as info:
        register_camera_to_arm(model_p, model_n, clouds, scene.X_BS, config)
    # The reported direction is the cylinder's axis (B's z: link1 is upright).
    axis = np.array(
        eval(str(info.value).split("about/along ")[1].split(" in B")[0])
    )
    assert abs(axis[2]) > np.cos(np.radians(10)), str(info.value)


def test_config_validation_names_the_field():
    with pytest.raises(ConfigError, match="trim_fraction"):
        load_config(
            ArmCalibrationConfig,
            data="""
arm_model_instances: [a]
base_frame: b
trim_fraction: 1.5
""",
        )
    with pytest.raises(ConfigError, match="not_a_key"):
        load_config(
            ArmCalibrationConfig,
            data="""
arm_model_instances: [a]
base_frame: b
not_a_key: 1
""",
        )
    with pytest.raises(ConfigError, match="arm_model_instances"):
        load_config(ArmCalibrationConfig, data="base_frame: b")


def test_unknown_model_instance_is_a_config_error(scene):
    with pytest.raises(ConfigError, match="no_such_arm"):
        sample_arm_surface(
            scene.plant,
            scene.scene_graph.model_inspector(),
            ArmCalibrationConfig(
                arm_model_instances=["no_such_arm"], base_frame="base"
            ),
        )


def test_calibrator_system_in_a_rendered_diagram():
    """Arm stepping through 4 poses (zero-order hold), camera rendered at the
    true X_BS, Drake's DepthImageToPointCloud, the calibrator started 4 cm /
    4 deg off; after the 4th capture X_BS equals the truth."""
    scene = RenderedArmScene(with_clutter=True)
    builder = DiagramBuilder()
    diagram, calibrator = build_stepping_diagram(
        builder,
        ARM_POSES[[0, 1, 3, 4]],
        dwell=1.0,
        config=ArmCalibratorSystemConfig(
            registration=_config(),
            first_capture_time=0.5,
            capture_period=1.0,
            num_poses=4,
        ),
        X_BS_initial=perturb(
            scene.X_BS, 0.04, np.radians(4.0), np.random.default_rng(7)
        ),
        X_BS_true=scene.X_BS,
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    calibrator_context = calibrator.GetMyContextFromRoot(context)
    simulator.AdvanceTo(2.9)
    status = calibrator.GetOutputPort("calibration_status").Eval(
        calibrator_context
    )
    assert status[0] == 3 and status[1] == 0  # not done before the 4th
    simulator.AdvanceTo(4.0)
    status = calibrator.GetOutputPort("calibration_status").Eval(
        calibrator_context
    )
    assert status[0] == 4 and status[1] == 1
    X_BS = calibrator.GetOutputPort("X_BS").Eval(calibrator_context)
    errors = pose_errors(X_BS, scene.X_BS)
    # Noise-free rendering, 4 poses: same bound as the noisy joint test.
    assert errors["translation_m"] < 2e-3, errors
    assert np.degrees(errors["rotation_rad"]) < 0.15, errors


def test_bad_config_in_constructor_names_field_and_value(scene):
    from closerange.systems.calibration.arm_calibration import (
        ArmCameraCalibrator,
    )

    inspector = scene.scene_graph.model_inspector()
    for config, match in [
        (
            ArmCalibratorSystemConfig(registration=_config(), num_poses=0),
            r"num_poses = 0",
        ),
        (
            ArmCalibratorSystemConfig(registration=_config(trim_fraction=1.5)),
            r"trim_fraction = 1.5",
        ),
    ]:
        with pytest.raises(ConfigError, match=match):
            ArmCameraCalibrator(scene.plant, inspector, config, scene.X_BS)


def test_two_simulators_side_by_side_equal_each_alone(scene, noisy_data):
    """One calibrator, two contexts fed the clouds of two cameras (the
    scene's and one 1 cm / 1 deg from it), captured and registered
    interleaved: each context gets what it gets alone (the captures are
    context state), and each its own camera."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.perception import BaseField, Fields, PointCloud

    from closerange.systems.calibration.arm_calibration import (
        ArmCameraCalibrator,
    )

    _, _, clouds = noisy_data
    poses = ARM_POSES[:4]
    X_SD = RigidTransform(
        RollPitchYaw(0.0, np.radians(1.0), 0.0), [0.01, 0, 0]
    )
    cameras = [
        (scene.X_BS, clouds[:4]),
        (
            scene.X_BS @ X_SD,
            [X_SD.inverse().multiply(c.T).T for c in clouds[:4]],
        ),
    ]
    calibrator = ArmCameraCalibrator(
        scene.plant,
        scene.scene_graph.model_inspector(),
        ArmCalibratorSystemConfig(
            registration=_config(),
            first_capture_time=0.5,
            capture_period=1.0,
            num_poses=4,
        ),
        perturb(scene.X_BS, 0.02, np.radians(2.0), np.random.default_rng(3)),
    )

    def cloud(points):
        finite = points[np.all(np.isfinite(points), axis=1)]
        c = PointCloud(len(finite), Fields(BaseField.kXYZs))
        c.mutable_xyzs()[:] = finite.T
        return c

    def run(which):
        sims = [Simulator(calibrator) for _ in which]
        for k, q in enumerate(poses):
            for sim, i in zip(sims, which):
                context = sim.get_mutable_context()
                calibrator.GetInputPort("point_cloud_S").FixValue(
                    context, cloud(cameras[i][1][k])
                )
                calibrator.GetInputPort("plant_positions").FixValue(context, q)
                sim.AdvanceTo(0.6 + k)
        return [
            calibrator.GetOutputPort("X_BS")
            .Eval(sim.get_context())
            .GetAsMatrix4()
            for sim in sims
        ]

    together = run([0, 1])
    alone = [run([0])[0], run([1])[0]]
    for i in range(2):
        np.testing.assert_array_equal(together[i], alone[i])
        errors = pose_errors(RigidTransform(together[i]), cameras[i][0])
        assert errors["translation_m"] < 2e-3, (i, errors)


def test_mesh_arm_is_registered_against_its_true_surface(tmp_path):
    """The iiwa 14 with mesh collision (each link its collision OBJ) as the
    target: measured clouds are points of its true surface facing the
    camera (another sampling than the model's, with 1 mm noise), at a
    known X_BS; the registration from 3 cm / 3 deg off recovers it."""
    from pydrake.geometry import SceneGraph
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.plant import MultibodyPlant

    from closerange.systems.common.mesh_geometry import (
        sample_robot_surfaces,
    )
    from tests.fixtures.third_party_robots import (
        drake_models_parser,
        iiwa14_mesh_collision_urdf,
    )

    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    drake_models_parser(plant).AddModels(
        str(iiwa14_mesh_collision_urdf(tmp_path))
    )
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    config = ArmCalibrationConfig(
        arm_model_instances=["iiwa14"],
        base_frame="base",
        correspondence_distances=[0.1, 0.05, 0.025, 0.015, 0.01],
    )
    surface = sample_arm_surface(plant, inspector, config)
    frame_B = resolve_base_frame(plant, config)
    # The measured side: a denser, differently seeded sampling of the
    # same true surfaces.
    truth = sample_robot_surfaces(
        plant, inspector, [plant.GetModelInstanceByName("iiwa14")], 0.005
    )
    X_BS = RigidTransform(
        RollPitchYaw(-np.pi / 2 - 0.4, 0.0, -np.pi / 2 - 0.3), [1.6, -0.5, 1.2]
    )
    rng = np.random.default_rng(5)
    context = plant.CreateDefaultContext()
    model_p, model_n, clouds = [], [], []
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for _ in range(5):
        q = rng.uniform(0.5 * lo, 0.5 * hi)
        plant.SetPositions(context, q)
        p, n = surface.posed_in(plant, context, frame_B)
        model_p.append(p)
        model_n.append(n)
        points = []
        for s in truth:
            X_BL = plant.CalcRelativeTransform(
                context, frame_B, plant.get_body(s.body_index).body_frame()
            )
            p_B = X_BL.multiply(s.p_BQ.T).T
            n_B = s.n_BQ @ X_BL.rotation().matrix().T
            facing = np.einsum("ij,ij->i", n_B, X_BS.translation() - p_B) > 0
            points.append(p_B[facing])
        p_B = np.vstack(points)
        p_S = X_BS.inverse().multiply(p_B.T).T
        clouds.append(p_S + rng.normal(0, 0.001, p_S.shape))
    result = register_camera_to_arm(
        model_p,
        model_n,
        clouds,
        perturb(X_BS, 0.03, np.radians(3.0), rng),
        config,
    )
    errors = pose_errors(result.X_BS, X_BS)
    # Thousands of inliers with 1 mm noise on the true surface: sub-mm;
    # a hull model would be biased by the hull's stand-off (cm).
    assert errors["translation_m"] < 1.5e-3, errors
    assert np.degrees(errors["rotation_rad"]) < 0.1, errors
    assert result.rms_residual < 2e-3
