"""Analytic ray casting of simple scenes into ClassifiedRays.

Used by the octree tests: exact ranges to boxes, spheres, vertical
cylinders and planes, with the class of the first hit (robot or obstacle)
known by construction. Independent of the fuser and of Drake's renderer.
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
    ClassifiedRays,
)


@dataclasses.dataclass
class Shape:
    kind: str  # "box" | "sphere" | "cylinder_z" | "plane_z"
    params: tuple  # box: (lo3, hi3); sphere: (c3, r);
    #                           cylinder_z: (cx, cy, r, z0, z1); plane_z: (z,)
    is_robot: bool = False


def pinhole_directions(width, height, fov_x_deg, fov_y_deg):
    """Unit ray directions (row-major pixels) of a pinhole camera, z forward,
    x right, y down (Drake's camera frame convention)."""
    fx = width / 2 / np.tan(np.radians(fov_x_deg) / 2)
    fy = height / 2 / np.tan(np.radians(fov_y_deg) / 2)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack(
        [(u - width / 2) / fx, (v - height / 2) / fy, np.ones_like(u)], axis=-1
    ).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def laser_directions(n_beams, fov_deg):
    """Planar scanner beams in the sensor's x-y plane, centred on +x."""
    a = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, n_beams))
    return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)


def look_at(p_WS, p_Wtarget, up_W=(0, 0, 1)):
    """Pose of a camera frame (z forward, y down) at p_WS looking at a
    point."""
    z = np.asarray(p_Wtarget, float) - p_WS
    z /= np.linalg.norm(z)
    x = np.cross(z, up_W)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0, 0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p_WS)


def _hit_box(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        ta = (lo - o) * inv
        tb = (hi - o) * inv
    ta = np.where(np.isnan(ta), -np.inf, ta)
    tb = np.where(np.isnan(tb), np.inf, tb)
    t0 = np.max(np.minimum(ta, tb), axis=1)
    t1 = np.min(np.maximum(ta, tb), axis=1)
    t = np.where(t0 > 0, t0, t1)
    return np.where((t1 >= t0) & (t > 0), t, np.inf)


def _hit_sphere(o, d, c, r):
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    s = np.sqrt(np.maximum(disc, 0))
    t = np.where(-b - s > 0, -b - s, -b + s)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _hit_cylinder_z(o, d, cx, cy, r, z0, z1):
    ox, oy = o[0] - cx, o[1] - cy
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = d[:, 0] * ox + d[:, 1] * oy
    cc = ox * ox + oy * oy - r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * cc
        t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    z = o[2] + d[:, 2] * t
    side = np.where(
        (disc >= 0) & (a > 1e-12) & (t > 0) & (z >= z0) & (z <= z1), t, np.inf
    )
    caps = np.full(len(d), np.inf)
    for zc in (z0, z1):
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (zc - o[2]) / d[:, 2]
            x = o[0] + d[:, 0] * tc - cx
            y = o[1] + d[:, 1] * tc - cy
            ok = (tc > 0) & (x * x + y * y <= r * r)
        caps = np.where(ok, np.minimum(caps, tc), caps)
    return np.minimum(side, caps)


def _hit_plane_z(o, d, z):
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[2]) / d[:, 2]
    return np.where(t > 0, t, np.inf)


def cast(
    shapes,
    X_WS,
    directions_S,
    min_range,
    max_range,
    time=0.0,
    name="sensor",
    image_shape=(1, 0),
    invalid_fraction=0.0,
    noise_sigma=0.0,
    rng=None,
):
    """ClassifiedRays of a sensor at X_WS in a scene of ``shapes`` (world
    frame). Rays with no hit in [min_range, max_range] are INVALID (no
    return); ``invalid_fraction`` more are made INVALID at random; a
    Gaussian range noise of ``noise_sigma`` [m] is added to valid rays
    (their class stays the class of the true first hit)."""
    o = X_WS.translation()
    d_W = directions_S @ X_WS.rotation().matrix().T
    best = np.full(len(d_W), np.inf)
    robot = np.zeros(len(d_W), bool)
    for s in shapes:
        if s.kind == "box":
            t = _hit_box(
                o, d_W, np.asarray(s.params[0]), np.asarray(s.params[1])
            )
        elif s.kind == "sphere":
            t = _hit_sphere(o, d_W, np.asarray(s.params[0]), s.params[1])
        elif s.kind == "cylinder_z":
            t = _hit_cylinder_z(o, d_W, *s.params)
        elif s.kind == "plane_z":
            t = _hit_plane_z(o, d_W, s.params[0])
        else:
            raise ValueError(s.kind)
        closer = t < best
        best = np.where(closer, t, best)
        robot = np.where(closer, s.is_robot, robot)
    ranges = best.copy()
    if noise_sigma > 0:
        ranges = ranges + rng.normal(0, noise_sigma, len(ranges))
    valid = (ranges >= min_range) & (ranges <= max_range)
    if invalid_fraction > 0:
        valid &= rng.random(len(ranges)) >= invalid_fraction
    classes = np.where(robot, ROBOT, OBSTACLE).astype(np.uint8)
    classes[~valid] = INVALID
    ranges = np.where(valid, ranges, np.nan)
    if image_shape == (1, 0):
        image_shape = (1, len(ranges))
    return ClassifiedRays(
        np.ascontiguousarray(directions_S),
        ranges,
        classes,
        float(min_range),
        float(max_range),
        float(time),
        name,
        image_shape,
    )
