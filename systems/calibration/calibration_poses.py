"""Choosing the K arm poses of the arm-as-target calibration (seed §3.3).

"In order to cover a wide field of view and to reduce ambiguities resulting
from partial symmetry of the arm, point clouds of several different arm poses
are incorporated in the registration process."

Criterion. The registration estimates six numbers (X_BS). Near the solution
its Gauss-Newton information matrix is H = sum_i J_i^T J_i over the visible
arm points, J_i = [((p_i - c) x n_i) / L, n_i] (rotation about a fixed centre
c scaled by a length L, so all six are in metres). A partial symmetry of the
arm (a cylindrical link turning about its axis or sliding along it, a flat
face sliding in its plane) is a direction in which one pose's H is (nearly)
singular. We therefore choose the poses greedily for **D-optimality**: each
next pose maximises log det of the per-point average information of the chosen
set (this is minus the log volume of the error ellipsoid, and it is -inf while
any direction is unconstrained, so poses that present surfaces across the
still-weak directions win). A secondary term rewards **coverage of the
image** (fraction of the cells of a coarse grid over the image that contain a
visible arm point), so the poses also spread over the camera's view, as the
seed asks. Candidates are random joint configurations inside a fraction of
the joint limits, kept only if enough arm points are visible (projected with
the nominal X_BS, normal facing the camera, front-most in a z-buffer) and, if
given, a collision check accepts them.
"""

import dataclasses

import numpy as np

from closerange.systems.common.config import (
    require,
    require_positive,
    validate_config,
)


@dataclasses.dataclass
class PoseSelectionConfig:
    """How the calibration poses are chosen (lengths in metres)."""

    num_poses: int = 6
    num_candidates: int = 150
    # Candidates are uniform in this fraction of each joint's range, centred
    # on the middle of the range.
    joint_range_fraction: float = 0.8
    # A candidate needs at least this many visible arm points (at the
    # selection image resolution below).
    min_visible_points: int = 150
    # Visibility is evaluated on the camera image downsampled by this factor.
    image_downsample: int = 4
    # z-buffer tolerance: a point within this of the front-most depth of its
    # pixel is visible [m].
    zbuffer_tolerance: float = 0.02
    # Image coverage grid (columns, rows) and the weight of the coverage
    # fraction against log det of the information.
    coverage_grid: list[int] = dataclasses.field(
        default_factory=lambda: [8, 6]
    )
    coverage_weight: float = 1.0
    # Candidates whose arm points (except those of the arm's first two
    # bodies, the base and the first link, which turn in place) come below
    # this height in the base frame are rejected [m] (e.g. the platform's
    # deck); None = no check.
    min_height: float | None = None
    seed: int = 0

    def validate(self):
        for name in (
            "num_poses",
            "num_candidates",
            "min_visible_points",
            "image_downsample",
        ):
            require(
                isinstance(getattr(self, name), int)
                and getattr(self, name) >= 1,
                self,
                name,
                "must be an integer >= 1",
            )
        require(
            self.num_candidates >= self.num_poses,
            self,
            "num_candidates",
            f"must be >= num_poses = {self.num_poses}",
        )
        require(
            0 < self.joint_range_fraction <= 1,
            self,
            "joint_range_fraction",
            "must be in (0, 1]",
        )
        require_positive(self, "zbuffer_tolerance")
        require(
            len(self.coverage_grid) == 2
            and all(isinstance(c, int) and c >= 1 for c in self.coverage_grid),
            self,
            "coverage_grid",
            "must be [columns, rows], integers >= 1",
        )
        require(
            self.coverage_weight >= 0, self, "coverage_weight", "must be >= 0"
        )


