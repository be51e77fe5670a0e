"""The robot self-filter ("Realtime URDF Filter", seed §3.2).

"The Realtime URDF Filter renders a virtual depth image based on the known
robot model and the current robot state. Comparing the real depth image
retrieved from the sensor with the virtual depth image allows for classifying
all pixels into robot or other objects."

:class:`DepthSelfFilter` is a Diagram: a private robot-only scene
(:class:`closerange.systems.perception._robot_only_scene.RobotOnlyScene`,
primitives inflated by ``padding``) posed from the *measured* robot
positions, seen with the camera's own intrinsics and pose, and a classifier.
With padding p > 0 the virtual depth z_p of the padded robot is made of two
parts: the robot bodies welded to the camera's body (a mobile base and its
masts; for a world-fixed camera, those welded to the world) look the same in
every frame, so VTK renders them once per camera pose (curved primitives as
coarse polyhedra containing them, ``render_facet_tolerance``) and the image
is cached; the moving bodies' padded primitives are ray-cast exactly into a
copy of it every frame
(:func:`closerange.systems.common.primitive_raycast.cast_depth_image`). The
true robot's depth z_u is needed only on the pixels seen through the padded
shell: those rays are cast against the true primitives. With p = 0 VTK
renders the exact robot every frame (z_p = z_u). Mesh geometry (Mesh,
Convex: docs/robot_geometry.md): a padded mesh is the few-plane polytope
bounding its hull grown by the padding, drawn face by face
(``cast_polytopes_depth_image``); the true mesh is its triangles, tested
on the pixels seen through the shell
(:func:`closerange.systems.common.mesh_raycast.meshes_on_surface_image`).
Per pixel, with measured depth z_m and the depth tolerance τ(z) =
tolerance + tolerance_quadratic·z² (the sensor's noise at depth z; τ =
τ(z_p) against the padded shell, τ(z_m) against the true surface, whose
depth the measurement itself estimates):

* z_m invalid (NaN, 0, ±inf)                          → INVALID;
* no (padded) robot on the pixel                       → OBSTACLE;
* z_m < z_p − τ (something in front of the padded robot) → OBSTACLE;
* |z_m − z_u| ≤ τ(z_m) (on the true robot surface; ray
  cast: within τ(z_m) of any true primitive's surface on
  the ray)                                              → ROBOT;
* z_m ≤ z_p + 2p + τ (inside the padding shell: a robot
  the measured state lags behind, a calibration error)  → ROBOT;
* otherwise (seen *through* the robot, further than the
  shell and not on another robot part)                  → OBSTACLE, unless
  ``behind_robot_is_robot`` (the original Realtime URDF Filter's rule: all
  of z_m ≥ z_p − τ is robot). Fail towards caution: what is seen behind the
  robot's shell is not known to be robot.

:class:`ScanSelfFilter` is the beam-wise variant for a planar laser scanner
(the same rules on ranges along each beam; the padded and the true robot
both rendered as one-row depth images, the true robot only for a scan with
some beam seen behind the padded shell: the only beams its ranges decide).

Faults: measured robot positions or a sensor pose that are not finite make
the frame unclassifiable: every ray INVALID (it frees nothing in the
octree), empty clouds, and the ``fault`` output says why. The private scene
is never posed from such values.
"""

import dataclasses
from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import (
    Diagram,
    DiagramBuilder,
    LeafSystem,
    ValueProducer,
)
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import ImageDepth32F, ImageGrey8U

from closerange.systems.common.config import (
    require,
    require_non_negative,
    validate_config,
)
from closerange.systems.common.mesh_geometry import is_mesh_shape
from closerange.systems.common.mesh_raycast import (
    TriangleMeshes,
    meshes_on_surface_image,
)
from closerange.systems.common.primitive_raycast import (
    box_depth_bounds,
    cast_depth_image,
    cast_polytopes_depth_image,
    cover_spheres,
    front_planes,
    half_extents,
    on_any_surface_image,
    primitive_parameters,
    ray_slope_bounds,
)
from closerange.systems.perception._robot_only_scene import (
    RobotOnlyScene,
    inflate_shape,
)
from closerange.systems.perception._robot_raycast import (
    PosedMeshes,
    padded_mesh_set,
    pose_meshes,
    true_mesh_set,
)
from closerange.systems.perception.classified_rays import (
    ClassifiedRays,
)
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
    check_depth_image,
    pixel_ray_directions,
    resolve_frame,
)
from closerange.systems.perception.fault_injection import (
    SensorFaultInjector,
)
from closerange.systems.perception.laser_scanner import (
    AddLaserScanner,
    LaserScannerConfig,
    PlanarScanRenderer,
)

# [m] Growth of the unpadded primitives for ray casting (see _cast_geometry):
# far below τ and VTK's own 50-facet tessellation error (0.002 r).
CAST_GROWTH = 1e-4

# ``fault`` output codes.
FILTER_OK = 0
FILTER_BAD_POSITIONS = 1  # measured robot positions not finite
FILTER_BAD_POSE = 2  # the X_PS input not finite


@dataclasses.dataclass
class SelfFilterConfig:
    """Which model instances are the robot and how pixels are classified."""

    # Model instance names of the robot, e.g. ["omnirob_lwr"]; the robot
    # positions input is their positions concatenated in this order.
    robot_model_instances: list[str] = dataclasses.field(default_factory=list)
    # [m] <= 0.5: inflation of every robot geometry (a Mesh or Convex: the
    # polytope bounding its hull grown by it, see docs/robot_geometry.md).
    padding: float = 0.02
    # Depth band τ(z) = tolerance + tolerance_quadratic·z² [m] around the
    # virtual depth. The defaults bound the Kinect model's 3σ(z) + half a
    # quantisation step (0.0036 + 0.0057 (z − 0.4)² + 0.0014 z²) at every z
    # in the valid range, with 6 mm to spare at 1 m.
    tolerance: float = 0.01  # [m]
    tolerance_quadratic: float = 0.0072  # [1/m]
    behind_robot_is_robot: bool = False
    # [m] in [0, 0.02]. With padding > 0, the VTK render of the robot bodies
    # rigid with the sensor (and the laser filter's padded render) draws the
    # curved padded primitives (spheres, capsules, cylinders, ellipsoids) as
    # coarse polyhedra that contain them and lie at most this far outside
    # them (RobotOnlyScene / render_polytope): ≈ 3x cheaper renders on a
    # CPU renderer; the padding grows by at most this much. 0: Drake's
    # primitives as VTK tessellates them. The unpadded robot (and padding
    # 0, the exact-robot mode) is never coarsened. A padded Mesh or Convex
    # is the few-plane polytope that stands at most this far beyond its
    # padded hull (RobotOnlyScene / inflate_shape; 2 mm where this is 0).
    render_facet_tolerance: float = 0.002
    renderer_name: str = "closerange_self_filter_vtk"

    def validate(self):
        require(
            isinstance(self.robot_model_instances, list)
            and len(self.robot_model_instances) > 0
            and all(
                isinstance(n, str) and n for n in self.robot_model_instances
            ),
            self,
            "robot_model_instances",
            "must name at least one model instance",
        )
        require_non_negative(
            self,
            "padding",
            "tolerance",
            "tolerance_quadratic",
            "render_facet_tolerance",
        )
        require(
            self.render_facet_tolerance <= 0.02,
            self,
            "render_facet_tolerance",
            "must be <= 0.02 m",
        )
        require(self.padding <= 0.5, self, "padding", "must be <= 0.5 m")
        require(
            isinstance(self.renderer_name, str) and self.renderer_name,
            self,
            "renderer_name",
            "must be a non-empty string",
        )


