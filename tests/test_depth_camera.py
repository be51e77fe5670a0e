"""Depth camera geometry and the Kinect noise model against analytic scenes."""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth16U, ImageDepth32F

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
    KinectNoise,
    kinect_raw_to_depth,
    pixel_ray_directions,
)
from tests.fixtures.side_by_side import run_side_by_side
from tests.reference.kinect_incidence import incidence_cosine


def wall_scene(X_WWall, camera_config, size=(20.0, 20.0, 0.1)):
    """A big thin box ("wall") in front of a world-fixed camera. The wall's
    front face is its local z = -size[2]/2 face."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    body = plant.AddRigidBody("wall")
    plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WWall)
    plant.RegisterVisualGeometry(
        body, RigidTransform(), Box(*size), "wall", [0.5, 0.5, 0.5, 1]
    )
    plant.Finalize()
    camera = AddDepthCamera(builder, plant, scene_graph, camera_config)
    diagram = builder.Build()
    return diagram, plant, camera, body


def eval_port(diagram, port, time=1e-4):
    """Evaluates ``port`` after simulating to ``time`` (the discrete sensor
    samples its first frame at t = 0)."""
    simulator = Simulator(diagram)
    simulator.AdvanceTo(time)
    context = simulator.get_context()
    return port.Eval(port.get_system().GetMyContextFromRoot(context))


def plane_depth(config, n_C, p_C):
    """Analytic z depth per pixel of the plane {x : n·(x − p) = 0} in S."""
    d = pixel_ray_directions(config.camera_info())
    return (n_C @ p_C) / (d @ n_C)


def quiet_config(**kw):
    cfg = DepthCameraConfig(width=64, height=48, **kw)
    cfg.noise.enabled = False
    return cfg


@pytest.mark.parametrize("tilt_z_deg, tilt_x_deg", [(30, 0), (-20, 25)])
def test_tilted_wall_depth_matches_ray_plane_intersection(
    tilt_z_deg, tilt_x_deg
):
    # Camera at the world origin looking along +x world (S: z fwd, x right,
    # y down), wall 2 m ahead tilted by 30 degrees about the vertical.
    cfg = quiet_config()
    X_WC = RigidTransform(
        RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)),
        [0.1, 0.2, 0.3],
    )
    cfg.X_PS = Transform(X_WC)
    # Wall tilted about the vertical (varies depth along image rows) and
    # about the horizontal (along columns): checks both principal points.
    R_WWall = (
        RotationMatrix.MakeZRotation(math.radians(tilt_z_deg))
        @ RotationMatrix.MakeYRotation(np.pi / 2)
        @ RotationMatrix.MakeXRotation(math.radians(tilt_x_deg))
    )
    # Wall local z axis = R_WWall[:,2]; front face at local z = -0.05.
    z_W = R_WWall.matrix()[:, 2]
    p_Wcenter = np.array([2.05, 0.2, 0.3])
    X_WWall = RigidTransform(R_WWall, p_Wcenter)
    diagram, plant, camera, _ = wall_scene(X_WWall, cfg)
    depth = eval_port(diagram, camera.GetOutputPort("depth_image")).data[
        :, :, 0
    ]
    ideal = eval_port(diagram, camera.GetOutputPort("ideal_depth_image")).data[
        :, :, 0
    ]
    p_Wfront = p_Wcenter - 0.05 * z_W
    R_CW = X_WC.rotation().inverse()
    expected = plane_depth(
        cfg, R_CW @ z_W, R_CW @ (p_Wfront - X_WC.translation())
    )
    in_range = (expected >= cfg.min_range) & (expected <= cfg.max_range)
    assert in_range.mean() > 0.9
    np.testing.assert_array_equal(np.isfinite(depth), in_range)
    # Noise off: the only error is the float32 render (≈1e-7 relative); the
    # issue asks ≤ 1 mm. (A half-pixel principal-point error would be 2 mm.)
    np.testing.assert_allclose(ideal, expected, atol=1e-4)
    np.testing.assert_allclose(depth[in_range], expected[in_range], atol=1e-4)


def test_point_cloud_is_backprojected_depth_and_label_is_body_index():
    cfg = quiet_config()
    X_WC = RigidTransform([0, 0, 0])  # S == W: looking along +z
    cfg.X_PS = Transform(X_WC)
    diagram, plant, camera, body = wall_scene(
        RigidTransform([0, 0, 1.55]), cfg
    )
    cloud = eval_port(diagram, camera.GetOutputPort("point_cloud_S"))
    depth = eval_port(diagram, camera.GetOutputPort("depth_image")).data[
        :, :, 0
    ]
    d = pixel_ray_directions(cfg.camera_info()).reshape(-1, 3)
    np.testing.assert_allclose(
        cloud.xyzs().T, d * depth.reshape(-1, 1), atol=1e-6
    )
    np.testing.assert_allclose(depth, 1.5, atol=1e-3)
    labels = eval_port(diagram, camera.GetOutputPort("label_image")).data[
        :, :, 0
    ]
    assert np.all(labels == int(body.index()))


@pytest.mark.parametrize(
    "z_wall, expect_valid",
    [(0.6, False), (1.0, True), (3.9, True), (4.5, False)],
)
def test_valid_range(z_wall, expect_valid):
    cfg = quiet_config()
    diagram, _, camera, _ = wall_scene(
        RigidTransform([0, 0, z_wall + 0.05]), cfg
    )
    depth = eval_port(diagram, camera.GetOutputPort("depth_image")).data
    assert np.all(np.isfinite(depth) == expect_valid)


def test_reference_incidence_cosine_of_analytic_plane():
    cfg = quiet_config()
    info = cfg.camera_info()
    d = pixel_ray_directions(info)
    angle = math.radians(50)
    n = np.array([math.sin(angle), 0.0, -math.cos(angle)])
    z = plane_depth(cfg, n, np.array([0, 0, 2.0]))
    cos = incidence_cosine(z, d)
    expected = np.abs(d @ n) / np.linalg.norm(d, axis=2)
    # Differences of points on a plane span the plane exactly: only rounding.
    np.testing.assert_allclose(cos, expected, atol=1e-9)


def bumpy_depth(cfg, seed):
    """A smooth random surface with depth edges and holes: z in [1, 3] m
    over a sum of random sinusoids, a nearer box, NaN/0/inf pixels."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0 : cfg.height, 0 : cfg.width] / 20.0
    z = 2.0 + sum(
        rng.uniform(0.05, 0.4)
        * np.sin(rng.uniform(0.2, 2) * u + rng.uniform(0.2, 2) * v + ph)
        for ph in rng.uniform(0, 6, 4)
    )
    z[10:20, 30:45] -= 0.7  # a depth edge
    holes = rng.random(z.shape) < 0.03
    z[holes] = rng.choice([np.nan, 0.0, np.inf], holes.sum())
    return z.astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("max_angle", [60.0, 75.0, 85.0])
