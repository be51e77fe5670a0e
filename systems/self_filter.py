"""The robot self-filter ("Realtime URDF Filter", seed §3.2).

"The Realtime URDF Filter renders a virtual depth image based on the known
robot model and the current robot state. Comparing the real depth image
retrieved from the sensor with the virtual depth image allows for classifying
all pixels into robot or other objects."

:class:`DepthSelfFilter` is a Diagram: a private robot-only scene
(:class:`systems.robot_only_scene.RobotOnlyScene`, primitives inflated by
``padding``) posed from the *measured* robot positions, rendered with the
camera's own intrinsics and pose, and a classifier. With padding p > 0 the
filter renders twice: the padded robot (depth z_p) and the true robot (z_u);
with p = 0 once (z_p = z_u). Per pixel, with measured depth z_m and tolerance
τ = tolerance + tolerance_quadratic·z_p²:

* z_m invalid (NaN, 0, ±inf)                          → INVALID;
* no (padded) robot on the pixel                       → OBSTACLE;
* z_m < z_p − τ (something in front of the padded robot) → OBSTACLE;
* |z_m − z_u| ≤ τ (on the true robot surface)          → ROBOT;
* z_m ≤ z_p + 2p + τ (inside the padding shell: a robot
  the measured state lags behind, a calibration error)  → ROBOT;
* otherwise (seen *through* the robot, further than the
  shell and not on another robot part)                  → OBSTACLE, unless
  ``behind_robot_is_robot`` (the original Realtime URDF Filter's rule: all
  of z_m ≥ z_p − τ is robot). Fail towards caution: what is seen behind the
  robot's shell is not known to be robot.

:class:`ScanSelfFilter` is the beam-wise variant for a planar laser scanner
(same rules on ranges along each beam).
"""

import dataclasses
import math

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import (BasicVector, Diagram, DiagramBuilder,
                                       LeafSystem, ValueProducer)
from pydrake.systems.sensors import ImageDepth32F, ImageGrey8U

from systems.classified_rays import (INVALID, OBSTACLE, ROBOT,
                                     ClassifiedRays)
from systems.config import ConfigError, require, require_non_negative
from systems.depth_camera import (DepthCameraConfig, check_depth_image,
                                  pixel_ray_directions, resolve_frame)
from systems.robot_only_scene import RobotOnlyScene


@dataclasses.dataclass
class SelfFilterConfig:
    """Which model instances are the robot and how pixels are classified."""
    # Model instance names of the robot, e.g. ["omnirob_lwr"]; the robot
    # positions input is their positions concatenated in this order.
    robot_model_instances: list[str] = dataclasses.field(default_factory=list)
    padding: float = 0.02            # [m] inflation of every robot primitive
    tolerance: float = 0.03          # [m] depth band around the virtual depth
    tolerance_quadratic: float = 0.006  # [1/m] τ(z) = tolerance + this·z²
    behind_robot_is_robot: bool = False
    renderer_name: str = "closerange_self_filter_vtk"

    def validate(self):
        require(isinstance(self.robot_model_instances, list)
                and len(self.robot_model_instances) > 0
                and all(isinstance(n, str) and n
                        for n in self.robot_model_instances), self,
                "robot_model_instances",
                "must name at least one model instance")
        require_non_negative(self, "padding", "tolerance",
                             "tolerance_quadratic")
        require(self.padding <= 0.5, self, "padding", "must be <= 0.5 m")


def check_pose(X, who):
    """Raises ValueError unless X is a RigidTransform with a proper rotation
    (orthonormal to 1e-6, det +1) and a finite translation."""
    if not isinstance(X, RigidTransform):
        raise ValueError(f"{who}: got {type(X).__name__}, expected "
                         f"RigidTransform")
    R = X.rotation().matrix()
    p = X.translation()
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
        raise ValueError(f"{who}: pose has non-finite entries: {X}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"{who}: rotation is not a proper rotation "
                         f"(R^T R != I or det < 0): {R.tolist()}")


