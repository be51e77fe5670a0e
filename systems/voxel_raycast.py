"""Ray traversal of a dense voxel grid (Amanatides & Woo 3D DDA, numba).

The per-sensor sets of the seed's §3.2 (V_i, P_i, O_i, R_i) are computed by
walking each sensor ray through the leaves of the bounding box. This module
holds the hot loops; :mod:`systems.obstacle_octree` holds the semantics.

Grid convention: leaf (i, j, k) is the box
``[lo + (i, j, k) * h, lo + (i + 1, j + 1, k + 1) * h)`` in the tree frame B,
flattened C-order, ``flat = (i * ny + j) * nz + k``. Per leaf and sensor one
uint8 holds the bit flags below.
"""

import numpy as np
from numba import njit

# Per-sensor leaf flags (bits of one uint8).
FLAG_VIEW = np.uint8(1)       # V_i: crossed by a ray within [min, max] range
FLAG_POINT = np.uint8(2)      # P_i: holds an obstacle point
FLAG_OCCLUDED = np.uint8(4)   # O_i: obstacle point or behind one on its ray
FLAG_ROBOT = np.uint8(8)      # R_i: robot point or behind one on its ray
FLAG_INVALID = np.uint8(16)   # crossed by an INVALID ray (no information)

_CLASS_INVALID = 0
_CLASS_ROBOT = 1
_CLASS_OBSTACLE = 2


@njit(cache=True)
def _clip_to_box(o, d, t0, t1, lo, hi):
    """Slab clip of the segment o + d t, t in [t0, t1] against [lo, hi]."""
    for a in range(3):
        if d[a] == 0.0:
            if o[a] < lo[a] or o[a] > hi[a]:
                return 1.0, 0.0
        else:
            inv = 1.0 / d[a]
            ta = (lo[a] - o[a]) * inv
            tb = (hi[a] - o[a]) * inv
            if ta > tb:
                ta, tb = tb, ta
            if ta > t0:
                t0 = ta
            if tb < t1:
                t1 = tb
    return t0, t1


@njit(cache=True)
def _walk(o, d, t0, t1, lo, h, nx, ny, nz, flags, bits):
    """ORs ``bits`` into every leaf that the segment o + d t, t in [t0, t1]
    (already clipped to the box) passes through."""
    if t1 < t0:
        return
    n = (nx, ny, nz)
    cell = np.empty(3, np.int64)
    step = np.empty(3, np.int64)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    for a in range(3):
        g = (o[a] + d[a] * t0 - lo[a]) / h
        c = int(np.floor(g))
        if c < 0:
            c = 0
        if c > n[a] - 1:
            c = n[a] - 1
        cell[a] = c
        if d[a] > 0.0:
            step[a] = 1
            t_max[a] = t0 + ((c + 1) - g) * h / d[a]
            t_delta[a] = h / d[a]
        elif d[a] < 0.0:
            step[a] = -1
            t_max[a] = t0 + (c - g) * h / d[a]
            t_delta[a] = -h / d[a]
        else:
            step[a] = 0
            t_max[a] = np.inf
            t_delta[a] = np.inf
    while True:
        flags[(cell[0] * ny + cell[1]) * nz + cell[2]] |= bits
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        if t_max[a] >= t1:
            return
        cell[a] += step[a]
        if cell[a] < 0 or cell[a] >= n[a]:
            return
        t_max[a] += t_delta[a]


@njit(cache=True)
def trace_view(origin_B, directions_B, min_range, max_range, lo, hi, h,
               nx, ny, nz, flags):
    """V_i: marks FLAG_VIEW in every leaf crossed by a ray between
    ``min_range`` and ``max_range`` (all rays, whatever their class)."""
    for k in range(directions_B.shape[0]):
        d = directions_B[k]
        t0, t1 = _clip_to_box(origin_B, d, min_range, max_range, lo, hi)
        _walk(origin_B, d, t0, t1, lo, h, nx, ny, nz, flags, FLAG_VIEW)