def pose_is_finite(X, who):
    """True if X is a finite RigidTransform, False if it has non-finite
    entries (a fault, not an error: see FILTER_BAD_POSE). Raises ValueError
    naming ``who`` for anything else: not a RigidTransform, or a rotation
    that is not proper (orthonormal to 1e-6, det +1)."""
    if not isinstance(X, RigidTransform):
        raise ValueError(
            f"{who}: got {type(X).__name__}, expected RigidTransform"
        )
    R = X.rotation().matrix()
    p = X.translation()
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
        return False
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(
            f"{who}: rotation is not a proper rotation "
            f"(R^T R != I or det < 0): {R.tolist()}"
        )
    return True


# ---------------------------------------------------------------------------
# Kernels (numba). Their arguments: measured and virtual depths, and
# NamedTuples for the rest.

_BEHIND = 3  # seen through the padded shell: robot iff on a true surface


class FilterRules(NamedTuple):
    """The classification rules of a :class:`SelfFilterConfig`."""

    padding: float  # [m]
    tolerance: float  # [m]
    tolerance_quadratic: float  # [1/m]
    behind_robot_is_robot: bool

    @classmethod
    def of(cls, config):
        return cls(
            float(config.padding),
            float(config.tolerance),
            float(config.tolerance_quadratic),
            bool(config.behind_robot_is_robot),
        )


class PosedPrimitives(NamedTuple):
    """Primitives posed in the camera frame S, for ray casting: kinds and
    parameters (``primitive_raycast.primitive_parameters``), X_GS, the
    depth range [near, far] of the render, the ray-slope bounds, z depth
    range and front plane of each primitive, and its cover balls in S
    (rows start[g]:start[g + 1])."""

    kinds: np.ndarray  # (n,) int64
    params: np.ndarray  # (n, 3)
    R_GS: np.ndarray  # (n, 3, 3)
    p_GS: np.ndarray  # (n, 3) [m]
    near: float  # [m]
    far: float  # [m]
    slopes: np.ndarray  # (n, 4)
    depths: np.ndarray  # (n, 2) [m] z min, z max (box_depth_bounds)
    planes: np.ndarray  # (n, 4) front planes [n, h] (front_planes)
    balls_S: np.ndarray  # (n_balls, 4) [m] centre, radius
    ball_start: np.ndarray  # (n + 1,) int64


class PixelRays(NamedTuple):
    """Pixel (u, v) of a row-major H × W image casts the ray
    (ray_x[u], ray_y[v], 1) in S (z depth 1)."""

    ray_x: np.ndarray  # (W,)
    ray_y: np.ndarray  # (H,)


# No true meshes: an empty set for _filter_cast (one compiled signature).
_NO_MESHES = (
    TriangleMeshes(
        node_lo=np.zeros((0, 3)),
        node_hi=np.zeros((0, 3)),
        node_left=np.zeros(0, np.int64),
        node_right=np.zeros(0, np.int64),
        node_first=np.zeros(0, np.int64),
        node_count=np.zeros(0, np.int64),
        node_start=np.zeros(1, np.int64),
        triangles=np.zeros((0, 9)),
        tri_start=np.zeros(1, np.int64),
    ),
    PosedMeshes(
        np.zeros((0, 3, 3)),
        np.zeros((0, 3)),
        np.zeros((0, 4)),
        np.zeros((0, 4)),
    ),
)


@njit(cache=True, inline="always")
def _band(z, rules):
    """τ(z) = tolerance + tolerance_quadratic·z² [m] (the sensor's noise)."""
    return rules.tolerance + rules.tolerance_quadratic * z * z


@njit(cache=True, inline="always")
def _shell_class(zm, zp, rules):
    """One pixel against the padded robot (module doc): 0 invalid, 1 robot,
    2 obstacle, or _BEHIND: further than the shell, robot iff z_m is within
    τ(z_m) of a true robot surface on its ray."""
    if not (zm > 0.0 and zm < np.inf):
        return 0
    if not (zp > 0.0 and zp < np.inf):
        return 2
    tol = _band(zp, rules)
    if zm < zp - tol:
        return 2
    if rules.behind_robot_is_robot or zm <= zp + 2.0 * rules.padding + tol:
        return 1
    return _BEHIND


@njit(cache=True)
def _classify_depths(z_m, z_p, z_u, rules):
    """Per element: 0 invalid, 1 robot, 2 obstacle (see module doc)."""
    flat_m = z_m.ravel()
    flat_p = z_p.ravel()
    flat_u = z_u.ravel()
    n = flat_m.size
    out = np.empty(n, dtype=np.uint8)
    for k in range(n):
        zm = flat_m[k]
        c = _shell_class(zm, flat_p[k], rules)
        if c == _BEHIND:
            c = 1 if abs(zm - flat_u[k]) <= _band(zm, rules) else 2
        out[k] = c
    return out


def classify_depths(
    z_measured, z_padded, config: SelfFilterConfig, z_unpadded=None
):
    """(N,) uint8 classes from measured depth and the virtual depths of the
    padded and the true (unpadded) robot; ``z_unpadded`` None means the same
    as ``z_padded`` (padding 0). The rules on plain arrays."""
    z_m = np.ascontiguousarray(z_measured, dtype=np.float64).ravel()
    z_p = np.ascontiguousarray(z_padded, dtype=np.float64).ravel()
    z_u = (
        z_p
        if z_unpadded is None
        else np.ascontiguousarray(z_unpadded, dtype=np.float64).ravel()
    )
    return _classify_depths(z_m, z_p, z_u, FilterRules.of(config))


@njit(cache=True)
def _any_behind(z_m, z_p, rules):
    """Some element is seen behind the padded shell (its class depends on
    the true robot's depth)."""
    for k in range(z_m.size):
        if _shell_class(z_m[k], z_p[k], rules) == _BEHIND:
            return True
    return False


@njit(cache=True)
def _clouds(classes, flat_m, d, n_robot, n_obstacle):
    """The robot and obstacle points in S as (3, n) float32 arrays
    (transposed views of C-ordered (n, 3) arrays: the memory layout of
    PointCloud's 3 × n xyzs)."""
    robot = np.empty((n_robot, 3), dtype=np.float32)
    obstacle = np.empty((n_obstacle, 3), dtype=np.float32)
    i_r = 0
    i_o = 0
    for k in range(classes.size):
        c = classes[k]
        if c == 0:
            continue
        z = flat_m[k]
        if c == 1:
            for a in range(3):
                robot[i_r, a] = z * d[k, a]
            i_r += 1
        else:
            for a in range(3):
                obstacle[i_o, a] = z * d[k, a]
            i_o += 1
    return robot.T, obstacle.T


@njit(cache=True)
def _filter_rendered(z_m, z_p, z_u, d_norm, rules):
    """Classes (the rules of _classify_depths) against rendered virtual
    depths, ranges along the rays d (z_m · |d|, NaN where invalid) and the
    robot and obstacle counts (their points z_m · d: :func:`_clouds`). A
    camera: z depths and rays with z = 1; a laser: ranges and unit beams
    (|d| = 1)."""
    classes = _classify_depths(z_m, z_p, z_u, rules)
    flat_m = z_m.ravel()
    n = classes.size
    ranges = np.empty(n)
    n_robot = 0
    n_obstacle = 0
    for k in range(n):
        c = classes[k]
        if c == 0:
            ranges[k] = np.nan
        else:
            ranges[k] = flat_m[k] * d_norm[k]
            if c == 1:
                n_robot += 1
            else:
                n_obstacle += 1
    return classes, ranges, n_robot, n_obstacle


