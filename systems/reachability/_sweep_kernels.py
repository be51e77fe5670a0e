"""Numba kernels of the reachability grid (seed §3.2): sweep, collapse, mark.

Every cloud handled here is a :class:`Cloud` ``(p, t, r)``: (N, 3) points
[m] in some body frame, (N,) lower bounds on the time [s] at which each
point can be reached, and (N,) covering radii [m]. The invariant every
kernel keeps is

    for every truly reachable (x, t_x) that the cloud stands for, some cloud
    point i has |x - p_i| <= r_i and t_i <= t_x,

so the final marking (every world cell meeting a ball B(p_i, r_i) gets time
<= t_i) can never miss a reachable point. The module docstring of
``reachability_grid`` gives the argument in full.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

# Joint kinds of a JointSweep.
REVOLUTE = 0
PRISMATIC = 1
WELD = 2
# A polar grid with more slots than this (dense int32, 1 GB) is refused.
MAX_POLAR_SLOTS = 1 << 28


class Cloud(NamedTuple):
    """Points with lower bounds on their reach times and covering radii."""

    p: np.ndarray  # (N, 3) [m], in the cloud's body frame
    t: np.ndarray  # (N,) [s]
    r: np.ndarray  # (N,) [m]


class JointSweep(NamedTuple):
    """A child cloud's motion about (revolute) or along (prismatic) its
    joint, then its placement in the parent frame P."""

    kind: int  # REVOLUTE, PRISMATIC or WELD
    origin_C: np.ndarray  # (3,) a point of the joint axis, in C [m]
    axis_C: np.ndarray  # (3,) unit joint axis, in C
    d_lo: float  # smallest displacement [rad or m], <= 0
    d_hi: float  # largest displacement [rad or m], >= 0
    speed: float  # speed limit [rad/s or m/s]
    R_PC: np.ndarray  # (3, 3) rotation of C in P
    p_PC: np.ndarray  # (3,) origin of C in P [m]


class PolarSizing(NamedTuple):
    """How ``polar_sweep_collapse`` picks its cell size: the smallest of
    s_min 2^(k / 8) (and s_max) [m] whose estimated occupied cells (the
    points the next sweep, or the marking, has to handle) fit
    ``cell_budget`` and whose estimated bin visits (the sweep's own work)
    fit ``visit_budget``."""

    s_min: float
    s_max: float
    cell_budget: float
    visit_budget: float


class CartesianCollapse(NamedTuple):
    """Cells [i s, (i+1) s)^3 of a block of the parent frame (index offset
    ``lo``, shape ``dims``) being filled by ``sweep_into_grid``: ``slot``
    maps a flat cell index to its row in the cell_* arrays (-1: empty)."""

    s: float  # [m]
    lo: np.ndarray  # (3,) int64
    dims: np.ndarray  # (3,) int64
    slot: np.ndarray  # (prod(dims),) int32
    cell_key: np.ndarray  # (capacity,) int64 flat cell index
    cell_t: np.ndarray  # (capacity,) [s] minimum time
    cell_r: np.ndarray  # (capacity,) [m] covering radius


class GridTranslation(NamedTuple):
    """A world-axis translation of the whole grid (a mobile base's x or y):
    every displacement D in [D_lo, D_hi] [m] (D_lo <= 0 <= D_hi) at
    ``speed`` [m/s] along grid axis ``axis``."""

    axis: int
    D_lo: float
    D_hi: float
    speed: float


@njit(cache=True, error_model="numpy")
def _bin_min_abs(b0, b1):
    """min |d| over d in [b0, b1]."""
    if b0 <= 0.0 <= b1:
        return 0.0
    return min(abs(b0), abs(b1))


@njit(cache=True, error_model="numpy")
def grid_index_bounds(p, r, s):
    """Lowest and highest world cell indices met by any ball B(p_i, r_i)."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for axis in range(3):
        lo[axis] = np.iinfo(np.int64).max
        hi[axis] = np.iinfo(np.int64).min
    for i in range(p.shape[0]):
        for axis in range(3):
            a = np.int64(math.floor((p[i, axis] - r[i]) / s))
            b = np.int64(math.floor((p[i, axis] + r[i]) / s))
            if a < lo[axis]:
                lo[axis] = a
            if b > hi[axis]:
                hi[axis] = b
    return lo, hi


@njit(cache=True, error_model="numpy")
def _num_bins(kind, span, rho, spacing):
    if kind == WELD or span <= 0.0:
        return 1
    if kind == REVOLUTE:
        k = int(math.ceil(span * rho / spacing))
    else:
        k = int(math.ceil(span / spacing))
    return k if k >= 1 else 1


@njit(cache=True, error_model="numpy")
def _swept_sample(sweep, p0, p1, p2, c_angle, out):
    """The point (p0, p1, p2) moved by the joint displacement c_angle about
    / along the axis, then mapped into the parent frame."""
    o = sweep.origin_C
    a = sweep.axis_C
    if sweep.kind == REVOLUTE:
        vx = p0 - o[0]
        vy = p1 - o[1]
        vz = p2 - o[2]
        along = vx * a[0] + vy * a[1] + vz * a[2]
        cs = math.cos(c_angle)
        sn = math.sin(c_angle)
        f = (1.0 - cs) * along
        q0 = o[0] + cs * vx + sn * (a[1] * vz - a[2] * vy) + f * a[0]
        q1 = o[1] + cs * vy + sn * (a[2] * vx - a[0] * vz) + f * a[1]
        q2 = o[2] + cs * vz + sn * (a[0] * vy - a[1] * vx) + f * a[2]
    elif sweep.kind == PRISMATIC:
        q0 = p0 + c_angle * a[0]
        q1 = p1 + c_angle * a[1]
        q2 = p2 + c_angle * a[2]
    else:
        q0 = p0
        q1 = p1
        q2 = p2
    R = sweep.R_PC
    x = sweep.p_PC
    for row in range(3):
        out[row] = R[row, 0] * q0 + R[row, 1] * q1 + R[row, 2] * q2 + x[row]


@njit(cache=True, error_model="numpy")
def _rho(p0, p1, p2, o, a):
    vx = p0 - o[0]
    vy = p1 - o[1]
    vz = p2 - o[2]
    along = vx * a[0] + vy * a[1] + vz * a[2]
    wx = vx - along * a[0]
    wy = vy - along * a[1]
    wz = vz - along * a[2]
    return math.sqrt(wx * wx + wy * wy + wz * wz)


@njit(cache=True, error_model="numpy")
def _point_rho(sweep, p, i):
    if sweep.kind != REVOLUTE:
        return 0.0
    return _rho(p[i, 0], p[i, 1], p[i, 2], sweep.origin_C, sweep.axis_C)


@njit(cache=True, error_model="numpy")
def count_samples(cloud, sweep, spacing):
    """Number of samples ``sweep_points`` emits at ``spacing`` [m]."""
    span = sweep.d_hi - sweep.d_lo
    total = 0
    for i in range(cloud.p.shape[0]):
        rho = _point_rho(sweep, cloud.p, i)
        total += _num_bins(sweep.kind, span, rho, spacing)
    return total


@njit(cache=True, error_model="numpy")
def sweep_points(cloud, sweep, spacing):
    """The sampled sweep, every sample in the parent frame: per point k
    bins of the displacement range (arcs of at most ``spacing``); each bin
    emits the point moved by the bin's centre, with time max(t, min |d| over
    the bin / speed) and radius r + 2 rho sin(w / 4) (revolute, w the bin's
    angle: the largest chord between the bin centre and any angle of the
    bin) or r + w / 2 (prismatic)."""
    p = cloud.p
    span = sweep.d_hi - sweep.d_lo
    n = p.shape[0]
    total = count_samples(cloud, sweep, spacing)
    out_p = np.empty((total, 3))
    out_t = np.empty(total)
    out_r = np.empty(total)
    out = np.empty(3)
    m = 0
    for i in range(n):
        rho = _point_rho(sweep, p, i)
        k = _num_bins(sweep.kind, span, rho, spacing)
        w = span / k
        if sweep.kind == REVOLUTE:
            grow = 2.0 * rho * math.sin(0.25 * w)
        elif sweep.kind == PRISMATIC:
            grow = 0.5 * w
        else:
            grow = 0.0
        for j in range(k):
            if sweep.kind == WELD:
                c = 0.0
                bin_time = cloud.t[i]
            else:
                b0 = sweep.d_lo + j * w
                c = b0 + 0.5 * w
                bin_time = max(
                    cloud.t[i], _bin_min_abs(b0, b0 + w) / sweep.speed
                )
            _swept_sample(sweep, p[i, 0], p[i, 1], p[i, 2], c, out)
            out_p[m, 0] = out[0]
            out_p[m, 1] = out[1]
            out_p[m, 2] = out[2]
            out_t[m] = bin_time
            out_r[m] = cloud.r[i] + grow
            m += 1
    return Cloud(out_p, out_t, out_r)


@njit(cache=True, error_model="numpy")
def swept_bounds(cloud, sweep, s, lo, hi):
    """Widens the cell index range [lo, hi] (in place) so that it holds
    every sample ``sweep_into_grid`` could emit, from a per-point bound:
    the point's full circle about the axis (revolute) or its segment
    (prismatic), in the parent frame."""
    p = cloud.p
    o = sweep.origin_C
    a = sweep.axis_C
    R = sweep.R_PC
    x = sweep.p_PC
    ar = np.empty(3)
    for row in range(3):
        ar[row] = R[row, 0] * a[0] + R[row, 1] * a[1] + R[row, 2] * a[2]
    ext = np.empty(3)
    centre = np.empty(3)
    for i in range(p.shape[0]):
        if sweep.kind == REVOLUTE:
            vx = p[i, 0] - o[0]
            vy = p[i, 1] - o[1]
            vz = p[i, 2] - o[2]
            along = vx * a[0] + vy * a[1] + vz * a[2]
            wx = vx - along * a[0]
            wy = vy - along * a[1]
            wz = vz - along * a[2]
            rho = math.sqrt(wx * wx + wy * wy + wz * wz)
            c0 = o[0] + along * a[0]
            c1 = o[1] + along * a[1]
            c2 = o[2] + along * a[2]
            for row in range(3):
                centre[row] = (
                    R[row, 0] * c0 + R[row, 1] * c1 + R[row, 2] * c2 + x[row]
                )
                ext[row] = rho * math.sqrt(max(0.0, 1.0 - ar[row] ** 2)) + 1e-9
        else:
            prismatic = sweep.kind == PRISMATIC
            dmid = 0.5 * (sweep.d_lo + sweep.d_hi) if prismatic else 0.0
            half = 0.5 * (sweep.d_hi - sweep.d_lo) if prismatic else 0.0
            q0 = p[i, 0] + dmid * a[0]
            q1 = p[i, 1] + dmid * a[1]
            q2 = p[i, 2] + dmid * a[2]
            for row in range(3):
                centre[row] = (
                    R[row, 0] * q0 + R[row, 1] * q1 + R[row, 2] * q2 + x[row]
                )
                ext[row] = half * abs(ar[row]) + 1e-9
        for row in range(3):
            c_lo = np.int64(math.floor((centre[row] - ext[row]) / s))
            c_hi = np.int64(math.floor((centre[row] + ext[row]) / s))
            if c_lo < lo[row]:
                lo[row] = c_lo
            if c_hi > hi[row]:
                hi[row] = c_hi


@njit(cache=True, error_model="numpy")
def sweep_into_grid(cloud, sweep, spacing, collapse, m):
    """``sweep_points``' samples collapsed straight into the Cartesian
    cells of ``collapse``: per cell the minimum time and the radius
    max(|sample - centre| + sample radius). Returns the new number of
    occupied cells (rows) after ``m``."""
    p = cloud.p
    t = cloud.t
    r = cloud.r
    s = collapse.s
    lo = collapse.lo
    ny = collapse.dims[1]
    nz = collapse.dims[2]
    slot = collapse.slot
    span = sweep.d_hi - sweep.d_lo
    kind = sweep.kind
    out = np.empty(3)
    for i in range(p.shape[0]):
        rho = _point_rho(sweep, p, i)
        k = _num_bins(kind, span, rho, spacing)
        w = span / k
        if kind == REVOLUTE:
            grow = 2.0 * rho * math.sin(0.25 * w)
        elif kind == PRISMATIC:
            grow = 0.5 * w
        else:
            grow = 0.0
        for j in range(k):
            if kind == WELD:
                c = 0.0
                bin_time = t[i]
            else:
                b0 = sweep.d_lo + j * w
                c = b0 + 0.5 * w
                bin_time = max(t[i], _bin_min_abs(b0, b0 + w) / sweep.speed)
            _swept_sample(sweep, p[i, 0], p[i, 1], p[i, 2], c, out)
            fx = math.floor(out[0] / s)
            fy = math.floor(out[1] / s)
            fz = math.floor(out[2] / s)
            key = (
                (np.int64(fx) - lo[0]) * ny + (np.int64(fy) - lo[1])
            ) * nz + (np.int64(fz) - lo[2])
            dx = out[0] - (fx + 0.5) * s
            dy = out[1] - (fy + 0.5) * s
            dz = out[2] - (fz + 0.5) * s
            reach = math.sqrt(dx * dx + dy * dy + dz * dz) + r[i] + grow
            row = slot[key]
            if row < 0:
                slot[key] = m
                collapse.cell_key[m] = key
                collapse.cell_t[m] = bin_time
                collapse.cell_r[m] = reach
                m += 1
            else:
                if bin_time < collapse.cell_t[row]:
                    collapse.cell_t[row] = bin_time
                if reach > collapse.cell_r[row]:
                    collapse.cell_r[row] = reach
    return m


@njit(cache=True, error_model="numpy")
def collapsed_cloud(collapse, m):
    """The first m occupied cells of ``collapse`` as a Cloud of cell
    centres."""
    s = collapse.s
    lo = collapse.lo
    ny = collapse.dims[1]
    nz = collapse.dims[2]
    centres = np.empty((m, 3))
    for j in range(m):
        key = collapse.cell_key[j]
        iz = key % nz
        iy = (key // nz) % ny
        ix = key // (nz * ny)
        centres[j, 0] = (lo[0] + ix + 0.5) * s
        centres[j, 1] = (lo[1] + iy + 0.5) * s
        centres[j, 2] = (lo[2] + iz + 0.5) * s
    return Cloud(
        centres, collapse.cell_t[:m].copy(), collapse.cell_r[:m].copy()
    )


@njit(cache=True, error_model="numpy")
def quantise_times(t, quantum):
    """Rounds times down to multiples of ``quantum`` (conservative), in
    place."""
    for j in range(t.shape[0]):
        t[j] = math.floor(t[j] / quantum + 1e-9) * quantum


@njit(cache=True, error_model="numpy")
def time_level_indices(t, quantum, n_levels):
    """Per time, the index of the time level k quantum it rounds down to
    (as ``quantise_times``), clipped to the last of ``n_levels``."""
    level_of = np.empty(t.shape[0], np.int64)
    for i in range(t.shape[0]):
        k = np.int64(math.floor(t[i] / quantum + 1e-9))
        level_of[i] = min(max(k, 0), n_levels - 1)
    return level_of


@njit(cache=True, error_model="numpy")
def dilate_along_axis(grid, translation, s, quantum):
    """Translates the reachable cells along a grid axis by every world
    displacement of ``translation`` (a GridTranslation).

    Knowing only that a point is somewhere in cell i, it can land in cell
    i + k iff some D in [D_lo, D_hi] lies in ((k-1) s, (k+1) s); its time is
    max(t_i, inf |D| over that intersection / speed), rounded down to
    ``quantum``. Returns the dilated grid (same shape; the caller sizes the
    grid to hold every target). Loops are ordered so that each shift reads
    and writes whole contiguous rows."""
    axis = translation.axis
    D_lo = translation.D_lo
    D_hi = translation.D_hi
    out = grid.copy()
    nx, ny, nz = grid.shape
    k_lo = int(math.floor(D_lo / s)) - 1
    k_hi = int(math.ceil(D_hi / s)) + 1
    nk = k_hi - k_lo + 1
    shift_time = np.full(nk, np.inf)
    for idx in range(nk):
        k = k_lo + idx
        if D_lo < (k + 1) * s and D_hi > (k - 1) * s:
            a = max(D_lo, (k - 1) * s)
            b = min(D_hi, (k + 1) * s)
            t = _bin_min_abs(a, b) / translation.speed
            shift_time[idx] = math.floor(t / quantum + 1e-9) * quantum
    if axis == 0:
        for ix in range(nx):
            for idx in range(nk):
                st = shift_time[idx]
                if st == np.inf:
                    continue
                jx = ix + k_lo + idx
                if jx < 0 or jx >= nx:
                    continue
                for iy in range(ny):
                    for iz in range(nz):
                        t0 = grid[ix, iy, iz]
                        t = t0 if t0 > st else st
                        if t < out[jx, iy, iz]:
                            out[jx, iy, iz] = t
    elif axis == 1:
        for ix in range(nx):
            for iy in range(ny):
                for idx in range(nk):
                    st = shift_time[idx]
                    if st == np.inf:
                        continue
                    jy = iy + k_lo + idx
                    if jy < 0 or jy >= ny:
                        continue
                    for iz in range(nz):
                        t0 = grid[ix, iy, iz]
                        t = t0 if t0 > st else st
                        if t < out[ix, jy, iz]:
                            out[ix, jy, iz] = t
    else:
        for ix in range(nx):
            for iy in range(ny):
                for iz in range(nz):
                    t0 = grid[ix, iy, iz]
                    if t0 == np.inf:
                        continue
                    for idx in range(nk):
                        st = shift_time[idx]
                        if st == np.inf:
                            continue
                        jz = iz + k_lo + idx
                        if jz < 0 or jz >= nz:
                            continue
                        t = t0 if t0 > st else st
                        if t < out[ix, iy, jz]:
                            out[ix, iy, jz] = t
    return out


@njit(cache=True, error_model="numpy")
def add_z_run(diff, level, gx, gy, z, half, lo_z, s):
    """Adds the run of cells of column (gx, gy) that [z - half, z + half]
    meets (clipped to the block) to level ``level`` of ``diff``."""
    nz = diff.shape[3] - 1
    z_lo = max(np.int64(0), np.int64(math.floor((z - half) / s)) - lo_z)
    z_hi = min(nz - 1, np.int64(math.floor((z + half) / s)) - lo_z)
    if z_lo <= z_hi:
        diff[level, gx, gy, z_lo] += 1
        diff[level, gx, gy, z_hi + 1] -= 1


@njit(cache=True, error_model="numpy")
def accumulate_balls(diff, lo, s, cloud, level_of):
    """Adds each ball B(p_i, r_i)'s z runs (per (x, y) column of cells
    [i s, (i+1) s)^2, the run of z cells the ball meets, from the exact
    squared distance of its centre to the column) at time level
    ``level_of[i]`` to the per-level difference array ``diff`` (levels, nx,
    ny, nz + 1) of the world block starting at cell ``lo``."""
    p = cloud.p
    r = cloud.r
    nx, ny = diff.shape[1], diff.shape[2]
    for i in range(p.shape[0]):
        li = level_of[i]
        rr = r[i] * r[i]
        ax = np.int64(math.floor((p[i, 0] - r[i]) / s))
        bx = np.int64(math.floor((p[i, 0] + r[i]) / s))
        ay = np.int64(math.floor((p[i, 1] - r[i]) / s))
        by = np.int64(math.floor((p[i, 1] + r[i]) / s))
        for ix in range(ax, bx + 1):
            gx = ix - lo[0]
            if gx < 0 or gx >= nx:
                continue
            x0 = ix * s
            dx = 0.0
            if p[i, 0] < x0:
                dx = x0 - p[i, 0]
            elif p[i, 0] > x0 + s:
                dx = p[i, 0] - x0 - s
            for iy in range(ay, by + 1):
                gy = iy - lo[1]
                if gy < 0 or gy >= ny:
                    continue
                y0 = iy * s
                dy = 0.0
                if p[i, 1] < y0:
                    dy = y0 - p[i, 1]
                elif p[i, 1] > y0 + s:
                    dy = p[i, 1] - y0 - s
                dxy = dx * dx + dy * dy
                if dxy > rr:
                    continue
                add_z_run(
                    diff, li, gx, gy, p[i, 2], math.sqrt(rr - dxy), lo[2], s
                )


@njit(cache=True, error_model="numpy")
def resolve_levels(grid, diff, levels):
    """Per cell, the smallest level whose runs in ``diff`` cover it (if
    smaller than the cell's time in ``grid``)."""
    nx, ny, nz = grid.shape
    for k in range(levels.shape[0]):
        tk = levels[k]
        for gx in range(nx):
            for gy in range(ny):
                run = 0
                for gz in range(nz):
                    run += diff[k, gx, gy, gz]
                    if run > 0 and tk < grid[gx, gy, gz]:
                        grid[gx, gy, gz] = tk


@njit(cache=True, error_model="numpy")
def _polar_frame(a):
    """Unit vectors e1, e2 with (e1, e2, a) right-handed orthonormal."""
    ax, ay, az = a[0], a[1], a[2]
    if abs(ax) < 0.9:
        hx, hy, hz = 1.0, 0.0, 0.0
    else:
        hx, hy, hz = 0.0, 1.0, 0.0
    # e1 = normalise(h - (h.a) a); e2 = a x e1.
    d = hx * ax + hy * ay + hz * az
    e1 = np.empty(3)
    e1[0] = hx - d * ax
    e1[1] = hy - d * ay
    e1[2] = hz - d * az
    n = math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    for row in range(3):
        e1[row] /= n
    e2 = np.empty(3)
    e2[0] = ay * e1[2] - az * e1[1]
    e2[1] = az * e1[0] - ax * e1[2]
    e2[2] = ax * e1[1] - ay * e1[0]
    return e1, e2


@njit(cache=True, error_model="numpy")
def _polar_cost(rho, along, phi, extent, span, s, visit_budget, cell_budget):
    """(estimated bin visits, estimated occupied cells) of a polar sweep of
    cell size s (the points' distances to the axis, heights along it and
    angles about it; ``extent`` = (z_min, z_max, rho_max) of them): per
    point, the bins its arc meets; per occupied (ring, slab) pair, the bins
    its members' angles plus the span can meet (at most the ring's bins).
    Both sums only grow, so as soon as one exceeds its budget the size is
    rejected: (inf, inf)."""
    n = rho.shape[0]
    two_pi = 2.0 * math.pi
    z_min, z_max, rho_max = extent
    k0 = np.int64(math.floor(z_min / s))
    n_slabs = np.int64(math.floor(z_max / s)) - k0 + 1
    n_rings = np.int64(math.floor(rho_max / s)) + 1
    if n_rings * n_slabs > MAX_POLAR_SLOTS:
        return np.inf, np.inf
    # Each ring's bins, and a point's visits in that ring.
    ring_bins = np.empty(n_rings)
    ring_visits = np.empty(n_rings)
    for j in range(n_rings):
        ring_bins[j] = max(1, math.ceil(two_pi * (j + 0.5)))
        ring_visits[j] = span * ring_bins[j] / two_pi + 1.0
    ring_of = np.empty(n, np.int64)
    visits = 0.0
    for i in range(n):
        j = min(np.int64(math.floor(rho[i] / s)), n_rings - 1)
        ring_of[i] = j
        visits += ring_visits[j]
        if visits > visit_budget:
            return np.inf, np.inf
    lo = np.full(n_rings * n_slabs, np.inf)
    hi = np.full(n_rings * n_slabs, -np.inf)
    for i in range(n):
        k = min(max(np.int64(math.floor(along[i] / s)) - k0, 0), n_slabs - 1)
        q = ring_of[i] * n_slabs + k
        lo[q] = min(lo[q], phi[i])
        hi[q] = max(hi[q], phi[i])
    cells = 0.0
    for j in range(n_rings):
        nb = ring_bins[j]
        for k in range(n_slabs):
            q = j * n_slabs + k
            if lo[q] <= hi[q]:
                cells += min(nb, (hi[q] - lo[q] + span) * nb / two_pi + 2.0)
        if cells > cell_budget:
            return np.inf, np.inf
    return visits, cells


@njit(cache=True, error_model="numpy")
def _cell_size(rho, along, phi, extent, span, sizing):
    """(s, its estimated bin visits) by ``sizing``: both estimates only
    decrease with s, so a bisection over the sizes."""
    sizes = [sizing.s_min]
    while sizes[-1] * 1.0905077327 < sizing.s_max:
        sizes.append(sizes[-1] * 1.0905077327)
    sizes.append(sizing.s_max)
    lo = 0
    hi = len(sizes) - 1
    hi_visits = -1.0  # not yet estimated: only for the coarsest size
    while lo < hi:
        mid = (lo + hi) // 2
        visits, cells = _polar_cost(
            rho,
            along,
            phi,
            extent,
            span,
            sizes[mid],
            sizing.visit_budget,
            sizing.cell_budget,
        )
        if visits <= sizing.visit_budget and cells <= sizing.cell_budget:
            hi = mid
            hi_visits = visits
        else:
            lo = mid + 1
    if hi_visits < 0.0:
        hi_visits, _ = _polar_cost(
            rho, along, phi, extent, span, sizes[hi], np.inf, np.inf
        )
    return sizes[lo], hi_visits


@njit(cache=True, error_model="numpy")
def polar_sweep_collapse(cloud, sweep, sizing):
    """Sweeps ``cloud`` about the revolute axis of ``sweep`` by every angle
    d in [d_lo, d_hi] (d_lo <= 0 <= d_hi, d_hi - d_lo <= 2 pi) and collapses
    the swept arcs into a polar grid of the axis in the parent frame, in
    one pass with no sweep samples. Returns (collapsed Cloud, the
    estimated bin visits of the sweep).

    Polar grid (in the parent frame: origin o_P, axis a_P, perpendicular
    unit vectors e1, e2): rings j (rho in [j s, (j+1) s)) x slabs k (along
    in [k s, (k+1) s)) x n_j angular bins of width dphi_j = 2 pi / n_j,
    n_j = ceil(2 pi rho_m / s) (rho_m = (j + 1/2) s: an arc of at most s at
    the ring's middle). A point keeps its rho_i and along_i under the
    rotation, so its arc lies in one ring and slab; every bin it meets
    gets the time max(t_i, min |d| over the part of [d_lo, d_hi] whose
    angle lies in the bin / speed): every swept position in that bin is
    reached no earlier.

    Cell size (``sizing``, a PolarSizing): the finest whose estimated
    occupied cells and bin visits fit its budgets. Any s > 0 keeps the
    invariant; the budgets only trade time for tightness.

    Each cell's representative sits at the bin's middle angle theta_m and,
    whichever gives the smaller radius, either

    * (cell fit) at the middle rho_c = (rho_lo + rho_hi) / 2, z_c = (z_lo +
      z_hi) / 2 of the rho and along ranges of the arcs that met the cell,
      radius r_max + sqrt(h_z^2 + h_rho^2 + 4 rho_hi rho_c sin^2(dphi / 4))
      (h_z = (z_hi - z_lo) / 2, h_rho likewise, r_max the largest member
      radius), or
    * (slab fit) at its (ring, slab) pair's fitted point (the middle of the
      pair's members' rho and along ranges), radius the largest over the
      members of r_i + sqrt((z_i - z_c)^2 + (rho_i - rho_c)^2 + 4 rho_i
      rho_c sin^2(dphi / 4)).

    A swept position y of member i (rho_i, z_i, angle theta within dphi / 2
    of theta_m) has, by the law of cosines, |y - c|^2 = (z_i - z_c)^2 +
    (rho_i - rho_c)^2 + 4 rho_i rho_c sin^2((theta - theta_m) / 2), and each
    term is at most its counterpart above, so |y - c| + r_i <= radius: the
    invariant, with no sample chord. Only the (ring, slab) pairs that hold
    points get bin slots, so a fine s on a large extent costs memory only
    where the cloud is. Raises ValueError when the polar grid would hold
    more than ``MAX_POLAR_SLOTS`` slots."""
    p = cloud.p
    n = p.shape[0]
    two_pi = 2.0 * math.pi
    R = sweep.R_PC
    x = sweep.p_PC
    a = sweep.axis_C
    o = sweep.origin_C
    d_lo = sweep.d_lo
    d_hi = sweep.d_hi
    a_P = np.empty(3)
    o_P = np.empty(3)
    for row in range(3):
        a_P[row] = R[row, 0] * a[0] + R[row, 1] * a[1] + R[row, 2] * a[2]
        o_P[row] = (
            R[row, 0] * o[0] + R[row, 1] * o[1] + R[row, 2] * o[2] + x[row]
        )
    e1, e2 = _polar_frame(a_P)
    rho = np.empty(n)
    along = np.empty(n)
    phi = np.empty(n)
    z_min = np.inf
    z_max = -np.inf
    rho_max = 0.0
    for i in range(n):
        vx = (
            R[0, 0] * p[i, 0]
            + R[0, 1] * p[i, 1]
            + R[0, 2] * p[i, 2]
            + x[0]
            - o_P[0]
        )
        vy = (
            R[1, 0] * p[i, 0]
            + R[1, 1] * p[i, 1]
            + R[1, 2] * p[i, 2]
            + x[1]
            - o_P[1]
        )
        vz = (
            R[2, 0] * p[i, 0]
            + R[2, 1] * p[i, 1]
            + R[2, 2] * p[i, 2]
            + x[2]
            - o_P[2]
        )
        z = vx * a_P[0] + vy * a_P[1] + vz * a_P[2]
        u1 = vx * e1[0] + vy * e1[1] + vz * e1[2]
        u2 = vx * e2[0] + vy * e2[1] + vz * e2[2]
        along[i] = z
        rho[i] = math.sqrt(u1 * u1 + u2 * u2)
        f = math.atan2(u2, u1)
        if f < 0.0:
            f += two_pi
        phi[i] = f
        if z < z_min:
            z_min = z
        if z > z_max:
            z_max = z
        if rho[i] > rho_max:
            rho_max = rho[i]
    if n == 0:
        return Cloud(np.zeros((0, 3)), np.zeros(0), np.zeros(0)), 0.0
    span = d_hi - d_lo
    s, visits = _cell_size(
        rho, along, phi, (z_min, z_max, rho_max), span, sizing
    )
    k0 = np.int64(math.floor(z_min / s))
    n_slabs = np.int64(math.floor(z_max / s)) - k0 + 1
    n_rings = np.int64(math.floor(rho_max / s)) + 1
    if n_rings * n_slabs > MAX_POLAR_SLOTS:
        raise ValueError("polar_sweep_collapse: polar grid too large")
    bins = np.empty(n_rings, np.int64)
    dphis = np.empty(n_rings)
    sin_quarter = np.empty(n_rings)
    ring_bin = np.empty(n_rings + 1, np.int64)  # first bin of a ring
    ring_bin[0] = 0
    for j in range(n_rings):
        rho_m = (j + 0.5) * s
        bins[j] = max(1, np.int64(math.ceil(two_pi * rho_m / s)))
        dphis[j] = two_pi / bins[j]
        sin_quarter[j] = math.sin(0.25 * dphis[j])
        ring_bin[j + 1] = ring_bin[j] + bins[j]
    # Slots only for the occupied (ring, slab) pairs.
    ring_of = np.empty(n, np.int64)
    slab_of = np.empty(n, np.int64)
    pair = np.full(n_rings * n_slabs, -1, np.int64)
    for i in range(n):
        j = min(np.int64(math.floor(rho[i] / s)), n_rings - 1)
        k = np.int64(math.floor(along[i] / s)) - k0
        if k < 0:
            k = 0
        if k > n_slabs - 1:
            k = n_slabs - 1
        ring_of[i] = j
        slab_of[i] = k
        pair[j * n_slabs + k] = 0
    # The slab fit: one representative rho_c, z_c per (ring, slab) pair,
    # the middle of its members' rho and along ranges.
    pair_rho = np.zeros(n_rings * n_slabs)
    pair_z = np.zeros(n_rings * n_slabs)
    lo_r = np.full(n_rings * n_slabs, np.inf)
    hi_r = np.full(n_rings * n_slabs, -np.inf)
    lo_z = np.full(n_rings * n_slabs, np.inf)
    hi_z = np.full(n_rings * n_slabs, -np.inf)
    for i in range(n):
        q = ring_of[i] * n_slabs + slab_of[i]
        lo_r[q] = min(lo_r[q], rho[i])
        hi_r[q] = max(hi_r[q], rho[i])
        lo_z[q] = min(lo_z[q], along[i])
        hi_z[q] = max(hi_z[q], along[i])
    for q in range(n_rings * n_slabs):
        if pair[q] == 0:
            pair_rho[q] = 0.5 * (lo_r[q] + hi_r[q])
            pair_z[q] = 0.5 * (lo_z[q] + hi_z[q])
    total = np.int64(0)
    for j in range(n_rings):
        for k in range(n_slabs):
            if pair[j * n_slabs + k] == 0:
                pair[j * n_slabs + k] = total
                total += bins[j]
    if total > MAX_POLAR_SLOTS:
        raise ValueError("polar_sweep_collapse: polar grid too large")
    slot = np.full(total, -1, np.int32)
    # Upper bound on the occupied cells: the bins every arc meets.
    capacity = np.int64(0)
    for i in range(n):
        dphi = dphis[ring_of[i]]
        capacity += (
            np.int64(math.floor((phi[i] + d_hi) / dphi))
            - np.int64(math.floor((phi[i] + d_lo) / dphi))
            + 1
        )
    capacity = min(capacity, total)
    cell_j = np.empty(capacity, np.int64)
    cell_k = np.empty(capacity, np.int64)
    cell_b = np.empty(capacity, np.int64)
    # Per cell, in one row (one cache line): time, largest member radius,
    # rho_lo, -rho_hi, z_lo, -z_hi, slab-fit radius (negated maxima: every
    # update is a min).
    cell = np.empty((capacity, 7))
    inv_speed = 1.0 / sweep.speed
    t = cloud.t
    r = cloud.r
    m = 0
    for i in range(n):
        j = ring_of[i]
        k = slab_of[i]
        nb = bins[j]
        dphi = dphis[j]
        rho_m = pair_rho[j * n_slabs + k]
        z_m = pair_z[j * n_slabs + k]
        dz = along[i] - z_m
        dr = rho[i] - rho_m
        sq = sin_quarter[j]
        reach_b = (
            math.sqrt(dz * dz + dr * dr + 4.0 * rho[i] * rho_m * sq * sq)
            + r[i]
        )
        reach = r[i]
        base_key = pair[j * n_slabs + k]
        f = phi[i]
        b_lo = np.int64(math.floor((f + d_lo) / dphi))
        b_hi = np.int64(math.floor((f + d_hi) / dphi))
        # f in [0, 2 pi) and |d_lo| <= 2 pi: b_lo in [-nb, 2 nb).
        bb = b_lo
        while bb < 0:
            bb += nb
        while bb >= nb:
            bb -= nb
        t_i = t[i]
        rho_i = rho[i]
        z_i = along[i]
        for b in range(b_lo, b_hi + 1):
            u = max(d_lo, b * dphi - f)
            v = min(d_hi, (b + 1) * dphi - f)
            if u <= 0.0 <= v:
                d_min = 0.0
            else:
                d_min = min(abs(u), abs(v))
            time = max(t_i, d_min * inv_speed)
            key = base_key + bb
            row = slot[key]
            if row < 0:
                slot[key] = m
                cell_j[m] = j
                cell_k[m] = k
                cell_b[m] = bb
                cell[m, 0] = time
                cell[m, 1] = -reach
                cell[m, 2] = rho_i
                cell[m, 3] = -rho_i
                cell[m, 4] = z_i
                cell[m, 5] = -z_i
                cell[m, 6] = -reach_b
                m += 1
            else:
                cell[row, 0] = min(cell[row, 0], time)
                cell[row, 1] = min(cell[row, 1], -reach)
                cell[row, 2] = min(cell[row, 2], rho_i)
                cell[row, 3] = min(cell[row, 3], -rho_i)
                cell[row, 4] = min(cell[row, 4], z_i)
                cell[row, 5] = min(cell[row, 5], -z_i)
                cell[row, 6] = min(cell[row, 6], -reach_b)
            bb += 1
            if bb == nb:
                bb = 0
    # cos, sin of each bin's middle angle, computed when first needed.
    bin_cos = np.full(ring_bin[n_rings], np.nan)
    bin_sin = np.empty(ring_bin[n_rings])
    cell_p = np.empty((m, 3))
    cell_t = np.empty(m)
    cell_r = np.empty(m)
    for c in range(m):
        j = cell_j[c]
        dphi = dphis[j]
        theta = (cell_b[c] + 0.5) * dphi
        cell_t[c] = cell[c, 0]
        cell_r[c] = -cell[c, 1]
        rho_lo, rho_hi = cell[c, 2], -cell[c, 3]
        z_lo, z_hi = cell[c, 4], -cell[c, 5]
        rho_c = 0.5 * (rho_lo + rho_hi)
        z_c = 0.5 * (z_lo + z_hi)
        h_r = 0.5 * (rho_hi - rho_lo)
        h_z = 0.5 * (z_hi - z_lo)
        sq = sin_quarter[j]
        cell_r[c] += math.sqrt(
            h_z * h_z + h_r * h_r + 4.0 * rho_hi * rho_c * sq * sq
        )
        if -cell[c, 6] < cell_r[c]:
            # The (ring, slab) representative bounds this cell tighter.
            cell_r[c] = -cell[c, 6]
            rho_c = pair_rho[j * n_slabs + cell_k[c]]
            z_c = pair_z[j * n_slabs + cell_k[c]]
        g = ring_bin[j] + cell_b[c]
        if math.isnan(bin_cos[g]):
            bin_cos[g] = math.cos(theta)
            bin_sin[g] = math.sin(theta)
        c1 = rho_c * bin_cos[g]
        c2 = rho_c * bin_sin[g]
        for ax in range(3):
            cell_p[c, ax] = o_P[ax] + z_c * a_P[ax] + c1 * e1[ax] + c2 * e2[ax]
    return Cloud(cell_p, cell_t, cell_r), visits
