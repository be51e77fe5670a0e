"""The robot self-filter against Drake's label image and an independent
robot-only render, on a small mobile manipulator built in the test; its
faults (non-finite positions or pose), its config checks and its contexts."""

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth32F

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
)
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
    KinectNoiseConfig,
    pixel_ray_directions,
)
from closerange.systems.perception.self_filter import (
    FILTER_BAD_POSE,
    FILTER_BAD_POSITIONS,
    FILTER_OK,
    DepthSelfFilter,
    SelfFilterConfig,
    classify_depths,
)
from tests.fixtures.side_by_side import run_side_by_side

INERTIA = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))


def add_bot(plant, name="bot"):
    """Mobile base (prismatic x, y + yaw) with a 2-link arm, all primitives;
    a camera mount frame on the base looking at the arm."""
    mi = plant.AddModelInstance(name)
    bx = plant.AddRigidBody("base_x", mi, INERTIA)
    by = plant.AddRigidBody("base_y", mi, INERTIA)
    base = plant.AddRigidBody("base", mi, INERTIA)
    link1 = plant.AddRigidBody("link1", mi, INERTIA)
    link2 = plant.AddRigidBody("link2", mi, INERTIA)
    plant.AddJoint(
        PrismaticJoint("px", plant.world_frame(), bx.body_frame(), [1, 0, 0])
    )
    plant.AddJoint(
        PrismaticJoint("py", bx.body_frame(), by.body_frame(), [0, 1, 0])
    )
    plant.AddJoint(
        RevoluteJoint("yaw", by.body_frame(), base.body_frame(), [0, 0, 1])
    )
    top = plant.AddFrame(
        FixedOffsetFrame(
            "top", base.body_frame(), RigidTransform([0.2, 0, 0.35])
        )
    )
    plant.AddJoint(RevoluteJoint("j1", top, link1.body_frame(), [0, 1, 0]))
    elbow = plant.AddFrame(
        FixedOffsetFrame(
            "elbow", link1.body_frame(), RigidTransform([0, 0, 0.5])
        )
    )
    plant.AddJoint(RevoluteJoint("j2", elbow, link2.body_frame(), [0, 1, 0]))
    grey = [0.7, 0.7, 0.7, 1]
    plant.RegisterVisualGeometry(
        base, RigidTransform([0, 0, 0.15]), Box(0.8, 0.5, 0.3), "base", grey
    )
    plant.RegisterVisualGeometry(
        link1, RigidTransform([0, 0, 0.25]), Cylinder(0.06, 0.5), "link1", grey
    )
    plant.RegisterVisualGeometry(
        link2, RigidTransform([0, 0, 0.2]), Box(0.08, 0.08, 0.4), "link2", grey
    )
    plant.RegisterVisualGeometry(
        link2, RigidTransform([0, 0, 0.42]), Sphere(0.05), "tool", grey
    )
    # Camera behind the arm, above the base, looking forward (R: camera z
    # along base x, camera x along −y, y down) and pitched 0.55 rad down.
    R = RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float))
    plant.AddFrame(
        FixedOffsetFrame(
            "cam_mount",
            base.body_frame(),
            RigidTransform(
                RotationMatrix.MakeYRotation(0.55) @ R, [-1.0, 0.0, 1.3]
            ),
        )
    )
    return mi


def build_scene(camera_config, filter_config, hand=True, wall=True):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    bot = add_bot(plant)
    human = plant.AddModelInstance("human")
    hand_body = plant.AddRigidBody("hand", human, INERTIA)
    if hand:
        plant.RegisterVisualGeometry(
            hand_body, RigidTransform(), Sphere(0.05), "hand", [1, 0.8, 0.6, 1]
        )
    if wall:
        w = plant.AddRigidBody("wall", plant.AddModelInstance("env"), INERTIA)
        plant.WeldFrames(
            plant.world_frame(), w.body_frame(), RigidTransform([2.3, 0, 1.0])
        )
        plant.RegisterVisualGeometry(
            w, RigidTransform(), Box(0.1, 6, 2), "wall", [0.5, 0.5, 0.5, 1]
        )
    plant.Finalize()
    camera = AddDepthCamera(builder, plant, scene_graph, camera_config)
    filt = builder.AddSystem(
        DepthSelfFilter(plant, scene_graph, camera_config, filter_config)
    )
    builder.Connect(
        camera.GetOutputPort("depth_image"), filt.GetInputPort("depth_image")
    )
    builder.ExportInput(
        filt.GetInputPort("robot_positions"), "robot_positions"
    )
    diagram = builder.Build()
    return diagram, plant, camera, filt, bot, hand_body