@njit(cache=True)
def _filter_pass(z_m, z_p, pixels, rules):
    """First pass of :func:`_filter_cast`: classes and ranges of every
    pixel not behind the padded shell, the (ascending) list of those behind
    it and the counts so far. The ray norms are formed on the fly from the
    pixel rays."""
    ray_x, ray_y = pixels.ray_x, pixels.ray_y
    H = ray_y.size
    W = ray_x.size
    n = z_m.size
    classes = np.empty(n, dtype=np.uint8)
    ranges = np.empty(n)
    behind = np.empty(n, dtype=np.int64)  # pixels behind the shell
    m = 0
    n_robot = 0
    n_obstacle = 0
    for v in range(H):
        yy = ray_y[v] * ray_y[v]
        for u in range(W):
            k = v * W + u
            zm = z_m[k]
            c = _shell_class(zm, z_p[k], rules)
            classes[k] = c
            if c == 0:
                ranges[k] = np.nan
                continue
            x = ray_x[u]
            ranges[k] = zm * np.sqrt(x * x + yy + 1.0)
            if c == 1:
                n_robot += 1
            elif c == 2:
                n_obstacle += 1
            else:
                behind[m] = k
                m += 1
    return classes, ranges, behind[:m], n_robot, n_obstacle


@njit(cache=True)
def _pixel_clouds(classes, z_m, pixels, n_robot, n_obstacle):
    """:func:`_clouds` with the pixel rays formed on the fly."""
    ray_x, ray_y = pixels.ray_x, pixels.ray_y
    H = ray_y.size
    W = ray_x.size
    robot = np.empty((n_robot, 3), dtype=np.float32)
    obstacle = np.empty((n_obstacle, 3), dtype=np.float32)
    i_r = 0
    i_o = 0
    for v in range(H):
        y = ray_y[v]
        for u in range(W):
            k = v * W + u
            c = classes[k]
            if c == 0:
                continue
            z = z_m[k]
            if c == 1:
                robot[i_r, 0] = z * ray_x[u]
                robot[i_r, 1] = z * y
                robot[i_r, 2] = z * 1.0
                i_r += 1
            else:
                obstacle[i_o, 0] = z * ray_x[u]
                obstacle[i_o, 1] = z * y
                obstacle[i_o, 2] = z * 1.0
                i_o += 1
    return robot.T, obstacle.T


@njit(cache=True)
def _filter_cast(z_m, z_p, pixels, rules, true_robot, meshes, meshes_pose):
    """Classes, ranges and robot / obstacle counts of a depth image
    against the padded virtual depth z_p, the true robot (``true_robot``:
    PosedPrimitives; ``meshes``: its TriangleMeshes, posed by
    ``meshes_pose``: PosedMeshes)
    ray-cast on just the pixels whose class depends on it (z_m behind the
    padded shell): robot iff z_m is within τ(z_m) of the surface of *any*
    true primitive or mesh along the ray (the render's rule |z_m − z_u| <=
    τ with z_u the first surface, a superset: a grazing front primitive
    that the sensor's renderer tessellates a little smaller, or that lags,
    does not hide the robot surface the sensor sees behind it). The pixel
    rays are formed on the fly (≈ 10 MB less memory traffic per 640 × 480
    frame than reading (N, 3) arrays, which counts when the caches are
    cold, as between a monitor cycle's systems). The clouds are made only
    if read (:func:`_pixel_clouds`)."""
    classes, ranges, behind, n_robot, n_obstacle = _filter_pass(
        z_m, z_p, pixels, rules
    )
    m = behind.size
    z = np.empty(m)
    tol_b = np.empty(m)
    for j in range(m):
        k = behind[j]
        z[j] = z_m[k]
        tol_b[j] = _band(z_m[k], rules)  # the noise at z_m
    t = true_robot
    on_robot = on_any_surface_image(
        behind,
        pixels.ray_x,
        pixels.ray_y,
        z,
        tol_b,
        t.kinds,
        t.params,
        t.R_GS,
        t.p_GS,
        t.near,
        t.far,
        t.slopes,
        t.depths,
        t.balls_S,
        t.ball_start,
    )
    if meshes.node_start.size > 1:
        # The meshes on the pixels no primitive claimed.
        rest = np.flatnonzero(~on_robot)
        on_mesh = meshes_on_surface_image(
            behind[rest],
            pixels.ray_x,
            pixels.ray_y,
            z[rest],
            tol_b[rest],
            meshes,
            meshes_pose.R_GS,
            meshes_pose.p_GS,
            t.near,
            t.far,
            meshes_pose.slopes,
            meshes_pose.balls_S,
        )
        for i in range(rest.size):
            if on_mesh[i]:
                on_robot[rest[i]] = True
    for j in range(m):
        if on_robot[j]:
            classes[behind[j]] = 1
            n_robot += 1
        else:
            classes[behind[j]] = 2
            n_obstacle += 1
    return classes, ranges, n_robot, n_obstacle


# ---------------------------------------------------------------------------
# Helpers of the classifier systems.


def _read_only(array):
    array.setflags(write=False)
    return array


class _Classified(NamedTuple):
    """One classified frame, shared read-only by the outputs (its points:
    the clouds cache entry, made only when a cloud output is read)."""

    classes: np.ndarray  # (N,) uint8
    ranges: np.ndarray  # (N,) float64 [m], NaN where invalid
    n_robot: int  # rays classed ROBOT
    n_obstacle: int  # rays classed OBSTACLE
    fault: int  # FILTER_OK / FILTER_BAD_POSITIONS / FILTER_BAD_POSE

    @classmethod
    def of(cls, classes, ranges, n_robot, n_obstacle, fault=FILTER_OK):
        for a in (classes, ranges):
            _read_only(a)
        return cls(classes, ranges, int(n_robot), int(n_obstacle), fault)

    @classmethod
    def unclassifiable(cls, n, fault):
        """A frame that cannot be classified: every ray INVALID (it frees
        nothing), no points."""
        return cls.of(np.zeros(n, np.uint8), np.full(n, np.nan), 0, 0, fault)


_NO_POINTS = np.zeros((3, 0), np.float32)


def _make_cloud_S(xyz):
    """PointCloud from a (3, n) float32 array."""
    cloud = PointCloud(xyz.shape[1], Fields(BaseField.kXYZs))
    if xyz.shape[1]:
        cloud.mutable_xyzs()[:] = xyz
    return cloud


def _fill_cloud_S(output, xyz):
    """Writes a (3, n) float32 array into the output's PointCloud in place
    (no new cloud per frame: resize, then one copy)."""
    cloud = output.get_mutable_value()
    if cloud.fields() != Fields(BaseField.kXYZs):
        output.set_value(_make_cloud_S(xyz))
        return
    cloud.resize(xyz.shape[1])
    if xyz.shape[1]:
        cloud.mutable_xyzs()[:] = xyz


def _cover_balls(geometry):
    """(balls in G (n_balls, 4), start (n + 1,)) of ray-cast geometry
    (kinds, params, ...): primitive g's cover balls (cover_spheres) are
    rows start[g]:start[g + 1]."""
    balls = [cover_spheres(k, p) for k, p in zip(geometry[0], geometry[1])]
    return (
        np.vstack(balls) if balls else np.zeros((0, 4)),
        np.cumsum([0] + [len(b) for b in balls]).astype(np.int64),
    )


def _balls_in_sensor(balls, R_GS, p_GS):
    """(balls in S, start): centres p_S = R_SG (p_G − p_GS)."""
    balls_G, start = balls
    owner = np.repeat(np.arange(len(start) - 1), np.diff(start))
    balls_S = balls_G.copy()
    balls_S[:, :3] = np.einsum(
        "gji,gj->gi", R_GS[owner], balls_G[:, :3] - p_GS[owner]
    )
    return balls_S, start


class _RayModel(NamedTuple):
    """What a sensor's ClassifiedRays carry besides the classes."""

    directions_S: np.ndarray  # (N, 3) unit, read-only
    min_range: float
    max_range: float
    sensor_name: str
    image_shape: tuple
    period: float  # [s] the sensor's frame period


