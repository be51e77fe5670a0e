"""Ray traversal of a dense voxel grid (Amanatides & Woo 3D DDA, numba).

The per-sensor sets of the seed's §3.2 (V_i, P_i, O_i, R_i) are computed by
walking each sensor ray through the leaves of the bounding box. This module
holds the hot loops; :mod:`closerange.systems.mapping.obstacle_octree` holds
the semantics.

Two traversals of a frame's measurements: :func:`trace_measurements`, the
exact per-ray walk (lasers, and cameras with ``ray_tile_px: 1``), and
:func:`trace_tiles` for dense cameras: P_i per ray, O_i / R_i / invalid
leaves by one conservative tube per pixel tile and class
(:func:`_walk_tube`), a superset of the exact sets. :func:`fuse` is the
fusion pass (its reference, the seed's formula applied literally, lives in
``tests/reference``).

Kernel arguments are NamedTuples (numba compiles their fields as
constants of the tuple type): :class:`LeafLattice` (the grid),
:class:`SensorFrame` (one frame's rays in B), :class:`TraceRules` (the
fuser's policies) and :class:`PixelTiles` (a camera's tiling).

Grid convention: leaf (i, j, k) is the box
``[lo + (i, j, k) * h, lo + (i + 1, j + 1, k + 1) * h)`` in the tree frame B,
flattened C-order, ``flat = (i * ny + j) * nz + k``. Per leaf and sensor one
uint8 holds the bit flags below.
"""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

# Per-sensor leaf flags (bits of one uint8).
FLAG_VIEW = np.uint8(1)  # V_i: crossed by a ray within [min, max] range
FLAG_POINT = np.uint8(2)  # P_i: holds an obstacle point
FLAG_OCCLUDED = np.uint8(4)  # O_i: obstacle point or behind one on its ray
FLAG_ROBOT = np.uint8(8)  # R_i: robot point or behind one on its ray
FLAG_INVALID = np.uint8(16)  # crossed by an INVALID ray (no information)
# Free by the seed's no-overhang assumption (a laser's free beam, its
# column): counted for the unobserved space only, never for O(t).
FLAG_ASSUMED_FREE = np.uint8(32)

_CLASS_INVALID = 0
_CLASS_ROBOT = 1
_CLASS_OBSTACLE = 2


class LeafLattice(NamedTuple):
    """The leaves of the tree in frame B (see the module's convention)."""

    lo: np.ndarray  # (3,) [m] lower corner
    hi: np.ndarray  # (3,) [m] upper corner, lo + h * (nx, ny, nz)
    h: float  # [m] leaf edge
    nx: int
    ny: int
    nz: int


class SensorFrame(NamedTuple):
    """One frame of a sensor's rays in B, with their in-box intervals from
    :func:`trace_view` (t_enter > t_exit: the ray misses the box)."""

    origin_B: np.ndarray  # (3,) [m] sensor origin
    directions_B: np.ndarray  # (N, 3) unit rays
    dz_B: np.ndarray  # (N,) directions_B[:, 2], contiguous
    t_enter: np.ndarray  # (N,) [m]
    t_exit: np.ndarray  # (N,) [m]
    ranges: np.ndarray  # (N,) [m], NaN where INVALID
    classes: np.ndarray  # (N,) uint8 INVALID / ROBOT / OBSTACLE


class TraceRules(NamedTuple):
    """The fuser's policies as the kernels apply them."""

    invalid_bits: int  # FLAG_INVALID, | FLAG_OCCLUDED when cautious
    z_floor_points: float  # [m] in B; lower points are the floor (or -inf)


class PixelTiles(NamedTuple):
    """A camera image's s × s pixel tiles (from :func:`tile_setup`)."""

    height: int  # [px]
    width: int  # [px]
    s: int  # [px] tile edge
    dirs: np.ndarray  # (n_tiles, 3) unit centre ray of each tile, in B
    beta: np.ndarray  # (n_tiles,) max |d_k - d_c| over the tile's rays
    max_depth: int  # quadtree levels (ObstacleOctreeConfig.ray_tile_levels)
    tight: bool  # ObstacleOctreeConfig.ray_tile_tight


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, inline="always", error_model="numpy")
def _axis_setup(o, d, t0, lo, h, n):
    g = (o + d * t0 - lo) / h
    c = int(np.floor(g))
    if c < 0:
        c = 0
    if c > n - 1:
        c = n - 1
    if d > 0.0:
        return c, 1, t0 + ((c + 1) - g) * h / d, h / d
    if d < 0.0:
        return c, -1, t0 + (c - g) * h / d, -h / d
    return c, 0, np.inf, np.inf


