"""The conventional baseline of seed §3.3: a planar calibration target.

"Unlike a conventional calibration method used for comparison, the proposed
approach achieves the accuracy required for the Realtime URDF Filter."

A rectangular plate (checkerboard-sized, known size) stands at a known pose
X_BT in the base frame, where it can be placed: away from the arm, in the
camera's view. From one depth image we fit the plate's plane (RANSAC, then a
least-squares refit) and its edges (the plate's boundary pixels projected into
the plane, a rectangle of the known size fitted to them with a robust loss),
which gives X_ST and hence X_BS = X_BT X_ST^-1. Depth noise and the pixel
footprint at the plate's range limit this; its rotation error is then
magnified by the lever arm from the plate to the arm's workspace, which is
the seed's point.

Plate frame T: origin at the centre of the front face, z its normal
(the face towards the camera), x along ``width``, y along ``height``.
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.optimize import least_squares

from closerange.systems.common.config import (
    require,
    require_positive,
    validate_config,
)


@dataclasses.dataclass
class PlateTargetConfig:
    """The plate and its fit (lengths in metres)."""

    width: float = 0.60
    height: float = 0.45
    thickness: float = 0.01
    # Points farther than this from the expected plate (posed with the guess)
    # are not considered [m].
    crop_margin: float = 0.15
    ransac_iterations: int = 200
    plane_inlier_distance: float = 0.012
    # Plate pixels lie within this of the fitted plane [m].
    segmentation_band: float = 0.06
    seed: int = 0

    def validate(self):
        require_positive(
            self,
            "width",
            "height",
            "thickness",
            "crop_margin",
            "plane_inlier_distance",
            "segmentation_band",
        )
        require(
            isinstance(self.ransac_iterations, int)
            and self.ransac_iterations >= 1,
            self,
            "ransac_iterations",
            "must be an integer >= 1",
        )


def plate_sdf(config, name="calibration_plate"):
    """An SDFormat string of the plate (a box, front face at z = 0, weld
    it), visual only."""
    return f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="{name}">
  <link name="plate">
    <visual name="v"><pose>0 0 {-config.thickness / 2} 0 0 0</pose>
      <geometry><box>
        <size>{config.width} {config.height} {config.thickness}</size>
      </box></geometry>
      <material><diffuse>0.9 0.9 0.9 1</diffuse></material></visual>
  </link></model></sdf>"""


def back_project(depth, camera_info):
    """(H, W, 3) points [m] in S of a z-depth image (NaN where invalid), with
    the back-projection convention of ``camera_info`` (integer pixel
    centres, as
    closerange.systems.perception.depth_camera.DepthCameraConfig.camera_info)."""
    z = np.array(depth, dtype=float)
    z[~(np.isfinite(z) & (z > 0))] = np.nan
    v, u = np.mgrid[0 : z.shape[0], 0 : z.shape[1]]
    return np.dstack(
        [
            (u - camera_info.center_x()) * z / camera_info.focal_x(),
            (v - camera_info.center_y()) * z / camera_info.focal_y(),
            z,
        ]
    )


def _fit_plane(points):
    centroid = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, Vt[2]


