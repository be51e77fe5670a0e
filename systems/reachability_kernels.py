"""Numba kernels of the reachability grid (seed §3.2): sweep, collapse, mark.

Every cloud handled here is a triple ``(p, t, r)``: (N, 3) points [m] in
some body frame, (N,) lower bounds on the time [s] at which each point can be
reached, and (N,) covering radii [m]. The invariant every kernel keeps is

    for every truly reachable (x, t_x) that the cloud stands for, some cloud
    point i has |x - p_i| <= r_i and t_i <= t_x.

so the final marking (every world cell meeting a ball B(p_i, r_i) gets time
<= t_i) can never miss a reachable point. See ``systems/reachability.py`` for
the argument in full.
"""

import math

import numpy as np
from numba import njit

# Dense collapse grids larger than this fall back to sort-based collapse.
_MAX_DENSE_CELLS = 1 << 25


@njit(cache=True)
def _bin_min_abs(b0, b1):
    """min |d| over d in [b0, b1]."""
    if b0 <= 0.0 <= b1:
        return 0.0
    return min(abs(b0), abs(b1))


@njit(cache=True)
def sweep_revolute(p, t, r, o, a, d_lo, d_hi, speed, spacing):
    """Rotates each point about the axis (origin ``o``, unit direction ``a``)
    by every angle in [d_lo, d_hi] [rad] (d_lo <= 0 <= d_hi).

    The interval is cut, per point, into k bins of width w with
    k = ceil((d_hi - d_lo) * rho / spacing) (rho: distance to the axis); each
    bin emits the point rotated by the bin centre, with time
    max(t, min |d| over the bin / speed) and radius r + 2 rho sin(w / 4), the
    largest chord between the bin centre and any angle of the bin.
    """
    n = p.shape[0]
    span = d_hi - d_lo
    counts = np.empty(n, np.int64)
    total = 0
    for i in range(n):
        vx = p[i, 0] - o[0]
        vy = p[i, 1] - o[1]
        vz = p[i, 2] - o[2]
        along = vx * a[0] + vy * a[1] + vz * a[2]
        wx = vx - along * a[0]
        wy = vy - along * a[1]
        wz = vz - along * a[2]
        rho = math.sqrt(wx * wx + wy * wy + wz * wz)
        k = int(math.ceil(span * rho / spacing))
        if k < 1:
            k = 1
        counts[i] = k
        total += k
    out_p = np.empty((total, 3))
    out_t = np.empty(total)
    out_r = np.empty(total)
    m = 0
    for i in range(n):
        k = counts[i]
        w = span / k
        vx = p[i, 0] - o[0]
        vy = p[i, 1] - o[1]
        vz = p[i, 2] - o[2]
        along = vx * a[0] + vy * a[1] + vz * a[2]
        ux = a[1] * vz - a[2] * vy
        uy = a[2] * vx - a[0] * vz
        uz = a[0] * vy - a[1] * vx
        wx = vx - along * a[0]
        wy = vy - along * a[1]
        wz = vz - along * a[2]
        rho = math.sqrt(wx * wx + wy * wy + wz * wz)
        chord = 2.0 * rho * math.sin(0.25 * w)
        for j in range(k):
            b0 = d_lo + j * w
            b1 = b0 + w
            c = b0 + 0.5 * w
            cs = math.cos(c)
            sn = math.sin(c)
            f = (1.0 - cs) * along
            out_p[m, 0] = o[0] + cs * vx + sn * ux + f * a[0]
            out_p[m, 1] = o[1] + cs * vy + sn * uy + f * a[1]
            out_p[m, 2] = o[2] + cs * vz + sn * uz + f * a[2]
            out_t[m] = max(t[i], _bin_min_abs(b0, b1) / speed)
            out_r[m] = r[i] + chord
            m += 1
    return out_p, out_t, out_r


@njit(cache=True)
def sweep_prismatic(p, t, r, a, d_lo, d_hi, speed, spacing):
    """Translates each point along unit ``a`` by every d in [d_lo, d_hi] [m]
    (d_lo <= 0 <= d_hi): k = ceil((d_hi - d_lo) / spacing) bins of width w,
    each emitting the bin centre with time max(t, min |d| over the bin /
    speed) and radius r + w / 2."""
    n = p.shape[0]
    span = d_hi - d_lo
    k = int(math.ceil(span / spacing))
    if k < 1:
        k = 1
    w = span / k
    out_p = np.empty((n * k, 3))
    out_t = np.empty(n * k)
    out_r = np.empty(n * k)
    m = 0
    for j in range(k):
        b0 = d_lo + j * w
        b1 = b0 + w
        c = b0 + 0.5 * w
        dt = _bin_min_abs(b0, b1) / speed
        for i in range(n):
            out_p[m, 0] = p[i, 0] + c * a[0]
            out_p[m, 1] = p[i, 1] + c * a[1]
            out_p[m, 2] = p[i, 2] + c * a[2]
            out_t[m] = max(t[i], dt)
            out_r[m] = r[i] + 0.5 * w
            m += 1
    return out_p, out_t, out_r


@njit(cache=True)
def transform(p, R, x):
    """R @ p_i + x for every row."""
    n = p.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        for row in range(3):
            out[i, row] = (R[row, 0] * p[i, 0] + R[row, 1] * p[i, 1]
                           + R[row, 2] * p[i, 2] + x[row])
    return out