class _RobotClassifier(LeafSystem):
    """The classifier inside :class:`DepthSelfFilter` and
    :class:`ScanSelfFilter`: what a depth image and a scan share. Input
    ports: the private robot scenes' query objects, ``robot_positions``,
    the measurement, ``X_PS``, ``capture_time``, ``sequence``; one cached
    classification
    per input change (the subclass's ``_Classify``); output ports
    ``obstacle_cloud_S``, ``robot_cloud_S``, ``counts``,
    ``classified_rays`` and ``fault``. Non-finite positions or pose make
    the frame unclassifiable before anything else is evaluated (the private
    scene is never posed from them)."""

    def __init__(
        self,
        who,
        rays,
        measurement,
        parent_frame_ids,
        X_PbP,
        X_PS_default,
        num_robot_positions,
    ):
        """``who``: the name in messages; ``rays``: a _RayModel;
        ``measurement``: (port name, AbstractValue model or vector size);
        ``parent_frame_ids``: the sensor parent's FrameId in each private
        scene (padded first); the render pose is X_PbP · X_PS."""
        super().__init__()
        self._who = who
        self._rays = rays
        self._parent_frame_ids = parent_frame_ids
        self._X_PbP = X_PbP
        self._X_PS_default = X_PS_default
        self._query_ports = [
            self.DeclareAbstractInputPort(
                name, AbstractValue.Make(QueryObject())
            )
            for name in ("query_object_padded", "query_object_unpadded")[
                : len(parent_frame_ids)
            ]
        ]
        self._positions_port = self.DeclareVectorInputPort(
            "robot_positions", num_robot_positions
        )
        name, model = measurement
        self._measurement_port = (
            self.DeclareVectorInputPort(name, model)
            if isinstance(model, int)
            else self.DeclareAbstractInputPort(name, model)
        )
        self._pose_port = self.DeclareAbstractInputPort(
            "X_PS", AbstractValue.Make(RigidTransform())
        )
        self._capture_time_port = self.DeclareVectorInputPort(
            "capture_time", 1
        )
        self._sequence_port = self.DeclareVectorInputPort("sequence", 1)
        n = len(rays.directions_S)
        self._class_cache = self.DeclareCacheEntry(
            "classification",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    _Classified.unclassifiable(n, FILTER_OK)
                ),
                calc=self._CalcClassified,
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        tickets = {self._class_cache.ticket()}
        # (robot, obstacle) points in S as (3, n) float32: only for the
        # cloud outputs (the fuser reads classified_rays).
        self._cloud_cache = self.DeclareCacheEntry(
            "clouds",
            ValueProducer(
                allocate=lambda: AbstractValue.Make((_NO_POINTS, _NO_POINTS)),
                calc=lambda c, v: v.set_value(self._clouds_of(c)),
            ),
            prerequisites_of_calc=tickets,
        )
        for name, k in (("obstacle_cloud_S", 1), ("robot_cloud_S", 0)):
            self.DeclareAbstractOutputPort(
                name,
                lambda: AbstractValue.Make(PointCloud(0)),
                lambda c, o, k=k: _fill_cloud_S(
                    o, self._cloud_cache.Eval(c)[k]
                ),
                prerequisites_of_calc={self._cloud_cache.ticket()},
            )
        self.DeclareVectorOutputPort(
            "counts", 3, self.CalcCounts, prerequisites_of_calc=tickets
        )
        self.DeclareAbstractOutputPort(
            "classified_rays",
            lambda: AbstractValue.Make(
                ClassifiedRays(
                    rays.directions_S,
                    np.full(n, np.nan),
                    np.zeros(n, np.uint8),
                    rays.min_range,
                    rays.max_range,
                    -np.inf,  # no frame yet
                    rays.sensor_name,
                    rays.image_shape,
                    period=rays.period,
                )
            ),
            self.CalcClassifiedRays,
            prerequisites_of_calc={
                self._class_cache.ticket(),
                self.time_ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "fault",
            1,
            lambda c, o: o.SetAtIndex(0, self._classified(c).fault),
            prerequisites_of_calc=tickets,
        )

    def _render_prerequisites(self, k):
        """What a virtual render from private scene k depends on."""
        return {
            self.input_port_ticket(self._query_ports[k].get_index()),
            self.input_port_ticket(self._positions_port.get_index()),
            self.input_port_ticket(self._pose_port.get_index()),
        }

    def _fault(self, context):
        """FILTER_OK, or why this frame cannot be classified."""
        q = self._positions_port.Eval(context)
        if not np.all(np.isfinite(q)):
            return FILTER_BAD_POSITIONS
        if self._pose_port.HasValue(context) and not pose_is_finite(
            self._pose_port.Eval(context), f"{self._who}.X_PS"
        ):
            return FILTER_BAD_POSE
        return FILTER_OK

    def _X_PbS(self, context):
        """The render pose X_PbP · X_PS, X_PS from the input if connected
        (checked finite by _fault)."""
        X_PS = self._X_PS_default
        if self._pose_port.HasValue(context):
            X_PS = self._pose_port.Eval(context)
        return self._X_PbP @ X_PS

    def _CalcClassified(self, context, abstract_value):
        fault = self._fault(context)
        if fault != FILTER_OK:
            abstract_value.set_value(
                _Classified.unclassifiable(len(self._rays.directions_S), fault)
            )
            return
        abstract_value.set_value(self._Classify(context))

    def _classified(self, context):
        return self._class_cache.Eval(context)

    def _clouds_of(self, context):
        """(robot, obstacle) points z · d in S of the classified frame."""
        c = self._classified(context)
        if c.fault != FILTER_OK:
            return _NO_POINTS, _NO_POINTS
        return self._points_S(context, c)

    def CalcCounts(self, context, output):
        # The clouds hold exactly the robot and obstacle rays.
        c = self._classified(context)
        n_robot, n_obstacle = c.n_robot, c.n_obstacle
        output.SetFromVector(
            [c.classes.size - n_robot - n_obstacle, n_robot, n_obstacle]
        )

    def CalcClassifiedRays(self, context, output):
        c = self._classified(context)
        r = self._rays
        time = (
            float(self._capture_time_port.Eval(context)[0])
            if self._capture_time_port.HasValue(context)
            else context.get_time()
        )
        if self._sequence_port.HasValue(context):
            sequence = self._sequence_port.Eval(context)[0]
        else:  # a periodic sensor: the index of its capture instant
            sequence = time / r.period
        sequence = int(round(sequence)) if np.isfinite(sequence) else -1
        output.set_value(
            ClassifiedRays(
                directions_S=r.directions_S,
                ranges=c.ranges,
                classes=c.classes,
                min_range=r.min_range,
                max_range=r.max_range,
                time=time,
                sensor_name=r.sensor_name,
                image_shape=r.image_shape,
                sequence=sequence,
                period=r.period,
                fault=c.fault,
            )
        )


class _DepthClassifier(_RobotClassifier):
    """The classifier inside :class:`DepthSelfFilter` (see there)."""

    def __init__(
        self,
        camera_config,
        config,
        parent_frame_ids,
        X_PbP,
        X_PS_default,
        num_robot_positions,
        true_robot=None,
        moving_geometry=None,
        true_meshes=None,
        moving_meshes=None,
    ):
        """``true_robot``: with padding > 0, the unpadded robot's primitives
        for ray casting, (kinds, params, frame ids in the padded scene, X_FG
        as (n, 4, 4), bounding-box half extents per geometry) (see
        _cast_geometry), ``true_meshes`` its meshes (a _robot_raycast
        MeshSet of triangles, or None). ``moving_geometry``: the padded
        robot's primitives that the padded scene does not render, in the
        same form, and ``moving_meshes`` its padded meshes (a MeshSet of
        polytopes, or None), ray-cast into the cached render of the
        rest."""
        cam = camera_config
        w, h = cam.width, cam.height
        d = pixel_ray_directions(cam.camera_info()).reshape(-1, 3)
        norms = np.linalg.norm(d, axis=1)
        super().__init__(
            f"DepthSelfFilter({cam.name!r})",
            _RayModel(
                _read_only(d / norms[:, None]),
                cam.min_range,
                cam.max_range,
                cam.name,
                (h, w),
                1.0 / cam.rate_hz,
            ),
            ("depth_image", AbstractValue.Make(ImageDepth32F(w, h))),
            parent_frame_ids,
            X_PbP,
            X_PS_default,
            num_robot_positions,
        )
        self._camera_config = cam
        self._rules = FilterRules.of(config)
        self._true_robot = true_robot
        self._moving = moving_geometry
        self._true_meshes = true_meshes
        self._moving_meshes = moving_meshes
        # The same intrinsics and render convention as the camera; near clip
        # small so robot parts close to the lens are still rendered.
        self._render_camera = dataclasses.replace(
            cam,
            clipping_near=min(0.01, cam.clipping_near),
            renderer_name=config.renderer_name,
        ).depth_render_camera()
        self._d_scaled = _read_only(d)  # z = 1 rays
        self._d_norm = _read_only(norms)
        # Pixel rays (ray_x[u], ray_y[v], 1): the rows and columns of d.
        info = cam.camera_info()
        self._pixels = PixelRays(
            _read_only((np.arange(w) - info.center_x()) / info.focal_x()),
            _read_only((np.arange(h) - info.center_y()) / info.focal_y()),
        )
        if true_robot is not None:
            self._true_balls = _cover_balls(true_robot)

        def image_cache(description, calc, prerequisites):
            return self.DeclareCacheEntry(
                description,
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(ImageDepth32F(w, h)),
                    calc=calc,
                ),
                prerequisites_of_calc=prerequisites,
            )

        self._virtual_cache = image_cache(
            "virtual depth", self._CalcVirtual, self._render_prerequisites(0)
        )
        if moving_geometry is not None:
            self._moving_balls = _cover_balls(moving_geometry)
            # Rendered once per camera pose: the robot positions are not a
            # prerequisite (this geometry is rigid with the camera).
            self._static_cache = image_cache(
                "static virtual depth",
                lambda context, value: value.set_value(self._render(context)),
                {self.input_port_ticket(self._pose_port.get_index())},
            )
        tickets = {self._class_cache.ticket()}
        self.DeclareAbstractOutputPort(
            "class_image",
            lambda: AbstractValue.Make(ImageGrey8U(w, h)),
            self.CalcClassImage,
            prerequisites_of_calc=tickets,
        )
        self.DeclareAbstractOutputPort(
            "virtual_depth_image",
            lambda: AbstractValue.Make(ImageDepth32F(w, h)),
            self.CalcVirtualDepthImage,
            prerequisites_of_calc={
                self._virtual_cache.ticket(),
                self.input_port_ticket(self._positions_port.get_index()),
                self.input_port_ticket(self._pose_port.get_index()),
            },
        )

    def _render(self, context):
        """VTK's depth image of the padded scene from the camera."""
        X_PbS = self._X_PbS(context)  # before the query: a checked pose
        return (
            self._query_ports[0]
            .Eval(context)
            .RenderDepthImage(
                self._render_camera, self._parent_frame_ids[0], X_PbS
            )
        )

    def _CalcVirtual(self, context, abstract_value):
        if self._moving is None:
            abstract_value.set_value(self._render(context))
            return
        # The cached render of the geometry rigid with the camera, and the
        # moving padded primitives ray-cast into a copy of it.
        static = self._static_cache.Eval(context)
        image = abstract_value.get_mutable_value()
        z = image.mutable_data[:, :, 0]
        z[:] = static.data[:, :, 0]
        moving = self._posed(context, self._moving, self._moving_balls)
        cast_depth_image(
            z,
            self._pixels.ray_x,
            self._pixels.ray_y,
            moving.kinds,
            moving.params,
            moving.R_GS,
            moving.p_GS,
            moving.near,
            moving.far,
            self._render_camera.depth_range().min_depth(),
            moving.slopes,
            moving.depths,
            moving.planes,
            moving.balls_S,
            moving.ball_start,
        )
        if self._moving_meshes is not None:
            posed = self._posed_meshes(context, self._moving_meshes)
            cast_polytopes_depth_image(
                z,
                self._pixels.ray_x,
                self._pixels.ray_y,
                self._moving_meshes.polytopes,
                posed.R_GS,
                posed.p_GS,
                moving.near,
                moving.far,
                self._render_camera.depth_range().min_depth(),
            )

    def _measured_depth(self, context):
        """The measured depth image as a flat float32 array."""
        cam = self._camera_config
        measured = self._measurement_port.Eval(context)
        check_depth_image(
            measured, cam.width, cam.height, f"{self._who}.depth_image"
        )
        return np.ascontiguousarray(measured.data, dtype=np.float32).ravel()

    def _points_S(self, context, c):
        z_m = self._measured_depth(context)
        if self._true_robot is None:
            return _clouds(
                c.classes, z_m, self._d_scaled, c.n_robot, c.n_obstacle
            )
        return _pixel_clouds(
            c.classes, z_m, self._pixels, c.n_robot, c.n_obstacle
        )

    def _Classify(self, context):
        z_m = self._measured_depth(context)
        z_p = np.ascontiguousarray(
            self._virtual_cache.Eval(context).data
        ).ravel()
        if self._true_robot is None:  # padding 0: z_u = z_p
            return _Classified.of(
                *_filter_rendered(z_m, z_p, z_p, self._d_norm, self._rules)
            )
        true_robot = self._posed(context, self._true_robot, self._true_balls)
        if self._true_meshes is None:
            meshes, meshes_pose = _NO_MESHES
        else:
            meshes = self._true_meshes.triangles
            meshes_pose = self._posed_meshes(context, self._true_meshes)
        return _Classified.of(
            *_filter_cast(
                z_m,
                z_p,
                self._pixels,
                self._rules,
                true_robot,
                meshes,
                meshes_pose,
            )
        )

    def _X_WS(self, context):
        """(padded scene's QueryObject, X_WS as a 4 × 4 matrix)."""
        X_PbS = self._X_PbS(context)  # before the query: a checked pose
        query = self._query_ports[0].Eval(context)
        X_WS = query.GetPoseInWorld(self._parent_frame_ids[0]) @ X_PbS
        return query, X_WS.GetAsMatrix4()

    def _posed_meshes(self, context, mesh_set):
        """PosedMeshes of a _robot_raycast MeshSet for the current camera
        pose."""
        query, X_WS = self._X_WS(context)
        return pose_meshes(
            mesh_set,
            query,
            X_WS,
            self._render_camera.core().clipping().near(),
        )

    def _posed(self, context, geometry, balls):
        """PosedPrimitives of ray-cast geometry (kinds, params, frame ids in
        the padded scene, X_FG as (n, 4, 4), extents) posed by the padded
        scene for the current camera pose."""
        kinds, params, frame_ids, X_FG, extents = geometry
        query, X_WS = self._X_WS(context)
        X_WF = np.array(
            [query.GetPoseInWorld(f).GetAsMatrix4() for f in frame_ids]
        ).reshape(-1, 4, 4)
        X_WG = X_WF @ X_FG
        R_GW = X_WG[:, :3, :3].transpose(0, 2, 1)
        R_GS = R_GW @ X_WS[:3, :3]
        p_GS = np.einsum("gij,gj->gi", R_GW, X_WS[:3, 3] - X_WG[:, :3, 3])
        R_SG = R_GS.transpose(0, 2, 1)
        p_SG = -np.einsum("gij,gj->gi", R_SG, p_GS)
        near = self._render_camera.core().clipping().near()
        balls_S, start = _balls_in_sensor(balls, R_GS, p_GS)
        return PosedPrimitives(
            kinds,
            params,
            R_GS,
            p_GS,
            near,
            self._render_camera.depth_range().max_depth(),
            ray_slope_bounds(R_SG, p_SG, extents, near),
            box_depth_bounds(R_SG, p_SG, extents),
            front_planes(kinds, params, R_SG, p_SG),
            balls_S,
            start,
        )

    def CalcClassImage(self, context, output):
        c = self._classified(context)
        image = output.get_mutable_value()
        image.mutable_data[:, :, 0] = c.classes.reshape(
            self._camera_config.height, self._camera_config.width
        )

    def CalcVirtualDepthImage(self, context, output):
        if self._fault(context) != FILTER_OK:  # never pose the scene so
            image = output.get_mutable_value()
            image.mutable_data[:] = np.nan
            return
        output.set_value(self._virtual_cache.Eval(context))


