"""Extrinsic depth-camera calibration with the robot arm as the target (seed
§3.3).

"The 3D point cloud of the manipulator arm is acquired by the depth cameras.
This point cloud is registered to an accurate 3D model of the arm using
iterative closest point (ICP) methods ... point clouds of several different arm
poses are incorporated in the registration process."

The model side is the arm's collision surface, sampled once per body
(:func:`closerange.systems.common.mesh_geometry.sample_robot_surfaces`:
primitives, and Mesh and Convex shapes from OBJ or glTF on their true
surface, not their hull, which would stand off a link's concave parts) and
posed in the base
frame B by the plant's forward kinematics at each of the K known joint states.
The measured side is the camera's cloud at each pose, in the camera frame S,
cropped to the neighbourhood of the expected arm (points of other objects are
outliers). All K poses are registered jointly to one X_BS by robust
point-to-plane Gauss-Newton ICP:

  minimise over X_BS   sum_k sum_i  rho( n_Bq_ki . (X_BS p_Sp_ki - p_Bq_ki) )

where q_ki is the model point nearest (scipy ``cKDTree``) to the measured point
p_ki mapped into B, n its outward model normal, and rho the Huber loss.
Correspondences are gated by a coarse-to-fine distance schedule, by the model
normal facing the camera (no back faces), by the compatibility of the model
normal with the measured normal (Drake ``PointCloud.EstimateNormals``), and
trimmed to the best ``trim_fraction``.

Frames: B is the base frame named in the config (the platform body the camera
is mounted on, e.g. ``omnirob_base``); C is the camera's optical frame as in
Drake's ``RgbdSensor`` (+z forward, +x right, +y down).
"""

import dataclasses
from dataclasses import field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem
from scipy.spatial import cKDTree

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.mesh_geometry import sample_robot_surfaces


class CalibrationError(RuntimeError):
    """The calibration data cannot determine X_BS (too few poses, too few arm
    points in view at a pose, or poses that leave a direction unconstrained).
    The message names the pose and the reason."""


