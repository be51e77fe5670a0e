"""Exact ray casting against Drake primitives, per pixel, in numba.

The depth self-filter needs the depth of the *unpadded* robot only on the
few pixels seen through the padded robot's shell (z_m > z_p + 2·padding +
τ, see :mod:`closerange.systems.perception.self_filter`). Rendering the
unpadded robot with VTK
costs ≈ 10 ms per 640 × 480 frame on a CPU renderer (its finely tessellated
capsules and spheres); casting just those pixels' rays against the robot's
primitives costs well under a millisecond and is exact (VTK's tessellation
lies up to r(1 − cos(π/50)) ≈ 0.002 r inside the true surface).

Shapes (in their frame G, Drake's conventions): Box (half extents),
Sphere, Ellipsoid (semi-axes), Cylinder and Capsule (radius, half length,
along z). A ray is o + t·d with d's camera-frame z component 1, so t is
the z depth.
"""

from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

from closerange.systems.common.config import ConfigError

KIND_BOX, KIND_SPHERE, KIND_ELLIPSOID, KIND_CYLINDER, KIND_CAPSULE = range(5)


def primitive_parameters(shape):
    """(kind, (3,) parameters) of a primitive; ConfigError for a mesh or
    any other shape (no exact ray cast)."""
    if isinstance(shape, Box):
        return KIND_BOX, 0.5 * np.array(
            [shape.width(), shape.depth(), shape.height()]
        )
    if isinstance(shape, Sphere):
        return KIND_SPHERE, np.array([shape.radius(), 0.0, 0.0])
    if isinstance(shape, Ellipsoid):
        return KIND_ELLIPSOID, np.array([shape.a(), shape.b(), shape.c()])
    if isinstance(shape, Cylinder):
        return KIND_CYLINDER, np.array(
            [shape.radius(), 0.5 * shape.length(), 0.0]
        )
    if isinstance(shape, Capsule):
        return KIND_CAPSULE, np.array(
            [shape.radius(), 0.5 * shape.length(), 0.0]
        )
    raise ConfigError(f"ray cast: unsupported shape {type(shape).__name__}")


def half_extents(kind, prm):
    """(3,) half extents of the primitive's bounding box in G."""
    if kind == KIND_BOX or kind == KIND_ELLIPSOID:
        return np.asarray(prm, dtype=float)
    if kind == KIND_SPHERE:
        return np.full(3, float(prm[0]))
    if kind == KIND_CYLINDER:
        return np.array([prm[0], prm[0], prm[1]], dtype=float)
    return np.array([prm[0], prm[0], prm[0] + prm[1]], dtype=float)


_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
    dtype=float,
)


def ray_slope_bounds(R_CG, p_CG, extents, near):
    """(n, 4) [x/z min, x/z max, y/z min, y/z max] of the camera rays that
    can meet each primitive's bounding box (R_CG (n, 3, 3), p_CG (n, 3),
    half ``extents`` (n, 3)): the box's corners projected (a convex set
    projects to the hull of its corners' projections), or all rays (±inf)
    for a box not entirely beyond ``near``."""
    corners_G = _CORNER_SIGNS[None, :, :] * extents[:, None, :]
    corners_C = p_CG[:, None, :] + np.einsum("gij,gkj->gki", R_CG, corners_G)
    z = corners_C[:, :, 2]
    bounds = np.empty((len(extents), 4))
    bounds[:, [0, 2]] = -np.inf
    bounds[:, [1, 3]] = np.inf
    ahead = (z > near).all(axis=1)
    if ahead.any():
        sx = corners_C[ahead, :, 0] / z[ahead]
        sy = corners_C[ahead, :, 1] / z[ahead]
        bounds[ahead] = np.stack(
            [sx.min(1), sx.max(1), sy.min(1), sy.max(1)], axis=1
        )
    return bounds


# [m] Margin of the depth culling (box_depth_bounds): far above the
# rounding of a computed ray depth (≈ 1e-8 m at a grazing ray: sqrt(eps)
# of the depth), so a culled pixel could never have been written or hit.
_DEPTH_EPS = 1e-5