def camera_on_base(noise=False, **kw):
    cfg = DepthCameraConfig(
        width=160,
        height=120,
        parent_frame="bot::cam_mount",
        min_range=0.3,
        **kw,
    )
    cfg.noise.enabled = noise
    return cfg


def evaluate(scene, q_bot, X_WHand, q_measured=None):
    """Simulates a moment at the given configuration and returns a dict of
    the camera's and the filter's outputs."""
    diagram, plant, camera, filt, bot, hand = scene
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, bot, q_bot)
    plant.SetFreeBodyPose(plant_context, hand, X_WHand)
    diagram.get_input_port(0).FixValue(
        context, q_bot if q_measured is None else q_measured
    )
    simulator.AdvanceTo(1e-4)
    fc = filt.GetMyContextFromRoot(context)
    out = {
        name: filt.GetOutputPort(name).Eval(fc)
        for name in (
            "class_image",
            "counts",
            "classified_rays",
            "obstacle_cloud_S",
            "robot_cloud_S",
            "virtual_depth_image",
        )
    }
    cc = camera.GetMyContextFromRoot(context)
    out["labels"] = (
        camera.GetOutputPort("label_image").Eval(cc).data[:, :, 0].copy()
    )
    out["depth"] = (
        camera.GetOutputPort("depth_image").Eval(cc).data[:, :, 0].copy()
    )
    robot_labels = [int(i) for i in plant.GetBodyIndices(bot)]
    out["truth_robot"] = np.isin(out["labels"], robot_labels)
    return out


def random_configurations(n, rng):
    qs = []
    for _ in range(n):
        qs.append(
            np.array(
                [
                    rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.6, 0.6),
                    rng.uniform(-0.3, 1.2),
                    rng.uniform(-1.5, 1.5),
                ]
            )
        )
    return qs


