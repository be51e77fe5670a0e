"""Exact distance between convex primitives and axis-aligned boxes (numba).

The minimum-distance query of seed §3.2 needs the distance between each
robot collision geometry and many octree leaves (axis-aligned boxes in the
tree frame B). Spheres and capsules are handled through their core (point,
segment) plus radius; boxes, cylinders, ellipsoids and convex polytopes (a
mesh's convex hull, given by its vertices) with GJK on support functions.
GJK stops when the duality gap bounds the distance error by
``GJK_TOLERANCE``; polytopes converge exactly in a few iterations.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

SHAPE_SPHERE = 0  # params: (radius, 0, 0)
SHAPE_BOX = 1  # params: half extents (x, y, z)
SHAPE_CYLINDER = 2  # params: (radius, half length, 0), axis z
SHAPE_CAPSULE = 3  # params: (radius, half length, 0), axis z
SHAPE_ELLIPSOID = 4  # params: semi-axes (a, b, c)
# params: half extents of the vertices' box, whose centre is the frame's
# origin; the vertices are the geometry's rows of RobotGeometry.vertices.
SHAPE_POLYTOPE = 5


class RobotGeometry(NamedTuple):
    """The robot's collision geometries, grouped by body: geometry g has
    kind ``kinds[g]``, ``params[g]`` (see the SHAPE_* constants), belongs
    to body ``owner[g]`` (non-decreasing), and, for a polytope, the
    vertices ``vertices[vertex_start[g]:vertex_start[g + 1]]`` in its
    frame."""

    kinds: np.ndarray  # (G,) int64
    params: np.ndarray  # (G, 3)
    owner: np.ndarray  # (G,) int64
    vertices: np.ndarray  # (V, 3)
    vertex_start: np.ndarray  # (G + 1,) int64


GJK_TOLERANCE = 1e-8  # [m] upper bound on the distance error
_MAX_ITERATIONS = 128


@njit(cache=True, error_model="numpy")
def _support_shape(kind, params, R, p, d, verts):
    """Support point of a shape posed (R, p) in direction d (``verts``:
    a polytope's vertices in its frame)."""
    dl = R.T @ d
    s = np.zeros(3)
    if kind == SHAPE_POLYTOPE:
        best = -np.inf
        for i in range(verts.shape[0]):
            h = verts[i, 0] * dl[0] + verts[i, 1] * dl[1] + verts[i, 2] * dl[2]
            if h > best:
                best = h
                s[0], s[1], s[2] = verts[i, 0], verts[i, 1], verts[i, 2]
    elif kind == SHAPE_BOX:
        for a in range(3):
            s[a] = params[a] if dl[a] >= 0 else -params[a]
    elif kind == SHAPE_CYLINDER:
        nxy = np.sqrt(dl[0] ** 2 + dl[1] ** 2)
        if nxy > 0:
            s[0] = params[0] * dl[0] / nxy
            s[1] = params[0] * dl[1] / nxy
        s[2] = params[1] if dl[2] >= 0 else -params[1]
    elif kind == SHAPE_ELLIPSOID:
        q = np.array(
            [
                params[0] ** 2 * dl[0],
                params[1] ** 2 * dl[1],
                params[2] ** 2 * dl[2],
            ]
        )
        nn = np.sqrt(q[0] * dl[0] + q[1] * dl[1] + q[2] * dl[2])
        if nn > 0:
            s = q / nn
    else:  # core of sphere (point) or capsule (segment)
        if kind == SHAPE_CAPSULE:
            s[2] = params[1] if dl[2] >= 0 else -params[1]
    return p + R @ s


@njit(cache=True, error_model="numpy")
def _support_aabb(c, e, d):
    s = np.empty(3)
    for a in range(3):
        s[a] = c[a] + (e[a] if d[a] >= 0 else -e[a])
    return s


@njit(cache=True, error_model="numpy")
def _closest_on_simplex(W, n, lam):
    """Closest point to the origin of conv(W[:n]); writes weights into lam
    (zero for dropped vertices). Brute force over the 2^n - 1 faces: the
    closest point is the affine projection onto the face whose weights are
    all positive and whose point is nearest."""
    best = np.inf
    best_mask = 0
    best_w = np.zeros(4)
    for mask in range(1, 1 << n):
        idx = np.empty(4, np.int64)
        m = 0
        for k in range(n):
            if mask & (1 << k):
                idx[m] = k
                m += 1
        w = np.zeros(4)
        if m == 1:
            w[0] = 1.0
        else:
            # Solve for weights: minimise |sum w_k x_k| with sum w = 1.
            # Using x_0 as base: (x_k - x_0)·(x_0 + sum_j mu_j (x_j - x_0)) = 0
            A = np.empty((m - 1, m - 1))
            b = np.empty(m - 1)
            x0 = W[idx[0]]
            for r in range(m - 1):
                dr = W[idx[r + 1]] - x0
                b[r] = -(dr @ x0)
                for cc in range(m - 1):
                    A[r, cc] = dr @ (W[idx[cc + 1]] - x0)
            det = np.linalg.det(A)
            scale = 1.0
            for r in range(m - 1):
                scale *= max(A[r, r], 1e-300)
            if abs(det) <= 1e-12 * scale:
                continue
            mu = np.linalg.solve(A, b)
            w[0] = 1.0 - mu.sum()
            for r in range(m - 1):
                w[r + 1] = mu[r]
            ok = True
            for r in range(m):
                if w[r] < -1e-12:
                    ok = False
            if not ok:
                continue
        v = np.zeros(3)
        for r in range(m):
            v += w[r] * W[idx[r]]
        dist = v @ v
        if dist < best:
            best = dist
            best_mask = mask
            best_w[:] = 0.0
            for r in range(m):
                best_w[idx[r]] = w[r]
    lam[:] = best_w
    return best_mask


@njit(cache=True, error_model="numpy")
def gjk_shape_aabb(kind, params, R, p, c, e, verts):
    """(distance, p_A, p_B) between a posed primitive (its *core* for
    spheres and capsules) and the box c ± e; distance 0 if they overlap."""
    WA = np.zeros((4, 3))
    WB = np.zeros((4, 3))
    W = np.zeros((4, 3))
    lam = np.zeros(4)
    d0 = c - p
    if d0 @ d0 == 0:
        d0 = np.array([1.0, 0.0, 0.0])
    a = _support_shape(kind, params, R, p, -d0, verts)
    b = _support_aabb(c, e, d0)
    WA[0] = a
    WB[0] = b
    W[0] = a - b
    n = 1
    v = W[0].copy()
    pA = a
    pB = b
    for _ in range(_MAX_ITERATIONS):
        vv = v @ v
        if vv < 1e-24:
            return 0.0, pA, pB
        a = _support_shape(kind, params, R, p, -v, verts)
        b = _support_aabb(c, e, v)
        w = a - b
        gap = vv - v @ w
        if gap <= GJK_TOLERANCE * np.sqrt(vv):
            break
        dup = False
        for k in range(n):
            if np.abs(W[k] - w).max() < 1e-15:
                dup = True
        if dup:
            break
        WA[n] = a
        WB[n] = b
        W[n] = w
        n += 1
        mask = _closest_on_simplex(W, n, lam)
        m = 0
        for k in range(n):
            if mask & (1 << k):
                WA[m] = WA[k]
                WB[m] = WB[k]
                W[m] = W[k]
                lam[m] = lam[k]
                m += 1
        n = m
        v = np.zeros(3)
        pA = np.zeros(3)
        pB = np.zeros(3)
        for k in range(n):
            v += lam[k] * W[k]
            pA += lam[k] * WA[k]
            pB += lam[k] * WB[k]
        if n == 4:
            return 0.0, pA, pB
    return np.sqrt(v @ v), pA, pB


@njit(cache=True, error_model="numpy")
def _point_aabb(q, c, e):
    r = np.empty(3)
    for a in range(3):
        r[a] = min(max(q[a], c[a] - e[a]), c[a] + e[a])
    return r


@njit(cache=True, error_model="numpy")
def shape_aabb_distance(kind, params, R, p, c, e, verts):
    """(distance, p_on_shape, p_on_box); 0 when touching or overlapping
    (``verts``: a polytope's vertices in its frame, else unused)."""
    if kind == SHAPE_SPHERE:
        pB = _point_aabb(p, c, e)
        pA_core = p.copy()
        dist = np.sqrt((pB - p) @ (pB - p))
    else:
        dist, pA_core, pB = gjk_shape_aabb(kind, params, R, p, c, e, verts)
    if kind == SHAPE_SPHERE or kind == SHAPE_CAPSULE:
        r = params[0]
        if dist <= r:
            return 0.0, pB, pB
        pA = pA_core + (pB - pA_core) * (r / dist)
        return dist - r, pA, pB
    return dist, pA_core, pB


@njit(cache=True, error_model="numpy")
def segment_aabb_distance(a, b, c, e):
    """(distance, p_on_segment, p_on_box) between the segment [a, b] and
    the box c ± e, exact (closed form). The squared distance of a + t(b − a)
    to the box is a convex piecewise quadratic in t whose pieces change
    where a coordinate crosses a box face: each piece is minimised in
    closed form and the smallest of them returned."""
    u = b - a
    lo = c - e
    hi = c + e
    ts = np.empty(8)
    ts[0] = 0.0
    n = 1
    for k in range(3):
        if u[k] != 0.0:
            for bound in (lo[k], hi[k]):
                t = (bound - a[k]) / u[k]
                if 0.0 < t < 1.0:
                    ts[n] = t
                    n += 1
    ts[n] = 1.0
    n += 1
    ts[:n].sort()
    best = np.inf
    best_t = 0.0
    for i in range(n - 1):
        t0 = ts[i]
        t1 = ts[i + 1]
        tm = 0.5 * (t0 + t1)
        # On (t0, t1) each coordinate stays below, inside or above its slab:
        # f(t) = Σ_active (a_k + t u_k − bound_k)², minimised at
        # t* = −Σ u_k w_k / Σ u_k², clamped to the piece.
        num = 0.0
        den = 0.0
        for k in range(3):
            x = a[k] + tm * u[k]
            if x < lo[k]:
                w = a[k] - lo[k]
            elif x > hi[k]:
                w = a[k] - hi[k]
            else:
                continue
            num += u[k] * w
            den += u[k] * u[k]
        t = t0
        if den > 0.0:
            t = min(max(-num / den, t0), t1)
        d2 = 0.0
        for k in range(3):
            x = a[k] + t * u[k]
            if x < lo[k]:
                d2 += (lo[k] - x) ** 2
            elif x > hi[k]:
                d2 += (x - hi[k]) ** 2
        if d2 < best:
            best = d2
            best_t = t
    pS = a + best_t * u
    return np.sqrt(best), pS, _point_aabb(pS, c, e)


@njit(cache=True, error_model="numpy")
def core_lower_bounds(kind, params, R, p, a, b, centres, slack, out):
    """Writes into out[j] a lower bound on the distance between a posed
    primitive and any box whose centre is centres[j] and whose half
    diagonal is ``slack``: the distance from the centre to a core of the
    shape (point, segment, the box itself) minus the shape's radius about
    that core, minus ``slack``. Capsules and cylinders (inside the capsule
    of their axis and radius): segment [a, b]; boxes: the box; polytopes:
    their vertices' box; spheres: the centre p; ellipsoids: their bounding
    sphere. Scalar code without
    temporaries or views: this runs for every geometry × leaf pair."""
    M = centres.shape[0]
    if kind == SHAPE_CAPSULE or kind == SHAPE_CYLINDER:
        ux = b[0] - a[0]
        uy = b[1] - a[1]
        uz = b[2] - a[2]
        uu = ux * ux + uy * uy + uz * uz
        r = params[0] + slack
        for j in range(M):
            wx = centres[j, 0] - a[0]
            wy = centres[j, 1] - a[1]
            wz = centres[j, 2] - a[2]
            t = 0.0
            if uu > 0.0:
                t = min(max((wx * ux + wy * uy + wz * uz) / uu, 0.0), 1.0)
            wx -= t * ux
            wy -= t * uy
            wz -= t * uz
            out[j] = np.sqrt(wx * wx + wy * wy + wz * wz) - r
    elif kind == SHAPE_BOX or kind == SHAPE_POLYTOPE:
        hx = params[0]
        hy = params[1]
        hz = params[2]
        for j in range(M):
            qx = centres[j, 0] - p[0]
            qy = centres[j, 1] - p[1]
            qz = centres[j, 2] - p[2]
            # |coordinates in the box frame| beyond the half extents.
            gx = abs(R[0, 0] * qx + R[1, 0] * qy + R[2, 0] * qz) - hx
            gy = abs(R[0, 1] * qx + R[1, 1] * qy + R[2, 1] * qz) - hy
            gz = abs(R[0, 2] * qx + R[1, 2] * qy + R[2, 2] * qz) - hz
            gx = max(gx, 0.0)
            gy = max(gy, 0.0)
            gz = max(gz, 0.0)
            out[j] = np.sqrt(gx * gx + gy * gy + gz * gz) - slack
    else:
        r = params[0]
        if kind != SHAPE_SPHERE:  # ellipsoid: its bounding sphere
            r = max(params[0], max(params[1], params[2]))
        r += slack
        for j in range(M):
            qx = centres[j, 0] - p[0]
            qy = centres[j, 1] - p[1]
            qz = centres[j, 2] - p[2]
            out[j] = np.sqrt(qx * qx + qy * qy + qz * qz) - r


@njit(cache=True, error_model="numpy")
def _box_separation(params, R, p, c, half):
    """Largest gap between the projections of a posed box (half extents
    params, pose R, p) and the axis-aligned cube c ± half on the three
    axes of either: a lower bound on their distance (projection onto a
    unit axis does not increase distances)."""
    gap = -np.inf
    for k in range(3):  # tree axes
        ext = (
            abs(R[k, 0]) * params[0]
            + abs(R[k, 1]) * params[1]
            + abs(R[k, 2]) * params[2]
        )
        gap = max(gap, abs(c[k] - p[k]) - half - ext)
    for k in range(3):  # box axes
        x = (
            R[0, k] * (c[0] - p[0])
            + R[1, k] * (c[1] - p[1])
            + R[2, k] * (c[2] - p[2])
        )
        ext = half * (abs(R[0, k]) + abs(R[1, k]) + abs(R[2, k]))
        gap = max(gap, abs(x) - params[k] - ext)
    return gap


@njit(cache=True, error_model="numpy")
def _exact_pair(kind, params, R, p, a, b, c, e, best, verts):
    """(distance, p_on_shape, p_on_box) of a geometry against the box
    c ± e, or (inf, ., .) as soon as a tighter lower bound shows that it
    cannot beat ``best``. Capsules and spheres in closed form (core +
    radius), the rest with GJK (shape_aabb_distance); a box, or a polytope
    through its vertices' box, first by separating axes."""
    if kind == SHAPE_SPHERE or kind == SHAPE_CAPSULE or kind == SHAPE_CYLINDER:
        if kind == SHAPE_SPHERE:
            pB = _point_aabb(p, c, e)
            pC = p.copy()
            dist = np.sqrt((pB - p) @ (pB - p))
        else:
            dist, pC, pB = segment_aabb_distance(a, b, c, e)
        r = params[0]
        if kind == SHAPE_CYLINDER:
            # The capsule about the axis contains the cylinder: a bound.
            if dist - r >= best:
                return np.inf, pC, pB
            return shape_aabb_distance(kind, params, R, p, c, e, verts)
        if dist <= r:
            return 0.0, pB, pB
        return dist - r, pC + (pB - pC) * (r / dist), pB
    if kind == SHAPE_BOX or kind == SHAPE_POLYTOPE:
        if _box_separation(params, R, p, c, e[0]) >= best:
            return np.inf, p, c
    return shape_aabb_distance(kind, params, R, p, c, e, verts)


@njit(cache=True, error_model="numpy")
def min_distance_per_body(geometry, Rs, ps, n_bodies, centres, half):
    """Per body k: the exact minimum distance from its geometries
    (:class:`RobotGeometry`, those g with owner[g] == k, grouped by body,
    posed in the tree frame by Rs[g], ps[g]) to any leaf box centre ±
    half.

    For each (geometry, leaf) pair a core lower bound (core_lower_bounds:
    distance from the leaf centre to the shape's point/segment/box core,
    minus the shape's radius about it and the leaf's half diagonal) is
    computed; the pair with the smallest bound is measured exactly, then the
    pairs whose bound is below that body's best are visited in increasing
    bound order until the next bound reaches the best (every skipped pair's
    exact distance is at least its bound, hence at least the best). Returns
    (dist (n_bodies,), p_on_geometry (n_bodies, 3), p_on_leaf (n_bodies, 3),
    geometry (n_bodies,), leaf (n_bodies,)); inf / NaN / -1 for bodies
    without geometry or when there is no leaf."""
    kinds = geometry.kinds
    params = geometry.params
    owner = geometry.owner
    vstart = geometry.vertex_start
    G = kinds.shape[0]
    M = centres.shape[0]
    dist = np.full(n_bodies, np.inf)
    pa = np.full((n_bodies, 3), np.nan)
    pb = np.full((n_bodies, 3), np.nan)
    geom = np.full(n_bodies, -1, np.int64)
    leaf = np.full(n_bodies, -1, np.int64)
    if M == 0 or G == 0:
        return dist, pa, pb, geom, leaf
    e = np.array([half, half, half])
    slack = np.sqrt(3.0) * half
    # Segment cores (capsule, cylinder axes) in the tree frame.
    seg_a = np.empty((G, 3))
    seg_b = np.empty((G, 3))
    for g in range(G):
        L = (
            params[g, 1]
            if (kinds[g] == SHAPE_CAPSULE or kinds[g] == SHAPE_CYLINDER)
            else 0.0
        )
        for k in range(3):
            seg_a[g, k] = ps[g, k] - L * Rs[g, k, 2]
            seg_b[g, k] = ps[g, k] + L * Rs[g, k, 2]
    g0 = 0
    while g0 < G:
        body = owner[g0]
        g1 = g0
        while g1 < G and owner[g1] == body:
            g1 += 1
        ng = g1 - g0
        lb = np.empty(ng * M)
        for gg in range(ng):
            g = g0 + gg
            core_lower_bounds(
                kinds[g],
                params[g],
                Rs[g],
                ps[g],
                seg_a[g],
                seg_b[g],
                centres,
                slack,
                lb[gg * M : (gg + 1) * M],
            )
        i_min = np.argmin(lb)
        best = np.inf
        order = np.empty(0, np.int64)
        for sweep in range(2):
            if sweep == 0:
                cand = np.array([i_min])
            else:
                n_c = 0
                for i in range(ng * M):
                    if lb[i] < best and i != i_min:
                        n_c += 1
                cand = np.empty(n_c, np.int64)
                n_c = 0
                for i in range(ng * M):
                    if lb[i] < best and i != i_min:
                        cand[n_c] = i
                        n_c += 1
                order = np.argsort(lb[cand])
                cand = cand[order]
            for i in cand:
                if lb[i] >= best:
                    break
                g = g0 + i // M
                j = i % M
                d, a, b = _exact_pair(
                    kinds[g],
                    params[g],
                    Rs[g],
                    ps[g],
                    seg_a[g],
                    seg_b[g],
                    centres[j],
                    e,
                    best,
                    geometry.vertices[vstart[g] : vstart[g + 1]],
                )
                if d < best:
                    best = d
                    dist[body] = d
                    pa[body] = a
                    pb[body] = b
                    geom[body] = g
                    leaf[body] = j
                    if d == 0.0:
                        break
            if best == 0.0:
                break
        g0 = g1
    return dist, pa, pb, geom, leaf
