"""A small arm, a clutter box and a rendered depth camera for the calibration
tests (no project models needed). The camera is rendered by Drake's
RenderEngineVtk: an independent ground truth for the registration."""

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import CameraInfo, RgbdSensor

ARM_SDF = """<?xml version="1.0"?>
<sdf version="1.9"><model name="test_arm">
  <link name="base"><visual name="v"><pose>0 0 0.05 0 0 0</pose><geometry><box><size>0.3 0.3 0.1</size></box></geometry></visual>
    <collision name="c"><pose>0 0 0.05 0 0 0</pose><geometry><box><size>0.3 0.3 0.1</size></box></geometry></collision></link>
  <link name="link1"><pose>0 0 0.1 0 0 0</pose><inertial><mass>1</mass></inertial>
    <visual name="v"><pose>0 0 0.15 0 0 0</pose><geometry><cylinder><radius>0.06</radius><length>0.3</length></cylinder></geometry></visual>
    <collision name="c"><pose>0 0 0.15 0 0 0</pose><geometry><cylinder><radius>0.06</radius><length>0.3</length></cylinder></geometry></collision></link>
  <link name="link2"><pose>0 0 0.4 0 0 0</pose><inertial><mass>1</mass></inertial>
    <visual name="v"><pose>0 0 0.175 0 0 0</pose><geometry><box><size>0.08 0.1 0.35</size></box></geometry></visual>
    <collision name="c"><pose>0 0 0.175 0 0 0</pose><geometry><box><size>0.08 0.1 0.35</size></box></geometry></collision></link>
  <link name="link3"><pose>0 0 0.75 0 0 0</pose><inertial><mass>1</mass></inertial>
    <visual name="v"><pose>0 0 0.12 0 0 0</pose><geometry><cylinder><radius>0.045</radius><length>0.24</length></cylinder></geometry></visual>
    <collision name="c"><pose>0 0 0.12 0 0 0</pose><geometry><cylinder><radius>0.045</radius><length>0.24</length></cylinder></geometry></collision>
    <visual name="h"><pose>0.04 0 0.26 0 0 0</pose><geometry><box><size>0.12 0.05 0.04</size></box></geometry></visual>
    <collision name="h"><pose>0.04 0 0.26 0 0 0</pose><geometry><box><size>0.12 0.05 0.04</size></box></geometry></collision></link>
  <joint name="j1" type="revolute"><parent>base</parent><child>link1</child><axis><xyz>0 0 1</xyz><limit><lower>-3</lower><upper>3</upper></limit></axis></joint>
  <joint name="j2" type="revolute"><parent>link1</parent><child>link2</child><axis><xyz>0 1 0</xyz><limit><lower>-2</lower><upper>2</upper></limit></axis></joint>
  <joint name="j3" type="revolute"><parent>link2</parent><child>link3</child><axis><xyz>0 1 0</xyz><limit><lower>-2</lower><upper>2</upper></limit></axis></joint>
</model></sdf>"""

CLUTTER_SDF = """<?xml version="1.0"?>
<sdf version="1.9"><model name="clutter">
  <link name="box"><visual name="v"><geometry><box><size>0.25 0.25 0.4</size></box></geometry></visual></link>
</model></sdf>"""

# Arm poses used by the tests: varied so the links present faces in several
# directions (they break the cylinders' symmetry).
ARM_POSES = np.array(
    [
        [0.0, 0.3, 0.6],
        [0.9, -0.4, 1.0],
        [-0.8, 0.6, -0.7],
        [1.8, 0.2, 1.2],
        [-1.6, -0.5, 0.4],
        [2.6, 0.8, -1.0],
    ]
)


# Camera C in the base B: 1.3 m in front, 0.9 m up, looking at the arm.
def true_X_BC():
    p_BS = np.array([1.3, -0.35, 0.95])
    target = np.array([0.0, 0.0, 0.55])
    z = target - p_BS
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p_BS)


