"""The reachability grid's last sweep marked straight into the world grid.

The chain's last revolute sweep (a fixed arm's first joint, a mobile base's
yaw) usually turns about W's vertical. Instead of collapsing that sweep into
polar cells, whose covering radius grows by the cell's spread, and marking
one ball per cell, each member ball B(p_i, r_i) (time t_i) is swept about
the vertical axis through o and the world cells its tube meets are marked
directly: the world grid is then the union of the exact tubes, with no
collapse term at all.

Geometry. With the axis vertical, member i has radius rho_i and angle phi_i
about o and height z_i. At rotation theta its centre is
o + rho_i (cos(phi_i + theta), sin(phi_i + theta)) at z_i, so a world cell
(square Q in x, y times [z0, z0 + s]) is met by the swept ball iff
d^2 + dz^2 <= r_i^2, with d the plane distance from Q to the arc
{phi_i + theta: theta in [e_lo, e_hi]} of radius rho_i and dz the distance
from z_i to [z0, z0 + s]. Per (x, y) column the met cells are the run
|z - z_i| <= sqrt(r_i^2 - d^2): one entry of the per-level difference array.

d is bounded from below (never above, so every met cell is marked) by:

- the radial gap max(0, rho_min(Q) - rho_i, rho_i - rho_max(Q)) (rho_min,
  rho_max: the nearest and farthest distance of Q from o): for p on the
  circle and q in Q, |p - q| >= ||p| - |q||. It is exact when Q's angular
  span about o lies within the arc (Q holds points at every distance in
  [rho_min, rho_max], at angles the arc covers);
- when the arc misses Q's angular span, the distance of its nearer end
  point to Q, exactly: for q in Q, |p(alpha) - q| grows with the angle
  between p(alpha) and q, so the arc point nearest to Q is an end.

Time. The ball can only touch the column when its centre's angle is within
mu_i = asin(r_i / rho_i) of Q's angular span (if |p - q| <= r_i < rho_i the
angle gamma between p and q has sin(gamma) = |p - q| sin(angle at q) / rho_i
<= r_i / rho_i, and gamma <= pi / 2 as |p - q| < |p|). The smallest |theta|
that brings phi_i + theta into that widened span, over the speed, is a lower
bound on when the column is first met; the whole run gets max(t_i, that),
rounded down to a time level. Every cell thus gets a time no later than the
true one (cells at a run's far ends may get an earlier time than they need:
conservative).
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


class Arcs(NamedTuple):
    """Member balls swept about the vertical axis through ``o_W`` by a
    rotation theta in [e_lo, e_hi] [rad] about +z at ``speed`` [rad/s]."""

    rho: np.ndarray  # (N,) distance to the axis [m]
    phi: np.ndarray  # (N,) angle about the axis, in [0, 2 pi)
    z: np.ndarray  # (N,) height [m]
    t: np.ndarray  # (N,) lower bounds on the reach times [s]
    r: np.ndarray  # (N,) ball radii [m]
    o_W: np.ndarray  # (3,) a point of the axis [m]
    e_lo: float  # <= 0
    e_hi: float  # >= 0
    speed: float


@njit(cache=True, error_model="numpy")
def _wrap(angle):
    """angle mod 2 pi, in [0, 2 pi) (a loop: the angles here are within a
    few turns, where it beats a float modulo)."""
    while angle < 0.0:
        angle += TWO_PI
    while angle >= TWO_PI:
        angle -= TWO_PI
    return angle


@njit(cache=True, error_model="numpy")
def _point_square_distance(px, py, x0, y0, s):
    return math.sqrt(_point_square_distance2(px, py, x0, y0, s))


@njit(cache=True, error_model="numpy")
def arc_members(cloud, sweep, o_W, s, budget):
    """(rho, phi, z, visits) of the points of ``cloud``, mapped into W by
    the placement of ``sweep`` (a JointSweep into W), about the vertical
    axis through o_W: distance to the axis [m], angle in [0, 2 pi), height
    [m], and the estimated column visits of ``accumulate_arcs`` for arcs of
    the sweep's width [rad] and the cloud's ball radii r: per member (rho
    width + 2 r + s)(2 r + s) / s^2. Stops (empty arrays) as soon as the
    visits exceed ``budget``, before any angle is computed."""
    p = cloud.p
    r = cloud.r
    R = sweep.R_PC
    x = sweep.p_PC
    width = sweep.d_hi - sweep.d_lo
    n = p.shape[0]
    rho = np.empty(n)
    z = np.empty(n)
    dxy = np.empty((n, 2))
    visits = 0.0
    limit = budget * s * s
    for i in range(n):
        w0 = R[0, 0] * p[i, 0] + R[0, 1] * p[i, 1] + R[0, 2] * p[i, 2] + x[0]
        w1 = R[1, 0] * p[i, 0] + R[1, 1] * p[i, 1] + R[1, 2] * p[i, 2] + x[1]
        z[i] = R[2, 0] * p[i, 0] + R[2, 1] * p[i, 1] + R[2, 2] * p[i, 2] + x[2]
        dxy[i, 0] = w0 - o_W[0]
        dxy[i, 1] = w1 - o_W[1]
        rho[i] = math.sqrt(dxy[i, 0] ** 2 + dxy[i, 1] ** 2)
        visits += (rho[i] * width + 2.0 * r[i] + s) * (2.0 * r[i] + s)
        if visits > limit:
            return np.empty(0), np.empty(0), np.empty(0), visits / (s * s)
    phi = np.empty(n)
    for i in range(n):
        phi[i] = _wrap(math.atan2(dxy[i, 1], dxy[i, 0]))
    return rho, phi, z, visits / (s * s)


@njit(cache=True, error_model="numpy")
def _point_square_distance2(px, py, x0, y0, s):
    """Squared distance from (px, py) to the square [x0, x0 + s] x [y0, y0
    + s]."""
    dx = 0.0
    if px < x0:
        dx = x0 - px
    elif px > x0 + s:
        dx = px - x0 - s
    dy = 0.0
    if py < y0:
        dy = y0 - py
    elif py > y0 + s:
        dy = py - y0 - s
    return dx * dx + dy * dy


@njit(cache=True, error_model="numpy")
def _time_level(tau, levels, quantum):
    """Index of the last of ``levels`` (k quantum) that is <= tau."""
    n_levels = levels.shape[0]
    level = 0
    if n_levels > 1:
        level = min(n_levels - 1, np.int64(math.floor(tau / quantum)))
        while level > 0 and levels[level] > tau:
            level -= 1
    return level


@njit(cache=True, error_model="numpy")
def _arc_box(rho, a0, width, u_ax, u_ay, u_bx, u_by):
    """(x_lo, x_hi, y_lo, y_hi) about the axis of the arc of radius rho over
    the angles [a0, a0 + width], whose ends are the unit vectors u_a, u_b:
    its end points and the axis extremes it passes."""
    x_lo, x_hi = rho * min(u_ax, u_bx), rho * max(u_ax, u_bx)
    y_lo, y_hi = rho * min(u_ay, u_by), rho * max(u_ay, u_by)
    for q in range(4):
        if _wrap(q * 0.5 * math.pi - a0) <= width:
            if q == 0:
                x_hi = rho
            elif q == 1:
                y_hi = rho
            elif q == 2:
                x_lo = -rho
            else:
                y_lo = -rho
    return x_lo, x_hi, y_lo, y_hi


@njit(cache=True, error_model="numpy")
def arc_ends(arcs):
    """(N, 8) per member: the unit vectors u_a, u_b of its arc's ends about
    the axis (x, y each) and the arc's box (x_lo, x_hi, y_lo, y_hi) about
    the axis (``_arc_box``); computed once for ``arc_index_bounds`` and
    ``accumulate_arcs``."""
    rho, phi = arcs.rho, arcs.phi
    e_lo, e_hi = arcs.e_lo, arcs.e_hi
    arc_w = e_hi - e_lo
    # The arc's ends from cos, sin of phi_i: two sines per member, not four.
    cos_lo, sin_lo = math.cos(e_lo), math.sin(e_lo)
    cos_hi, sin_hi = math.cos(e_hi), math.sin(e_hi)
    ends = np.empty((rho.shape[0], 8))
    for i in range(rho.shape[0]):
        c_i, s_i = math.cos(phi[i]), math.sin(phi[i])
        u_ax = c_i * cos_lo - s_i * sin_lo
        u_ay = s_i * cos_lo + c_i * sin_lo
        u_bx = c_i * cos_hi - s_i * sin_hi
        u_by = s_i * cos_hi + c_i * sin_hi
        x_lo, x_hi, y_lo, y_hi = _arc_box(
            rho[i], phi[i] + e_lo, arc_w, u_ax, u_ay, u_bx, u_by
        )
        ends[i, 0] = u_ax
        ends[i, 1] = u_ay
        ends[i, 2] = u_bx
        ends[i, 3] = u_by
        ends[i, 4] = x_lo
        ends[i, 5] = x_hi
        ends[i, 6] = y_lo
        ends[i, 7] = y_hi
    return ends


@njit(cache=True, error_model="numpy")
def arc_index_bounds(arcs, ends, s, lo, hi):
    """Widens the world cell index bounds lo, hi (3,) to every cell a swept
    member's tube can meet (the arc's box, from ``arc_ends``, grown by
    r_i)."""
    z, r, o_W = arcs.z, arcs.r, arcs.o_W
    for i in range(z.shape[0]):
        bounds = (
            (o_W[0] + ends[i, 4], o_W[0] + ends[i, 5]),
            (o_W[1] + ends[i, 6], o_W[1] + ends[i, 7]),
            (z[i], z[i]),
        )
        for axis in range(3):
            a = np.int64(math.floor((bounds[axis][0] - r[i]) / s))
            b = np.int64(math.floor((bounds[axis][1] + r[i]) / s))
            if a < lo[axis]:
                lo[axis] = a
            if b > hi[axis]:
                hi[axis] = b


@njit(cache=True, error_model="numpy")
def accumulate_arcs(diff, lo, s, arcs, ends, levels):
    """Adds the z runs of every member's swept tube (``arcs``, their
    ``arc_ends``) to the per-level difference array ``diff`` (levels, nx,
    ny, nz + 1) of the world block starting at cell ``lo``; see the module
    docstring for the bounds. Member times t_i need not be levels (rounded
    down)."""
    rho, phi, z, r, t, o_W = (
        arcs.rho,
        arcs.phi,
        arcs.z,
        arcs.r,
        arcs.t,
        arcs.o_W,
    )
    e_lo, e_hi, speed = arcs.e_lo, arcs.e_hi, arcs.speed
    nx, ny = diff.shape[1], diff.shape[2]
    n_levels = levels.shape[0]
    # Per column: nearest and farthest distance from the axis, and the
    # angular span [beta_lo, beta_lo + beta_w] (beta_w < 0: holds the axis).
    rho_min = np.empty((nx, ny))
    rho_max = np.empty((nx, ny))
    beta_lo = np.empty((nx, ny))
    beta_w = np.empty((nx, ny))
    for gx in range(nx):
        x0 = (gx + lo[0]) * s - o_W[0]
        for gy in range(ny):
            y0 = (gy + lo[1]) * s - o_W[1]
            rho_min[gx, gy] = _point_square_distance(0.0, 0.0, x0, y0, s)
            far = 0.0
            for cx in (x0, x0 + s):
                for cy in (y0, y0 + s):
                    far = max(far, math.sqrt(cx * cx + cy * cy))
            rho_max[gx, gy] = far
            if rho_min[gx, gy] == 0.0:
                beta_lo[gx, gy] = 0.0
                beta_w[gx, gy] = -1.0
                continue
            centre = math.atan2(y0 + 0.5 * s, x0 + 0.5 * s)
            d_lo = math.inf
            d_hi = -math.inf
            for cx in (x0, x0 + s):
                for cy in (y0, y0 + s):
                    d = math.atan2(cy, cx) - centre
                    if d > math.pi:
                        d -= TWO_PI
                    elif d < -math.pi:
                        d += TWO_PI
                    d_lo = min(d_lo, d)
                    d_hi = max(d_hi, d)
            beta_lo[gx, gy] = _wrap(centre + d_lo)
            beta_w[gx, gy] = d_hi - d_lo
    arc_w = e_hi - e_lo
    inv_speed = 1.0 / speed
    quantum = levels[1] - levels[0] if n_levels > 1 else 1.0
    nz = diff.shape[3] - 1
    lo_z = lo[2]
    for i in range(rho.shape[0]):
        rho_i = rho[i]
        r_i = r[i]
        rr_i = r_i * r_i
        z_i = z[i]
        phi_i = phi[i]
        mu = math.pi
        if r_i < rho_i:
            mu = math.asin(r_i / rho_i)
        level_i = _time_level(t[i], levels, quantum)
        # A column's time bound is at most the arc's farther end over the
        # speed: where that rounds down to level_i, no column raises it.
        timed = level_i < _time_level(
            max(e_hi, -e_lo) * inv_speed, levels, quantum
        )
        # Below the next level's time a column's level stays level_i.
        next_time = levels[level_i + 1] if timed else math.inf
        # The z run of a column at radial gap 0 (half height r_i).
        run_lo = max(np.int64(0), np.int64(math.floor((z_i - r_i) / s)) - lo_z)
        run_hi = min(nz - 1, np.int64(math.floor((z_i + r_i) / s)) - lo_z)
        u_ax, u_ay, u_bx, u_by = ends[i, 0], ends[i, 1], ends[i, 2], ends[i, 3]
        end_ax = o_W[0] + rho_i * u_ax
        end_ay = o_W[1] + rho_i * u_ay
        end_bx = o_W[0] + rho_i * u_bx
        end_by = o_W[1] + rho_i * u_by
        # Candidate columns: the arc's box grown by r_i.
        x_lo, x_hi, y_lo, y_hi = ends[i, 4], ends[i, 5], ends[i, 6], ends[i, 7]
        ix_lo = max(lo[0], np.int64(math.floor((o_W[0] + x_lo - r_i) / s)))
        ix_hi = min(
            lo[0] + nx - 1, np.int64(math.floor((o_W[0] + x_hi + r_i) / s))
        )
        iy_lo = max(lo[1], np.int64(math.floor((o_W[1] + y_lo - r_i) / s)))
        iy_hi = min(
            lo[1] + ny - 1, np.int64(math.floor((o_W[1] + y_hi + r_i) / s))
        )
        outer = rho_i + r_i
        inner = rho_i - r_i
        for ix in range(ix_lo, ix_hi + 1):
            gx = ix - lo[0]
            # Only the columns that reach the tube's annulus about the axis:
            # within its outer radius, and not wholly inside its inner one
            # (the hole rows [hole_lo, hole_hi] are skipped).
            x0 = ix * s - o_W[0]
            x_near = 0.0 if x0 <= 0.0 <= x0 + s else min(abs(x0), abs(x0 + s))
            if x_near > outer:
                continue
            half = math.sqrt(outer * outer - x_near * x_near)
            jy_lo = max(iy_lo, np.int64(math.floor((o_W[1] - half) / s)))
            jy_hi = min(iy_hi, np.int64(math.floor((o_W[1] + half) / s)))
            hole_lo = jy_hi + 1
            hole_hi = jy_hi
            x_far = max(abs(x0), abs(x0 + s))
            if x_far < inner:
                # Less 1 nm: a column touching the inner circle stays in.
                y_hole = math.sqrt(inner * inner - x_far * x_far) - 1e-9
                # Rows whose whole cell lies within |y - o_y| < y_hole.
                hole_lo = np.int64(math.floor((o_W[1] - y_hole) / s)) + 1
                hole_hi = np.int64(math.floor((o_W[1] + y_hole) / s)) - 1
            for side in range(2):
                if side == 0:
                    row_lo, row_hi = jy_lo, min(jy_hi, hole_lo - 1)
                else:
                    row_lo, row_hi = max(jy_lo, hole_hi + 1), jy_hi
                for iy in range(row_lo, row_hi + 1):
                    gy = iy - lo[1]
                    d = max(
                        0.0, rho_min[gx, gy] - rho_i, rho_i - rho_max[gx, gy]
                    )
                    if d > r_i:
                        continue
                    level = level_i
                    width = beta_w[gx, gy]
                    if width >= 0.0:
                        # The span [delta, delta + width] seen from phi_i,
                        # forward (phi_i and beta_lo are in [0, 2 pi)).
                        delta = beta_lo[gx, gy] - phi_i
                        if delta < 0.0:
                            delta += TWO_PI
                        start = delta - e_lo  # from the arc's start
                        if start >= TWO_PI:
                            start -= TWO_PI
                        if start > arc_w and start + width < TWO_PI:
                            # The arc misses the span: its nearer end.
                            x0 = ix * s
                            y0 = iy * s
                            dd = min(
                                _point_square_distance2(
                                    end_ax, end_ay, x0, y0, s
                                ),
                                _point_square_distance2(
                                    end_bx, end_by, x0, y0, s
                                ),
                            )
                            if dd > rr_i:
                                continue
                            d = math.sqrt(dd)
                    if timed and width >= 0.0:
                        # Smallest |theta| in [e_lo, e_hi] whose angle is
                        # within mu of the span: forward to its start or back
                        # to its end (none needed if phi_i is within).
                        forward = delta - mu
                        backward = TWO_PI - (delta + width + mu)
                        theta_min = min(
                            forward if forward <= e_hi else math.inf,
                            backward if backward <= -e_lo else math.inf,
                        )
                        outside = (
                            (forward > 0.0)
                            & (backward > 0.0)
                            & (theta_min < math.inf)
                        )
                        # theta_min inf: rounding; stay conservative (0).
                        tau = theta_min * inv_speed if outside else 0.0
                        if tau >= next_time:
                            level = max(
                                level_i, _time_level(tau, levels, quantum)
                            )
                    if d == 0.0:
                        z_lo, z_hi = run_lo, run_hi
                    else:
                        h = math.sqrt(max(0.0, rr_i - d * d))
                        z_lo = max(
                            np.int64(0),
                            np.int64(math.floor((z_i - h) / s)) - lo_z,
                        )
                        z_hi = min(
                            nz - 1, np.int64(math.floor((z_i + h) / s)) - lo_z
                        )
                    if z_lo <= z_hi:
                        diff[level, gx, gy, z_lo] += 1
                        diff[level, gx, gy, z_hi + 1] -= 1