@njit(cache=True)
def _classify_depths(z_m, z_p, z_u, padding, tol0, tolq, behind_is_robot):
    """Per element: 0 invalid, 1 robot, 2 obstacle (see module doc)."""
    flat_m = z_m.ravel()
    flat_p = z_p.ravel()
    flat_u = z_u.ravel()
    n = flat_m.size
    out = np.empty(n, dtype=np.uint8)
    for k in range(n):
        zm = flat_m[k]
        if not (zm > 0.0 and zm < np.inf):
            out[k] = 0
            continue
        zp = flat_p[k]
        if not (zp > 0.0 and zp < np.inf):
            out[k] = 2
            continue
        tol = tol0 + tolq * zp * zp
        zu = flat_u[k]
        if zm < zp - tol:
            out[k] = 2
        elif behind_is_robot or abs(zm - zu) <= tol or \
                zm <= zp + 2.0 * padding + tol:
            out[k] = 1
        else:
            out[k] = 2
    return out


def classify_depths(z_measured, z_padded, config: SelfFilterConfig,
                    z_unpadded=None):
    """(N,) uint8 classes from measured depth and the virtual depths of the
    padded and the true (unpadded) robot; ``z_unpadded`` None means the same
    as ``z_padded`` (padding 0)."""
    z_p = np.ascontiguousarray(z_padded, dtype=np.float32).ravel()
    z_u = z_p if z_unpadded is None else np.ascontiguousarray(
        z_unpadded, dtype=np.float32).ravel()
    return _classify_depths(
        np.ascontiguousarray(z_measured, dtype=np.float32).ravel(), z_p, z_u,
        config.padding, config.tolerance, config.tolerance_quadratic,
        config.behind_robot_is_robot)


def _make_cloud(points):
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs))
    if len(points):
        cloud.mutable_xyzs()[:] = points.T
    return cloud


@dataclasses.dataclass
class _Classified:
    classes: np.ndarray     # (N,) uint8
    ranges: np.ndarray      # (N,) float64, NaN where invalid


