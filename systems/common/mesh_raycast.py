"""Exact ray casting against triangle meshes (a robot's mesh geometry), in
numba, through a bounding volume hierarchy per mesh.

The depth self-filter asks, for the few pixels seen through the padded
robot's shell, whether the measured point lies within the sensor's noise
band of the *true* robot surface along its ray
(:func:`meshes_on_surface_image`): a segment query. Each mesh's triangles
(:func:`closerange.systems.common.mesh_geometry.mesh_triangles`, the same
ones the renderer draws) sit in a BVH of axis-aligned boxes in the mesh's
frame G, built once (median split on the longest axis); a query visits
only the boxes its segment crosses, so most pixels cost one box test per
mesh. The triangle test is Möller–Trumbore's.

Rays are o + t·d in G with d the image of a camera ray (x, y, 1), so t is
the camera z depth.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

_LEAF_SIZE = 4
_EDGE_SLACK = 1e-9  # barycentric slack: no crack along shared edges


class TriangleMeshes(NamedTuple):
    """Triangle meshes in their frames G with their BVHs, stacked: mesh g
    has the nodes ``node_start[g]:node_start[g + 1]`` (node 0 of a mesh
    its root; child indices local to the mesh) and the triangles
    ``tri_start[g]:tri_start[g + 1]`` (rows [a, b − a, c − a]; a leaf
    holds ``node_count`` of them from ``node_first``, local)."""

    node_lo: np.ndarray  # (N, 3)
    node_hi: np.ndarray  # (N, 3)
    node_left: np.ndarray  # (N,) int64, -1 at a leaf
    node_right: np.ndarray  # (N,) int64
    node_first: np.ndarray  # (N,) int64
    node_count: np.ndarray  # (N,) int64
    node_start: np.ndarray  # (n + 1,) int64
    triangles: np.ndarray  # (T, 9)
    tri_start: np.ndarray  # (n + 1,) int64


@njit(cache=True)
def _build(lo, hi, centre, leaf_size):
    """BVH over boxes [lo, hi] with centres ``centre``: (order, node
    arrays). Iterative median split along the longest axis of the
    centres' box."""
    n = lo.shape[0]
    order = np.arange(n)
    cap = max(1, 2 * n)
    n_lo = np.empty((cap, 3))
    n_hi = np.empty((cap, 3))
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    first = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    stack = np.empty((cap, 3), np.int64)  # node, begin, end
    n_nodes = 1
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, 0, n
    top = 1
    while top > 0:
        top -= 1
        node, b, e = stack[top, 0], stack[top, 1], stack[top, 2]
        box_lo = np.full(3, np.inf)
        box_hi = np.full(3, -np.inf)
        c_lo = np.full(3, np.inf)
        c_hi = np.full(3, -np.inf)
        for i in range(b, e):
            k = order[i]
            for a in range(3):
                box_lo[a] = min(box_lo[a], lo[k, a])
                box_hi[a] = max(box_hi[a], hi[k, a])
                c_lo[a] = min(c_lo[a], centre[k, a])
                c_hi[a] = max(c_hi[a], centre[k, a])
        n_lo[node] = box_lo
        n_hi[node] = box_hi
        axis = np.argmax(c_hi - c_lo)
        if e - b <= leaf_size or c_hi[axis] - c_lo[axis] <= 0.0:
            first[node] = b
            count[node] = e - b
            continue
        keys = centre[order[b:e], axis]
        sub = np.argsort(keys, kind="mergesort")
        order[b:e] = order[b:e][sub]
        mid = (b + e) // 2
        left[node] = n_nodes
        right[node] = n_nodes + 1
        stack[top, 0], stack[top, 1], stack[top, 2] = n_nodes, b, mid
        stack[top + 1, 0], stack[top + 1, 1] = n_nodes + 1, mid
        stack[top + 1, 2] = e
        top += 2
        n_nodes += 2
    return (
        order,
        n_lo[:n_nodes].copy(),
        n_hi[:n_nodes].copy(),
        left[:n_nodes].copy(),
        right[:n_nodes].copy(),
        first[:n_nodes].copy(),
        count[:n_nodes].copy(),
    )