def estimate_X_CT(depth, camera_info, X_ST_guess, config):
    """The plate's pose in S (the camera frame) from one depth image.

    Raises ValueError naming the reason if the plate is not found (too few
    points near the expected plate, no dominant plane, too few edge pixels).
    """
    validate_config(config)
    P = back_project(depth, camera_info)
    H, W, _ = P.shape
    flat = P.reshape(-1, 3)
    valid = np.all(np.isfinite(flat), axis=1)
    X_TS = X_ST_guess.inverse()
    p_T = flat @ X_TS.rotation().matrix().T + X_TS.translation()
    m = config.crop_margin
    near = (
        valid
        & (np.abs(p_T[:, 0]) < config.width / 2 + m)
        & (np.abs(p_T[:, 1]) < config.height / 2 + m)
        & (np.abs(p_T[:, 2]) < m)
    )
    candidates = np.nonzero(near)[0]
    if len(candidates) < 50:
        raise ValueError(
            f"plate target: only {len(candidates)} pixels near "
            f"the expected plate; is it in view?"
        )
    rng = np.random.default_rng(config.seed)
    pts = flat[candidates]
    best_inliers = None
    for _ in range(config.ransac_iterations):
        sample = pts[rng.choice(len(pts), 3, replace=False)]
        normal = np.cross(sample[1] - sample[0], sample[2] - sample[0])
        if np.linalg.norm(normal) < 1e-9:
            continue
        normal /= np.linalg.norm(normal)
        inliers = (
            np.abs((pts - sample[0]) @ normal) < config.plane_inlier_distance
        )
        if best_inliers is None or inliers.sum() > best_inliers.sum():
            best_inliers = inliers
    centroid, normal = _fit_plane(pts[best_inliers])
    # Refit on the points of the final plane (one more pass, tighter).
    inliers = np.abs((pts - centroid) @ normal) < config.plane_inlier_distance
    centroid, normal = _fit_plane(pts[inliers])
    if normal @ centroid > 0:  # the front face's normal points at the camera
        normal = -normal
    # Segmentation: plate pixels are near the expected plate and within
    # segmentation_band of the fitted plane (wider than the depth noise at
    # the plate's range); its edge pixels are those with a 4-neighbour that
    # is background, i.e. invalid or farther than the plane by the band
    # (a depth silhouette, not a noisy interior pixel).
    signed = np.full(H * W, np.nan)
    signed[valid] = (flat[valid] - centroid) @ normal
    band = config.segmentation_band
    plate_mask = np.zeros(H * W, bool)
    plate_mask[candidates] = np.abs(signed[candidates]) < band
    plate_mask = plate_mask.reshape(H, W)
    behind = (~valid | (signed < -band)).reshape(H, W)
    padded = np.pad(behind, 1, constant_values=True)
    boundary = plate_mask & (
        padded[:-2, 1:-1]
        | padded[2:, 1:-1]
        | padded[1:-1, :-2]
        | padded[1:-1, 2:]
    )
    edge_points = P[boundary]
    if len(edge_points) < 20:
        raise ValueError(f"plate target: only {len(edge_points)} edge pixels")
    # In-plane basis: x along the guess's x projected into the plane.
    x_guess = X_ST_guess.rotation().matrix()[:, 0]
    e1 = x_guess - (x_guess @ normal) * normal
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    uv = np.column_stack(
        [(edge_points - centroid) @ e1, (edge_points - centroid) @ e2]
    )
    # Boundary pixel centres lie on average half a pixel footprint inside
    # the true edge, on every side: fit a rectangle one footprint smaller.
    footprint = float(np.nanmedian(edge_points[:, 2])) / camera_info.focal_x()
    half = np.array([config.width - footprint, config.height - footprint]) / 2

    def residuals(x):
        c, s = np.cos(x[0]), np.sin(x[0])
        d = uv - x[1:3]
        local = np.column_stack(
            [c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]
        )
        q = np.abs(local) - half
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        return outside + np.minimum(np.max(q, axis=1), 0)

    p_guess = X_ST_guess.translation()
    x0 = np.array([0.0, (p_guess - centroid) @ e1, (p_guess - centroid) @ e2])
    fit = least_squares(residuals, x0, loss="soft_l1", f_scale=footprint)
    theta, cu, cv = fit.x
    # Every side must be seen as a silhouette along most of its length (a
    # plate partly occluded, or cut by the image border, would otherwise give
    # a rectangle fitted to three sides: a silent error).
    c, s_ = np.cos(theta), np.sin(theta)
    d = uv - [cu, cv]
    local = np.column_stack(
        [c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1]]
    )
    for axis, side_name in ((0, "x"), (1, "y")):
        other = 1 - axis
        for sign in (-1, 1):
            near_side = (
                np.abs(local[:, axis] - sign * half[axis]) < 2 * footprint
            ) & (np.abs(local[:, other]) < half[other])
            expected = 2 * half[other] / footprint
            if np.count_nonzero(near_side) < 0.5 * expected:
                raise ValueError(
                    f"plate target: the {'+' if sign > 0 else '-'}{side_name}"
                    f" edge is seen along only {np.count_nonzero(near_side)}"
                    f" of ~{expected:.0f} pixels; the plate is occluded or "
                    f"cut by the image border"
                )
    on_edge = np.mean(np.abs(residuals(fit.x)) < 2 * footprint)
    if on_edge < 0.5:
        raise ValueError(
            f"plate target: only {on_edge:.0%} of the {len(uv)} edge pixels "
            f"lie within 2 px of the fitted {config.width} x {config.height} "
            f"m rectangle; the plate is occluded or not the expected size"
        )
    x_axis = np.cos(theta) * e1 + np.sin(theta) * e2
    y_axis = np.cross(normal, x_axis)
    R_ST = RotationMatrix(np.column_stack([x_axis, y_axis, normal]))
    # The fitted plane is the front face (z_T = 0 by the frame definition).
    p_ST = centroid + cu * e1 + cv * e2
    return RigidTransform(R_ST, p_ST)


def calibrate_with_plate(depth, camera_info, X_BT, X_BS_guess, config):
    """X_BS from one depth image of the plate at the known pose X_BT."""
    X_ST = estimate_X_CT(
        depth, camera_info, X_BS_guess.inverse() @ X_BT, config
    )
    return X_BT @ X_ST.inverse()