@dataclasses.dataclass
class ArmCalibrationConfig:
    """Configuration of the arm-as-target registration. Lengths in metres,
    angles in degrees at this boundary (converted to radians inside)."""

    # Model instances whose collision surface is the calibration target.
    arm_model_instances: list[str] = field(default_factory=list)
    # Optional subset of bodies (names) of those instances; empty = all with
    # collision geometry.
    arm_body_names: list[str] = field(default_factory=list)
    # The frame B in which X_BS is estimated (body or frame name) and,
    # optionally, the model instance it belongs to ("" = unique name).
    base_frame: str = ""
    base_frame_model_instance: str = ""
    # Spacing of the model surface samples [m].
    surface_spacing: float = 0.008
    # Measured clouds are voxel-downsampled to this size [m] (0 = off).
    voxel_size: float = 0.006
    # At most this many measured points per pose (after cropping) enter the
    # registration: a seeded random subset (0 = all). Thousands of points per
    # pose already average the depth noise far below a millimetre.
    max_points_per_pose: int = 2500
    # Drake PointCloud.EstimateNormals parameters for the measured cloud.
    normal_radius: float = 0.03
    normal_neighbours: int = 20
    # Measured points farther than this from the expected arm (posed with the
    # initial X_BS) are dropped before registration [m]. Must exceed the
    # largest expected displacement of an arm point by the initial error.
    crop_margin: float = 0.25
    # Coarse-to-fine correspondence distance gates [m], one ICP stage each.
    correspondence_distances: list[float] = field(
        default_factory=lambda: [0.20, 0.10, 0.05, 0.025, 0.015, 0.010]
    )
    iterations_per_stage: int = 12
    # Stages whose gate exceeds this use point-to-point residuals (a wider
    # basin of convergence than point-to-plane, which can slide along flat
    # and cylindrical faces while far off) [m].
    point_to_point_above: float = 0.04
    # Multi-start: ICP also runs from the ``num_starts`` best rotations of C
    # (about its origin) on a grid of +-coarse_search_deg in steps of
    # coarse_search_step_deg [deg], scored by the measured points within
    # coarse_search_gate [m] of the model; the result explaining the most
    # points wins. num_starts = 0 runs from the initial pose only.
    num_starts: int = 3
    coarse_search_deg: float = 6.0
    coarse_search_step_deg: float = 3.0
    coarse_search_gate: float = 0.02
    # Huber loss scale [m] (about the depth noise at the working range).
    huber_scale: float = 0.004
    # Fraction of gated correspondences kept (smallest |residual|).
    trim_fraction: float = 0.9
    # Max angle between model normal and measured normal (sign-free) [deg].
    normal_gate_deg: float = 60.0
    # Fail if fewer poses than this are given.
    min_poses: int = 3
    # Fail if a pose has fewer measured points near the expected arm, or
    # fewer final inlier correspondences, than this.
    min_points_per_pose: int = 200
    # Fail if the smallest eigenvalue of the per-point normalised
    # point-to-plane information (rotation scaled by the cloud's radius of
    # gyration) is below this: the poses leave a direction unconstrained.
    min_information: float = 2e-3
    # Stop a stage when the update is below these [m], [deg].
    convergence_translation: float = 1e-6
    convergence_rotation_deg: float = 1e-5

    def validate(self):
        require(
            len(self.arm_model_instances) > 0,
            self,
            "arm_model_instances",
            "name at least one model instance",
        )
        require(
            isinstance(self.base_frame, str) and self.base_frame != "",
            self,
            "base_frame",
            "name the frame B of X_BS",
        )
        require_positive(
            self,
            "surface_spacing",
            "normal_radius",
            "crop_margin",
            "huber_scale",
            "normal_gate_deg",
            "convergence_translation",
            "convergence_rotation_deg",
        )
        require_non_negative(
            self,
            "voxel_size",
            "min_information",
            "point_to_point_above",
            "coarse_search_deg",
        )
        require_positive(self, "coarse_search_step_deg", "coarse_search_gate")
        require(
            isinstance(self.num_starts, int) and self.num_starts >= 0,
            self,
            "num_starts",
            "must be an integer >= 0",
        )
        require(
            isinstance(self.max_points_per_pose, int)
            and self.max_points_per_pose >= 0,
            self,
            "max_points_per_pose",
            "must be an integer >= 0",
        )
        require(
            isinstance(self.normal_neighbours, int)
            and self.normal_neighbours >= 3,
            self,
            "normal_neighbours",
            "must be an integer >= 3",
        )
        require(
            len(self.correspondence_distances) > 0
            and all(
                np.isfinite(d) and d > 0 for d in self.correspondence_distances
            ),
            self,
            "correspondence_distances",
            "must be a non-empty list of finite distances > 0 [m]",
        )
        require(
            isinstance(self.iterations_per_stage, int)
            and self.iterations_per_stage >= 1,
            self,
            "iterations_per_stage",
            "must be an integer >= 1",
        )
        require(
            0 < self.trim_fraction <= 1,
            self,
            "trim_fraction",
            "must be in (0, 1]",
        )
        require(
            self.normal_gate_deg <= 90,
            self,
            "normal_gate_deg",
            "must be in (0, 90] degrees",
        )
        require(
            isinstance(self.min_poses, int) and self.min_poses >= 1,
            self,
            "min_poses",
            "must be an integer >= 1",
        )
        require(
            isinstance(self.min_points_per_pose, int)
            and self.min_points_per_pose >= 6,
            self,
            "min_points_per_pose",
            "must be an integer >= 6",
        )


@dataclasses.dataclass
class CalibrationResult:
    """Result of :func:`register_camera_to_arm`.

    Attributes:
      X_BS: the estimated pose of the camera frame S in the base frame B.
      rms_residual: RMS point-to-plane residual of the final inliers [m].
      inliers_per_pose: (K,) final inlier correspondences per pose.
      cropped_points_per_pose: (K,) measured points kept near the arm.
      information_eigenvalues: (6,) eigenvalues of the normalised
        information matrix (see ArmCalibrationConfig.min_information).
      iterations: Gauss-Newton iterations run in total.
    """

    X_BS: RigidTransform
    rms_residual: float
    inliers_per_pose: np.ndarray
    cropped_points_per_pose: np.ndarray
    information_eigenvalues: np.ndarray
    iterations: int


@dataclasses.dataclass
class ArmModelSurface:
    """The sampled arm surface: per body the body index and the samples in
    the body frame (from sample_robot_surfaces)."""

    body_indices: list
    p_LQ: list
    n_LQ: list

    def posed_in(self, plant, plant_context, frame_B):
        """(N, 3) points and normals of the whole arm surface in B at the
        plant context's joint state."""
        points, normals = [], []
        for body_index, p_LQ, n_LQ in zip(
            self.body_indices, self.p_LQ, self.n_LQ
        ):
            X_BL = plant.CalcRelativeTransform(
                plant_context, frame_B, plant.get_body(body_index).body_frame()
            )
            R_BL = X_BL.rotation().matrix()
            points.append(p_LQ @ R_BL.T + X_BL.translation())
            normals.append(n_LQ @ R_BL.T)
        return np.vstack(points), np.vstack(normals)