def hand_touching_link2(plant, bot, q):
    """World pose of a hand sphere (r 0.05) touching link2's box side."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, bot, q)
    X_WL2 = plant.GetBodyByName("link2", bot).EvalPoseInWorld(context)
    # Box half-width 0.04 along link2's y; sphere centre 0.04 + 0.05 away.
    return RigidTransform(
        X_WL2.translation() + X_WL2.rotation() @ np.array([0, 0.09, 0.25])
    )


def test_virtual_depth_equals_robot_only_render_of_the_real_scene():
    # Padding 0: the private scene must render exactly what the real scene's
    # camera sees of the robot when nothing else is there (independent
    # reference: the real SceneGraph, with no hand and no wall).
    cam = camera_on_base()
    scene = build_scene(
        cam,
        SelfFilterConfig(robot_model_instances=["bot"], padding=0.0),
        hand=False,
        wall=False,
    )
    rng = np.random.default_rng(1)
    for q in random_configurations(4, rng):
        out = evaluate(scene, q, RigidTransform([9, 9, 9]))
        virtual = out["virtual_depth_image"].data[:, :, 0]
        seen = np.isfinite(out["depth"])
        # Same triangles from the same pose; differences are the depth
        # buffer's resolution (measured ≤ 2e-5 m), far below 1 mm.
        np.testing.assert_allclose(
            virtual[seen], out["depth"][seen], atol=1e-4
        )
        assert np.all(np.isinf(virtual[out["labels"] == 32766]))


def test_classification_matches_label_image_over_configurations():
    cam = camera_on_base()
    config = SelfFilterConfig(robot_model_instances=["bot"], padding=0.01)
    scene = build_scene(cam, config)
    plant, bot = scene[1], scene[4]
    rng = np.random.default_rng(2)
    correct = total = 0
    for q in random_configurations(6, rng):
        X_WH = hand_touching_link2(plant, bot, q)
        out = evaluate(scene, q, X_WH)
        classes = out["class_image"].data[:, :, 0]
        valid = np.isfinite(out["depth"])
        np.testing.assert_array_equal(classes == INVALID, ~valid)
        expected = np.where(out["truth_robot"], ROBOT, OBSTACLE)
        correct += np.count_nonzero(classes[valid] == expected[valid])
        total += np.count_nonzero(valid)
        counts = out["counts"]
        np.testing.assert_array_equal(
            counts, [np.count_nonzero(classes == c) for c in range(3)]
        )
        assert counts[ROBOT] > 100 and counts[OBSTACLE] > 100
    # The acceptance level; errors only where the padded silhouette
    # or the hand's contact patch overlap the other class.
    assert correct / total >= 0.995


def test_clouds_and_rays_are_consistent_with_depth():
    cam = camera_on_base()
    scene = build_scene(cam, SelfFilterConfig(robot_model_instances=["bot"]))
    q = np.array([0.1, -0.2, 0.3, 0.5, 0.7])
    out = evaluate(scene, q, hand_touching_link2(scene[1], scene[4], q))
    rays = out["classified_rays"]
    classes = out["class_image"].data[:, :, 0].reshape(-1)
    np.testing.assert_array_equal(rays.classes, classes)
    d = pixel_ray_directions(cam.camera_info()).reshape(-1, 3)
    z = out["depth"].reshape(-1)
    # Ranges are Euclidean distances along the ray, not z depth.
    valid = classes != INVALID
    np.testing.assert_allclose(
        rays.ranges[valid],
        np.linalg.norm(d[valid] * z[valid, None], axis=1),
        rtol=1e-6,
    )
    assert np.all(np.isnan(rays.ranges[~valid]))
    np.testing.assert_allclose(np.linalg.norm(rays.directions_S, axis=1), 1.0)
    for cls, name in (
        (ROBOT, "robot_cloud_S"),
        (OBSTACLE, "obstacle_cloud_S"),
    ):
        np.testing.assert_allclose(
            out[name].xyzs().T, rays.points_S(cls), atol=1e-4
        )
        assert out[name].size() == rays.count(cls)


def test_tolerance_band_rules():
    cfg = SelfFilterConfig(
        robot_model_instances=["x"],
        tolerance=0.02,
        tolerance_quadratic=0.0,
        padding=0.0,
    )
    z_v = np.array([1.0, 1.0, 1.0, 1.0, np.inf, 1.0, 1.0], np.float32)
    z_m = np.array([1.01, 0.95, 1.05, np.nan, 2.0, 0.0, 0.981], np.float32)
    np.testing.assert_array_equal(
        classify_depths(z_m, z_v, cfg),
        [ROBOT, OBSTACLE, OBSTACLE, INVALID, OBSTACLE, INVALID, ROBOT],
    )
    cfg.behind_robot_is_robot = True
    assert classify_depths(z_m, z_v, cfg)[2] == ROBOT
    # With padding 0.05: the padded shell is at z_p, the true robot at z_u.
    cfg = SelfFilterConfig(
        robot_model_instances=["x"],
        padding=0.05,
        tolerance=0.02,
        tolerance_quadratic=0.0,
    )
    z_p = np.full(6, 1.0, np.float32)
    z_u = np.array([1.05, 1.05, np.inf, np.inf, 2.0, 2.0], np.float32)
    z_m = np.array([1.06, 1.3, 1.11, 1.13, 2.01, 1.5], np.float32)
    # On the true surface; behind it; inside the shell (1 + 2·0.05 + 0.02);
    # beyond the shell; on a robot part behind the shell; between the shell
    # and that part (an obstacle there).
    np.testing.assert_array_equal(
        classify_depths(z_m, z_p, cfg, z_unpadded=z_u),
        [ROBOT, OBSTACLE, ROBOT, OBSTACLE, ROBOT, OBSTACLE],
    )


def test_robot_seen_through_a_near_shell_gets_the_noise_of_its_own_depth():
    """A link 0.33 m from the camera pads a wide band of pixels; through
    it the camera sees the platform deck at 1.3 m. That measurement carries
    the sensor's noise at 1.3 m, not at the shell's 0.33 m: a deck pixel
    off by 4σ(z) + half a quantisation step (the Kinect model's error at
    1.3 m; beyond 4σ falls 1 draw in 16 000, ~20 pixels of a 640 × 480
    frame) is robot, a point off by more than the band is obstacle.
    (The demo's 0 m false alarms came from the band taken at z_p.)"""
    cfg = SelfFilterConfig(robot_model_instances=["x"], padding=0.02)
    noise = KinectNoiseConfig()
    z_deck = 1.3
    err = 4 * noise.sigma(z_deck) + 0.5 * noise.quantization_q * z_deck**2
    band_shell = cfg.tolerance + cfg.tolerance_quadratic * 0.33**2
    band_deck = cfg.tolerance + cfg.tolerance_quadratic * z_deck**2
    assert band_shell < err < band_deck  # the case the old rule got wrong
    z_p = np.full(4, 0.33, np.float32)
    z_u = np.full(4, z_deck, np.float32)
    z_m = np.array(
        [
            z_deck + err,
            z_deck - err,
            z_deck + 1.5 * band_deck,
            z_deck - 1.5 * band_deck,
        ],
        np.float32,
    )
    np.testing.assert_array_equal(
        classify_depths(z_m, z_p, cfg, z_unpadded=z_u),
        [ROBOT, ROBOT, OBSTACLE, OBSTACLE],
    )


def test_latency_turns_robot_pixels_into_obstacle_and_padding_absorbs_it():
    cam = camera_on_base()
    q = np.array([0.0, 0.0, 0.0, 0.4, 0.6])
    lagged = q - np.array([0, 0, 0.02, 0.06, 0.1])  # measured state lags
    left_as_obstacle = {}
    for padding in (0.0, 0.04):
        scene = build_scene(
            cam,
            SelfFilterConfig(robot_model_instances=["bot"], padding=padding),
            hand=False,
        )
        out = evaluate(scene, q, RigidTransform([9, 9, 9]), q_measured=lagged)
        classes = out["class_image"].data[:, :, 0]
        left_as_obstacle[padding] = np.count_nonzero(
            out["truth_robot"] & (classes == OBSTACLE)
        )
    assert left_as_obstacle[0.0] > 50
    assert left_as_obstacle[0.04] < 0.5 * left_as_obstacle[0.0]


def test_world_fixed_camera_and_pose_input():
    # A camera fixed in the world; the X_PC input overrides the config pose.
    R = RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float))
    X_WC = RigidTransform(
        RotationMatrix.MakeYRotation(0.4) @ R, [-1.5, 0.3, 1.5]
    )
    cam = DepthCameraConfig(
        width=120, height=90, min_range=0.3, X_PS=Transform(X_WC)
    )
    cam.noise.enabled = False
    scene = build_scene(
        cam,
        SelfFilterConfig(robot_model_instances=["bot"], padding=0.0),
        hand=False,
    )
    diagram, plant, camera, filt, bot, hand = scene
    q = np.array([0.2, 0.1, -0.3, 0.6, 0.3])
    out = evaluate(scene, q, RigidTransform([9, 9, 9]))
    seen = out["truth_robot"]
    virtual = out["virtual_depth_image"].data[:, :, 0]
    seen &= np.isfinite(out["depth"])  # grazing pixels are invalid
    np.testing.assert_allclose(virtual[seen], out["depth"][seen], atol=1e-4)
    # The X_PS input (e.g. from a calibration) replaces the config pose:
    # the same pose renders the same image, a moved one a different image.
    ctx = filt.CreateDefaultContext()
    filt.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(120, 90))
    filt.GetInputPort("robot_positions").FixValue(ctx, q)
    port = filt.GetOutputPort("virtual_depth_image")
    default = port.Eval(ctx).data.copy()
    filt.GetInputPort("X_PS").FixValue(ctx, X_WC)
    np.testing.assert_array_equal(port.Eval(ctx).data, default)
    filt.GetInputPort("X_PS").FixValue(
        ctx, X_WC @ RigidTransform([0.0, 0.0, -0.1])
    )  # 10 cm back
    moved = port.Eval(ctx).data
    both = np.isfinite(moved) & np.isfinite(default)
    assert np.median(moved[both] - default[both]) > 0.05
    # Bad pose on the input: a clear error.
    R_bad = np.diag([1.0, 1.0, -1.0])
    try:
        bad = RigidTransform(
            np.vstack([np.hstack([R_bad, [[0], [0], [1]]]), [0, 0, 0, 1]])
        )
    except Exception as e:  # Drake refused the improper rotation itself.
        pytest.skip(f"Drake rejects improper rotations upstream: {e}")
    filt.GetInputPort("X_PS").FixValue(ctx, bad)
    with pytest.raises(ValueError, match="X_PS"):
        filt.GetOutputPort("counts").Eval(ctx)