def test_valid_mask_is_the_reference_incidence_test(seed, max_angle):
    """Incidence dependence on a random surface with edges and holes: the
    kernel keeps exactly the pixels whose reference incidence angle is
    within the limit (and in range)."""
    cfg = quiet_config(min_range=0.5, max_range=4.5)
    cfg.noise.max_incidence_angle_deg = max_angle
    z = bumpy_depth(cfg, seed)
    out = KinectNoise(cfg).noisy_depth(z, 0.0, 0)
    cos = incidence_cosine(z, pixel_ray_directions(cfg.camera_info()))
    expected = cos >= math.cos(math.radians(max_angle))
    assert 0.05 < expected.mean() < 0.99  # the limit bites
    np.testing.assert_array_equal(np.isfinite(out), expected)
    np.testing.assert_array_equal(out[expected], z[expected])


@pytest.mark.parametrize("z_true", [0.9, 1.5, 2.5, 3.5])
def test_noise_mean_and_variance_per_depth_follow_sigma(z_true):
    """Quantisation off: per depth, the error is N(0, σ(z)²) with σ the
    config's formula (mean within 4 standard errors, variance within 4 %
    = 8 standard errors of a 30720-sample variance)."""
    cfg = DepthCameraConfig(width=192, height=160, max_range=4.5)
    cfg.noise.quantization_q = 0.0
    noise = KinectNoise(cfg)
    z = np.full((160, 192), z_true)
    err = noise.noisy_depth(z, 0.0, 11).astype(np.float64) - z_true
    sigma = float(cfg.noise.sigma(z_true))
    n = err.size
    assert abs(err.mean()) < 4 * sigma / math.sqrt(n)
    np.testing.assert_allclose(err.var(), sigma**2, rtol=0.04)
    # Normal tails: 4.55 % beyond 2σ (binomial sd 0.12 %).
    assert abs(np.mean(np.abs(err) > 2 * sigma) - 0.0455) < 0.005


