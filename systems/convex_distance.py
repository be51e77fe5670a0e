"""Exact distance between convex primitives and axis-aligned boxes (numba).

The minimum-distance query of seed §3.2 needs the distance between each
robot collision geometry and many octree leaves (axis-aligned boxes in the
tree frame B). Spheres and capsules are handled through their core (point,
segment) plus radius; boxes, cylinders and ellipsoids with GJK on support
functions. GJK stops when the duality gap bounds the distance error by
``GJK_TOLERANCE``; polytopes converge exactly in a few iterations.
"""

import numpy as np
from numba import njit

SHAPE_SPHERE = 0      # params: (radius, 0, 0)
SHAPE_BOX = 1         # params: half extents (x, y, z)
SHAPE_CYLINDER = 2    # params: (radius, half length, 0), axis z
SHAPE_CAPSULE = 3     # params: (radius, half length, 0), axis z
SHAPE_ELLIPSOID = 4   # params: semi-axes (a, b, c)

GJK_TOLERANCE = 1e-8  # [m] upper bound on the distance error
_MAX_ITERATIONS = 128


@njit(cache=True, error_model="numpy")
def _support_shape(kind, params, R, p, d):
    """Support point of a shape posed (R, p) in direction d."""
    dl = R.T @ d
    s = np.zeros(3)
    if kind == SHAPE_BOX:
        for a in range(3):
            s[a] = params[a] if dl[a] >= 0 else -params[a]
    elif kind == SHAPE_CYLINDER:
        nxy = np.sqrt(dl[0] ** 2 + dl[1] ** 2)
        if nxy > 0:
            s[0] = params[0] * dl[0] / nxy
            s[1] = params[0] * dl[1] / nxy
        s[2] = params[1] if dl[2] >= 0 else -params[1]
    elif kind == SHAPE_ELLIPSOID:
        q = np.array([params[0] ** 2 * dl[0], params[1] ** 2 * dl[1],
                      params[2] ** 2 * dl[2]])
        nn = np.sqrt(q[0] * dl[0] + q[1] * dl[1] + q[2] * dl[2])
        if nn > 0:
            s = q / nn
    else:   # core of sphere (point) or capsule (segment)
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
def gjk_shape_aabb(kind, params, R, p, c, e):
    """(distance, p_A, p_B) between a posed primitive (its *core* for
    spheres and capsules) and the box c ± e; distance 0 if they overlap."""
    WA = np.zeros((4, 3))
    WB = np.zeros((4, 3))
    W = np.zeros((4, 3))
    lam = np.zeros(4)
    d0 = c - p
    if d0 @ d0 == 0:
        d0 = np.array([1.0, 0.0, 0.0])
    a = _support_shape(kind, params, R, p, -d0)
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
        a = _support_shape(kind, params, R, p, -v)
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
def shape_aabb_distance(kind, params, R, p, c, e):
    """(distance, p_on_shape, p_on_box); 0 when touching or overlapping."""
    if kind == SHAPE_SPHERE:
        pB = _point_aabb(p, c, e)
        pA_core = p.copy()
        dist = np.sqrt((pB - p) @ (pB - p))
    else:
        dist, pA_core, pB = gjk_shape_aabb(kind, params, R, p, c, e)
    if kind == SHAPE_SPHERE or kind == SHAPE_CAPSULE:
        r = params[0]
        if dist <= r:
            return 0.0, pB, pB
        pA = pA_core + (pB - pA_core) * (r / dist)
        return dist - r, pA, pB
    return dist, pA_core, pB


@njit(cache=True, error_model="numpy")
def min_distance_to_leaves(kinds, params, Rs, ps, radii, centres, half):
    """Per geometry g: min distance to any leaf box (centre ± half).

    Leaves whose lower bound |c - p_g| - r_g - √3·half exceeds the current
    best of that geometry are skipped (r_g bounds the geometry about its
    origin), so the result equals the exhaustive minimum. Returns
    (dist (G,), p_on_geometry (G, 3), p_on_leaf (G, 3), leaf (G,))."""
    G = kinds.shape[0]
    M = centres.shape[0]
    dist = np.full(G, np.inf)
    pa = np.full((G, 3), np.nan)
    pb = np.full((G, 3), np.nan)
    leaf = np.full(G, -1, np.int64)
    e = np.array([half, half, half])
    slack = np.sqrt(3.0) * half
    for g in range(G):
        if M == 0:
            continue
        lb = np.empty(M)
        j0 = 0
        for j in range(M):
            dc = centres[j] - ps[g]
            lb[j] = np.sqrt(dc @ dc) - radii[g] - slack
            if lb[j] < lb[j0]:
                j0 = j
        # Exact distance of the most promising leaf first, then every leaf
        # whose lower bound is below the best so far.
        for jj in range(M + 1):
            j = j0 if jj == 0 else jj - 1
            if (jj > 0 and j == j0) or lb[j] >= dist[g]:
                continue
            d, a, b = shape_aabb_distance(kinds[g], params[g], Rs[g], ps[g],
                                          centres[j], e)
            if d < dist[g]:
                dist[g] = d
                pa[g] = a
                pb[g] = b
                leaf[g] = j
                if d == 0.0:
                    break
    return dist, pa, pb, leaf