class RenderedArmScene:
    """The test arm (welded base = B = world), a clutter box and a 160x120
    depth camera at ``X_BS`` (defaults to true_X_BC())."""

    def __init__(
        self,
        X_BS=None,
        width=160,
        height=120,
        fov_y=np.pi / 3,
        with_clutter=True,
    ):
        self.X_BS = X_BS if X_BS is not None else true_X_BC()
        builder = DiagramBuilder()
        self.scene_graph = builder.AddSystem(SceneGraph())
        self.plant = MultibodyPlant(0.0)
        self.plant.RegisterAsSourceForSceneGraph(self.scene_graph)
        parser = Parser(self.plant)
        self.arm = parser.AddModelsFromString(ARM_SDF, "sdf")[0]
        self.plant.WeldFrames(
            self.plant.world_frame(), self.plant.GetFrameByName("base")
        )
        if with_clutter:
            clutter = parser.AddModelsFromString(CLUTTER_SDF, "sdf")[0]
            # Right beside the arm, inside the crop margin of its base.
            self.plant.WeldFrames(
                self.plant.world_frame(),
                self.plant.GetFrameByName("box", clutter),
                RigidTransform([0.12, -0.42, 0.2]),
            )
        self.plant.Finalize()
        self.scene_graph.AddRenderer(
            "vtk", MakeRenderEngineVtk(RenderEngineVtkParams())
        )
        self.positions = builder.AddSystem(
            ConstantVectorSource(np.zeros(self.plant.num_positions()))
        )
        to_pose = builder.AddSystem(
            MultibodyPositionToGeometryPose(self.plant)
        )
        builder.Connect(
            self.positions.get_output_port(), to_pose.get_input_port()
        )
        builder.Connect(
            to_pose.get_output_port(),
            self.scene_graph.get_source_pose_port(self.plant.get_source_id()),
        )
        self.camera_info = CameraInfo(width, height, fov_y)
        core = RenderCameraCore(
            "vtk", self.camera_info, ClippingRange(0.1, 8.0), RigidTransform()
        )
        self.camera = builder.AddSystem(
            RgbdSensor(
                self.plant.GetBodyFrameIdOrThrow(
                    self.plant.world_body().index()
                ),
                self.X_BS,
                DepthRenderCamera(core, DepthRange(0.2, 6.0)),
            )
        )
        builder.Connect(
            self.scene_graph.get_query_output_port(),
            self.camera.query_object_input_port(),
        )
        self.builder_outputs = None
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()

    def depth_image(self, q):
        self.positions.get_mutable_source_value(
            self.positions.GetMyContextFromRoot(self.context)
        ).SetFromVector(q)
        image = self.camera.depth_image_32F_output_port().Eval(
            self.camera.GetMyContextFromRoot(self.context)
        )
        return np.array(image.data[:, :, 0], float)

    def cloud_S(self, q, rng=None, sigma_at_1m=0.0015, outlier_fraction=0.0):
        """Points [m] in S from the rendered depth; axial Gaussian noise
        sigma = sigma_at_1m * z^2 (Kinect-like), plus uniformly scattered
        outliers (a fraction of the valid points) in the view frustum."""
        return depth_to_cloud_C(
            self.depth_image(q),
            self.camera_info,
            rng,
            sigma_at_1m,
            outlier_fraction,
        )

    def plant_positions(self, q_arm):
        return np.asarray(q_arm, float)


def depth_to_cloud_C(
    depth, camera_info, rng=None, sigma_at_1m=0.0, outlier_fraction=0.0
):
    # Drake's renderer puts pixel (u, v)'s centre at (u + 0.5, v + 0.5) in
    # the CameraInfo convention (checked against ComputeSignedDistanceToPoint:
    # residuals < 0.2 mm instead of +-6 mm at 160x120).
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]] + 0.5
    z = depth.copy()
    valid = np.isfinite(z) & (z > 0)
    z, u, v = z[valid], u[valid], v[valid]
    if rng is not None and sigma_at_1m > 0:
        z = z + rng.normal(size=z.shape) * sigma_at_1m * z**2
    x = (u - camera_info.center_x()) * z / camera_info.focal_x()
    y = (v - camera_info.center_y()) * z / camera_info.focal_y()
    points = np.column_stack([x, y, z])
    if rng is not None and outlier_fraction > 0:
        n = int(outlier_fraction * len(points))
        zo = rng.uniform(0.5, 2.5, n)
        uo = rng.uniform(0, depth.shape[1], n)
        vo = rng.uniform(0, depth.shape[0], n)
        points = np.vstack(
            [
                points,
                np.column_stack(
                    [
                        (uo - camera_info.center_x())
                        * zo
                        / camera_info.focal_x(),
                        (vo - camera_info.center_y())
                        * zo
                        / camera_info.focal_y(),
                        zo,
                    ]
                ),
            ]
        )
    return points