def test_wrong_image_size_and_bad_config():
    cam = camera_on_base()
    scene = build_scene(cam, SelfFilterConfig(robot_model_instances=["bot"]))
    filt = scene[3]
    ctx = filt.CreateDefaultContext()
    filt.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(10, 10))
    filt.GetInputPort("robot_positions").FixValue(ctx, np.zeros(5))
    with pytest.raises(ValueError, match="10x10, expected 160x120"):
        filt.GetOutputPort("counts").Eval(ctx)
    with pytest.raises(ConfigError, match="robot_model_instances"):
        load_config(SelfFilterConfig, data="{padding: 0.01}")
    with pytest.raises(ConfigError, match="padding"):
        load_config(
            SelfFilterConfig,
            data="{robot_model_instances: [bot], padding: -1}",
        )
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_bot(plant)
    plant.Finalize()
    with pytest.raises(ConfigError, match="no model instance 'robot'"):
        DepthSelfFilter(
            plant, sg, cam, SelfFilterConfig(robot_model_instances=["robot"])
        )
    # A config built in Python is checked by the constructor, naming the
    # field and the value.
    for config, match in (
        (
            SelfFilterConfig(robot_model_instances=["bot"], padding=-1.0),
            "padding = -1.0",
        ),
        (
            SelfFilterConfig(
                robot_model_instances=["bot"], render_facet_tolerance=0.5
            ),
            "render_facet_tolerance = 0.5",
        ),
        (SelfFilterConfig(), "robot_model_instances = \\[\\]"),
    ):
        with pytest.raises(ConfigError, match=match):
            DepthSelfFilter(plant, sg, cam, config)
    bad_camera = camera_on_base()
    bad_camera.min_range = 20.0
    with pytest.raises(ConfigError, match="max_range"):
        DepthSelfFilter(
            plant,
            sg,
            bad_camera,
            SelfFilterConfig(robot_model_instances=["bot"]),
        )