def resolve_model_instances(plant, names, owner, field_name):
    """ModelInstanceIndex list for ``names``; ConfigError naming the field."""
    result = []
    for name in names:
        if not plant.HasModelInstanceNamed(name):
            raise ConfigError(
                f"{type(owner).__name__}.{field_name}: no model instance "
                f"named {name!r} in the plant"
            )
        result.append(plant.GetModelInstanceByName(name))
    return result


def resolve_base_frame(plant, config):
    """The plant frame B named by config.base_frame."""
    if config.base_frame_model_instance:
        instance = resolve_model_instances(
            plant,
            [config.base_frame_model_instance],
            config,
            "base_frame_model_instance",
        )[0]
        if not plant.HasFrameNamed(config.base_frame, instance):
            raise ConfigError(
                f"ArmCalibrationConfig.base_frame = {config.base_frame!r}: no "
                f"such frame in {config.base_frame_model_instance!r}"
            )
        return plant.GetFrameByName(config.base_frame, instance)
    if not plant.HasFrameNamed(config.base_frame):
        raise ConfigError(
            f"ArmCalibrationConfig.base_frame = {config.base_frame!r}: no "
            f"such frame in the plant"
        )
    return plant.GetFrameByName(config.base_frame)


def sample_arm_surface(plant, inspector, config):
    """Samples the collision surface of the configured arm bodies."""
    instances = resolve_model_instances(
        plant, config.arm_model_instances, config, "arm_model_instances"
    )
    surfaces = sample_robot_surfaces(
        plant, inspector, instances, config.surface_spacing
    )
    if config.arm_body_names:
        names = set(config.arm_body_names)
        found = {s.body_name for s in surfaces}
        missing = names - found
        if missing:
            raise ConfigError(
                f"ArmCalibrationConfig.arm_body_names: {sorted(missing)} are "
                f"not bodies with collision geometry of "
                f"{config.arm_model_instances}"
            )
        surfaces = [s for s in surfaces if s.body_name in names]
    if not surfaces:
        raise ConfigError(
            f"ArmCalibrationConfig.arm_model_instances = "
            f"{config.arm_model_instances!r}: no collision geometry to use as "
            f"the calibration target"
        )
    return ArmModelSurface(
        [s.body_index for s in surfaces],
        [s.p_BQ for s in surfaces],
        [s.n_BQ for s in surfaces],
    )