def box_depth_bounds(R_CG, p_CG, extents):
    """(n, 2) [z min, z max] in C of each primitive's bounding box (R_CG
    (n, 3, 3), p_CG (n, 3), half ``extents`` (n, 3)), widened by
    _DEPTH_EPS: every surface point's z depth (a ray's t) lies within."""
    corners_G = _CORNER_SIGNS[None, :, :] * extents[:, None, :]
    z = p_CG[:, None, 2] + np.einsum("gj,gkj->gk", R_CG[:, 2, :], corners_G)
    return np.stack([z.min(1) - _DEPTH_EPS, z.max(1) + _DEPTH_EPS], axis=1)


def front_planes(kinds, params, R_CG, p_CG):
    """(n, 4) rows [n, h]: primitive g (posed by R_CG[g], p_CG[g]) lies
    in the half-space n·p_C >= h, n the unit direction from the camera to
    its centre, h = n·p_CG − support(n) − _DEPTH_EPS (every primitive is
    symmetric about its centre; a box or an ellipsoid by its bounding
    box's support). A ray (x, y, 1) with n·d > 0 meets it at z depths
    t >= h / (n·d) only."""
    dist = np.linalg.norm(p_CG, axis=1)
    n = p_CG / np.where(dist > 0.0, dist, 1.0)[:, None]
    # n in G: the components along the primitive's axes.
    n_G = np.abs(np.einsum("gji,gj->gi", R_CG, n))
    r, L = params[:, 0], params[:, 1]
    support = np.where(
        kinds == KIND_SPHERE,
        r,
        np.where(
            kinds == KIND_CAPSULE,
            r + L * n_G[:, 2],
            np.where(
                kinds == KIND_CYLINDER,
                L * n_G[:, 2]
                + r * np.sqrt(np.maximum(0.0, 1.0 - n_G[:, 2] ** 2)),
                np.einsum("gi,gi->g", n_G, np.abs(params)),
            ),
        ),
    )
    h = np.einsum("gi,gi->g", n, p_CG) - support - _DEPTH_EPS
    # The camera at the centre: no bound.
    h = np.where(dist > 0.0, h, -np.inf)
    return np.column_stack([n, h])


@njit(cache=True)
def _sphere_interval(ox, oy, oz, dx, dy, dz, r):
    a = dx * dx + dy * dy + dz * dz
    b = ox * dx + oy * dy + oz * dz
    c = ox * ox + oy * oy + oz * oz - r * r
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf, -np.inf
    s = np.sqrt(disc)
    return (-b - s) / a, (-b + s) / a


@njit(cache=True)
def _tube_interval(ox, oy, dx, dy, r):
    """Ray interval inside the infinite cylinder x² + y² <= r²."""
    a = dx * dx + dy * dy
    c = ox * ox + oy * oy - r * r
    if a < 1e-300:
        if c > 0.0:
            return np.inf, -np.inf
        return -np.inf, np.inf
    b = ox * dx + oy * dy
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf, -np.inf
    s = np.sqrt(disc)
    return (-b - s) / a, (-b + s) / a


@njit(cache=True)
def _slab_interval(o, d, h):
    """Ray interval inside |x| <= h along one axis."""
    if abs(d) < 1e-300:
        if abs(o) > h:
            return np.inf, -np.inf
        return -np.inf, np.inf
    t0 = (-h - o) / d
    t1 = (h - o) / d
    if t0 > t1:
        return t1, t0
    return t0, t1


@njit(cache=True)
def ray_interval(kind, p0, p1, p2, ox, oy, oz, dx, dy, dz):
    """(t_enter, t_exit) of the ray o + t d (in G) through the convex
    primitive with parameters (p0, p1, p2) (see primitive_parameters);
    t_enter > t_exit if it misses."""
    if kind == KIND_BOX:
        t0, t1 = _slab_interval(ox, dx, p0)
        a0, a1 = _slab_interval(oy, dy, p1)
        t0, t1 = max(t0, a0), min(t1, a1)
        a0, a1 = _slab_interval(oz, dz, p2)
        return max(t0, a0), min(t1, a1)
    if kind == KIND_SPHERE:
        return _sphere_interval(ox, oy, oz, dx, dy, dz, p0)
    if kind == KIND_ELLIPSOID:
        return _sphere_interval(
            ox / p0, oy / p1, oz / p2, dx / p0, dy / p1, dz / p2, 1.0
        )
    r, h = p0, p1
    t0, t1 = _tube_interval(ox, oy, dx, dy, r)
    a0, a1 = _slab_interval(oz, dz, h)
    t0, t1 = max(t0, a0), min(t1, a1)
    if kind == KIND_CYLINDER:
        return t0, t1
    # Capsule: convex union of the tube section and the two end spheres.
    for zc in (h, -h):
        a0, a1 = _sphere_interval(ox, oy, oz - zc, dx, dy, dz, r)
        if a0 <= a1:
            if t0 > t1:
                t0, t1 = a0, a1
            else:
                t0, t1 = min(t0, a0), max(t1, a1)
    return t0, t1