class _DepthClassifier(LeafSystem):
    """The classifier inside :class:`DepthSelfFilter` (see there)."""

    def __init__(self, camera_config, config, parent_frame_ids, X_PbP,
                 X_PC_default):
        """``parent_frame_ids``: the camera parent's FrameId in the padded
        and, if padding > 0, the unpadded private scene."""
        super().__init__()
        self._camera_config = camera_config
        self._config = config
        self._parent_frame_ids = parent_frame_ids
        self._X_PbP = X_PbP
        self._X_PC_default = X_PC_default
        cam = camera_config
        # The same intrinsics and render convention as the camera; near clip
        # small so robot parts close to the lens are still rendered.
        self._render_camera = dataclasses.replace(
            cam, clipping_near=min(0.01, cam.clipping_near),
            renderer_name=config.renderer_name).depth_render_camera()
        d = pixel_ray_directions(cam.camera_info()).reshape(-1, 3)
        self._d_scaled = d                       # z = 1 rays
        norms = np.linalg.norm(d, axis=1)
        self._d_norm = norms
        self._directions = d / norms[:, None]
        self._directions.flags.writeable = False
        w, h = cam.width, cam.height
        self._query_ports = [self.DeclareAbstractInputPort(
            name, AbstractValue.Make(QueryObject())) for name in
            ("query_object_padded", "query_object_unpadded")[
                :len(parent_frame_ids)]]
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(w, h)))
        self._pose_port = self.DeclareAbstractInputPort(
            "X_PC", AbstractValue.Make(RigidTransform()))
        self._virtual_caches = [self.DeclareCacheEntry(
            f"virtual depth {k}", ValueProducer(
                allocate=lambda: AbstractValue.Make(ImageDepth32F(w, h)),
                calc=lambda context, value, k=k: self._CalcVirtual(
                    context, value, k)),
            prerequisites_of_calc={
                self.input_port_ticket(port.get_index()),
                self.input_port_ticket(self._pose_port.get_index())})
            for k, port in enumerate(self._query_ports)]
        self._virtual_cache = self._virtual_caches[0]
        self._class_cache = self.DeclareCacheEntry(
            "classification", ValueProducer(
                allocate=lambda: AbstractValue.Make(_Classified(
                    np.zeros(0, np.uint8), np.zeros(0))),
                calc=self._CalcClassified),
            prerequisites_of_calc={self.all_input_ports_ticket()})
        tickets = {self._class_cache.ticket()}
        self.DeclareAbstractOutputPort(
            "class_image", lambda: AbstractValue.Make(ImageGrey8U(w, h)),
            self.CalcClassImage, prerequisites_of_calc=tickets)
        self.DeclareAbstractOutputPort(
            "obstacle_cloud_S", lambda: AbstractValue.Make(PointCloud(0)),
            self.CalcObstacleCloud, prerequisites_of_calc=tickets)
        self.DeclareAbstractOutputPort(
            "robot_cloud_S", lambda: AbstractValue.Make(PointCloud(0)),
            self.CalcRobotCloud, prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort("counts", 3, self.CalcCounts,
                                     prerequisites_of_calc=tickets)
        self.DeclareAbstractOutputPort(
            "classified_rays", lambda: AbstractValue.Make(ClassifiedRays(
                np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.uint8),
                cam.min_range, cam.max_range, 0.0, cam.name,
                (cam.height, cam.width))),
            self.CalcClassifiedRays,
            prerequisites_of_calc={self._class_cache.ticket(),
                                   self.time_ticket()})
        self.DeclareAbstractOutputPort(
            "virtual_depth_image",
            lambda: AbstractValue.Make(ImageDepth32F(w, h)),
            self.CalcVirtualDepthImage,
            prerequisites_of_calc={self._virtual_cache.ticket()})

    def _X_PbC(self, context):
        """The render pose: X_PbP · X_PC, X_PC from the input if connected."""
        X_PC = self._X_PC_default
        if self._pose_port.HasValue(context):
            X_PC = self._pose_port.Eval(context)
            check_pose(X_PC, f"DepthSelfFilter({self._camera_config.name!r})"
                             f".X_PC")
        return self._X_PbP @ X_PC

    def _CalcVirtual(self, context, abstract_value, k):
        query = self._query_ports[k].Eval(context)
        image = query.RenderDepthImage(self._render_camera,
                                       self._parent_frame_ids[k],
                                       self._X_PbC(context))
        abstract_value.set_value(image)

    def _CalcClassified(self, context, abstract_value):
        cam = self._camera_config
        measured = self._depth_port.Eval(context)
        check_depth_image(measured, cam.width, cam.height,
                          f"DepthSelfFilter({cam.name!r}).depth_image")
        z_p = self._virtual_caches[0].Eval(context).data
        z_u = self._virtual_caches[-1].Eval(context).data
        z_m = measured.data.reshape(-1)
        classes = classify_depths(z_m, z_p, self._config, z_unpadded=z_u)
        ranges = z_m.astype(np.float64) * self._d_norm
        ranges[classes == INVALID] = np.nan
        abstract_value.set_value(_Classified(classes, ranges))

    def _points(self, context, ray_class):
        c = self._class_cache.Eval(context)
        mask = c.classes == ray_class
        z = self._depth_port.Eval(context).data.reshape(-1)[mask]
        return self._d_scaled[mask] * z[:, None].astype(np.float64)

    def CalcClassImage(self, context, output):
        c = self._class_cache.Eval(context)
        image = output.get_mutable_value()
        image.mutable_data[:, :, 0] = c.classes.reshape(
            self._camera_config.height, self._camera_config.width)

    def CalcObstacleCloud(self, context, output):
        output.set_value(_make_cloud(self._points(context, OBSTACLE)))

    def CalcRobotCloud(self, context, output):
        output.set_value(_make_cloud(self._points(context, ROBOT)))

    def CalcCounts(self, context, output):
        c = self._class_cache.Eval(context)
        output.SetFromVector(np.bincount(c.classes, minlength=3)[:3]
                             .astype(float))

    def CalcClassifiedRays(self, context, output):
        c = self._class_cache.Eval(context)
        cam = self._camera_config
        output.set_value(ClassifiedRays(
            directions_S=self._directions, ranges=c.ranges.copy(),
            classes=c.classes.copy(), min_range=cam.min_range,
            max_range=cam.max_range, time=context.get_time(),
            sensor_name=cam.name, image_shape=(cam.height, cam.width)))

    def CalcVirtualDepthImage(self, context, output):
        output.set_value(self._virtual_cache.Eval(context))