@njit(cache=True)
def trace_measurements(origin_B, directions_B, ranges, classes, min_range,
                       max_range, invalid_as_occluded, lo, hi, h, nx, ny, nz,
                       flags):
    """P_i, O_i, R_i and the invalid-ray leaves of one frame.

    For an OBSTACLE ray with range r: the leaf holding the point gets
    FLAG_POINT (if the point is in the box) and every leaf on the ray from r
    to ``max_range`` gets FLAG_OCCLUDED (the point's own leaf included). A
    ROBOT ray marks FLAG_ROBOT the same way. An INVALID ray marks
    FLAG_INVALID on [min_range, max_range], and also FLAG_OCCLUDED when
    ``invalid_as_occluded``. Rays are clipped to the box, so a point outside
    the box still occludes the box space behind it; a ray whose point lies
    beyond the box exit marks nothing (its in-box part is free: V_i)."""
    n_points = 0
    for k in range(directions_B.shape[0]):
        d = directions_B[k]
        c = classes[k]
        if c == _CLASS_INVALID:
            t0, t1 = _clip_to_box(origin_B, d, min_range, max_range, lo, hi)
            bits = FLAG_INVALID
            if invalid_as_occluded:
                bits |= FLAG_OCCLUDED
            _walk(origin_B, d, t0, t1, lo, h, nx, ny, nz, flags, bits)
            continue
        r = ranges[k]
        t0, t1 = _clip_to_box(origin_B, d, r, max_range, lo, hi)
        if t1 < t0:
            continue
        bits = FLAG_OCCLUDED if c == _CLASS_OBSTACLE else FLAG_ROBOT
        if c == _CLASS_OBSTACLE and t0 == r:
            # The point itself is inside the box: mark its leaf P_i.
            p = np.empty(3, np.int64)
            inside = True
            for a in range(3):
                g = (origin_B[a] + d[a] * r - lo[a]) / h
                ia = int(np.floor(g))
                if ia == (nx, ny, nz)[a]:
                    ia -= 1       # a point on the upper face
                if ia < 0 or ia >= (nx, ny, nz)[a]:
                    inside = False
                p[a] = ia
            if inside:
                flags[(p[0] * ny + p[1]) * nz + p[2]] |= FLAG_POINT
                n_points += 1
        _walk(origin_B, d, t0, t1, lo, h, nx, ny, nz, flags, bits)
    return n_points


@njit(cache=True)
def mark_columns(origin_B, directions_B, ranges, classes, lo, hi, h, nx, ny,
                 nz, k_bottom, k_top, flags):
    """Laser column rule: for every OBSTACLE beam whose point is in the box,
    marks FLAG_POINT | FLAG_OCCLUDED in the vertical column of leaves
    k_bottom..k_top (inclusive) through the point's (i, j)."""
    for k in range(directions_B.shape[0]):
        if classes[k] != _CLASS_OBSTACLE:
            continue
        r = ranges[k]
        i = int(np.floor((origin_B[0] + directions_B[k, 0] * r - lo[0]) / h))
        j = int(np.floor((origin_B[1] + directions_B[k, 1] * r - lo[1]) / h))
        z = origin_B[2] + directions_B[k, 2] * r
        if i < 0 or i >= nx or j < 0 or j >= ny or z < lo[2] or z > hi[2]:
            continue
        base = (i * ny + j) * nz
        for kk in range(k_bottom, k_top + 1):
            flags[base + kk] |= FLAG_POINT | FLAG_OCCLUDED


@njit(cache=True)
def fuse(flags, usable_free, C, labels, observed):
    """O(t) = U_i C ∩ (P_i ∪ O_i \\ U_{j≠i} F_j), F_i = V_i \\ (O_i ∪ R_i ∪ invalid).

    flags: (n_sensors, n_leaves) uint8; usable_free[i]: sensor i may free
    space (fresh data); C: (n_leaves,) bool close range. Writes labels
    (0 unknown, 1 free, 2 occupied, 3 occluded) and observed (bool: in some
    usable V_i and not hidden by the robot or an invalid ray). Because
    F_i ∩ O_i = ∅, "not freed by any other sensor" equals "not freed by any
    sensor", so one pass suffices. Returns (n_occupied, n_occluded, n_free,
    n_close_range, n_close_range_observed)."""
    n_s, n = flags.shape
    n_occ = 0
    n_ocl = 0
    n_free = 0
    n_c = 0
    n_c_obs = 0
    blocked = FLAG_OCCLUDED | FLAG_ROBOT | FLAG_INVALID
    for v in range(n):
        any_p = False
        any_o = False
        any_f = False
        obs = False
        for s in range(n_s):
            f = flags[s, v]
            if f & FLAG_POINT:
                any_p = True
            if f & FLAG_OCCLUDED:
                any_o = True
            if usable_free[s] and (f & FLAG_VIEW):
                if not (f & blocked):
                    any_f = True
                if not (f & (FLAG_ROBOT | FLAG_INVALID)):
                    obs = True
        observed[v] = obs
        lab = 0
        if C[v]:
            n_c += 1
            if obs:
                n_c_obs += 1
            if any_p:
                lab = 2
            elif any_o and not any_f:
                lab = 3
        if lab == 0 and any_f:
            lab = 1
        labels[v] = lab
        if lab == 2:
            n_occ += 1
        elif lab == 3:
            n_ocl += 1
        elif lab == 1:
            n_free += 1
    return n_occ, n_ocl, n_free, n_c, n_c_obs
