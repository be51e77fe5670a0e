"""Coverage of the close range C(t) by a set of sensor mounts.

The objective of the placement search (issue 21): for the robot posed at q
in its scene, the share of the close-range leaves observed by at least one
and by at least two sensors. It is evaluated with the monitor's own
per-sensor code (:class:`~closerange.systems.mapping.obstacle_octree.
SensorFrameSets`: V_i, O_i, R_i and the invalid-ray leaves, Amanatides–Woo
walks in numba) on rays rendered from the scene with the sensor models'
resolution, field of view and valid range (RenderEngineVtk, as the
monitor's cameras and lasers render them), so robot self-occlusion is
included.

A leaf is observed by sensor i when a ray of i crosses it within the valid
range and no ray of i hides it: the leaf holding a hit or lying behind it
on its ray, or crossed by a ray with no valid return (which frees nothing
in the monitor). ``obstacle_shadow`` says whether space behind an obstacle
counts as observed: ``unobserved`` (default: a placement should not rely on
seeing through props or people) or ``observed`` (the monitor's ``coverage``
output, which counts occluded leaves as observed, hiding only the robot's
shadow and invalid rays). Hits below ``floor_z + floor_clearance`` of the
octree config are the floor and hide nothing.

Rays are classified by the label image (robot bodies → robot), the ideal
self-filter (the monitor self-filters cameras and lasers), when the class
matters (``obstacle_shadow: observed``); otherwise every valid ray is an
obstacle: a robot hit hides what is behind it either way, and a laser's
robot hit then marks its column (the octree's laser rule), which hides
at least as much.
"""

import dataclasses

import numpy as np
from pydrake.geometry import ColorRenderCamera
from pydrake.math import RigidTransform

from closerange.systems.common.config import (
    ConfigError,
    choice,
    validate_config,
)
from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping.obstacle_octree import (
    LeafGrid,
    ObstacleOctreeConfig,
    SensorFrameSets,
    close_range_mask,
)
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
    ClassifiedRays,
)
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    KinectNoise,
    pixel_ray_directions,
    resolve_frame,
)
from closerange.systems.perception.laser_scanner import (
    LaserScannerConfig,
    PlanarScanRenderer,
    apply_valid_range,
)


@dataclasses.dataclass
class CoverageConfig:
    """Configuration of :class:`CoverageEvaluator`.

    obstacle_shadow: ``unobserved`` (leaves behind an obstacle hit are not
      observed) or ``observed`` (the monitor's ``coverage`` definition).
    camera_model: ``kinect`` (default: the deterministic part of the
      cameras' KinectNoise model, as the monitor's cameras apply it: pixels
      beyond the grazing incidence angle or without a surface normal are
      invalid; no random noise) or ``ideal`` (every rendered pixel in the
      valid range is valid).
    octree: the leaves (box in B, leaf size, floor, tiling) the coverage is
      counted on; its ``sensors`` list is ignored (the mounts are given to
      :meth:`CoverageEvaluator.observed_sets`).
    """

    obstacle_shadow: str = choice("unobserved", "observed")
    camera_model: str = choice("kinect", "ideal")
    octree: ObstacleOctreeConfig = dataclasses.field(
        default_factory=ObstacleOctreeConfig
    )

    def validate(self):
        validate_config(self.octree)