class _RenderedScan(NamedTuple):
    """A robot-only scan and what it was rendered from (None: nothing)."""

    positions: np.ndarray  # (n_q,) robot positions
    X_PbS: np.ndarray  # (3, 4) render pose
    ranges: np.ndarray  # (N,) [m]


class _ScanClassifier(_RobotClassifier):
    """The classifier inside :class:`ScanSelfFilter` (see there)."""

    def __init__(
        self,
        laser_config,
        config,
        parent_frame_ids,
        X_PbP,
        X_PS_default,
        num_robot_positions,
    ):
        renderer = PlanarScanRenderer(
            laser_config, renderer_name=config.renderer_name
        )
        n = renderer.num_beams
        super().__init__(
            f"ScanSelfFilter({laser_config.name!r})",
            _RayModel(
                _read_only(laser_config.beam_directions_S()),
                laser_config.min_range,
                laser_config.max_range,
                laser_config.name,
                (1, n),
                1.0 / laser_config.rate_hz,
            ),
            ("ranges", n),
            parent_frame_ids,
            X_PbP,
            X_PS_default,
            num_robot_positions,
        )
        self._renderer = renderer
        self._rules = FilterRules.of(config)
        self._ones = _read_only(np.ones(n))
        self._virtual_caches = [
            self.DeclareCacheEntry(
                f"virtual ranges {k}",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(
                        _RenderedScan(None, None, np.zeros(n))
                    ),
                    calc=lambda context, value, k=k: self._CalcVirtual(
                        context, value, k
                    ),
                ),
                prerequisites_of_calc=self._render_prerequisites(k),
            )
            for k in range(len(self._query_ports))
        ]
        tickets = {self._class_cache.ticket()}
        self.DeclareVectorOutputPort(
            "classes",
            n,
            lambda c, o: o.SetFromVector(
                self._classified(c).classes.astype(float)
            ),
            prerequisites_of_calc=tickets,
        )
        self.DeclareVectorOutputPort(
            "virtual_ranges",
            n,
            self.CalcVirtualRanges,
            prerequisites_of_calc={
                self._virtual_caches[0].ticket(),
                self.input_port_ticket(self._positions_port.get_index()),
                self.input_port_ticket(self._pose_port.get_index()),
            },
        )

    def _CalcVirtual(self, context, value, k):
        """The robot-only scan of private scene k. The scene is posed from
        ``robot_positions`` alone, so the render is a function of the
        positions and the sensor pose: while both equal those of the
        render held in this cache entry (the positions hold keeps them
        between scans), that render is kept. Drake invalidates the entry
        at every state change (the query objects), which reran a render
        per fusion where one per scan suffices."""
        q = np.array(self._positions_port.Eval(context), copy=True)
        X_PbS = self._X_PbS(context).GetAsMatrix34()
        held = value.get_value()
        if (
            held.positions is not None
            and np.array_equal(held.positions, q)
            and np.array_equal(held.X_PbS, X_PbS)
        ):
            return
        ranges = self._renderer.render_ranges(
            self._query_ports[k].Eval(context),
            self._parent_frame_ids[k],
            self._X_PbS(context),
        )
        value.set_value(_RenderedScan(q, X_PbS, _read_only(ranges)))

    def _Classify(self, context):
        r_m = np.asarray(self._measurement_port.Eval(context), np.float64)
        r_p = self._virtual_caches[0].Eval(context).ranges
        # The true robot's scan is read only for beams seen behind the
        # padded shell: rendered only when there is one.
        r_u = (
            self._virtual_caches[-1].Eval(context).ranges
            if _any_behind(r_m, r_p, self._rules)
            else r_p
        )
        return _Classified.of(
            *_filter_rendered(r_m, r_p, r_u, self._ones, self._rules)
        )

    def _points_S(self, context, c):
        r_m = np.asarray(self._measurement_port.Eval(context), np.float64)
        return _clouds(
            c.classes, r_m, self._rays.directions_S, c.n_robot, c.n_obstacle
        )

    def CalcVirtualRanges(self, context, output):
        if self._fault(context) != FILTER_OK:  # never pose the scene so
            output.SetFromVector(np.full(output.size(), np.nan))
            return
        output.SetFromVector(self._virtual_caches[0].Eval(context).ranges)