def build_meshes(meshes):
    """:class:`TriangleMeshes` from a list of (vertices (V, 3), faces
    (F, 3)) in each mesh's frame."""
    parts = []
    for vertices, faces in meshes:
        v = np.asarray(vertices, float)
        f = np.asarray(faces, np.int64)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        lo = np.minimum(np.minimum(a, b), c)
        hi = np.maximum(np.maximum(a, b), c)
        order, n_lo, n_hi, left, right, first, count = _build(
            lo, hi, 0.5 * (lo + hi), _LEAF_SIZE
        )
        tri = np.hstack([a, b - a, c - a])[order]
        parts.append((n_lo, n_hi, left, right, first, count, tri))
    node_start = np.concatenate(
        [[0], np.cumsum([len(p[0]) for p in parts])]
    ).astype(np.int64)
    tri_start = np.concatenate(
        [[0], np.cumsum([len(p[6]) for p in parts])]
    ).astype(np.int64)

    def cat(k, shape, dtype=float):
        if not parts:
            return np.zeros(shape, dtype)
        return np.ascontiguousarray(np.concatenate([p[k] for p in parts]))

    return TriangleMeshes(
        node_lo=cat(0, (0, 3)),
        node_hi=cat(1, (0, 3)),
        node_left=cat(2, 0, np.int64),
        node_right=cat(3, 0, np.int64),
        node_first=cat(4, 0, np.int64),
        node_count=cat(5, 0, np.int64),
        node_start=node_start,
        triangles=cat(6, (0, 9)),
        tri_start=tri_start,
    )


@njit(cache=True, inline="always")
def _box_overlap(lo, hi, ox, oy, oz, ix, iy, iz, t_lo, t_hi):
    """Whether o + t d meets the box [lo, hi] for t in [t_lo, t_hi]
    (i = 1 / d per axis, ±inf for a zero component)."""
    a0 = (lo[0] - ox) * ix
    a1 = (hi[0] - ox) * ix
    if a0 > a1:
        a0, a1 = a1, a0
    b0 = (lo[1] - oy) * iy
    b1 = (hi[1] - oy) * iy
    if b0 > b1:
        b0, b1 = b1, b0
    c0 = (lo[2] - oz) * iz
    c1 = (hi[2] - oz) * iz
    if c0 > c1:
        c0, c1 = c1, c0
    t0 = max(max(a0, b0), max(c0, t_lo))
    t1 = min(min(a1, b1), min(c1, t_hi))
    # NaN (0 · inf: the ray in a face's plane) compares false: kept.
    return not (t0 > t1)


@njit(cache=True, inline="always")
def _triangle_t(tri, ox, oy, oz, dx, dy, dz):
    """Möller–Trumbore: t of the ray's hit on the triangle, NaN if none."""
    e1x, e1y, e1z = tri[3], tri[4], tri[5]
    e2x, e2y, e2z = tri[6], tri[7], tri[8]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.nan
    inv = 1.0 / det
    sx, sy, sz = ox - tri[0], oy - tri[1], oz - tri[2]
    u = (sx * px + sy * py + sz * pz) * inv
    if u < -_EDGE_SLACK or u > 1.0 + _EDGE_SLACK:
        return np.nan
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    w = (dx * qx + dy * qy + dz * qz) * inv
    if w < -_EDGE_SLACK or u + w > 1.0 + _EDGE_SLACK:
        return np.nan
    return (e2x * qx + e2y * qy + e2z * qz) * inv


# Traversal stack per query: a median-split BVH over n triangles is at most
# ceil(log2(n)) deep, and a depth-first walk holds at most depth + 1 nodes.
_STACK = 64


@njit(cache=True)
def mesh_segment_hit(
    meshes, g, ox, oy, oz, dx, dy, dz, t_lo, t_hi, first, stack
):
    """The ray o + t d (in mesh g's frame) against mesh g for t in
    [t_lo, t_hi]: with ``first`` the smallest such t of a hit (+inf if
    none), else any (the first found; +inf if none). ``stack``: scratch of
    _STACK int64 (allocated once by the caller)."""
    n0 = meshes.node_start[g]
    t0 = meshes.tri_start[g]
    ix = 1.0 / dx if dx != 0.0 else np.inf
    iy = 1.0 / dy if dy != 0.0 else np.inf
    iz = 1.0 / dz if dz != 0.0 else np.inf
    best = np.inf
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = n0 + stack[top]
        hi_t = min(t_hi, best) if first else t_hi
        if not _box_overlap(
            meshes.node_lo[node],
            meshes.node_hi[node],
            ox,
            oy,
            oz,
            ix,
            iy,
            iz,
            t_lo,
            hi_t,
        ):
            continue
        left = meshes.node_left[node]
        if left >= 0:
            stack[top] = meshes.node_right[node]
            stack[top + 1] = left
            top += 2
            continue
        k0 = t0 + meshes.node_first[node]
        for k in range(k0, k0 + meshes.node_count[node]):
            t = _triangle_t(meshes.triangles[k], ox, oy, oz, dx, dy, dz)
            if t >= t_lo and t <= t_hi and t < best:
                best = t
                if not first:
                    return best
    return best