def test_noise_is_seeded_and_independent_of_the_call_history():
    cfg = DepthCameraConfig(width=64, height=48)
    z = np.full((48, 64), 1.8)
    first = KinectNoise(cfg).noisy_depth(z, 2.0, 5)
    other = KinectNoise(cfg)
    other.noisy_depth(z, 0.5, 9)  # another frame and seed in between
    np.testing.assert_array_equal(other.noisy_depth(z, 2.0, 5), first)


def test_grazing_pixels_are_invalid():
    cfg = quiet_config()
    cfg.noise.max_incidence_angle_deg = 70.0
    noise = KinectNoise(cfg)
    d = pixel_ray_directions(cfg.camera_info())
    for angle_deg in (50.0, 80.0):
        a = math.radians(angle_deg)
        n = np.array([math.sin(a), 0.0, -math.cos(a)])
        z = plane_depth(cfg, n, np.array([0, 0, 2.0]))
        out = noise.noisy_depth(z, 0.0, 0)
        inc = np.degrees(np.arccos(np.abs(d @ n) / np.linalg.norm(d, axis=2)))
        in_range = (z >= cfg.min_range) & (z <= cfg.max_range)
        expected_valid = (inc <= 70.0) & in_range
        np.testing.assert_array_equal(np.isfinite(out), expected_valid)


def test_noise_statistics_follow_sigma_and_quantisation():
    cfg = DepthCameraConfig(width=640, height=480)
    noise = KinectNoise(cfg)
    z_true = 1.5
    z = np.full((480, 640), z_true)
    out = noise.noisy_depth(z, 0.0, 7).astype(np.float64)
    err = out - z_true
    sigma = cfg.noise.sigma(z_true)
    step = cfg.noise.quantization_q * z_true**2
    # Independent Gaussian noise followed by a rounding of step Δ: std
    # sqrt(σ² + Δ²/12) (Sheppard). 307200 samples: the std estimate is good
    # to ~0.3 %; 5 % leaves room for the Sheppard approximation (σ ≈ Δ/2).
    np.testing.assert_allclose(
        err.std(), math.sqrt(sigma**2 + step**2 / 12), rtol=0.05
    )
    assert abs(err.mean()) < 0.1 * sigma
    # All values on the disparity grid z = 1/(n q).
    n = 1.0 / (out * cfg.noise.quantization_q)
    np.testing.assert_allclose(n, np.round(n), atol=1e-3)
    # Within 3σ + half a step for all but a Gaussian tail (0.27 %).
    assert np.mean(np.abs(err) <= 3 * sigma + step / 2) > 0.995