# ---------------------------------------------------------------------------
# The filter diagrams.


def _cast_geometry(padded, unpadded):
    """The unpadded scene's geometries for ray casting, posed by the padded
    scene: (primitives, meshes). Primitives as (kinds, params, FrameIds of
    their bodies in the padded scene, X_FG (n, 4, 4), bounding-box half
    extents (n, 3)); meshes (the source plant's Mesh and Convex shapes) as
    a _robot_raycast MeshSet of their triangles, or None. Both scenes copy
    the same bodies in the same order."""
    inspector = unpadded.scene_graph.model_inspector()
    kinds, params, frame_ids, X_FG, meshes = [], [], [], [], []
    for geometry_id in inspector.GetAllGeometryIds():
        body = unpadded.plant.GetBodyFromFrameId(
            inspector.GetFrameId(geometry_id)
        )
        padded_body = padded.plant.get_body(body.index())
        assert padded_body.name() == body.name()
        frame_id = padded.plant.GetBodyFrameIdOrThrow(body.index())
        X = inspector.GetPoseInFrame(geometry_id).GetAsMatrix4()
        source = unpadded.source_shapes[geometry_id]
        if is_mesh_shape(source):
            meshes.append((frame_id, X, source))
            continue
        # Grown by 0.1 mm: a ray that grazes an edge within float
        # precision of a renderer's rasterisation (µm) still meets it, as
        # it does in the sensor's render (e.g. a base box edge on the floor).
        kind, prm = primitive_parameters(inflate_shape(source, CAST_GROWTH))
        kinds.append(kind)
        params.append(prm)
        frame_ids.append(frame_id)
        X_FG.append(X)
    return (
        _geometry_arrays(kinds, params, frame_ids, X_FG),
        true_mesh_set(meshes) if meshes else None,
    )


def _moving_geometry(scene):
    """The padded scene's unrendered geometries (RobotOnlyScene
    ``unrendered_geometries``) in the same form as :func:`_cast_geometry`:
    (primitives, padded meshes (the Convex polytopes inflate_shape made) as
    a MeshSet of polytopes or None)."""
    kinds, params, frame_ids, X_FG, meshes = [], [], [], [], []
    for body_index, shape, X_BG, _ in scene.unrendered_geometries:
        frame_id = scene.private_body_frame_id(body_index)
        if is_mesh_shape(shape):
            meshes.append((frame_id, X_BG.GetAsMatrix4(), shape))
            continue
        kind, prm = primitive_parameters(shape)
        kinds.append(kind)
        params.append(prm)
        frame_ids.append(frame_id)
        X_FG.append(X_BG.GetAsMatrix4())
    return (
        _geometry_arrays(kinds, params, frame_ids, X_FG),
        padded_mesh_set(meshes) if meshes else None,
    )