class DepthSelfFilter(Diagram):
    """Classifies each pixel of a depth image as robot, obstacle or invalid.

    .. pydrake_system::

        name: DepthSelfFilter
        input_ports:
        - depth_image
        - robot_positions
        - X_PC (optional)
        output_ports:
        - obstacle_cloud_S
        - robot_cloud_S
        - class_image
        - counts
        - classified_rays
        - virtual_depth_image

    * ``depth_image``: ImageDepth32F [m], measured z depth in the camera
      frame S (= Drake's camera frame C), NaN/0/inf where invalid; size must
      match the camera config (ValueError otherwise).
    * ``robot_positions``: the *measured* robot positions [m, rad]: each robot
      model instance's positions (``plant.GetPositions(context, instance)``)
      concatenated in ``config.robot_model_instances`` order.
    * ``X_PC``: RigidTransform, the camera's pose in its parent frame P
      (``camera_config.parent_frame``), e.g. from a calibration. Unconnected:
      the camera config's X_PC. Not a proper rigid transform → ValueError.
    * ``obstacle_cloud_S`` / ``robot_cloud_S``: PointCloud [m] in S of the
      pixels classified OBSTACLE / ROBOT (compact: only those points).
    * ``class_image``: ImageGrey8U, per pixel 0 invalid, 1 robot, 2 obstacle
      (``systems.classified_rays`` constants).
    * ``counts``: BasicVector(3), number of pixels [invalid, robot, obstacle].
    * ``classified_rays``: :class:`ClassifiedRays`, all pixels in row-major
      order, ranges = Euclidean distance along the ray [m] (not z depth).
    * ``virtual_depth_image``: ImageDepth32F [m], the robot-only render of
      the padded robot (+inf where no robot).
    """

    def __init__(self, plant, scene_graph, camera_config: DepthCameraConfig,
                 config: SelfFilterConfig):
        super().__init__()
        camera_config.validate()
        config.validate()
        self.camera_config = camera_config
        self.config = config
        # The padded robot, and the true robot when padding > 0.
        paddings = [config.padding] + ([0.0] if config.padding > 0 else [])
        self.robot_scenes = [RobotOnlyScene(
            plant, scene_graph, config.robot_model_instances, p,
            config.renderer_name) for p in paddings]
        self.robot_scene = self.robot_scenes[0]
        # The camera's parent frame P in a private scene is Pb (the copied
        # robot body's frame, or the world for a world-fixed mount);
        # X_PbC = X_PbP X_PC.
        frame = resolve_frame(plant, camera_config.parent_frame)
        X_PC = camera_config.X_PC.GetDeterministicValue()
        mounts = [scene.camera_mount(frame, X_PC)
                  for scene in self.robot_scenes]
        X_PbC = mounts[0][1]
        builder = DiagramBuilder()
        classifier = builder.AddSystem(_DepthClassifier(
            camera_config, config, [m[0] for m in mounts],
            X_PbP=X_PbC @ X_PC.inverse(), X_PC_default=X_PC))
        classifier.set_name(f"self_filter_classifier_{camera_config.name}")
        builder.ExportInput(classifier.GetInputPort("depth_image"),
                            "depth_image")
        for k, (scene, port_name) in enumerate(zip(
                self.robot_scenes, ("query_object_padded",
                                    "query_object_unpadded"))):
            scene.AddTo(builder, f"{camera_config.name}_{k}")
            builder.Connect(scene.query_output,
                            classifier.GetInputPort(port_name))
            if k == 0:
                builder.ExportInput(scene.positions_input, "robot_positions")
            else:
                builder.ConnectInput("robot_positions", scene.positions_input)
        builder.ExportInput(classifier.GetInputPort("X_PC"), "X_PC")
        for name in ("obstacle_cloud_S", "robot_cloud_S", "class_image",
                     "counts", "classified_rays", "virtual_depth_image"):
            builder.ExportOutput(classifier.GetOutputPort(name), name)
        builder.BuildInto(self)
        self.set_name(f"self_filter_{camera_config.name}")


def AddDepthSelfFilter(builder, plant, scene_graph, camera,
                       config: SelfFilterConfig):
    """Adds a :class:`DepthSelfFilter` for a :class:`DepthCamera` (from
    ``AddDepthCamera``) and connects its depth image. The caller connects
    ``robot_positions`` (the measured joint positions)."""
    filt = builder.AddSystem(DepthSelfFilter(plant, scene_graph,
                                             camera.config, config))
    builder.Connect(camera.depth_image_port, filt.GetInputPort("depth_image"))
    return filt