def test_noise_is_reproducible_and_varies_per_frame():
    cfg = DepthCameraConfig(width=64, height=48)
    noise = KinectNoise(cfg)
    z = np.full((48, 64), 2.0)
    a = noise.noisy_depth(z, 0.0, 3)
    np.testing.assert_array_equal(a, noise.noisy_depth(z, 0.01, 3))
    assert not np.array_equal(a, noise.noisy_depth(z, 1 / 30.0, 3))
    assert not np.array_equal(a, noise.noisy_depth(z, 0.0, 4))
    # The seed lives in the context: two contexts, two seeds.
    c1, c2 = noise.CreateDefaultContext(), noise.CreateDefaultContext()
    noise.SetSeed(c2, 4)
    image = ImageDepth32F(64, 48)
    image.mutable_data[:] = 2.0
    for c in (c1, c2):
        noise.GetInputPort("depth_image_ideal").FixValue(c, image)
    d1 = noise.GetOutputPort("depth_image").Eval(c1).data[:, :, 0]
    d2 = noise.GetOutputPort("depth_image").Eval(c2).data[:, :, 0]
    np.testing.assert_array_equal(d1, noise.noisy_depth(z, 0.0, 0))
    np.testing.assert_array_equal(d2, noise.noisy_depth(z, 0.0, 4))


def test_bad_image_size_is_an_error():
    cfg = DepthCameraConfig(width=64, height=48)
    noise = KinectNoise(cfg)
    context = noise.CreateDefaultContext()
    noise.GetInputPort("depth_image_ideal").FixValue(
        context, ImageDepth32F(32, 48)
    )
    with pytest.raises(ValueError, match="32x48, expected 64x48"):
        noise.GetOutputPort("depth_image").Eval(context)
    # A 16-bit (mm) image on the float depth port: Drake's port type check
    # refuses it, naming the expected kDepth32F.
    with pytest.raises(TypeError, match="kDepth32F"):
        noise.GetInputPort("depth_image_ideal").FixValue(
            context, ImageDepth16U(64, 48)
        )


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="max_range"):
        load_config(DepthCameraConfig, data="{min_range: 2.0, max_range: 1.0}")
    with pytest.raises(ConfigError, match="fov_x"):
        load_config(DepthCameraConfig, data="{fov_x: 60}")
    with pytest.raises(ConfigError, match="max_incidence_angle_deg"):
        load_config(
            DepthCameraConfig, data="{noise: {max_incidence_angle_deg: 120}}"
        )
    with pytest.raises(ConfigError, match="principal_point_px"):
        load_config(DepthCameraConfig, data="{principal_point_px: [700, 9]}")
    with pytest.raises(ConfigError, match="principal_point_px"):
        load_config(DepthCameraConfig, data="{principal_point_px: [.nan, 9]}")


def test_principal_point_sets_the_pixel_rays():
    """A camera's own principal point moves every pixel's ray: pixel (cx,
    cy) looks straight along +z of S, the pixel 100 px to its right at
    atan(100 / fx)."""
    config = load_config(
        DepthCameraConfig, data="{principal_point_px: [320.0, 240.0]}"
    )
    info = config.camera_info()
    assert (info.center_x(), info.center_y()) == (320.0, 240.0)
    default = DepthCameraConfig().camera_info()
    assert (default.center_x(), default.center_y()) == (319.5, 239.5)
    assert info.focal_x() == default.focal_x()
    d_S = pixel_ray_directions(info)
    np.testing.assert_array_equal(d_S[240, 320], [0.0, 0.0, 1.0])
    angle = np.arctan2(d_S[240, 420, 0], d_S[240, 420, 2])
    assert angle == pytest.approx(np.arctan(100 / info.focal_x()))


def test_kinect_raw_zero_is_invalid():
    z = kinect_raw_to_depth(np.array([[0, 1500]], np.uint16))
    assert np.isnan(z[0, 0]) and z[0, 1] == pytest.approx(1.5)


def test_bad_config_is_refused_by_the_constructors():
    bad = DepthCameraConfig(width=64, height=48, clipping_near=2.0)
    with pytest.raises(ConfigError, match="clipping_near = 2.0"):
        KinectNoise(bad)
    bad = DepthCameraConfig(width=64, height=48)
    bad.noise.sigma_a = -0.1
    with pytest.raises(ConfigError, match="sigma_a = -0.1"):
        KinectNoise(bad)
    with pytest.raises(ConfigError, match="width = 2"):
        wall_scene(RigidTransform([0, 0, 2]), DepthCameraConfig(width=2))