class CoverageEvaluator:
    """Per-sensor observed leaves and the coverage of C(t).

    ``plant``/``scene_graph``: a finalized plant registered with a scene
    graph that has each sensor's renderer; ``robot_instances``: the robot's
    model instances (their bodies' labels are the robot class);
    ``robot_base_frame``: scoped name of the frame B the leaves live in.
    Holds only what the config fixes (no context): one evaluator serves any
    number of contexts.
    """

    def __init__(
        self,
        plant,
        scene_graph,
        robot_instances,
        robot_base_frame,
        config: CoverageConfig,
    ):
        validate_config(config)
        self._plant = plant
        self._scene_graph = scene_graph
        self._config = config
        self._base = resolve_frame(plant, robot_base_frame)
        self.grid = LeafGrid(
            config.octree.box_min_B,
            config.octree.box_max_B,
            config.octree.leaf_size,
        )
        self._sets = {
            kind: SensorFrameSets(self.grid, kind, config.octree)
            for kind in ("camera", "laser")
        }
        labels = set()
        for instance in robot_instances:
            labels.update(int(b) for b in plant.GetBodyIndices(instance))
        self._robot_labels = np.array(sorted(labels), np.int64)
        hidden = vr.FLAG_ROBOT | vr.FLAG_INVALID
        if config.obstacle_shadow == "unobserved":
            hidden |= vr.FLAG_OCCLUDED | vr.FLAG_POINT
        self._hidden = np.uint8(hidden)

    def X_WB(self, plant_context):
        return self._base.CalcPoseInWorld(plant_context)

    def close_range_leaves(self, close_range, plant_context):
        """C(t) on the leaves ((n_leaves,) bool) from a ReachabilityGrid (or
        anything :func:`close_range_mask` takes)."""
        mask, _ = close_range_mask(
            close_range, self.grid, self.X_WB(plant_context)
        )
        return mask

    def _mount(self, plant_context, sensor):
        """(parent geometry frame id, X_BodyS, X_WS) of a sensor config."""
        frame = resolve_frame(self._plant, sensor.parent_frame)
        X_PS = sensor.X_PS.GetDeterministicValue()
        body = frame.body()
        X_BodyS = frame.GetFixedPoseInBodyFrame() @ X_PS
        frame_id = self._plant.GetBodyFrameIdIfExists(body.index())
        if frame_id is None:
            raise ConfigError(
                f"{sensor.name}: parent_frame {sensor.parent_frame!r} is on "
                f"a body without geometry frame"
            )
        X_WS = frame.CalcPoseInWorld(plant_context) @ X_PS
        return frame_id, X_BodyS, X_WS

    def camera_rays(self, query_object, plant_context, camera):
        """(ClassifiedRays, X_WS) of a DepthCameraConfig at the scene's
        current poses (ideal depth: no noise)."""
        frame_id, X_BodyS, X_WS = self._mount(plant_context, camera)
        depth_camera = camera.depth_render_camera()
        z = query_object.RenderDepthImage(
            depth_camera, frame_id, X_BodyS
        ).data[:, :, 0]
        if self._config.camera_model == "kinect":
            # The monitor's own sensor model, its random part switched off.
            model = dataclasses.replace(
                camera,
                noise=dataclasses.replace(camera.noise, enabled=False),
            )
            z = KinectNoise(model).noisy_depth(z, 0.0, 0)
        z = np.asarray(z, float).reshape(-1)
        d = pixel_ray_directions(camera.camera_info()).reshape(-1, 3)
        norms = np.linalg.norm(d, axis=1)
        valid = (
            np.isfinite(z) & (z >= camera.min_range) & (z <= camera.max_range)
        )
        classes = np.where(valid, OBSTACLE, INVALID).astype(np.uint8)
        if self._config.obstacle_shadow == "observed":
            label = query_object.RenderLabelImage(
                ColorRenderCamera(depth_camera.core(), False),
                frame_id,
                X_BodyS,
            ).data[:, :, 0]
            robot = np.isin(label.reshape(-1), self._robot_labels)
            classes[valid & robot] = ROBOT
        rays = ClassifiedRays(
            d / norms[:, None],
            np.where(valid, z * norms, np.nan),
            classes,
            camera.min_range,
            camera.max_range,
            0.0,
            camera.name,
            (camera.height, camera.width),
        )
        return rays, X_WS

    def laser_rays(self, query_object, plant_context, laser):
        """(ClassifiedRays, X_WS) of a LaserScannerConfig (true ranges)."""
        frame_id, X_BodyS, X_WS = self._mount(plant_context, laser)
        renderer = PlanarScanRenderer(laser)  # cheap: a few cameras
        ranges = apply_valid_range(
            renderer.render_ranges(query_object, frame_id, X_BodyS), laser
        )
        valid = np.isfinite(ranges)
        classes = np.where(valid, OBSTACLE, INVALID).astype(np.uint8)
        if self._config.obstacle_shadow == "observed":
            label = renderer.render_labels(query_object, frame_id, X_BodyS)
            classes[valid & np.isin(label, self._robot_labels)] = ROBOT
        rays = ClassifiedRays(
            laser.beam_directions_S(),
            ranges,
            classes,
            laser.min_range,
            laser.max_range,
            0.0,
            laser.name,
            (1, len(ranges)),
        )
        return rays, X_WS

    def sensor_observed(self, rays, X_BS, kind):
        """(n_leaves,) bool: the leaves one sensor frame observes."""
        sets = self._sets[kind]
        flags = sets.measurements(rays, X_BS, sets.view(rays, X_BS))
        return ((flags & vr.FLAG_VIEW) != 0) & ((flags & self._hidden) == 0)

    def observed_sets(self, query_object, plant_context, sensors):
        """(n_sensors, n_leaves) bool: the leaves each sensor
        (DepthCameraConfig or LaserScannerConfig) observes at the scene's
        current poses."""
        X_BW = self.X_WB(plant_context).inverse()
        out = np.zeros((len(sensors), self.grid.n_leaves), bool)
        for i, sensor in enumerate(sensors):
            validate_config(sensor)
            if isinstance(sensor, DepthCameraConfig):
                rays, X_WS = self.camera_rays(
                    query_object, plant_context, sensor
                )
                kind = "camera"
            elif isinstance(sensor, LaserScannerConfig):
                rays, X_WS = self.laser_rays(
                    query_object, plant_context, sensor
                )
                kind = "laser"
            else:
                raise ConfigError(
                    f"sensor {sensor!r}: expected a DepthCameraConfig or a "
                    f"LaserScannerConfig"
                )
            out[i] = self.sensor_observed(
                rays, RigidTransform(X_BW @ X_WS), kind
            )
        return out


def coverage_shares(observed, C):
    """(share of C observed by >= 1 sensor, by >= 2 sensors) from
    (n_sensors, n_leaves) bool sets and the (n_leaves,) bool close range;
    (1, 1) for an empty C, as the monitor's ``coverage`` output."""
    n_c = int(np.count_nonzero(C))
    if n_c == 0:
        return 1.0, 1.0
    count = observed[:, C].sum(axis=0)
    return (
        float(np.count_nonzero(count >= 1)) / n_c,
        float(np.count_nonzero(count >= 2)) / n_c,
    )