@njit(cache=True, error_model="numpy")
def _walk(o, d, t0, t1, lo, h, nx, ny, nz, flags, bits):
    """ORs ``bits`` into every leaf that the segment o + d t, t in [t0, t1]
    (already clipped to the box) passes through. The innermost call, once
    per ray: scalars rather than a LeafLattice (a tuple holding arrays costs
    their reference counting on every call)."""
    if t1 < t0:
        return
    ix, sx, tx, dx = _axis_setup(o[0], d[0], t0, lo[0], h, nx)
    iy, sy, ty, dy = _axis_setup(o[1], d[1], t0, lo[1], h, ny)
    iz, sz, tz, dz = _axis_setup(o[2], d[2], t0, lo[2], h, nz)
    while True:
        flags[(ix * ny + iy) * nz + iz] |= bits
        if tx <= ty and tx <= tz:
            if tx >= t1:
                return
            ix += sx
            if ix < 0 or ix >= nx:
                return
            tx += dx
        elif ty <= tz:
            if ty >= t1:
                return
            iy += sy
            if iy < 0 or iy >= ny:
                return
            ty += dy
        else:
            if tz >= t1:
                return
            iz += sz
            if iz < 0 or iz >= nz:
                return
            tz += dz


@njit(cache=True, inline="always", error_model="numpy")
def _point_cell(x, lo, h, n):
    """Cell of a coordinate, -1 outside; a point on the upper face belongs
    to the last cell."""
    c = int(np.floor((x - lo) / h))
    if c == n:
        c = n - 1
    if c < 0 or c >= n:
        return -1
    return c


@njit(cache=True, nogil=True, error_model="numpy")
def trace_view(
    origin_B, directions_B, min_range, max_range, g, flags, t_enter, t_exit
):
    """V_i: marks FLAG_VIEW in every leaf crossed by a ray between
    ``min_range`` and ``max_range`` (all rays, whatever their class), and
    stores each ray's in-box interval [t_enter, t_exit] (t_enter > t_exit
    when the ray misses the box) for :class:`SensorFrame`."""
    for k in range(directions_B.shape[0]):
        d = directions_B[k]
        t0, t1 = _clip_to_box(origin_B, d, min_range, max_range, g.lo, g.hi)
        t_enter[k] = t0
        t_exit[k] = t1
        _walk(
            origin_B, d, t0, t1, g.lo, g.h, g.nx, g.ny, g.nz, flags, FLAG_VIEW
        )


@njit(cache=True, nogil=True, error_model="numpy")
def trace_measurements(frame, rules, g, flags):
    """P_i, O_i, R_i of one frame (all rays); see :func:`_trace_rays`."""
    return _trace_rays(frame, rules, g, flags, 0, frame.ranges.shape[0])


@njit(cache=True, parallel=True, error_model="numpy")
def trace_measurements_parallel(frame, rules, g, flags, n_chunks):
    """As :func:`trace_measurements`, the rays split into ``n_chunks``
    threads, each marking its own copy of the flags, OR-ed at the end (the
    same result: OR is order independent)."""
    n = frame.ranges.shape[0]
    buffers = np.zeros((n_chunks, flags.shape[0]), np.uint8)
    counts = np.zeros(n_chunks, np.int64)
    for c in prange(n_chunks):
        counts[c] = _trace_rays(
            frame,
            rules,
            g,
            buffers[c],
            c * n // n_chunks,
            (c + 1) * n // n_chunks,
        )
    _or_buffers(buffers, flags)
    return counts.sum()


@njit(cache=True, parallel=True, error_model="numpy")
def _or_buffers(buffers, flags):
    """flags |= every row of ``buffers`` (the threads' private copies)."""
    for v in prange(flags.shape[0]):
        f = flags[v]
        for c in range(buffers.shape[0]):
            f |= buffers[c, v]
        flags[v] = f


@njit(cache=True, error_model="numpy")
def _trace_rays(frame, rules, g, flags, k_begin, k_end):
    """P_i, O_i, R_i and the invalid-ray leaves of rays k_begin..k_end-1.

    For an OBSTACLE ray with range r: the leaf holding the point gets
    FLAG_POINT (if the point is in the box) and every leaf on the ray from r
    to the ray's box exit gets FLAG_OCCLUDED (the point's own leaf
    included). A ROBOT ray marks FLAG_ROBOT the same way. An INVALID ray
    marks ``rules.invalid_bits`` on its in-box part of [min_range,
    max_range]. Rays are clipped to the box, so a point outside the box
    still occludes the box space behind it. A point beyond the ray's box
    exit (the seed's "farther than the box") costs one comparison: its
    in-box part is free, which V_i already holds. A point lower than
    ``rules.z_floor_points`` (in B) is taken as the floor: it marks nothing
    (the ray before it is free, the space below the floor is not
    monitored). Returns the number of obstacle points inside the box."""
    n_points = 0
    origin_B = frame.origin_B
    lo, h, nx, ny, nz = g.lo, g.h, g.nx, g.ny, g.nz
    invalid_bits = np.uint8(rules.invalid_bits)
    for k in range(k_begin, k_end):
        t1 = frame.t_exit[k]
        t0 = frame.t_enter[k]
        if t1 < t0:
            continue
        c = frame.classes[k]
        d = frame.directions_B[k]
        if c == _CLASS_INVALID:
            _walk(origin_B, d, t0, t1, lo, h, nx, ny, nz, flags, invalid_bits)
            continue
        r = frame.ranges[k]
        if r > t1:
            continue
        if origin_B[2] + d[2] * r < rules.z_floor_points:
            continue
        if c == _CLASS_OBSTACLE:
            bits = FLAG_OCCLUDED
            if r >= t0:
                # The point itself is inside the box: mark its leaf P_i.
                t0 = r
                i = _point_cell(origin_B[0] + d[0] * r, lo[0], h, nx)
                j = _point_cell(origin_B[1] + d[1] * r, lo[1], h, ny)
                kk = _point_cell(origin_B[2] + d[2] * r, lo[2], h, nz)
                if i >= 0 and j >= 0 and kk >= 0:
                    flags[(i * ny + j) * nz + kk] |= FLAG_POINT
                    n_points += 1
        else:
            bits = FLAG_ROBOT
            if r >= t0:
                t0 = r
        _walk(origin_B, d, t0, t1, lo, h, nx, ny, nz, flags, bits)
    return n_points