def test_classified_rays_carry_the_image_capture_time():
    # The camera holds its image for a frame; the rays must say when it was
    # captured (RgbdSensorDiscrete's image_time), so the fuser can see age.
    from closerange.systems.perception.self_filter import AddDepthSelfFilter

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    bot = add_bot(plant)
    plant.Finalize()
    camera_config = camera_on_base()
    camera = AddDepthCamera(builder, plant, scene_graph, camera_config)
    filt = AddDepthSelfFilter(
        builder,
        plant,
        scene_graph,
        camera,
        SelfFilterConfig(robot_model_instances=["bot"]),
    )
    builder.ExportInput(filt.GetInputPort("robot_positions"), "q")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("q").FixValue(
        context, plant.GetPositions(plant.GetMyContextFromRoot(context), bot)
    )
    period = 1.0 / camera_config.rate_hz
    simulator.AdvanceTo(1.5 * period)
    rays = filt.GetOutputPort("classified_rays").Eval(
        filt.GetMyContextFromRoot(context)
    )
    assert rays.time == pytest.approx(period)


def run_nan_positions_after_good_frames():
    """A running simulation: good measured positions, then NaN, then good
    again. The NaN frames are a flagged fault with every pixel INVALID (they
    free nothing), never an abort of the process (Drake's SetPositions
    check in the private scene); the good frames before and after classify
    normally. Run in a subprocess by the test below, so that a regression
    fails the test instead of killing the test run."""
    cam = camera_on_base()
    scene = build_scene(
        cam,
        SelfFilterConfig(robot_model_instances=["bot"], padding=0.02),
        hand=False,
    )
    diagram, plant, camera, filt, bot, _ = scene
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q = np.array([0.1, -0.2, 0.3, 0.5, 0.7])
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), bot, q)
    fc = filt.GetMyContextFromRoot(context)
    n = cam.width * cam.height

    def outputs():
        return {
            k: filt.GetOutputPort(k).Eval(fc)
            for k in (
                "fault",
                "counts",
                "classified_rays",
                "obstacle_cloud_S",
                "robot_cloud_S",
                "virtual_depth_image",
                "class_image",
            )
        }

    port = diagram.get_input_port(0)
    port.FixValue(context, q)
    simulator.AdvanceTo(0.05)
    good = outputs()
    assert good["fault"][0] == FILTER_OK
    assert good["counts"][ROBOT] > 100 and good["counts"][OBSTACLE] > 100
    for bad in ([0, 0, np.nan, 0, 0], [np.inf, 0, 0, 0, 0]):
        port.FixValue(context, np.array(bad))
        simulator.AdvanceTo(context.get_time() + 0.05)
        out = outputs()
        assert out["fault"][0] == FILTER_BAD_POSITIONS
        np.testing.assert_array_equal(out["counts"], [n, 0, 0])
        rays = out["classified_rays"]
        assert np.all(rays.classes == INVALID)
        assert np.all(np.isnan(rays.ranges))
        assert out["obstacle_cloud_S"].size() == 0
        assert out["robot_cloud_S"].size() == 0
        assert np.all(out["class_image"].data == INVALID)
        assert np.all(np.isnan(out["virtual_depth_image"].data))
    port.FixValue(context, q)
    simulator.AdvanceTo(context.get_time() + 0.05)
    again = outputs()
    assert again["fault"][0] == FILTER_OK
    np.testing.assert_array_equal(again["counts"], good["counts"])
    print("no abort")