@njit(cache=True)
def first_hit_depths(kinds, params, R_GC, p_GC, rays_C, near, far, slopes):
    """(m,) z depths of the first surface of any primitive along each
    camera ray ``rays_C`` (m, 3) (z component 1, from the camera origin),
    surfaces closer than ``near`` clipped away (then the far side of a
    shape the near plane cuts is what a renderer without culling shows);
    +inf if none within ``far``. ``slopes``: per primitive the (x/z, y/z)
    range of rays that can meet it (:func:`ray_slope_bounds`), to skip the
    exact test. Primitives outer, rays inner: no per-ray call overhead."""
    m = rays_C.shape[0]
    best = np.full(m, np.inf)
    for g in range(kinds.size):
        kind = kinds[g]
        p0, p1, p2 = params[g, 0], params[g, 1], params[g, 2]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        r00, r01, r02 = R_GC[g, 0, 0], R_GC[g, 0, 1], R_GC[g, 0, 2]
        r10, r11, r12 = R_GC[g, 1, 0], R_GC[g, 1, 1], R_GC[g, 1, 2]
        r20, r21, r22 = R_GC[g, 2, 0], R_GC[g, 2, 1], R_GC[g, 2, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        for j in range(m):
            ux, uy, uz = rays_C[j, 0], rays_C[j, 1], rays_C[j, 2]
            if ux < s0 or ux > s1 or uy < s2 or uy > s3:
                continue
            t0, t1 = ray_interval(
                kind,
                p0,
                p1,
                p2,
                ox,
                oy,
                oz,
                r00 * ux + r01 * uy + r02 * uz,
                r10 * ux + r11 * uy + r12 * uz,
                r20 * ux + r21 * uy + r22 * uz,
            )
            if t0 > t1:
                continue
            t = t0 if t0 >= near else t1
            if near <= t <= far and t < best[j]:
                best[j] = t
    return best


@njit(cache=True)
def _capsule_entry(r, h, ox, oy, oz, dx, dy, dz):
    """(t, ok): where the ray o + t d (in G) enters the capsule (axis z,
    half length h, radius r) when that is its first surface, as
    ray_interval's t_enter: if the ray enters the infinite tube within
    |z| <= h that is the entry (the end balls lie inside the tube); above
    (below) it, the entry is the top (bottom) ball's. ok false: missed, or
    a ray along the axis (ask ray_interval)."""
    a = dx * dx + dy * dy
    if a < 1e-300:
        return np.nan, False
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r * r
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf, False
    t = (-b - np.sqrt(disc)) / a
    z = oz + t * dz
    if abs(z) <= h:
        return t, True
    zc = h if z > h else -h
    s0, s1 = _sphere_interval(ox, oy, oz - zc, dx, dy, dz, r)
    if s0 > s1:
        return np.inf, False
    return s0, True


# [m] Cover balls' growth: a ray grazing a primitive where a ball's
# sphere touches it (a cylinder's rim) stays inside despite rounding.
_COVER_MARGIN = 1e-7


def cover_spheres(kind, prm):
    """(k, 4) spheres (centre in G, radius) whose union contains the
    primitive. A cylinder (radius r, half length L) as k balls of radius
    √(r² + (L/k)²) centred along its axis (a point at radial distance <= r
    lies within L/k along the axis of a centre), k = ⌈3L/r⌉ ≤ 16 (radius
    at most 1.054 r below the cap); a capsule as its cylinder's balls plus
    its two end balls (radius r); a sphere itself; a box or an ellipsoid
    its bounding ball. Radii grown by _COVER_MARGIN. Tight balls keep a
    row's span (:func:`_row_span`) close to the primitive's silhouette."""
    if kind == KIND_CAPSULE or kind == KIND_CYLINDER:
        r, L = float(prm[0]), float(prm[1])
        k = int(min(16, max(1, np.ceil(3.0 * L / max(r, 1e-9)))))
        z = -L + (2 * np.arange(k) + 1) * L / k
        rho = np.full(k, np.hypot(r, L / k))
        if kind == KIND_CAPSULE:
            z = np.concatenate([z, [-L, L]])
            rho = np.concatenate([rho, [r, r]])
        return np.column_stack(
            [np.zeros(z.size), np.zeros(z.size), z, rho + _COVER_MARGIN]
        )
    if kind == KIND_SPHERE:
        return np.array([[0.0, 0.0, 0.0, float(prm[0])]])
    if kind == KIND_ELLIPSOID:
        return np.array([[0.0, 0.0, 0.0, float(np.max(prm))]])
    return np.array([[0.0, 0.0, 0.0, float(np.linalg.norm(prm))]])


@njit(cache=True)
def _row_span(spheres_C, lo, hi, y):
    """[x_lo, x_hi] hull of the x = x/z slopes of the camera rays
    (x, y, 1) whose lines meet any of the balls (centre in C, radius),
    clipped to [lo, hi]; x_lo > x_hi if none. A ray's line meets the ball
    iff (c·d)² ≥ (|c|² − ρ²)|d|², a quadratic in x; the camera inside a
    ball (or an unbounded solution) gives the whole row."""
    x_lo = np.inf
    x_hi = -np.inf
    e = y * y + 1.0
    for i in range(spheres_C.shape[0]):
        cx, cy, cz, rho = (
            spheres_C[i, 0],
            spheres_C[i, 1],
            spheres_C[i, 2],
            spheres_C[i, 3],
        )
        A = cx * cx + cy * cy + cz * cz - rho * rho
        alpha = cx * cx - A
        if A <= 0.0 or alpha >= 0.0:
            return lo, hi
        b = cy * y + cz
        beta = cx * b
        gamma = b * b - A * e
        disc = beta * beta - alpha * gamma
        if disc < 0.0:
            continue
        sq = np.sqrt(disc)
        x_lo = min(x_lo, (-beta + sq) / alpha)
        x_hi = max(x_hi, (-beta - sq) / alpha)
    return max(x_lo, lo), min(x_hi, hi)


@njit(cache=True, inline="always")
def _sorted_span(values, lo, hi):
    """[i0, i1): the indices of the ascending ``values`` within [lo, hi]
    (±inf: open)."""
    i0 = np.searchsorted(values, lo) if lo > -np.inf else 0
    i1 = (
        np.searchsorted(values, hi, side="right")
        if hi < np.inf
        else values.size
    )
    return i0, i1


@njit(cache=True)
def cast_depth_image(
    z,
    ray_x,
    ray_y,
    kinds,
    params,
    R_GC,
    p_GC,
    near,
    far,
    min_depth,
    slopes,
    depths,
    planes,
    spheres_C,
    sphere_start,
):
    """Ray-casts primitives into the H × W float32 depth image ``z`` in
    place, keeping per pixel the nearer of its value and the primitives'
    first surface (:func:`first_hit_depths`' semantics: surfaces closer
    than the clipping ``near`` clipped away, none beyond ``far``), written
    as a renderer's depth image writes it: 0 (too close) below
    ``min_depth``. Pixel (v, u) casts the ray (ray_x[u], ray_y[v], 1)
    (ray_x, ray_y increasing). Primitive g visits only the pixels of its
    ``slopes`` rectangle (:func:`ray_slope_bounds`) whose rays' lines meet
    one of its cover balls spheres_C[sphere_start[g]:sphere_start[g + 1]]
    (centre in C, radius; :func:`cover_spheres`), a per-row span: the cost
    is about its screen area, not the image's. ``depths`` (n, 2): each
    primitive's z depth range (:func:`box_depth_bounds`); the primitives
    go nearest first and a pixel already at or nearer than a primitive's
    nearest possible value is not cast against it (the same minimum), nor
    one already nearer than the primitive's front plane on its ray
    (``planes`` (n, 4): :func:`front_planes`)."""
    for g in np.argsort(depths[:, 0], kind="mergesort"):
        kind = kinds[g]
        p0, p1, p2 = params[g, 0], params[g, 1], params[g, 2]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        r00, r01, r02 = R_GC[g, 0, 0], R_GC[g, 0, 1], R_GC[g, 0, 2]
        r10, r11, r12 = R_GC[g, 1, 0], R_GC[g, 1, 1], R_GC[g, 1, 2]
        r20, r21, r22 = R_GC[g, 2, 0], R_GC[g, 2, 1], R_GC[g, 2, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        balls = spheres_C[sphere_start[g] : sphere_start[g + 1]]
        # No value this primitive writes is below z_lo (float32 rounding
        # is monotone; below min_depth it writes 0).
        z_min = max(depths[g, 0], near)
        z_lo = np.float32(z_min) if z_min >= min_depth else np.float32(0.0)
        nx, ny, nz, h_front = (
            planes[g, 0],
            planes[g, 1],
            planes[g, 2],
            planes[g, 3],
        )
        v0, v1 = _sorted_span(ray_y, s2, s3)
        for v in range(v0, v1):
            uy = ray_y[v]
            x_lo, x_hi = _row_span(balls, s0, s1, uy)
            if x_lo > x_hi:
                continue
            u0, u1 = _sorted_span(ray_x, x_lo, x_hi)
            n_v = ny * uy + nz
            for u in range(u0, u1):
                z_vu = z[v, u]
                if z_vu <= z_lo:
                    continue
                ux = ray_x[u]
                # In front of the front plane (t >= h / (n·d) > z_vu, so
                # float32(t) >= z_vu; z_vu >= min_depth: no 0 written).
                nd = nx * ux + n_v
                if nd > 0.0 and z_vu >= min_depth and z_vu * nd <= h_front:
                    continue
                dx = r00 * ux + r01 * uy + r02
                dy = r10 * ux + r11 * uy + r12
                dz = r20 * ux + r21 * uy + r22
                t = np.nan
                if kind == KIND_CAPSULE:
                    # The common case in closed form: the entry alone.
                    t_in, ok = _capsule_entry(p0, p1, ox, oy, oz, dx, dy, dz)
                    if ok and t_in >= near:
                        t = t_in
                    elif not ok and t_in == np.inf:
                        continue
                if np.isnan(t):
                    t0, t1 = ray_interval(
                        kind, p0, p1, p2, ox, oy, oz, dx, dy, dz
                    )
                    if t0 > t1:
                        continue
                    t = t0 if t0 >= near else t1
                if near <= t <= far:
                    value = (
                        np.float32(t) if t >= min_depth else np.float32(0.0)
                    )
                    if value < z[v, u]:
                        z[v, u] = value


@njit(cache=True)
def on_any_surface_image(
    pixels,
    ray_x,
    ray_y,
    z,
    tol,
    kinds,
    params,
    R_GC,
    p_GC,
    near,
    far,
    slopes,
    depths,
    spheres_C,
    sphere_start,
):
    """:func:`on_any_surface` for the pixels ``pixels`` (m,) (row-major
    flat indices into the H × W image whose pixel (v, u) casts the ray
    (ray_x[u], ray_y[v], 1), sorted ascending), culled as in
    :func:`cast_depth_image`: primitive g visits only the listed pixels of
    its slope rectangle whose rays' lines meet one of its cover balls, and
    only those whose depth band z ± tol meets its z depth range ``depths``
    (:func:`box_depth_bounds`). Same result, element for element."""
    H = ray_y.size
    W = ray_x.size
    m = pixels.size
    hit = np.zeros(m, dtype=np.bool_)
    # row_start[v]: first listed pixel of row v.
    row_start = np.searchsorted(pixels, np.arange(H + 1) * W)
    for g in range(kinds.size):
        kind = kinds[g]
        p0, p1, p2 = params[g, 0], params[g, 1], params[g, 2]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        r00, r01, r02 = R_GC[g, 0, 0], R_GC[g, 0, 1], R_GC[g, 0, 2]
        r10, r11, r12 = R_GC[g, 1, 0], R_GC[g, 1, 1], R_GC[g, 1, 2]
        r20, r21, r22 = R_GC[g, 2, 0], R_GC[g, 2, 1], R_GC[g, 2, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        balls = spheres_C[sphere_start[g] : sphere_start[g + 1]]
        z_min, z_max = max(depths[g, 0], near), min(depths[g, 1], far)
        if z_min > z_max:
            continue  # no surface within [near, far]
        v0, v1 = _sorted_span(ray_y, s2, s3)
        for v in range(v0, v1):
            j0 = row_start[v]
            j1 = row_start[v + 1]
            if j0 == j1:
                continue
            uy = ray_y[v]
            x_lo, x_hi = _row_span(balls, s0, s1, uy)
            if x_lo > x_hi:
                continue
            u0, u1 = _sorted_span(ray_x, x_lo, x_hi)
            ja = j0 + np.searchsorted(pixels[j0:j1], v * W + u0)
            jb = j0 + np.searchsorted(pixels[j0:j1], v * W + u1)
            for j in range(ja, jb):
                if hit[j] or z[j] + tol[j] < z_min or z[j] - tol[j] > z_max:
                    continue
                ux = ray_x[pixels[j] - v * W]
                t0, t1 = ray_interval(
                    kind,
                    p0,
                    p1,
                    p2,
                    ox,
                    oy,
                    oz,
                    r00 * ux + r01 * uy + r02,
                    r10 * ux + r11 * uy + r12,
                    r20 * ux + r21 * uy + r22,
                )
                if t0 > t1:
                    continue
                t = t0 if t0 >= near else t1
                if near <= t <= far and abs(z[j] - t) <= tol[j]:
                    hit[j] = True
    return hit


@njit(cache=True)
def on_any_surface(
    kinds, params, R_GC, p_GC, rays_C, z, tol, near, far, slopes
):
    """(m,) bool: the point at z depth ``z[j]`` on ray ``rays_C[j]`` is
    within ``tol[j]`` (in z) of the near-side surface of *some* primitive
    the ray meets (not only the first: see
    closerange.systems.perception.self_filter). Rays,
    ``near``, ``far``, ``slopes`` as for :func:`first_hit_depths`."""
    m = rays_C.shape[0]
    hit = np.zeros(m, dtype=np.bool_)
    for g in range(kinds.size):
        kind = kinds[g]
        p0, p1, p2 = params[g, 0], params[g, 1], params[g, 2]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        r00, r01, r02 = R_GC[g, 0, 0], R_GC[g, 0, 1], R_GC[g, 0, 2]
        r10, r11, r12 = R_GC[g, 1, 0], R_GC[g, 1, 1], R_GC[g, 1, 2]
        r20, r21, r22 = R_GC[g, 2, 0], R_GC[g, 2, 1], R_GC[g, 2, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        for j in range(m):
            if hit[j]:
                continue
            ux, uy, uz = rays_C[j, 0], rays_C[j, 1], rays_C[j, 2]
            if ux < s0 or ux > s1 or uy < s2 or uy > s3:
                continue
            t0, t1 = ray_interval(
                kind,
                p0,
                p1,
                p2,
                ox,
                oy,
                oz,
                r00 * ux + r01 * uy + r02 * uz,
                r10 * ux + r11 * uy + r12 * uz,
                r20 * ux + r21 * uy + r22 * uz,
            )
            if t0 > t1:
                continue
            t = t0 if t0 >= near else t1
            if near <= t <= far and abs(z[j] - t) <= tol[j]:
                hit[j] = True
    return hit


# --------------------------------------------------------------------------
# Convex polytopes (a padded mesh: closerange.systems.common.mesh_geometry
# .bounding_polytope), as the intersection of half-spaces n·x <= b with
# their face polygons.


class Polytopes(NamedTuple):
    """Convex polytopes in their frames G, stacked: polytope g has the
    planes ``planes[plane_start[g]:plane_start[g + 1]]`` (rows [n, b],
    n·x <= b, n unit); plane p's face polygon is the vertices
    ``vertices[face_vertices[face_start[p]:face_start[p + 1]]]``
    (counter-clockwise seen from outside); polytope g's vertices are
    ``vertices[vertex_start[g]:vertex_start[g + 1]]``."""

    planes: np.ndarray  # (P, 4)
    plane_start: np.ndarray  # (n + 1,) int64
    vertices: np.ndarray  # (V, 3)
    vertex_start: np.ndarray  # (n + 1,) int64
    face_start: np.ndarray  # (P + 1,) int64
    face_vertices: np.ndarray  # (sum of face sizes,) int64


def stack_polytopes(polytopes):
    """:class:`Polytopes` from a list of mesh_geometry.Polytope."""
    planes, vertices, faces = [], [], []
    plane_start, vertex_start, face_start = [0], [0], [0]
    for poly in polytopes:
        v0 = vertex_start[-1]
        for face in poly.faces:
            faces.append(np.asarray(face, np.int64) + v0)
            face_start.append(face_start[-1] + len(face))
        planes.append(poly.planes)
        vertices.append(poly.vertices)
        plane_start.append(plane_start[-1] + len(poly.planes))
        vertex_start.append(v0 + len(poly.vertices))
    return Polytopes(
        planes=np.vstack(planes) if planes else np.zeros((0, 4)),
        plane_start=np.array(plane_start, np.int64),
        vertices=np.vstack(vertices) if vertices else np.zeros((0, 3)),
        vertex_start=np.array(vertex_start, np.int64),
        face_start=np.array(face_start, np.int64),
        face_vertices=(
            np.concatenate(faces) if faces else np.zeros(0, np.int64)
        ),
    )


def polytope_extents(polytopes):
    """(n, 3) centres and (n, 3) half extents of each polytope's
    bounding box in G."""
    n = len(polytopes.vertex_start) - 1
    centres = np.zeros((n, 3))
    half = np.zeros((n, 3))
    for g in range(n):
        v = polytopes.vertices[
            polytopes.vertex_start[g] : polytopes.vertex_start[g + 1]
        ]
        lo, hi = v.min(axis=0), v.max(axis=0)
        centres[g] = 0.5 * (lo + hi)
        half[g] = 0.5 * (hi - lo)
    return centres, half


@njit(cache=True)
def polytope_interval(planes, p0, p1, ox, oy, oz, dx, dy, dz):
    """(t_enter, t_exit) of the ray o + t d (in G) through the polytope of
    ``planes[p0:p1]``; t_enter > t_exit if it misses."""
    t0 = -np.inf
    t1 = np.inf
    for p in range(p0, p1):
        nx, ny, nz, b = planes[p, 0], planes[p, 1], planes[p, 2], planes[p, 3]
        den = nx * dx + ny * dy + nz * dz
        num = b - (nx * ox + ny * oy + nz * oz)
        if den == 0.0:
            if num < 0.0:
                return np.inf, -np.inf
            continue
        t = num / den
        if den < 0.0:
            if t > t0:
                t0 = t
        elif t < t1:
            t1 = t
        if t0 > t1:
            return t0, t1
    return t0, t1


_SPAN_EPS = 1e-9  # [1] slope: no crack between the faces of one polytope


@njit(cache=True)
def _write_depth(z, v, u, t, near, far, min_depth):
    if near <= t <= far:
        value = np.float32(t) if t >= min_depth else np.float32(0.0)
        if value < z[v, u]:
            z[v, u] = value


@njit(cache=True)
def cast_polytopes_depth_image(
    z, ray_x, ray_y, polytopes, R_GC, p_GC, near, far, min_depth
):
    """Ray-casts convex polytopes into the H × W float32 depth image ``z``
    in place, with :func:`cast_depth_image`'s semantics (pixel (v, u)
    casts the ray (ray_x[u], ray_y[v], 1); nearer value kept; surfaces
    closer than ``near`` clipped, none beyond ``far``; 0 below
    ``min_depth``). Polytope g is posed by R_GC[g], p_GC[g] (the camera in
    G). A polytope entirely beyond ``near`` is drawn face by face: each
    face the camera sees (camera outside its plane) is scan-converted
    over its projected polygon and each pixel gets the exact depth of its
    ray on the face's plane (one division), so the cost is the covered
    area, not the number of faces times pixels. One that reaches the near
    plane is cast ray by ray over the whole image (polytope_interval)."""
    H = ray_y.size
    W = ray_x.size
    n = polytopes.plane_start.size - 1
    planes = polytopes.planes
    verts = polytopes.vertices
    fstart = polytopes.face_start
    fverts = polytopes.face_vertices
    for g in range(n):
        R = R_GC[g]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        v0, v1 = polytopes.vertex_start[g], polytopes.vertex_start[g + 1]
        # Vertices in C: p_C = R^T (v - o).
        pc = np.empty((v1 - v0, 3))
        ahead = True
        for i in range(v1 - v0):
            qx = verts[v0 + i, 0] - ox
            qy = verts[v0 + i, 1] - oy
            qz = verts[v0 + i, 2] - oz
            for a in range(3):
                pc[i, a] = R[0, a] * qx + R[1, a] * qy + R[2, a] * qz
            if pc[i, 2] <= near:
                ahead = False
        p0, p1 = polytopes.plane_start[g], polytopes.plane_start[g + 1]
        if not ahead:
            for v in range(H):
                uy = ray_y[v]
                for u in range(W):
                    ux = ray_x[u]
                    t0, t1 = polytope_interval(
                        planes,
                        p0,
                        p1,
                        ox,
                        oy,
                        oz,
                        R[0, 0] * ux + R[0, 1] * uy + R[0, 2],
                        R[1, 0] * ux + R[1, 1] * uy + R[1, 2],
                        R[2, 0] * ux + R[2, 1] * uy + R[2, 2],
                    )
                    if t0 > t1:
                        continue
                    _write_depth(
                        z, v, u, t0 if t0 >= near else t1, near, far, min_depth
                    )
            continue
        for p in range(p0, p1):
            nx, ny, nz, b = (
                planes[p, 0],
                planes[p, 1],
                planes[p, 2],
                planes[p, 3],
            )
            c = b - (nx * ox + ny * oy + nz * oz)
            if c >= 0.0:
                continue  # the camera is inside this face's half-space
            # The plane normal in C: n·d_G = n_C·(x, y, 1).
            ncx = R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz
            ncy = R[0, 1] * nx + R[1, 1] * ny + R[2, 1] * nz
            ncz = R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz
            f0, f1 = fstart[p], fstart[p + 1]
            m = f1 - f0
            sx = np.empty(m)
            sy = np.empty(m)
            y_lo = np.inf
            y_hi = -np.inf
            for i in range(m):
                k = fverts[f0 + i] - v0
                sx[i] = pc[k, 0] / pc[k, 2]
                sy[i] = pc[k, 1] / pc[k, 2]
                y_lo = min(y_lo, sy[i])
                y_hi = max(y_hi, sy[i])
            r0 = np.searchsorted(ray_y, y_lo - _SPAN_EPS)
            r1 = np.searchsorted(ray_y, y_hi + _SPAN_EPS, side="right")
            for v in range(r0, r1):
                y = ray_y[v]
                x_lo = np.inf
                x_hi = -np.inf
                for i in range(m):
                    j = i + 1 if i + 1 < m else 0
                    ya, yb = sy[i], sy[j]
                    if (ya - y) * (yb - y) > 0.0:
                        continue
                    if ya == yb:
                        x_lo = min(x_lo, min(sx[i], sx[j]))
                        x_hi = max(x_hi, max(sx[i], sx[j]))
                        continue
                    x = sx[i] + (y - ya) * (sx[j] - sx[i]) / (yb - ya)
                    x_lo = min(x_lo, x)
                    x_hi = max(x_hi, x)
                if x_lo > x_hi:
                    # The row passes within the eps band of a vertex.
                    continue
                c0 = np.searchsorted(ray_x, x_lo - _SPAN_EPS)
                c1 = np.searchsorted(ray_x, x_hi + _SPAN_EPS, side="right")
                base = ncy * y + ncz
                for u in range(c0, c1):
                    den = ncx * ray_x[u] + base
                    if den >= 0.0:
                        continue
                    _write_depth(z, v, u, c / den, near, far, min_depth)