def prepare_measured_cloud(p_SQ, config, keep=None):
    """Finite points, voxel-downsampled, optionally cropped, with normals
    estimated by Drake.

    ``keep``: optional ``f(points (M, 3)) -> mask (M,)`` applied to the
    down-sampled points before the (costlier) normal estimation. Returns
    ``(p_SQ, n_SQ)`` (M, 3) each; points whose normal could not be estimated
    are dropped (they have too few neighbours to be a surface).
    """
    p_SQ = np.asarray(p_SQ, dtype=float)
    if p_SQ.ndim != 2 or p_SQ.shape[1] != 3:
        raise ValueError(
            f"measured cloud has shape {p_SQ.shape}; "
            f"expected (M, 3) [m] in the camera frame"
        )
    p_SQ = p_SQ[np.all(np.isfinite(p_SQ), axis=1)]
    cloud = PointCloud(len(p_SQ), Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = p_SQ.T
    if config.voxel_size > 0 and len(p_SQ) > 0:
        cloud = cloud.VoxelizedDownSample(config.voxel_size)
    points = cloud.xyzs().T.copy()
    if keep is not None and len(points):
        points = points[keep(points)]
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = points.T
    cloud.EstimateNormals(config.normal_radius, config.normal_neighbours)
    normals = cloud.normals().T.copy()
    ok = np.all(np.isfinite(normals), axis=1)
    return points[ok], normals[ok]


def _rotation_from_vector(omega):
    angle = np.linalg.norm(omega)
    if angle < 1e-15:
        return np.eye(3)
    k = omega / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _correspondences(
    trees, model_n, measured_p, measured_n, R, t, d_max, cos_gate
):
    """Per pose: measured point index, model point index and point-to-plane
    residual for the gated correspondences (vectorised per pose)."""
    rows = []
    for k, (tree, n_model, p_S, n_S) in enumerate(
        zip(trees, model_n, measured_p, measured_n)
    ):
        p_B = p_S @ R.T + t
        distance, index = tree.query(p_B, distance_upper_bound=d_max)
        ok = np.isfinite(distance)
        i_meas = np.nonzero(ok)[0]
        i_model = index[ok]
        q_B = tree.data[i_model]
        n_B = n_model[i_model]
        # Model normal must face the camera (origin of C at t in B).
        facing = np.einsum("ij,ij->i", n_B, t - q_B) > 0
        # Measured normal (sign-free) compatible with the model normal.
        compatible = (
            np.abs(np.einsum("ij,ij->i", n_B, n_S[i_meas] @ R.T)) >= cos_gate
        )
        keep = facing & compatible
        i_meas, i_model = i_meas[keep], i_model[keep]
        residual = np.einsum("ij,ij->i", n_B[keep], p_B[i_meas] - q_B[keep])
        rows.append((i_meas, i_model, residual))
    return rows


def _trimmed_mask(rows, trim_fraction):
    all_abs = (
        np.concatenate([np.abs(r[2]) for r in rows]) if rows else np.zeros(0)
    )
    if len(all_abs) == 0:
        return [np.zeros(0, bool) for _ in rows]
    threshold = np.quantile(all_abs, trim_fraction)
    return [np.abs(r[2]) <= threshold for r in rows]


def _normal_equations(
    rows,
    masks,
    trees,
    model_n,
    measured_p,
    R,
    t,
    center,
    scale_length,
    huber_scale,
    point_to_point=False,
):
    """J^T W J and J^T W r with the rotation about ``center`` (in B) scaled by
    ``scale_length`` so all six unknowns are in metres. Point-to-plane
    residuals n.(p - q), or, with ``point_to_point``, the three components of
    p - q (Huber-weighted by |p - q|)."""
    H = np.zeros((6, 6))
    g = np.zeros(6)
    count = 0
    sum_sq = 0.0
    for (i_meas, i_model, residual), mask, tree, n_model, p_S in zip(
        rows, masks, trees, model_n, measured_p
    ):
        if not np.any(mask):
            continue
        p_B = p_S[i_meas[mask]] @ R.T + t
        if point_to_point:
            e = p_B - tree.data[i_model[mask]]
            a = np.repeat(np.linalg.norm(e, axis=1), 3)
            p_B = np.repeat(p_B, 3, axis=0)
            n_B = np.tile(np.eye(3), (len(e), 1))
            r = e.ravel()
        else:
            n_B = n_model[i_model[mask]]
            r = residual[mask]
            a = np.abs(r)
        J = np.hstack([np.cross(p_B - center, n_B) / scale_length, n_B])
        w = np.where(a <= huber_scale, 1.0, huber_scale / np.maximum(a, 1e-12))
        H += (J * w[:, None]).T @ J
        g += (J * w[:, None]).T @ r
        count += len(r)
        sum_sq += float(r @ r)
    return H, g, count, sum_sq


@dataclasses.dataclass
class _Problem:
    trees: list
    model_n: list
    measured_p: list
    measured_n: list
    center: np.ndarray
    scale_length: float
    cos_gate: float
    config: ArmCalibrationConfig


def _icp(problem, R, t, stages):
    """Robust ICP from (R, t) through the correspondence gates ``stages``;
    returns (R, t, iterations)."""
    config = problem.config
    tol_rot = np.radians(config.convergence_rotation_deg)
    iterations = 0
    center, scale_length = problem.center, problem.scale_length
    for d_max in stages:
        for _ in range(config.iterations_per_stage):
            rows = _correspondences(
                problem.trees,
                problem.model_n,
                problem.measured_p,
                problem.measured_n,
                R,
                t,
                d_max,
                problem.cos_gate,
            )
            masks = _trimmed_mask(rows, config.trim_fraction)
            H, g, count, _ = _normal_equations(
                rows,
                masks,
                problem.trees,
                problem.model_n,
                problem.measured_p,
                R,
                t,
                center,
                scale_length,
                config.huber_scale,
                point_to_point=d_max > config.point_to_point_above,
            )
            iterations += 1
            if count < 6:
                break
            # Tiny Levenberg damping: keeps the solve defined when a stage's
            # gated set is momentarily degenerate.
            delta = -np.linalg.solve(H + 1e-9 * np.trace(H) * np.eye(6), g)
            omega = delta[:3] / scale_length
            v = delta[3:]
            dR = _rotation_from_vector(omega)
            R = dR @ R
            t = dR @ (t - center) + center + v
            if (
                np.linalg.norm(v) < config.convergence_translation
                and np.linalg.norm(omega) < tol_rot
            ):
                break
    return R, t, iterations


def _inlier_score(problem, R, t, d_gate=None):
    """Number of gated correspondences within ``d_gate`` (default: the last
    correspondence distance): how much of the measured arm the pose
    explains."""
    if d_gate is None:
        d_gate = problem.config.correspondence_distances[-1]
    rows = _correspondences(
        problem.trees,
        problem.model_n,
        problem.measured_p,
        problem.measured_n,
        R,
        t,
        d_gate,
        problem.cos_gate,
    )
    return sum(len(r[0]) for r in rows)


def _coarse_rotation_starts(problem, R, t):
    """The best ``num_starts`` rotations R R_S(rx, ry, rz) on a grid of
    +-coarse_search_deg in steps of coarse_search_step_deg (about C's axes,
    C's origin fixed), scored by the points explained within
    coarse_search_gate. Vectorised KD-tree queries, one per grid rotation."""
    config = problem.config
    if config.num_starts == 0 or config.coarse_search_deg == 0:
        return []
    steps = np.arange(
        -config.coarse_search_deg,
        config.coarse_search_deg + 1e-9,
        config.coarse_search_step_deg,
    )
    grid = np.radians(
        np.array(np.meshgrid(steps, steps, steps, indexing="ij"))
        .reshape(3, -1)
        .T
    )
    scored = []
    for rotation_vector in grid:
        if not np.any(rotation_vector):
            continue
        R_try = R @ _rotation_from_vector(rotation_vector)
        score = 0
        for tree, p_S in zip(problem.trees, problem.measured_p):
            # Every 4th point: the score only ranks grid rotations.
            distance, _ = tree.query(
                p_S[::4] @ R_try.T + t,
                distance_upper_bound=config.coarse_search_gate,
            )
            score += int(np.count_nonzero(np.isfinite(distance)))
        scored.append((score, R_try))
    scored.sort(key=lambda item: -item[0])
    return [(R_try, t.copy()) for _, R_try in scored[: config.num_starts]]


def register_camera_to_arm(
    model_points_B,
    model_normals_B,
    measured_points_C,
    X_BS_initial,
    config,
    pose_labels=None,
):
    """Jointly registers K measured clouds to the arm model at K poses.

    Args:
      model_points_B, model_normals_B: lists of K (N_k, 3) arrays: the arm
        surface [m] and its outward unit normals, in B, at pose k.
      measured_points_C: list of K (M_k, 3) arrays: the camera's points [m]
        in S at pose k (non-finite rows are ignored).
      X_BS_initial: the starting guess (the nominal mount pose).
      config: ArmCalibrationConfig.
      pose_labels: optional K strings naming the poses in error messages.

    Returns a CalibrationResult. Raises CalibrationError (naming the pose and
    the reason) for too few poses, too few arm points near the expected arm
    at a pose, too few final inliers at a pose, or an unconstrained direction.
    """
    K = len(measured_points_C)
    if pose_labels is None:
        pose_labels = [f"pose {k}" for k in range(K)]
    if not (
        len(model_points_B) == len(model_normals_B) == K == len(pose_labels)
    ):
        raise ValueError(
            "register_camera_to_arm: model points, normals, "
            "measured clouds and labels must have one entry "
            "per pose"
        )
    if K < config.min_poses:
        raise CalibrationError(
            f"only {K} calibration pose(s) given; need at least "
            f"ArmCalibrationConfig.min_poses = {config.min_poses} distinct "
            f"arm poses to break the arm's partial symmetries"
        )

    R = X_BS_initial.rotation().matrix().copy()
    t = X_BS_initial.translation().copy()
    trees = [cKDTree(p) for p in model_points_B]
    model_n = [np.asarray(n, float) for n in model_normals_B]

    # Measured side: finite, down-sampled, normals, cropped near the arm.
    measured_p, measured_n, cropped = [], [], []
    for k in range(K):
        # Crop to the expected arm (at the initial X_BS): first a box around
        # it on the raw points, then the KD-tree distance after down-sampling.
        raw = np.asarray(measured_points_C[k], dtype=float)
        if raw.ndim == 2 and raw.shape[1] == 3 and len(raw):
            model_C = (model_points_B[k] - t) @ R
            lower = model_C.min(axis=0) - config.crop_margin
            upper = model_C.max(axis=0) + config.crop_margin
            with np.errstate(invalid="ignore"):
                raw = raw[np.all((raw >= lower) & (raw <= upper), axis=1)]

        def near_arm(points, tree=trees[k]):
            distance, _ = tree.query(
                points @ R.T + t, distance_upper_bound=config.crop_margin
            )
            return np.isfinite(distance)

        p_S, n_S = prepare_measured_cloud(raw, config, keep=near_arm)
        cropped.append(len(p_S))
        if (
            config.max_points_per_pose
            and len(p_S) > config.max_points_per_pose
        ):
            subset = np.random.default_rng(k).choice(
                len(p_S), config.max_points_per_pose, replace=False
            )
            p_S, n_S = p_S[np.sort(subset)], n_S[np.sort(subset)]
        if len(p_S) < config.min_points_per_pose:
            raise CalibrationError(
                f"{pose_labels[k]}: only {len(p_S)} measured points lie "
                "within "
                f"crop_margin = {config.crop_margin} m of the expected arm "
                f"(need min_points_per_pose = {config.min_points_per_pose}); "
                f"the arm is out of the camera's view or occluded at this "
                f"pose, or the initial X_BS is too far off"
            )
        measured_p.append(p_S)
        measured_n.append(n_S)

    cos_gate = np.cos(np.radians(config.normal_gate_deg))
    all_model = np.vstack([p for p in model_points_B])
    center = np.mean(np.vstack([p @ R.T + t for p in measured_p]), axis=0)
    scale_length = max(
        float(
            np.sqrt(
                np.mean(
                    np.sum((all_model - all_model.mean(axis=0)) ** 2, axis=1)
                )
            )
        ),
        1e-3,
    )
    problem = _Problem(
        trees,
        model_n,
        measured_p,
        measured_n,
        center,
        scale_length,
        cos_gate,
        config,
    )

    # Multi-start: the nominal pose and the best rotations of C about its own
    # origin on a coarse grid (a rotation error moves far points by more than
    # a link's width, which is a different local minimum for ICP; a
    # translation error of a few cm is within the basin).
    # Every start runs the coarse stages (gates above point_to_point_above,
    # at least the first); the one explaining most points runs the rest.
    stages = list(config.correspondence_distances)
    n_coarse = max(1, sum(d > config.point_to_point_above for d in stages))
    starts = [(R, t)] + _coarse_rotation_starts(problem, R, t)
    best = None
    iterations = 0
    for R0, t0 in starts:
        R1, t1, n_iter = _icp(problem, R0, t0, stages[:n_coarse])
        iterations += n_iter
        score = _inlier_score(problem, R1, t1, stages[n_coarse - 1] / 2)
        if best is None or score > best[0]:
            best = (score, R1, t1)
    R, t, n_iter = _icp(problem, best[1], best[2], stages[n_coarse:])
    iterations += n_iter

    # Final gated, trimmed correspondences at the smallest gate.
    d_final = config.correspondence_distances[-1]
    rows = _correspondences(
        trees, model_n, measured_p, measured_n, R, t, d_final, cos_gate
    )
    masks = _trimmed_mask(rows, config.trim_fraction)
    H, _, count, sum_sq = _normal_equations(
        rows,
        masks,
        trees,
        model_n,
        measured_p,
        R,
        t,
        problem.center,
        problem.scale_length,
        np.inf,
    )
    inliers = np.array([int(np.count_nonzero(m)) for m in masks])
    for k in range(K):
        if inliers[k] < config.min_points_per_pose:
            raise CalibrationError(
                f"{pose_labels[k]}: after registration only {inliers[k]} "
                f"measured points match the arm model within "
                f"{d_final} m (need min_points_per_pose = "
                f"{config.min_points_per_pose}); the cloud near the arm at "
                f"this pose is mostly something else"
            )
    eigenvalues, eigenvectors = np.linalg.eigh(H / max(count, 1))
    if eigenvalues[0] < config.min_information:
        direction = eigenvectors[:, 0]
        kind = (
            "rotation"
            if np.linalg.norm(direction[:3]) > np.linalg.norm(direction[3:])
            else "translation"
        )
        axis = direction[:3] if kind == "rotation" else direction[3:]
        axis = axis / np.linalg.norm(axis)
        raise CalibrationError(
            f"the {K} poses ({', '.join(pose_labels)}) leave X_BS "
            f"unconstrained: smallest information eigenvalue "
            f"{eigenvalues[0]:.2e} < min_information = "
            f"{config.min_information} along a {kind} about/along "
            f"{np.round(axis, 3).tolist()} in B (the arm's partial "
            f"symmetry); add poses that present surfaces across that axis"
        )
    U, _, Vt = np.linalg.svd(R)  # re-orthonormalise
    X_BS = RigidTransform(RotationMatrix(U @ Vt), t)
    return CalibrationResult(
        X_BS=X_BS,
        rms_residual=float(np.sqrt(sum_sq / max(count, 1))),
        inliers_per_pose=inliers,
        cropped_points_per_pose=np.array(cropped),
        information_eigenvalues=eigenvalues,
        iterations=iterations,
    )


def pose_errors(X_BS_estimate, X_BS_true, p_B_workspace=None):
    """Errors of an estimate: translation [m], rotation angle [rad], and, if
    workspace points p_B (N, 3) are given, the RMS and max displacement [m]
    of those points when measured with the estimate instead of the truth
    (p_hat = X_BS_estimate X_BS_true^-1 p)."""
    X_err = X_BS_estimate @ X_BS_true.inverse()
    translation = float(
        np.linalg.norm(X_BS_estimate.translation() - X_BS_true.translation())
    )
    rotation = float(X_err.rotation().ToAngleAxis().angle())
    out = {"translation_m": translation, "rotation_rad": rotation}
    if p_B_workspace is not None:
        p = np.asarray(p_B_workspace, float)
        moved = p @ X_err.rotation().matrix().T + X_err.translation()
        d = np.linalg.norm(moved - p, axis=1)
        out["workspace_rms_m"] = float(np.sqrt(np.mean(d**2)))
        out["workspace_max_m"] = float(np.max(d))
    return out


@dataclasses.dataclass
class ArmCalibratorSystemConfig:
    """The capture schedule of :class:`ArmCameraCalibrator` plus the
    registration config."""

    registration: ArmCalibrationConfig = field(
        default_factory=ArmCalibrationConfig
    )
    # The i-th frame is captured at first_capture_time + i * capture_period
    # [s], once the arm has settled at pose i.
    first_capture_time: float = 0.5
    capture_period: float = 1.0
    num_poses: int = 6

    def validate(self):
        require_non_negative(self, "first_capture_time")
        require_positive(self, "capture_period")
        require(
            isinstance(self.num_poses, int) and self.num_poses >= 1,
            self,
            "num_poses",
            "must be an integer >= 1",
        )


class ArmCameraCalibrator(LeafSystem):
    """Captures the camera's cloud and the plant's joint state at K scheduled
    times and, after the K-th capture, estimates X_BS by
    :func:`register_camera_to_arm`.

    .. pydrake_system::

        name: ArmCameraCalibrator
        input_ports:
        - point_cloud_S
        - plant_positions
        output_ports:
        - X_BS
        - calibration_status

    - ``point_cloud_S`` (abstract ``PointCloud``): the camera's cloud [m] in
      its optical frame S (e.g. a DepthCamera's ``point_cloud_S``);
      non-finite points are ignored. The back-projection must match the
      renderer's pixel centres (see docs/calibration.md: a half-pixel offset
      becomes a rotation bias of X_BS).
    - ``plant_positions`` (vector, ``plant.num_positions()``): the full
      position vector q of ``plant`` [m, rad] at the time of capture.
    - ``X_BS`` (abstract ``RigidTransform``): the calibrated pose of C in the
      base frame B; equals ``X_BS_initial`` until the calibration is done.
    - ``calibration_status`` (vector, 5): [poses captured, done (0/1),
      RMS point-to-plane residual [m] (NaN until done), total inliers,
      smallest information eigenvalue (NaN until done)].

    A capture with a wrong-sized position vector or NaN positions raises
    ValueError naming the capture. Registration failures raise
    CalibrationError naming the pose (they stop the simulation: a camera
    that cannot be calibrated must not be used).
    """

    def __init__(
        self,
        plant,
        scene_graph_inspector,
        config,
        X_BS_initial,
        camera_name="camera",
    ):
        super().__init__()
        self._plant = plant
        self._config = validate_config(config)
        self._camera_name = camera_name
        self._X_BC_initial = RigidTransform(X_BS_initial)
        self._surface = sample_arm_surface(
            plant, scene_graph_inspector, config.registration
        )
        self._frame_B = resolve_base_frame(plant, config.registration)
        self._cloud_port = self.DeclareAbstractInputPort(
            "point_cloud_S", AbstractValue.Make(PointCloud())
        )
        self._positions_port = self.DeclareVectorInputPort(
            "plant_positions", plant.num_positions()
        )
        self._captures_index = self.DeclareAbstractState(
            AbstractValue.Make(())
        )
        self._result_index = self.DeclareAbstractState(
            AbstractValue.Make(_NoResult())
        )
        self.DeclareAbstractOutputPort(
            "X_BS",
            lambda: AbstractValue.Make(RigidTransform()),
            self.CalcX_BC,
            prerequisites_of_calc={
                self.abstract_state_ticket(self._result_index)
            },
        )
        self.DeclareVectorOutputPort(
            "calibration_status",
            5,
            self.CalcCalibrationStatus,
            prerequisites_of_calc={
                self.abstract_state_ticket(self._result_index),
                self.abstract_state_ticket(self._captures_index),
            },
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            config.capture_period, config.first_capture_time, self._Capture
        )

    def _Capture(self, context, state):
        captures = context.get_abstract_state(self._captures_index).get_value()
        if len(captures) >= self._config.num_poses:
            return
        label = (
            f"{self._camera_name} pose {len(captures)} "
            f"(t = {context.get_time():.3f} s)"
        )
        q = np.array(self._positions_port.Eval(context), float)
        if not np.all(np.isfinite(q)):
            raise ValueError(
                f"ArmCameraCalibrator {label}: plant_positions "
                f"contain non-finite values {q}"
            )
        cloud = self._cloud_port.Eval(context)
        p_SQ = (
            np.array(cloud.xyzs().T, float)
            if cloud.has_xyzs()
            else np.zeros((0, 3))
        )
        # A new tuple of read-only arrays: the state value is shared with
        # clones of the context (never appended to in place).
        q.setflags(write=False)
        p_SQ.setflags(write=False)
        captures = (*captures, (label, q, p_SQ))
        state.get_mutable_abstract_state(self._captures_index).set_value(
            captures
        )
        if len(captures) == self._config.num_poses:
            result = self.Calibrate(captures)
            state.get_mutable_abstract_state(self._result_index).set_value(
                result
            )

    def captures(self, context):
        """The (label, q, p_SQ) captures held in ``context`` so far."""
        return list(
            context.get_abstract_state(self._captures_index).get_value()
        )

    def registration_inputs(self, captures):
        """(model points, model normals, measured clouds, labels) of
        captures, the arguments of :func:`register_camera_to_arm`."""
        plant_context = self._plant.CreateDefaultContext()
        model_p, model_n, measured, labels = [], [], [], []
        for label, q, p_SQ in captures:
            self._plant.SetPositions(plant_context, q)
            p, n = self._surface.posed_in(
                self._plant, plant_context, self._frame_B
            )
            model_p.append(p)
            model_n.append(n)
            measured.append(p_SQ)
            labels.append(label)
        return model_p, model_n, measured, labels

    def Calibrate(self, captures):
        """Registers a list of (label, q, p_SQ) captures; returns the
        CalibrationResult (raises CalibrationError)."""
        model_p, model_n, measured, labels = self.registration_inputs(captures)
        return register_camera_to_arm(
            model_p,
            model_n,
            measured,
            self._X_BC_initial,
            self._config.registration,
            labels,
        )

    def CalcX_BC(self, context, output):
        result = context.get_abstract_state(self._result_index).get_value()
        output.set_value(
            result.X_BS
            if isinstance(result, CalibrationResult)
            else self._X_BC_initial
        )

    def CalcCalibrationStatus(self, context, output):
        captures = context.get_abstract_state(self._captures_index).get_value()
        result = context.get_abstract_state(self._result_index).get_value()
        if isinstance(result, CalibrationResult):
            output.SetFromVector(
                [
                    len(captures),
                    1.0,
                    result.rms_residual,
                    float(np.sum(result.inliers_per_pose)),
                    result.information_eigenvalues[0],
                ]
            )
        else:
            output.SetFromVector([len(captures), 0.0, np.nan, 0.0, np.nan])


class _NoResult:
    """Placeholder abstract state before the calibration has run."""