def moving_camera_scene(config):
    """A camera on a frame offset from a body that slides along x and turns
    about z (two joints), looking at a wall; returns (diagram, plant,
    camera, mount frame)."""
    from pydrake.multibody.tree import (
        FixedOffsetFrame,
        PrismaticJoint,
        RevoluteJoint,
        SpatialInertia,
        UnitInertia,
    )

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    slider = plant.AddRigidBody("slider", inertia)
    body = plant.AddRigidBody("body", inertia)
    plant.AddJoint(
        PrismaticJoint(
            "x", plant.world_frame(), slider.body_frame(), [1, 0, 0]
        )
    )
    plant.AddJoint(
        RevoluteJoint("yaw", slider.body_frame(), body.body_frame(), [0, 0, 1])
    )
    mount = plant.AddFrame(
        FixedOffsetFrame(
            "mount",
            body.body_frame(),
            RigidTransform(
                RotationMatrix.MakeXRotation(-1.2), [0.3, -0.1, 0.8]
            ),
        )
    )
    wall = plant.AddRigidBody("wall", inertia)
    plant.WeldFrames(
        plant.world_frame(), wall.body_frame(), RigidTransform([0, 3.0, 1.0])
    )
    plant.RegisterVisualGeometry(
        wall, RigidTransform(), Box(10, 0.1, 4), "wall", [0.5, 0.5, 0.5, 1]
    )
    plant.Finalize()
    config.parent_frame = "DefaultModelInstance::mount"
    camera = AddDepthCamera(builder, plant, scene_graph, config)
    return builder.Build(), plant, camera, mount


def test_sensor_pose_output_is_the_camera_frame_on_a_moving_mount():
    # X_WS is the camera frame S = mount · X_PS in the world (not the pose
    # of the body the mount is on), against the plant's kinematics.
    cfg = quiet_config()
    X_PS = RigidTransform(RotationMatrix.MakeYRotation(0.2), [0, 0, 0.03])
    cfg.X_PS = Transform(X_PS)
    diagram, plant, camera, mount = moving_camera_scene(cfg)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, [0.4, 0.7])
    X_WS = camera.GetOutputPort("X_WS").Eval(
        camera.GetMyContextFromRoot(context)
    )
    X_ref = plant.CalcRelativeTransform(pc, plant.world_frame(), mount) @ X_PS
    np.testing.assert_allclose(
        X_WS.GetAsMatrix4(), X_ref.GetAsMatrix4(), atol=1e-12
    )
    # The held image's capture time: the last frame at or before now.
    simulator.AdvanceTo(0.05)
    t = camera.GetOutputPort("capture_time").Eval(
        camera.GetMyContextFromRoot(context)
    )
    assert t[0] == pytest.approx(1 / 30.0)


def test_two_simulators_side_by_side_equal_each_alone():
    """Two contexts of one camera diagram with different noise seeds (a
    context parameter) and mount motions, advanced in turn, give the frames
    each gives alone; so does a context cloned mid-run."""
    cfg = DepthCameraConfig(width=64, height=48)
    diagram, plant, camera, _ = moving_camera_scene(cfg)
    noise = camera.GetSubsystemByName(f"kinect_noise_{cfg.name}")

    def setup(seed, q):
        def set_context(context):
            noise.SetSeed(noise.GetMyMutableContextFromRoot(context), seed)
            plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q)

        return set_context

    def read(context):
        cc = camera.GetMyContextFromRoot(context)
        return camera.GetOutputPort("depth_image").Eval(cc).data.copy()

    alone = run_side_by_side(
        diagram,
        [setup(3, [0.0, 0.2]), setup(11, [0.3, -0.4])],
        [0.01, 0.04, 0.07, 0.1],
        read,
    )
    # Seeds and frames differ (the noise really is per context and frame).
    assert not np.array_equal(alone[0][-1], alone[1][-1])
    assert not np.array_equal(alone[0][0], alone[0][-1])