@njit(cache=True)
def _cell_index_range(p, s):
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for axis in range(3):
        lo[axis] = np.int64(math.floor(p[0, axis] / s))
        hi[axis] = lo[axis]
    for i in range(1, p.shape[0]):
        for axis in range(3):
            c = np.int64(math.floor(p[i, axis] / s))
            if c < lo[axis]:
                lo[axis] = c
            if c > hi[axis]:
                hi[axis] = c
    return lo, hi


@njit(cache=True)
def collapse(p, t, r, s):
    """Collapses the cloud into the cells [i s, (i+1) s)^3 of its own frame:
    one point per occupied cell, at the cell centre c, with the members'
    minimum time and radius max over members of (|p_i - c| + r_i).

    Returns (centres, times, radii); cells in first-touched order.
    """
    n = p.shape[0]
    if n == 0:
        return p.copy(), t.copy(), r.copy()
    lo, hi = _cell_index_range(p, s)
    nx = hi[0] - lo[0] + 1
    ny = hi[1] - lo[1] + 1
    nz = hi[2] - lo[2] + 1
    keys = np.empty(n, np.int64)
    for i in range(n):
        ix = np.int64(math.floor(p[i, 0] / s)) - lo[0]
        iy = np.int64(math.floor(p[i, 1] / s)) - lo[1]
        iz = np.int64(math.floor(p[i, 2] / s)) - lo[2]
        keys[i] = (ix * ny + iy) * nz + iz
    if nx * ny * nz <= _MAX_DENSE_CELLS:
        slot = np.full(nx * ny * nz, -1, np.int64)
        cell_key = np.empty(n, np.int64)
        m = 0
        member_slot = np.empty(n, np.int64)
        for i in range(n):
            key = keys[i]
            if slot[key] < 0:
                slot[key] = m
                cell_key[m] = key
                m += 1
            member_slot[i] = slot[key]
    else:
        order = np.argsort(keys)
        cell_key = np.empty(n, np.int64)
        member_slot = np.empty(n, np.int64)
        m = 0
        previous = np.int64(-1)
        for idx in range(n):
            i = order[idx]
            if idx == 0 or keys[i] != previous:
                cell_key[m] = keys[i]
                m += 1
                previous = keys[i]
            member_slot[i] = m - 1
    centres = np.empty((m, 3))
    times = np.full(m, np.inf)
    radii = np.zeros(m)
    for j in range(m):
        key = cell_key[j]
        iz = key % nz
        iy = (key // nz) % ny
        ix = key // (nz * ny)
        centres[j, 0] = (lo[0] + ix + 0.5) * s
        centres[j, 1] = (lo[1] + iy + 0.5) * s
        centres[j, 2] = (lo[2] + iz + 0.5) * s
    for i in range(n):
        j = member_slot[i]
        dx = p[i, 0] - centres[j, 0]
        dy = p[i, 1] - centres[j, 1]
        dz = p[i, 2] - centres[j, 2]
        reach = math.sqrt(dx * dx + dy * dy + dz * dz) + r[i]
        if reach > radii[j]:
            radii[j] = reach
        if t[i] < times[j]:
            times[j] = t[i]
    return centres, times, radii


@njit(cache=True)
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


@njit(cache=True)
def mark_balls(grid, lo, p, t, r, s):
    """grid[cell] = min(grid[cell], t_i) for every cell [i s, (i+1) s)^3
    (indices offset by ``lo``) that meets the closed ball B(p_i, r_i)."""
    nx, ny, nz = grid.shape
    for i in range(p.shape[0]):
        rr = r[i] * r[i]
        ax = np.int64(math.floor((p[i, 0] - r[i]) / s))
        bx = np.int64(math.floor((p[i, 0] + r[i]) / s))
        ay = np.int64(math.floor((p[i, 1] - r[i]) / s))
        by = np.int64(math.floor((p[i, 1] + r[i]) / s))
        az = np.int64(math.floor((p[i, 2] - r[i]) / s))
        bz = np.int64(math.floor((p[i, 2] + r[i]) / s))
        for ix in range(ax, bx + 1):
            x0 = ix * s
            dx = 0.0
            if p[i, 0] < x0:
                dx = x0 - p[i, 0]
            elif p[i, 0] > x0 + s:
                dx = p[i, 0] - x0 - s
            gx = ix - lo[0]
            if gx < 0 or gx >= nx:
                continue
            for iy in range(ay, by + 1):
                y0 = iy * s
                dy = 0.0
                if p[i, 1] < y0:
                    dy = y0 - p[i, 1]
                elif p[i, 1] > y0 + s:
                    dy = p[i, 1] - y0 - s
                gy = iy - lo[1]
                if gy < 0 or gy >= ny:
                    continue
                dxy = dx * dx + dy * dy
                if dxy > rr:
                    continue
                for iz in range(az, bz + 1):
                    z0 = iz * s
                    dz = 0.0
                    if p[i, 2] < z0:
                        dz = z0 - p[i, 2]
                    elif p[i, 2] > z0 + s:
                        dz = p[i, 2] - z0 - s
                    if dxy + dz * dz > rr:
                        continue
                    gz = iz - lo[2]
                    if gz < 0 or gz >= nz:
                        continue
                    if t[i] < grid[gx, gy, gz]:
                        grid[gx, gy, gz] = t[i]