def visible_points(
    p_BQ,
    n_BQ,
    X_BS,
    camera_info,
    min_range,
    max_range,
    downsample=1,
    zbuffer_tolerance=0.02,
):
    """Which surface points a pinhole camera sees (approximately).

    A point is visible if it projects into the image, its z depth is in
    [min_range, max_range], its normal faces the camera, and it is within
    ``zbuffer_tolerance`` of the front-most such point of its (downsampled)
    pixel. Returns (mask (N,), pixel (N, 2) int of the downsampled image).
    Vectorised: a z-buffer by ``np.minimum.at``.
    """
    X_SB = X_BS.inverse()
    R = X_SB.rotation().matrix()
    p_S = p_BQ @ R.T + X_SB.translation()
    n_S = n_BQ @ R.T
    z = p_S[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (
            camera_info.focal_x() * p_S[:, 0] / z
            + camera_info.center_x()
            + 0.5
        ) / downsample
        v = (
            camera_info.focal_y() * p_S[:, 1] / z
            + camera_info.center_y()
            + 0.5
        ) / downsample
    width = int(np.ceil(camera_info.width() / downsample))
    height = int(np.ceil(camera_info.height() / downsample))
    candidate = (
        (z >= min_range)
        & (z <= max_range)
        & (u >= 0)
        & (u < width)
        & (v >= 0)
        & (v < height)
        & (np.einsum("ij,ij->i", n_S, p_S) < 0)
    )
    pixel = np.zeros((len(z), 2), dtype=int)
    pixel[candidate, 0] = u[candidate].astype(int)
    pixel[candidate, 1] = v[candidate].astype(int)
    flat = pixel[:, 1] * width + pixel[:, 0]
    zbuffer = np.full(width * height, np.inf)
    np.minimum.at(zbuffer, flat[candidate], z[candidate])
    visible = candidate.copy()
    visible[candidate] = (
        z[candidate] <= zbuffer[flat[candidate]] + zbuffer_tolerance
    )
    return visible, pixel


@dataclasses.dataclass
class PoseSelection:
    """Result of :func:`select_calibration_poses`.

    Attributes:
      positions: (K, n) the chosen full plant position vectors.
      candidate_indices: (K,) indices into the candidates, in choice order.
      visible_points: (K,) visible arm points per chosen pose (selection
        resolution).
      coverage: fraction of image cells covered by the chosen set.
      information_eigenvalues: (K, 6) eigenvalues of the average per-point
        information after each choice (ascending): the first rises from ~0
        as the symmetries are broken.
    """

    positions: np.ndarray
    candidate_indices: np.ndarray
    visible_points: np.ndarray
    coverage: float
    information_eigenvalues: np.ndarray


def _information(p_B, n_B, center, length):
    J = np.hstack([np.cross(p_B - center, n_B) / length, n_B])
    return J.T @ J


def select_calibration_poses(
    plant,
    surface,
    frame_B,
    arm_joint_names,
    q_default,
    X_BS_nominal,
    camera_info,
    min_range,
    max_range,
    config,
    collision_free=None,
):
    """Chooses ``config.num_poses`` arm configurations (see module doc).

    Args:
      plant: the finalized MultibodyPlant.
      surface: closerange.systems.calibration.arm_calibration.ArmModelSurface
      of the arm.
      frame_B: the base frame of X_BS.
      arm_joint_names: names of the (1-DoF) joints varied; each must have
        finite limits.
      q_default: (n,) full plant positions for all other joints.
      X_BS_nominal: the nominal camera pose in B.
      camera_info: the camera's CameraInfo (back-projection convention,
        pixel centres at integers + 0.5 in the renderer: see depth_camera).
      min_range, max_range: the camera's valid depth [m].
      collision_free: optional ``f(q) -> bool``; candidates with False are
        rejected (e.g. a SceneGraph check against the platform and props).

    Raises ValueError naming the problem if fewer than num_poses valid
    candidates exist.
    """
    validate_config(config)
    rng = np.random.default_rng(config.seed)
    context = plant.CreateDefaultContext()
    joints = [plant.GetJointByName(name) for name in arm_joint_names]
    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    for name, lo, hi in zip(arm_joint_names, lower, upper):
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(
                f"select_calibration_poses: joint {name!r} has "
                f"no finite limits [{lo}, {hi}]"
            )
    mid, half = (
        (lower + upper) / 2,
        (upper - lower) / 2 * config.joint_range_fraction,
    )
    indices = [j.position_start() for j in joints]
    first_body_points = sum(len(p) for p in surface.p_LQ[:2])

    candidates, infos, counts, cells = [], [], [], []
    all_visible = []
    columns, rows = config.coverage_grid
    width = int(np.ceil(camera_info.width() / config.image_downsample))
    height = int(np.ceil(camera_info.height() / config.image_downsample))
    rejected = {"collision": 0, "height": 0, "visibility": 0}
    for _ in range(config.num_candidates):
        q = np.array(q_default, float).copy()
        q[indices] = mid + half * rng.uniform(-1, 1, len(indices))
        plant.SetPositions(context, q)
        p_B, n_B = surface.posed_in(plant, context, frame_B)
        if (
            config.min_height is not None
            and np.min(p_B[first_body_points:, 2]) < config.min_height
        ):
            rejected["height"] += 1
            continue
        if collision_free is not None and not collision_free(q):
            rejected["collision"] += 1
            continue
        visible, pixel = visible_points(
            p_B,
            n_B,
            X_BS_nominal,
            camera_info,
            min_range,
            max_range,
            config.image_downsample,
            config.zbuffer_tolerance,
        )
        if np.count_nonzero(visible) < config.min_visible_points:
            rejected["visibility"] += 1
            continue
        cell = (pixel[visible, 0] * columns // width) * rows + pixel[
            visible, 1
        ] * rows // height
        candidates.append(q)
        counts.append(int(np.count_nonzero(visible)))
        cells.append(set(np.unique(cell).tolist()))
        all_visible.append((p_B[visible], n_B[visible]))
    if len(candidates) < config.num_poses:
        raise ValueError(
            f"select_calibration_poses: only {len(candidates)} of "
            f"{config.num_candidates} candidate poses are usable (rejected: "
            f"{rejected}); need num_poses = {config.num_poses}. Is the arm "
            f"in the camera's view (X_BS_nominal, ranges "
            f"[{min_range}, {max_range}] m)?"
        )
    stacked = np.vstack([p for p, _ in all_visible])
    center = stacked.mean(axis=0)
    length = max(
        float(np.sqrt(np.mean(np.sum((stacked - center) ** 2, axis=1)))), 1e-3
    )
    for p_B, n_B in all_visible:
        infos.append(_information(p_B, n_B, center, length) / len(p_B))

    chosen, eigenvalues = [], []
    H_sum = np.zeros((6, 6))
    covered = set()
    total_cells = columns * rows
    for _ in range(config.num_poses):
        best, best_score = None, -np.inf
        for k in range(len(candidates)):
            if k in chosen:
                continue
            H = (H_sum + infos[k]) / (len(chosen) + 1)
            sign, logdet = np.linalg.slogdet(H + 1e-12 * np.eye(6))
            coverage = len(covered | cells[k]) / total_cells
            score = logdet + config.coverage_weight * coverage
            if score > best_score:
                best, best_score = k, score
        chosen.append(best)
        H_sum += infos[best]
        covered |= cells[best]
        eigenvalues.append(np.linalg.eigvalsh(H_sum / len(chosen)))
    return PoseSelection(
        positions=np.array([candidates[k] for k in chosen]),
        candidate_indices=np.array(chosen),
        visible_points=np.array([counts[k] for k in chosen]),
        coverage=len(covered) / total_cells,
        information_eigenvalues=np.array(eigenvalues),
    )