def perturb(X, translation, angle, rng):
    """X composed with a random error of exactly the given translation [m]
    and rotation angle [rad] (random directions)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    from pydrake.common.eigen_geometry import AngleAxis

    R_err = RotationMatrix(AngleAxis(angle, axis))
    return RigidTransform(
        R_err @ X.rotation(), X.translation() + translation * direction
    )


def half_pixel_camera_info(camera_info):
    """A CameraInfo for Drake's DepthImageToPointCloud whose back-projection
    uses the renderer's pixel centres (u + 0.5, v + 0.5): shifts the principal
    point by half a pixel."""
    return CameraInfo(
        camera_info.width(),
        camera_info.height(),
        camera_info.focal_x(),
        camera_info.focal_y(),
        camera_info.center_x() - 0.5,
        camera_info.center_y() - 0.5,
    )


def build_stepping_diagram(
    builder,
    arm_poses,
    dwell,
    config,
    X_BS_initial,
    X_BS_true,
    width=160,
    height=120,
):
    """Test arm + clutter stepping through ``arm_poses`` (held ``dwell`` s
    each) -> SceneGraph -> RgbdSensor at X_BS_true -> DepthImageToPointCloud
    -> ArmCameraCalibrator. Returns (diagram, calibrator)."""
    from pydrake.perception import DepthImageToPointCloud
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from closerange.systems.calibration.arm_calibration import (
        ArmCameraCalibrator,
    )

    scene_graph = builder.AddSystem(SceneGraph())
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    parser.AddModelsFromString(ARM_SDF, "sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    clutter = parser.AddModelsFromString(CLUTTER_SDF, "sdf")[0]
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("box", clutter),
        RigidTransform([0.12, -0.42, 0.2]),
    )
    plant.Finalize()
    scene_graph.AddRenderer(
        "vtk", MakeRenderEngineVtk(RenderEngineVtkParams())
    )
    times = np.arange(len(arm_poses) + 1) * dwell
    samples = np.vstack([arm_poses, arm_poses[-1:]]).T
    trajectory = PiecewisePolynomial.ZeroOrderHold(times, samples)
    source = builder.AddSystem(TrajectorySource(trajectory))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    builder.Connect(source.get_output_port(), to_pose.get_input_port())
    builder.Connect(
        to_pose.get_output_port(),
        scene_graph.get_source_pose_port(plant.get_source_id()),
    )
    camera_info = CameraInfo(width, height, np.pi / 3)
    core = RenderCameraCore(
        "vtk", camera_info, ClippingRange(0.1, 8.0), RigidTransform()
    )
    camera = builder.AddSystem(
        RgbdSensor(
            plant.GetBodyFrameIdOrThrow(plant.world_body().index()),
            X_BS_true,
            DepthRenderCamera(core, DepthRange(0.2, 6.0)),
        )
    )
    builder.Connect(
        scene_graph.get_query_output_port(), camera.query_object_input_port()
    )
    to_cloud = builder.AddSystem(
        DepthImageToPointCloud(half_pixel_camera_info(camera_info))
    )
    builder.Connect(
        camera.depth_image_32F_output_port(), to_cloud.depth_image_input_port()
    )
    calibrator = builder.AddSystem(
        ArmCameraCalibrator(
            plant,
            scene_graph.model_inspector(),
            config,
            X_BS_initial,
            camera_name="test_camera",
        )
    )
    builder.Connect(
        to_cloud.point_cloud_output_port(),
        calibrator.GetInputPort("point_cloud_S"),
    )
    builder.Connect(
        source.get_output_port(), calibrator.GetInputPort("plant_positions")
    )
    return builder.Build(), calibrator