def test_nan_robot_positions_after_good_frames_are_a_fault_not_an_abort():
    import subprocess
    import sys
    from pathlib import Path

    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "from tests.test_self_filter import "
            "run_nan_positions_after_good_frames as f; f()",
        ],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "no abort" in result.stdout


def test_non_finite_camera_pose_is_a_fault():
    cam = camera_on_base()
    scene = build_scene(cam, SelfFilterConfig(robot_model_instances=["bot"]))
    filt = scene[3]
    ctx = filt.CreateDefaultContext()
    filt.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(160, 120))
    filt.GetInputPort("robot_positions").FixValue(ctx, np.zeros(5))
    X = RigidTransform([0.0, 0.0, np.nan])
    filt.GetInputPort("X_PS").FixValue(ctx, X)
    assert filt.GetOutputPort("fault").Eval(ctx)[0] == FILTER_BAD_POSE
    np.testing.assert_array_equal(
        filt.GetOutputPort("counts").Eval(ctx), [160 * 120, 0, 0]
    )


def test_two_simulators_side_by_side_equal_each_alone():
    """Two contexts of one camera + filter diagram (different robot
    configurations, so different cached renders) advanced in turn give what
    each gives alone, and so does a context cloned mid-run."""
    cam = camera_on_base(noise=True)
    scene = build_scene(
        cam, SelfFilterConfig(robot_model_instances=["bot"], padding=0.02)
    )
    diagram, plant, camera, filt, bot, hand = scene

    def setup(q):
        def set_context(context):
            pc = plant.GetMyMutableContextFromRoot(context)
            plant.SetPositions(pc, bot, q)
            plant.SetFreeBodyPose(pc, hand, hand_touching_link2(plant, bot, q))
            diagram.get_input_port(0).FixValue(context, q)

        return set_context

    def read(context):
        fc = filt.GetMyContextFromRoot(context)
        rays = filt.GetOutputPort("classified_rays").Eval(fc)
        virtual = filt.GetOutputPort("virtual_depth_image").Eval(fc)
        return rays.classes.copy(), rays.ranges.copy(), virtual.data.copy()

    alone = run_side_by_side(
        diagram,
        [
            setup(np.array([0.1, -0.2, 0.3, 0.5, 0.7])),
            setup(np.array([-0.2, 0.1, -0.4, 0.9, -0.6])),
        ],
        [0.02, 0.05, 0.09, 0.12],
        read,
    )
    assert not np.array_equal(alone[0][-1][0], alone[1][-1][0])