@njit(cache=True)
def meshes_on_surface_image(
    pixels,
    ray_x,
    ray_y,
    z,
    tol,
    meshes,
    R_GC,
    p_GC,
    near,
    far,
    slopes,
    balls_C,
):
    """(m,) bool: for the pixels ``pixels`` (row-major flat indices into
    the H × W image whose pixel (v, u) casts the ray (ray_x[u], ray_y[v],
    1)), whether some mesh surface crosses the ray within ``tol[j]`` (in
    z) of the depth ``z[j]`` (and within [near, far]): any mesh, any
    layer, as primitive_raycast.on_any_surface does for primitives. Mesh
    g is posed by R_GC[g], p_GC[g] (the camera in G) and is tried only
    for rays within its ``slopes`` rectangle (primitive_raycast
    .ray_slope_bounds of its box) whose measured point z·(x, y, 1) is
    within its ball ``balls_C[g]`` (centre in C, radius: one containing
    its box) grown by the band: most pixels behind a padded shell see
    something far from the mesh, and cost a few multiplications."""
    W = ray_x.size
    m = pixels.size
    hit = np.zeros(m, dtype=np.bool_)
    n = meshes.node_start.size - 1
    stack = np.empty(_STACK, np.int64)
    for g in range(n):
        R = R_GC[g]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        cx, cy, cz, rho = (
            balls_C[g, 0],
            balls_C[g, 1],
            balls_C[g, 2],
            balls_C[g, 3],
        )
        for j in range(m):
            if hit[j]:
                continue
            v = pixels[j] // W
            u = pixels[j] - v * W
            ux = ray_x[u]
            uy = ray_y[v]
            if ux < s0 or ux > s1 or uy < s2 or uy > s3:
                continue
            # The segment's points lie within tol·|d| of z·d.
            ex = z[j] * ux - cx
            ey = z[j] * uy - cy
            ez = z[j] - cz
            reach = rho + tol[j] * np.sqrt(ux * ux + uy * uy + 1.0)
            if ex * ex + ey * ey + ez * ez > reach * reach:
                continue
            t_lo = max(near, z[j] - tol[j])
            t_hi = min(far, z[j] + tol[j])
            if t_lo > t_hi:
                continue
            t = mesh_segment_hit(
                meshes,
                g,
                ox,
                oy,
                oz,
                R[0, 0] * ux + R[0, 1] * uy + R[0, 2],
                R[1, 0] * ux + R[1, 1] * uy + R[1, 2],
                R[2, 0] * ux + R[2, 1] * uy + R[2, 2],
                t_lo,
                t_hi,
                False,
                stack,
            )
            if t < np.inf:
                hit[j] = True
    return hit


@njit(cache=True)
def cast_meshes_depth_image(
    z, ray_x, ray_y, meshes, R_GC, p_GC, near, far, min_depth, slopes
):
    """Ray-casts the meshes into the H × W float32 depth image ``z`` in
    place (first surface beyond ``near``, within ``far``; nearer value
    kept; 0 below ``min_depth``), every pixel within each mesh's
    ``slopes`` rectangle: a renderer's depth image of the meshes, for
    tests and a laser's few beams (the self-filter casts meshes only on
    the pixels that need them, :func:`meshes_on_surface_image`)."""
    H = ray_y.size
    W = ray_x.size
    n = meshes.node_start.size - 1
    stack = np.empty(_STACK, np.int64)
    for g in range(n):
        R = R_GC[g]
        ox, oy, oz = p_GC[g, 0], p_GC[g, 1], p_GC[g, 2]
        s0, s1, s2, s3 = slopes[g, 0], slopes[g, 1], slopes[g, 2], slopes[g, 3]
        for v in range(H):
            uy = ray_y[v]
            if uy < s2 or uy > s3:
                continue
            for u in range(W):
                ux = ray_x[u]
                if ux < s0 or ux > s1:
                    continue
                t = mesh_segment_hit(
                    meshes,
                    g,
                    ox,
                    oy,
                    oz,
                    R[0, 0] * ux + R[0, 1] * uy + R[0, 2],
                    R[1, 0] * ux + R[1, 1] * uy + R[1, 2],
                    R[2, 0] * ux + R[2, 1] * uy + R[2, 2],
                    near,
                    min(far, z[v, u]),
                    True,
                    stack,
                )
                if t < np.inf:
                    value = (
                        np.float32(t) if t >= min_depth else np.float32(0.0)
                    )
                    if value < z[v, u]:
                        z[v, u] = value


def mesh_extents(meshes):
    """(n, 3) centres and (n, 3) half extents of each mesh's root box."""
    roots = meshes.node_start[:-1]
    lo, hi = meshes.node_lo[roots], meshes.node_hi[roots]
    return 0.5 * (lo + hi), 0.5 * (hi - lo)