@njit(cache=True, nogil=True, error_model="numpy")
def mark_columns(frame, g, k_bottom, k_top, flags):
    """Laser column rule: for every OBSTACLE beam whose point is in the box,
    marks FLAG_POINT | FLAG_OCCLUDED in the vertical column of leaves
    k_bottom..k_top (inclusive) through the point's (i, j)."""
    o = frame.origin_B
    lo, h = g.lo, g.h
    for k in range(frame.ranges.shape[0]):
        if frame.classes[k] != _CLASS_OBSTACLE:
            continue
        r = frame.ranges[k]
        d = frame.directions_B[k]
        i = int(np.floor((o[0] + d[0] * r - lo[0]) / h))
        j = int(np.floor((o[1] + d[1] * r - lo[1]) / h))
        z = o[2] + d[2] * r
        if (
            i < 0
            or i >= g.nx
            or j < 0
            or j >= g.ny
            or z < lo[2]
            or z > g.hi[2]
        ):
            continue
        base = (i * g.ny + j) * g.nz
        for kk in range(k_bottom, k_top + 1):
            flags[base + kk] |= FLAG_POINT | FLAG_OCCLUDED


@njit(cache=True, error_model="numpy")
def fuse(flags, usable_free, C, labels, observed, free):
    """O(t) = U_i C ∩ (P_i ∪ O_i \\ U_{j≠i} F_j), F_i = V_i \\ (O_i ∪ R_i ∪
    invalid).

    flags: (n_sensors, n_leaves) uint8; usable_free[i]: sensor i may free
    space (fresh data); C: (n_leaves,) bool close range. Writes labels
    (0 unknown, 1 free, 2 occupied, 3 occluded), observed (bool: in some
    usable V_i and not hidden by the robot or an invalid ray) and free
    (bool: in some usable F_i and in no P_i, over the whole box). Because
    F_i ∩ O_i = ∅, "not freed by any other sensor" equals "not freed by any
    sensor", so one pass suffices. Branch-free per leaf: one streaming pass
    per sensor ORs its bits into three per-leaf accumulators, then one pass
    labels and counts (SIMD-friendly). Returns (n_occupied, n_occluded,
    n_free, n_close_range, n_close_range_observed)."""
    n_s, n = flags.shape
    acc = np.zeros(n, np.uint8)  # OR of all flags (P, O)
    fre = np.zeros(n, np.uint8)  # some usable sensor frees the leaf
    obs = np.zeros(n, np.uint8)  # some usable sensor observes it
    blocked = FLAG_OCCLUDED | FLAG_ROBOT | FLAG_INVALID
    hidden = FLAG_ROBOT | FLAG_INVALID
    for s in range(n_s):
        row = flags[s]
        if usable_free[s]:
            for v in range(n):
                f = row[v]
                acc[v] |= f
                view = (f & FLAG_VIEW) != 0
                fre[v] |= np.uint8(view & ((f & blocked) == 0))
                obs[v] |= np.uint8(view & ((f & hidden) == 0))
        else:
            for v in range(n):
                acc[v] |= row[v]
    n_occ = 0
    n_ocl = 0
    n_free = 0
    n_c = 0
    n_c_obs = 0
    for v in range(n):
        c = np.uint8(C[v])
        p = np.uint8((acc[v] & FLAG_POINT) != 0)
        o = np.uint8((acc[v] & FLAG_OCCLUDED) != 0)
        fr = fre[v]
        in_o = c & (1 - p) & o & (1 - fr)
        lab = c * p * 2 + in_o * 3
        lab += (lab == 0) * fr
        labels[v] = lab
        observed[v] = obs[v] != 0
        free[v] = (fr & (1 - p)) != 0
        n_c += c
        n_c_obs += c & obs[v]
        n_occ += lab == 2
        n_ocl += lab == 3
        n_free += lab == 1
    return n_occ, n_ocl, n_free, n_c, n_c_obs


@njit(cache=True)
def cube_extent_in_B(half_cell, R_BW, h):
    """Half extents in B of the B-axis-aligned box around a world-aligned
    cube of half size ``half_cell``, shrunk by 1e-9 leaf ``h``: leaves that
    only touch a cell's face (a rounding artefact when the lattices
    coincide) do not meet it."""
    ext = np.empty(3)
    for a in range(3):
        ext[a] = (
            half_cell * (abs(R_BW[a, 0]) + abs(R_BW[a, 1]) + abs(R_BW[a, 2]))
            - 1e-9 * h
        )
    return ext