def _geometry_arrays(kinds, params, frame_ids, X_FG):
    extents = np.array(
        [half_extents(k, p) for k, p in zip(kinds, params)]
    ).reshape(-1, 3)
    return (
        np.array(kinds, dtype=np.int64),
        np.array(params, dtype=float).reshape(-1, 3),
        frame_ids,
        np.array(X_FG).reshape(-1, 4, 4),
        extents,
    )


def _build_into(
    diagram,
    plant,
    scene_graph,
    sensor_config,
    config,
    measurement,
    sensor_outputs,
    classifier,
):
    """Builds a self-filter into ``diagram``: the private robot scene(s)
    and the classifier (``classifier(parent_frame_ids, X_PbP, X_PS,
    num_robot_positions, **geometry)`` makes it), the input ports
    ``measurement`` (its name), X_PS, capture_time, sequence and
    robot_positions, the
    outputs every filter has plus ``sensor_outputs``; keeps ``config`` and
    ``excluded_geometries`` (the padded geometry left out because it
    encloses the sensor) on ``diagram``.

    The sensor's parent frame P in a private scene is Pb (the copied robot
    body's frame, or the world for a world-fixed mount): X_PbS = X_PbP X_PS.
    Padded geometry of the sensor's own body that would enclose its origin
    (a housing, a mast) is left out. With padding > 0 a depth camera's
    padded scene renders only the robot bodies welded to the sensor's body
    (rigid with the sensor: rendered once per sensor pose) and hands the
    other bodies' padded primitives and the whole unpadded robot to the
    classifier to ray-cast; a scanner gets a second, unpadded scene to
    render."""
    validate_config(sensor_config)
    validate_config(config)
    builder = DiagramBuilder()
    outputs = (
        "obstacle_cloud_S",
        "robot_cloud_S",
        *sensor_outputs,
        "counts",
        "classified_rays",
        "fault",
    )
    name = sensor_config.name
    X_PS = sensor_config.X_PS.GetDeterministicValue()
    depth = isinstance(sensor_config, DepthCameraConfig)
    frame = resolve_frame(plant, sensor_config.parent_frame)
    sensor_on_body = (
        frame.body(),
        (frame.GetFixedPoseInBodyFrame() @ X_PS).translation(),
    )
    padded = config.padding > 0

    def scene(padding, render_bodies=None):
        return RobotOnlyScene(
            plant,
            scene_graph,
            config.robot_model_instances,
            padding,
            config.renderer_name,
            sensor_on_body=sensor_on_body,
            facet_tolerance=(
                config.render_facet_tolerance if padding > 0 else 0.0
            ),
            render_bodies=render_bodies,
        )

    geometry = {}
    if padded and depth:
        rigid = {int(b.index()) for b in plant.GetBodiesWeldedTo(frame.body())}
        scenes = [scene(config.padding, rigid)]
        true_robot, true_meshes = _cast_geometry(scenes[0], scene(0.0))
        moving, moving_meshes = _moving_geometry(scenes[0])
        geometry = dict(
            true_robot=true_robot,
            moving_geometry=moving,
            true_meshes=true_meshes,
            moving_meshes=moving_meshes,
        )
    elif padded:
        scenes = [scene(config.padding), scene(0.0)]
    else:
        scenes = [scene(0.0)]
    mounts = [s.camera_mount(frame, X_PS) for s in scenes]
    X_PbS = mounts[0][1]
    system = builder.AddSystem(
        classifier(
            [m[0] for m in mounts],
            X_PbS @ X_PS.inverse(),
            X_PS,
            scenes[0].num_robot_positions,
            **geometry,
        )
    )
    system.set_name(f"self_filter_classifier_{name}")
    for port in (measurement, "X_PS", "capture_time", "sequence"):
        builder.ExportInput(system.GetInputPort(port), port)
    for k, (s, port) in enumerate(
        zip(scenes, ("query_object_padded", "query_object_unpadded"))
    ):
        s.AddTo(builder, f"{name}_{k}")
        builder.Connect(s.query_output, system.GetInputPort(port))
        if k == 0:
            builder.ExportInput(s.positions_input, "robot_positions")
        else:
            builder.ConnectInput("robot_positions", s.positions_input)
    builder.ConnectInput(
        "robot_positions", system.GetInputPort("robot_positions")
    )
    for output in outputs:
        builder.ExportOutput(system.GetOutputPort(output), output)
    builder.BuildInto(diagram)
    diagram.config = config
    diagram.excluded_geometries = scenes[0].excluded_geometries


class DepthSelfFilter(Diagram):
    """Classifies each pixel of a depth image as robot, obstacle or invalid.

    .. pydrake_system::

        name: DepthSelfFilter
        input_ports:
        - depth_image
        - robot_positions
        - X_PS (optional)
        - capture_time (optional)
        - sequence (optional)
        output_ports:
        - obstacle_cloud_S
        - robot_cloud_S
        - class_image
        - counts
        - classified_rays
        - virtual_depth_image
        - fault

    * ``depth_image``: ImageDepth32F [m], measured z depth in the camera
      frame S (Drake's camera convention: +z optical axis, +x right, +y
      down), NaN/0/inf where invalid; size must match the camera config
      (ValueError otherwise).
    * ``robot_positions``: the *measured* robot positions [m, rad]: each robot
      model instance's positions (``plant.GetPositions(context, instance)``)
      concatenated in ``config.robot_model_instances`` order, at the time
      the depth image was captured (a discrete camera holds its image for a
      frame: sample the positions with a ZeroOrderHold of the camera's
      period, or the mismatch acts as latency). Non-finite: a fault.
    * ``capture_time``: BasicVector(1) [s], when the depth image was
      captured (the DepthCamera's ``capture_time``); stamps
      ``classified_rays.time``. Unconnected: the current time.
    * ``sequence``: BasicVector(1), the frame's number (a recording's
      header seq, a fault injector's); stamps ``classified_rays.sequence``.
      Unconnected: round(capture_time · rate_hz), the index of the capture
      instant.
    * ``X_PS``: RigidTransform, the camera's pose in its parent frame P
      (``camera_config.parent_frame``), e.g. from a calibration. Unconnected:
      the camera config's X_PS. Non-finite: a fault; not a proper rigid
      transform: ValueError.
    * ``obstacle_cloud_S`` / ``robot_cloud_S``: PointCloud [m] in S of the
      pixels classified OBSTACLE / ROBOT (compact: only those points).
    * ``class_image``: ImageGrey8U, per pixel 0 invalid, 1 robot, 2 obstacle
      (``closerange.systems.perception.classified_rays`` constants).
    * ``counts``: BasicVector(3), number of pixels [invalid, robot, obstacle].
    * ``classified_rays``: :class:`ClassifiedRays`, all pixels in row-major
      order, ranges = Euclidean distance along the ray [m] (not z depth),
      stamped with the capture time, sequence, the camera's period and the
      ``fault`` code (time -inf before the first frame). Its arrays are
      read-only (shared with the other outputs): copy to modify.
    * ``virtual_depth_image``: ImageDepth32F [m], the robot-only depth of
      the padded robot (+inf where no robot; NaN in a faulted frame): the
      VTK render of the bodies welded to the camera's body (their curved
      primitives as polyhedra up to ``render_facet_tolerance`` larger,
      rendered once per X_PS) with the other padded primitives ray-cast
      exactly; with padding 0 the VTK render of the exact robot.
    * ``fault``: BasicVector(1), FILTER_OK (0), FILTER_BAD_POSITIONS (1:
      non-finite robot positions) or FILTER_BAD_POSE (2: non-finite X_PS).
      A faulted frame is unclassifiable: every pixel INVALID, no points.
    """

    def __init__(
        self,
        plant,
        scene_graph,
        camera_config: DepthCameraConfig,
        config: SelfFilterConfig,
    ):
        super().__init__()
        self.camera_config = camera_config
        _build_into(
            self,
            plant,
            scene_graph,
            camera_config,
            config,
            "depth_image",
            ("class_image", "virtual_depth_image"),
            lambda ids, X_PbP, X_PS, n, **geometry: _DepthClassifier(
                camera_config, config, ids, X_PbP, X_PS, n, **geometry
            ),
        )
        self.set_name(f"self_filter_{camera_config.name}")