@njit(cache=True, error_model="numpy")
def mark_cells_in_leaves(centres_W, half_cell, R_BW, p_BW, g, mask):
    """Marks every leaf of ``g`` that intersects the B-axis-aligned bounding
    box of a world-aligned cube (centre c_W, half size ``half_cell``) — a
    cautious (over-approximating) transfer of a world grid of reachable
    cells into the leaves of the tree frame B."""
    lo, h, nx, ny, nz = g.lo, g.h, g.nx, g.ny, g.nz
    ext = cube_extent_in_B(half_cell, R_BW, h)
    for m in range(centres_W.shape[0]):
        c0 = (
            R_BW[0, 0] * centres_W[m, 0]
            + R_BW[0, 1] * centres_W[m, 1]
            + R_BW[0, 2] * centres_W[m, 2]
            + p_BW[0]
        )
        c1 = (
            R_BW[1, 0] * centres_W[m, 0]
            + R_BW[1, 1] * centres_W[m, 1]
            + R_BW[1, 2] * centres_W[m, 2]
            + p_BW[1]
        )
        c2 = (
            R_BW[2, 0] * centres_W[m, 0]
            + R_BW[2, 1] * centres_W[m, 1]
            + R_BW[2, 2] * centres_W[m, 2]
            + p_BW[2]
        )
        # Leaves whose open interior meets [c - ext, c + ext].
        i0 = max(int(np.floor((c0 - ext[0] - lo[0]) / h)), 0)
        i1 = min(int(np.ceil((c0 + ext[0] - lo[0]) / h)) - 1, nx - 1)
        j0 = max(int(np.floor((c1 - ext[1] - lo[1]) / h)), 0)
        j1 = min(int(np.ceil((c1 + ext[1] - lo[1]) / h)) - 1, ny - 1)
        k0 = max(int(np.floor((c2 - ext[2] - lo[2]) / h)), 0)
        k1 = min(int(np.ceil((c2 + ext[2] - lo[2]) / h)) - 1, nz - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                base = (i * ny + j) * nz
                for k in range(k0, k1 + 1):
                    mask[base + k] = True


# ---------------------------------------------------------------------------
# Tiled (decimated) traversal with a conservative tube: the fast default path
# for dense cameras. See :func:`trace_tiles`.

# A tile node's class with at most this many pixels is walked per ray
# (exactly); a uniform node whose starts spread over at most this many
# leaves is one tube (a tightness / speed trade, not a safety one: the tube
# starts at the node's nearest point either way).
TILE_EXACT_RAYS = 4
TILE_SPREAD_LEAVES = 2.0


@njit(cache=True, nogil=True, error_model="numpy")
def rotate_directions(directions_S, R_BS, out):
    """out[k] = R_BS @ directions_S[k] (a plain loop: numpy's (N, 3) @ (3, 3)
    goes through BLAS, slow and thread-hungry for this shape)."""
    for k in range(directions_S.shape[0]):
        x = directions_S[k, 0]
        y = directions_S[k, 1]
        z = directions_S[k, 2]
        for a in range(3):
            out[k, a] = R_BS[a, 0] * x + R_BS[a, 1] * y + R_BS[a, 2] * z


@njit(cache=True, error_model="numpy")
def max_neighbour_chord(directions, height, width):
    """Largest |d_k − d_l| over horizontally and vertically neighbouring
    pixels k, l of a row-major (height, width) image of directions."""
    best = 0.0
    for row in range(height):
        for col in range(width):
            k = row * width + col
            if col + 1 < width:
                ex = directions[k + 1, 0] - directions[k, 0]
                ey = directions[k + 1, 1] - directions[k, 1]
                ez = directions[k + 1, 2] - directions[k, 2]
                e = ex * ex + ey * ey + ez * ez
                if e > best:
                    best = e
            if row + 1 < height:
                ex = directions[k + width, 0] - directions[k, 0]
                ey = directions[k + width, 1] - directions[k, 1]
                ez = directions[k + width, 2] - directions[k, 2]
                e = ex * ex + ey * ey + ez * ez
                if e > best:
                    best = e
    return np.sqrt(best)


@njit(cache=True, nogil=True, error_model="numpy")
def tile_setup(directions_B, height, width, s, tile_dirs, tile_beta):
    """Per s×s pixel tile of a row-major (height, width) image: the unit
    centre direction (normalised mean of the tile's ray directions) and
    ``beta`` = max |d_k − d_c| over the tile's rays, so that every ray point
    o + d_k t lies within ``beta * t`` of the centre ray point o + d_c t.
    Tiles at the right/bottom edge hold the remaining pixels."""
    ntx = (width + s - 1) // s
    nty = (height + s - 1) // s
    for ty in range(nty):
        for tx in range(ntx):
            m = ty * ntx + tx
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for row in range(ty * s, min(ty * s + s, height)):
                for col in range(tx * s, min(tx * s + s, width)):
                    k = row * width + col
                    sx += directions_B[k, 0]
                    sy += directions_B[k, 1]
                    sz += directions_B[k, 2]
            nrm = np.sqrt(sx * sx + sy * sy + sz * sz)
            sx /= nrm
            sy /= nrm
            sz /= nrm
            tile_dirs[m, 0] = sx
            tile_dirs[m, 1] = sy
            tile_dirs[m, 2] = sz
            b = 0.0
            for row in range(ty * s, min(ty * s + s, height)):
                for col in range(tx * s, min(tx * s + s, width)):
                    k = row * width + col
                    ex = directions_B[k, 0] - sx
                    ey = directions_B[k, 1] - sy
                    ez = directions_B[k, 2] - sz
                    e = np.sqrt(ex * ex + ey * ey + ez * ez)
                    if e > b:
                        b = e
            tile_beta[m] = b


@njit(cache=True, inline="always", error_model="numpy")
def _cell_range(a, b, eps, lo, inv_h, n):
    """Cells [i0, i1] (clamped to the grid) meeting [min(a,b) − eps,
    max(a,b) + eps]; i0 > i1 when none."""
    if a > b:
        a, b = b, a
    i0 = int(np.floor((a - eps - lo) * inv_h))
    i1 = int(np.floor((b + eps - lo) * inv_h))
    if i0 < 0:
        i0 = 0
    if i1 > n - 1:
        i1 = n - 1
    return i0, i1


@njit(cache=True, inline="always", error_model="numpy")
def _near_range(a, b, eps, c, lo_c, h, n):
    """Cells [c - 1 or c, c or c + 1] (clamped to the grid) that the
    interval [min(a,b) − eps, max(a,b) + eps] meets, for an interval inside
    cell c = [lo_c, lo_c + h] and eps < h."""
    if a > b:
        a, b = b, a
    i0 = c - 1 if a - eps < lo_c else c
    i1 = c + 1 if b + eps > lo_c + h else c
    if i0 < 0:
        i0 = 0
    if i1 > n - 1:
        i1 = n - 1
    return i0, i1


@njit(cache=True, inline="always", error_model="numpy")
def _axis_window(o, d, inv, ta, tb, i, ci, lo, h, eps):
    """The part [ta', tb'] of [ta, tb] where o + d t is within eps of cell
    i's interval [lo + i h, lo + (i + 1) h] on this axis (empty: ta' > tb';
    inv = 1 / d, unused when d == 0). For i == ci (the cell the piece is
    in) the whole [ta, tb]."""
    if i == ci:
        return ta, tb
    a = lo + i * h - eps
    b = a + h + 2.0 * eps
    if d == 0.0:
        if o < a or o > b:
            return 1.0, 0.0
        return ta, tb
    u = (a - o) * inv
    v = (b - o) * inv
    if u > v:
        u, v = v, u
    if u > ta:
        ta = u
    if v < tb:
        tb = v
    return ta, tb


@njit(cache=True, error_model="numpy")
def _walk_tube(o, d, t0, t1, beta, margin, g, flags, bits, tight, ws):
    """ORs ``bits`` into every leaf meeting the cone-shaped tube of radius
    eps(t) = beta * t + margin around the segment o + d t, t in [t0, t1]
    (t0 >= 0) — more precisely the union over the segment's per-cell pieces
    [ta, tb] of the piece's bounding box grown by eps(tb), or with
    ``tight`` of the piece grown by the cube of half size eps(tb) (both
    supersets of the round tube; ``tight`` is ignored when eps >= h). The
    centre line is walked with the same DDA as :func:`_walk` on the grid
    padded by ceil(eps(t1) / h) cells. ``ws``: (3, 3, 2) float64
    workspace."""
    lo, hi, h, nx, ny, nz = g.lo, g.hi, g.h, g.nx, g.ny, g.nz
    eps = beta * t1 + margin
    # Clip to the box grown by eps (scalar slabs: no temporaries).
    for a in range(3):
        la = lo[a] - eps
        ha = hi[a] + eps
        if d[a] == 0.0:
            if o[a] < la or o[a] > ha:
                return
        else:
            inv = 1.0 / d[a]
            ta_ = (la - o[a]) * inv
            tb_ = (ha - o[a]) * inv
            if ta_ > tb_:
                ta_, tb_ = tb_, ta_
            if ta_ > t0:
                t0 = ta_
            if tb_ < t1:
                t1 = tb_
    if t1 < t0:
        return
    small = eps < h
    pad = int(eps / h) + 1
    inv_h = 1.0 / h
    lx = lo[0] - pad * h
    ly = lo[1] - pad * h
    lz = lo[2] - pad * h
    px = nx + 2 * pad
    py = ny + 2 * pad
    pz = nz + 2 * pad
    ix, sx, tx, dx = _axis_setup(o[0], d[0], t0, lx, h, px)
    iy, sy, ty, dy = _axis_setup(o[1], d[1], t0, ly, h, py)
    iz, sz, tz, dz = _axis_setup(o[2], d[2], t0, lz, h, pz)
    xa = o[0] + d[0] * t0
    ya = o[1] + d[1] * t0
    za = o[2] + d[2] * t0
    ta = t0
    ivx = 1.0 / d[0] if d[0] != 0.0 else 0.0
    ivy = 1.0 / d[1] if d[1] != 0.0 else 0.0
    ivz = 1.0 / d[2] if d[2] != 0.0 else 0.0
    while True:
        tn = tx
        if ty < tn:
            tn = ty
        if tz < tn:
            tn = tz
        tb = tn if tn < t1 else t1
        eps = beta * tb + margin
        xb = o[0] + d[0] * tb
        yb = o[1] + d[1] * tb
        zb = o[2] + d[2] * tb
        if small:
            # The piece lies in cell (ix, iy, iz) - pad: only its faces'
            # neighbours can be within eps. Not ``tight``: every neighbour
            # meeting the piece's bounding box grown by eps. ``tight``: a
            # neighbour is marked only when the piece comes within eps of
            # it on every axis at one common t (the exact test against the
            # piece grown by the cube of half size eps; about half the
            # surplus leaves for about twice the time per tube).
            ci = ix - pad
            cj = iy - pad
            ck = iz - pad
            i0, i1 = _near_range(xa, xb, eps, ci, lx + ix * h, h, nx)
            j0, j1 = _near_range(ya, yb, eps, cj, ly + iy * h, h, ny)
            k0, k1 = _near_range(za, zb, eps, ck, lz + iz * h, h, nz)
            if not tight:
                for i in range(i0, i1 + 1):
                    for j in range(j0, j1 + 1):
                        base = (i * ny + j) * nz
                        for k in range(k0, k1 + 1):
                            flags[base + k] |= bits
            else:
                # t-windows of the cells below / in / above on each axis.
                for q in range(3):
                    ws[q, 1, 0] = ta
                    ws[q, 1, 1] = tb
                if i0 < ci:
                    ws[0, 0, 0], ws[0, 0, 1] = _axis_window(
                        o[0], d[0], ivx, ta, tb, ci - 1, ci, lo[0], h, eps
                    )
                if i1 > ci:
                    ws[0, 2, 0], ws[0, 2, 1] = _axis_window(
                        o[0], d[0], ivx, ta, tb, ci + 1, ci, lo[0], h, eps
                    )
                if j0 < cj:
                    ws[1, 0, 0], ws[1, 0, 1] = _axis_window(
                        o[1], d[1], ivy, ta, tb, cj - 1, cj, lo[1], h, eps
                    )
                if j1 > cj:
                    ws[1, 2, 0], ws[1, 2, 1] = _axis_window(
                        o[1], d[1], ivy, ta, tb, cj + 1, cj, lo[1], h, eps
                    )
                if k0 < ck:
                    ws[2, 0, 0], ws[2, 0, 1] = _axis_window(
                        o[2], d[2], ivz, ta, tb, ck - 1, ck, lo[2], h, eps
                    )
                if k1 > ck:
                    ws[2, 2, 0], ws[2, 2, 1] = _axis_window(
                        o[2], d[2], ivz, ta, tb, ck + 1, ck, lo[2], h, eps
                    )
                for i in range(i0, i1 + 1):
                    ua = ws[0, i - ci + 1, 0]
                    ub = ws[0, i - ci + 1, 1]
                    for j in range(j0, j1 + 1):
                        va = max(ua, ws[1, j - cj + 1, 0])
                        vb = min(ub, ws[1, j - cj + 1, 1])
                        base = (i * ny + j) * nz
                        for k in range(k0, k1 + 1):
                            if max(va, ws[2, k - ck + 1, 0]) <= min(
                                vb, ws[2, k - ck + 1, 1]
                            ):
                                flags[base + k] |= bits
        else:
            i0, i1 = _cell_range(xa, xb, eps, lo[0], inv_h, nx)
            j0, j1 = _cell_range(ya, yb, eps, lo[1], inv_h, ny)
            k0, k1 = _cell_range(za, zb, eps, lo[2], inv_h, nz)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    base = (i * ny + j) * nz
                    for k in range(k0, k1 + 1):
                        flags[base + k] |= bits
        if tn >= t1:
            return
        xa = xb
        ya = yb
        za = zb
        ta = tn
        if tx <= ty and tx <= tz:
            ix += sx
            if ix < 0 or ix >= px:
                return
            tx += dx
        elif ty <= tz:
            iy += sy
            if iy < 0 or iy >= py:
                return
            ty += dy
        else:
            iz += sz
            if iz < 0 or iz >= pz:
                return
            tz += dz


@njit(cache=True, error_model="numpy")
def _class_cone(
    directions_B, width, r0, r1, c0, c1, R0, C0, s, seg_c, c, d_out
):
    """Unit mean direction of the pixels [r0, r1) x [c0, c1) whose scratch
    class (``seg_c``, tile-local, tile corner R0, C0, edge s) is c, or of
    all of them for c = -1, into d_out; returns max |d_k - d_c| over them."""
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for row in range(r0, r1):
        for col in range(c0, c1):
            if c < 0 or seg_c[(row - R0) * s + (col - C0)] == c:
                k = row * width + col
                sx += directions_B[k, 0]
                sy += directions_B[k, 1]
                sz += directions_B[k, 2]
    nrm = np.sqrt(sx * sx + sy * sy + sz * sz)
    sx /= nrm
    sy /= nrm
    sz /= nrm
    d_out[0] = sx
    d_out[1] = sy
    d_out[2] = sz
    b = 0.0
    for row in range(r0, r1):
        for col in range(c0, c1):
            if c < 0 or seg_c[(row - R0) * s + (col - C0)] == c:
                k = row * width + col
                ex = directions_B[k, 0] - sx
                ey = directions_B[k, 1] - sy
                ez = directions_B[k, 2] - sz
                e = np.sqrt(ex * ex + ey * ey + ez * ez)
                if e > b:
                    b = e
    return b


@njit(cache=True, error_model="numpy")
def _trace_tiles(frame, rules, tiles, g, flags, m_begin, m_end):
    """P_i exact, O_i / R_i / invalid leaves by s×s pixel tiles (tiles
    m_begin..m_end-1), refined like a quadtree where a tile is not uniform.

    Each pixel's ray marks a segment of one class (or nothing), exactly as
    :func:`_trace_rays` decides it (the floor test reads ``frame.dz_B``, the
    contiguous z components, for every pixel); an OBSTACLE point inside the
    box marks its own leaf FLAG_POINT, per pixel. Per tile (then per
    quadrant, … down to ``tiles.max_depth`` levels) and class c:

    * at most TILE_EXACT_RAYS pixels mark c: they are walked one by one
      exactly as the per-ray path does (scattered invalid pixels, thin
      silhouettes);
    * every pixel of the node marks c and their starts lie within
      TILE_SPREAD_LEAVES leaves of each other, or the node is at
      ``max_depth``: one
      tube of radius beta * t around a centre ray d_c over [min start, max
      end], beta = max |d_k − d_c| over the node's pixels of class c (a
      pixel point at t is within beta * t of the centre ray point at t, so
      the tube holds every pixel segment); d_c is the mean direction of the
      node, or of its class-c pixels when they do not fill it;
    * otherwise the node is split into its four quadrants.

    The marked leaves are a superset of the exact per-ray ones (the tiles
    never free a leaf that the exact path keeps occluded, robot-hidden or
    invalid); the surplus is the tubes' fattening, the part of a node's
    cone in front of its farther points and, in a node at ``max_depth``,
    the gaps of a class's cone (pixels of other classes inside it)."""
    origin_B = frame.origin_B
    directions_B = frame.directions_B
    dz_B = frame.dz_B
    t_enter = frame.t_enter
    t_exit = frame.t_exit
    ranges = frame.ranges
    classes = frame.classes
    z_floor_points = rules.z_floor_points
    height, width, s = tiles.height, tiles.width, tiles.s
    tile_dirs, tile_beta = tiles.dirs, tiles.beta
    max_depth, tight = tiles.max_depth, tiles.tight
    lo, h, nx, ny, nz = g.lo, g.h, g.nx, g.ny, g.nz
    spread_tol = TILE_SPREAD_LEAVES * h
    n_points = 0
    invalid_bits = np.uint8(rules.invalid_bits)
    K = TILE_EXACT_RAYS
    cls_bits = np.empty(3, np.uint8)
    cls_bits[0] = invalid_bits
    cls_bits[1] = FLAG_ROBOT
    cls_bits[2] = FLAG_OCCLUDED
    t_a = np.empty(3)
    t_b = np.empty(3)
    t_s = np.empty(3)  # largest start
    cnt = np.empty(3, np.int64)
    stack = np.empty((256, 6), np.int64)  # r0, r1, c0, c1, classes, depth
    d_node = np.empty(3)
    d_class = np.empty(3)
    ws = np.empty((3, 3, 2))  # _walk_tube workspace
    # Per-tile scratch (stays in L1): each pixel's marked class and segment.
    seg_c = np.empty(s * s, np.int64)
    seg_a = np.empty(s * s)
    seg_b = np.empty(s * s)
    ntx = (width + s - 1) // s
    for m in range(m_begin, m_end):
        ty = m // ntx
        tx = m - ty * ntx
        R0 = ty * s
        C0 = tx * s
        R1 = min(R0 + s, height)
        C1 = min(C0 + s, width)
        for c in range(3):
            t_a[c] = np.inf
            t_b[c] = -np.inf
            t_s[c] = -np.inf
            cnt[c] = 0
        # Root pass: per-pixel segments, P_i, the tile's class statistics.
        for row in range(R0, R1):
            for col in range(C0, C1):
                k = row * width + col
                l = (row - R0) * s + (col - C0)
                # _pixel_segment, loading only what each test needs.
                c = int(classes[k])
                t1 = t_exit[k]
                r = ranges[k]
                if c != _CLASS_INVALID and (
                    r > t1 or origin_B[2] + dz_B[k] * r < z_floor_points
                ):
                    seg_c[l] = -1
                    continue
                t0 = t_enter[k]
                if t1 < t0:
                    seg_c[l] = -1
                    continue
                if c != _CLASS_INVALID and r >= t0:
                    t0 = r
                seg_c[l] = c
                seg_a[l] = t0
                seg_b[l] = t1
                if t0 < t_a[c]:
                    t_a[c] = t0
                if t0 > t_s[c]:
                    t_s[c] = t0
                if t1 > t_b[c]:
                    t_b[c] = t1
                cnt[c] += 1
                if c == _CLASS_OBSTACLE and t0 == r:
                    i = _point_cell(
                        origin_B[0] + directions_B[k, 0] * r, lo[0], h, nx
                    )
                    j = _point_cell(
                        origin_B[1] + directions_B[k, 1] * r, lo[1], h, ny
                    )
                    kk = _point_cell(origin_B[2] + dz_B[k] * r, lo[2], h, nz)
                    if i >= 0 and j >= 0 and kk >= 0:
                        flags[(i * ny + j) * nz + kk] |= FLAG_POINT
                        n_points += 1
        if cnt[0] + cnt[1] + cnt[2] == 0:
            continue
        stack[0, 0] = R0
        stack[0, 1] = R1
        stack[0, 2] = C0
        stack[0, 3] = C1
        stack[0, 4] = 7
        stack[0, 5] = 0
        top = 1
        root = True
        while top > 0:
            top -= 1
            r0 = stack[top, 0]
            r1 = stack[top, 1]
            c0 = stack[top, 2]
            c1 = stack[top, 3]
            mask = stack[top, 4]
            depth = stack[top, 5]
            n_pix = (r1 - r0) * (c1 - c0)
            if not root:
                for c in range(3):
                    t_a[c] = np.inf
                    t_b[c] = -np.inf
                    t_s[c] = -np.inf
                    cnt[c] = 0
                for row in range(r0, r1):
                    for col in range(c0, c1):
                        l = (row - R0) * s + (col - C0)
                        c = seg_c[l]
                        if c < 0:
                            continue
                        t0 = seg_a[l]
                        t1 = seg_b[l]
                        if t0 < t_a[c]:
                            t_a[c] = t0
                        if t0 > t_s[c]:
                            t_s[c] = t0
                        if t1 > t_b[c]:
                            t_b[c] = t1
                        cnt[c] += 1
            split = 0
            have_cone = False
            beta = 0.0
            for c in range(3):
                n_c = cnt[c]
                if n_c == 0 or not (mask >> c) & 1:
                    continue
                if n_c <= K or n_pix <= K or top + 4 > stack.shape[0]:
                    for row in range(r0, r1):
                        for col in range(c0, c1):
                            l = (row - R0) * s + (col - C0)
                            if seg_c[l] == c:
                                _walk(
                                    origin_B,
                                    directions_B[row * width + col],
                                    seg_a[l],
                                    seg_b[l],
                                    lo,
                                    h,
                                    nx,
                                    ny,
                                    nz,
                                    flags,
                                    cls_bits[c],
                                )
                elif n_c < n_pix and depth >= max_depth:
                    # A class that does not fill the node: its own cone.
                    beta_c = _class_cone(
                        directions_B,
                        width,
                        r0,
                        r1,
                        c0,
                        c1,
                        R0,
                        C0,
                        s,
                        seg_c,
                        c,
                        d_class,
                    )
                    _walk_tube(
                        origin_B,
                        d_class,
                        t_a[c],
                        t_b[c],
                        beta_c,
                        1e-9,
                        g,
                        flags,
                        cls_bits[c],
                        tight,
                        ws,
                    )
                elif depth >= max_depth or (
                    n_c == n_pix and t_s[c] - t_a[c] <= spread_tol
                ):
                    if not have_cone:
                        if root:
                            d_node[0] = tile_dirs[m, 0]
                            d_node[1] = tile_dirs[m, 1]
                            d_node[2] = tile_dirs[m, 2]
                            beta = tile_beta[m]
                        else:
                            beta = _class_cone(
                                directions_B,
                                width,
                                r0,
                                r1,
                                c0,
                                c1,
                                R0,
                                C0,
                                s,
                                seg_c,
                                -1,
                                d_node,
                            )
                        have_cone = True
                    # 1e-9 m: float rounding of the DDA boundary crossings.
                    _walk_tube(
                        origin_B,
                        d_node,
                        t_a[c],
                        t_b[c],
                        beta,
                        1e-9,
                        g,
                        flags,
                        cls_bits[c],
                        tight,
                        ws,
                    )
                else:
                    split |= 1 << c
            root = False
            if split:
                rm = (r0 + r1) // 2
                cm = (c0 + c1) // 2
                for q in range(4):
                    a0 = r0 if q < 2 else rm
                    a1 = rm if q < 2 else r1
                    b0 = c0 if q % 2 == 0 else cm
                    b1 = cm if q % 2 == 0 else c1
                    if a1 > a0 and b1 > b0:
                        stack[top, 0] = a0
                        stack[top, 1] = a1
                        stack[top, 2] = b0
                        stack[top, 3] = b1
                        stack[top, 4] = split
                        stack[top, 5] = depth + 1
                        top += 1
    return n_points


@njit(cache=True, nogil=True, error_model="numpy")
def trace_tiles(frame, rules, tiles, g, flags):
    """P_i, O_i, R_i of one camera frame by tiles; see :func:`_trace_tiles`.
    Returns the number of obstacle points inside the box."""
    return _trace_tiles(frame, rules, tiles, g, flags, 0, tiles.dirs.shape[0])


@njit(cache=True, parallel=True, error_model="numpy")
def trace_tiles_parallel(frame, rules, tiles, g, flags, n_chunks):
    """As :func:`trace_tiles`, the tiles split into ``n_chunks`` threads
    with private flag copies OR-ed at the end (identical result)."""
    n = tiles.dirs.shape[0]
    buffers = np.zeros((n_chunks, flags.shape[0]), np.uint8)
    counts = np.zeros(n_chunks, np.int64)
    for c in prange(n_chunks):
        counts[c] = _trace_tiles(
            frame,
            rules,
            tiles,
            g,
            buffers[c],
            c * n // n_chunks,
            (c + 1) * n // n_chunks,
        )
    _or_buffers(buffers, flags)
    return counts.sum()