class ScanSelfFilter(Diagram):
    """Beam-wise self-filter of a planar laser scan (same rules as
    :class:`DepthSelfFilter`, on ranges along each beam).

    .. pydrake_system::

        name: ScanSelfFilter
        input_ports:
        - ranges
        - robot_positions
        - X_PS (optional)
        - capture_time (optional)
        - sequence (optional)
        output_ports:
        - obstacle_cloud_S
        - robot_cloud_S
        - classes
        - counts
        - classified_rays
        - virtual_ranges
        - fault

    * ``ranges``: BasicVector(N) [m], the measured ranges of the scanner
      (``LaserScanner`` ``ranges``), NaN where invalid.
    * ``robot_positions``: measured robot positions, as for DepthSelfFilter.
    * ``capture_time``: BasicVector(1) [s], when the scan was taken
      (``LaserScanner`` ``scan_time``); stamps ``classified_rays.time``.
      Unconnected: the current time.
    * ``sequence``: BasicVector(1), the scan's number, as for
      DepthSelfFilter.
    * ``X_PS``: RigidTransform of the scanner in its parent frame
      (unconnected: the laser config's X_PS; non-finite: a fault; improper:
      ValueError).
    * ``classes``: BasicVector(N), per beam 0 invalid, 1 robot, 2 obstacle.
    * ``obstacle_cloud_S`` / ``robot_cloud_S``: PointCloud [m] in S.
    * ``counts``: BasicVector(3) [invalid, robot, obstacle].
    * ``classified_rays``: ClassifiedRays, image_shape (1, N).
    * ``virtual_ranges``: BasicVector(N) [m], ranges to the padded robot
      alone (+inf where it is not hit; NaN in a faulted scan).
    * ``fault``: BasicVector(1), as for DepthSelfFilter.
    """

    def __init__(
        self,
        plant,
        scene_graph,
        laser_config: LaserScannerConfig,
        config: SelfFilterConfig,
    ):
        super().__init__()
        self.laser_config = laser_config
        _build_into(
            self,
            plant,
            scene_graph,
            laser_config,
            config,
            "ranges",
            ("classes", "virtual_ranges"),
            lambda ids, X_PbP, X_PS, n: _ScanClassifier(
                laser_config, config, ids, X_PbP, X_PS, n
            ),
        )
        self.set_name(f"scan_self_filter_{laser_config.name}")


def AddDepthSelfFilter(
    builder, plant, scene_graph, camera, config: SelfFilterConfig
):
    """Adds a :class:`DepthSelfFilter` for a DepthCamera (from
    ``AddDepthCamera``) and connects its depth image and capture time. The
    caller connects ``robot_positions`` (the measured joint positions)."""
    filt = builder.AddSystem(
        DepthSelfFilter(plant, scene_graph, camera.config, config)
    )
    for port in ("depth_image", "capture_time"):
        builder.Connect(camera.GetOutputPort(port), filt.GetInputPort(port))
    return filt


def AddScanSelfFilter(builder, plant, scene_graph, scanner, config):
    """Adds a :class:`ScanSelfFilter` for a :class:`LaserScanner` and
    connects its ranges and scan time. The caller connects
    ``robot_positions``."""
    filt = builder.AddSystem(
        ScanSelfFilter(plant, scene_graph, scanner.config, config)
    )
    builder.Connect(
        scanner.GetOutputPort("ranges"), filt.GetInputPort("ranges")
    )
    builder.Connect(
        scanner.GetOutputPort("scan_time"), filt.GetInputPort("capture_time")
    )
    return filt


class SelfFilteredSensor(NamedTuple):
    """What :func:`AddSelfFilteredSensor` added: the sensor, its filter,
    and the two ports an ObstacleOctreeFuser takes from them."""

    sensor: object  # the DepthCamera or LaserScanner
    filter: object  # its DepthSelfFilter or ScanSelfFilter
    rays: object  # OutputPort: the filter's classified_rays
    X_WS: object  # OutputPort: the sensor pose as the monitor sees it
    injector: object = None  # the SensorFaultInjector, if faults are given


def AddSelfFilteredSensor(
    builder,
    plant,
    scene_graph,
    sensor_config,
    config: SelfFilterConfig,
    robot_positions,
    render_label_image=False,
    faults=(),
    fault_seed=0,
):
    """Adds a depth camera (a DepthCameraConfig) or a laser scanner (a
    LaserScannerConfig) and its self-filter, fed ``robot_positions`` (the
    output port of the measured robot positions, as the filter's
    ``robot_positions``) sampled by a ZeroOrderHold at the sensor's own
    period and phase, so that a held frame is classified against the robot
    as it was when the frame was captured (a later state would turn a
    moving arm's trail into obstacles). ``faults``: the sensor's
    FaultConfig list; if any, a SensorFaultInjector sits between the sensor
    and the filter (measurement, capture time, sequence, X_PS) and on the
    pose handed on (``fault_seed``: its noise seed). Returns a
    :class:`SelfFilteredSensor`."""
    if isinstance(sensor_config, DepthCameraConfig):
        sensor = AddDepthCamera(
            builder, plant, scene_graph, sensor_config, render_label_image
        )
        measurement, capture = "depth_image", "capture_time"
        filt = builder.AddSystem(
            DepthSelfFilter(plant, scene_graph, sensor_config, config)
        )
    elif isinstance(sensor_config, LaserScannerConfig):
        sensor = AddLaserScanner(builder, plant, scene_graph, sensor_config)
        measurement, capture = "ranges", "scan_time"
        filt = builder.AddSystem(
            ScanSelfFilter(plant, scene_graph, sensor_config, config)
        )
    else:
        raise TypeError(
            f"AddSelfFilteredSensor: {type(sensor_config).__name__} is "
            f"neither a DepthCameraConfig nor a LaserScannerConfig"
        )
    X_WS, injector = sensor.GetOutputPort("X_WS"), None
    if faults:
        injector = builder.AddNamedSystem(
            f"faults_{sensor_config.name}",
            SensorFaultInjector(sensor_config, faults, fault_seed),
        )
        for src, dst in (
            (measurement, "measurement"),
            (capture, "capture_time"),
            ("X_WS", "X_WS"),
        ):
            builder.Connect(
                sensor.GetOutputPort(src), injector.GetInputPort(dst)
            )
        for port in ("capture_time", "sequence"):
            builder.Connect(
                injector.GetOutputPort(port), filt.GetInputPort(port)
            )
        builder.Connect(
            injector.GetOutputPort("measurement"),
            filt.GetInputPort(measurement),
        )
        if any(f.kind in ("nan", "pose_error") for f in faults):
            builder.Connect(
                injector.GetOutputPort("X_PS"), filt.GetInputPort("X_PS")
            )
        X_WS = injector.GetOutputPort("X_WS")
    else:
        builder.Connect(
            sensor.GetOutputPort(measurement), filt.GetInputPort(measurement)
        )
        builder.Connect(
            sensor.GetOutputPort(capture), filt.GetInputPort("capture_time")
        )
    hold = builder.AddNamedSystem(
        f"robot_positions_at_{sensor_config.name}",
        ZeroOrderHold(1.0 / sensor_config.rate_hz, robot_positions.size()),
    )
    builder.Connect(robot_positions, hold.get_input_port())
    builder.Connect(
        hold.get_output_port(), filt.GetInputPort("robot_positions")
    )
    return SelfFilteredSensor(
        sensor, filt, filt.GetOutputPort("classified_rays"), X_WS, injector
    )
