"""How long free space stays free when no healthy sensor sees it.

The rule (the blind-spot bound of docs/close_range_monitor.md): every body
that can enter the close range moves at most at ``human_speed`` v_h (ISO
13855: 1.6 m/s walking; 2.0 m/s for an arm reaching within 0.5 m). At an
observation at time t_o, each body is somewhere in the *source* space S:
every leaf that no healthy sensor saw free at t_o and that the rule did not
still trust at t_o, and everything outside the box (except below the floor:
nothing comes out of the ground). A leaf seen free at t_o is at least
gap(leaf, S) from every body, so no body can be inside it before

    free_until = t_o + gap(leaf, S) / v_h,

gap being the distance between the leaf's cube and the nearest cube of S.
A leaf keeps the largest such bound of all its observations, and each bound
shrinks by δ / v_h whenever the tree frame B moves by δ in the world (the
leaf's cube then covers other world space). For leaves offset by (a, b, c)
cells the cubes are h·sqrt(Σ max(|a_i| − 1, 0)²) apart, which is the
Euclidean distance to S grown by one cell in the 26-neighbourhood: one
exact distance transform per fusion
(:mod:`closerange.systems.mapping._distance_transform`).

What the rule assumes, and nothing more: the speed bound; that the sources
hold every body at t_o (true when every body is either seen — it is then in
no F_i — or hidden, and hidden space is a source unless trusted); a flat
floor at ``floor_z`` with nothing rising out of it; t_o no later than every
healthy frame's capture time (the fuser passes the oldest).
"""

import math

import numpy as np
from numba import njit

from closerange.systems.mapping._distance_transform import (
    dilate_26,
    squared_edt,
)


def base_shift(X_WB_before, X_WB, grid):
    """[m] An upper bound on how far any point of the box moved in the
    world between the two poses of B: |Δp| + θ · r, θ the rotation angle
    between them and r the largest distance of a box corner from B's
    origin."""
    dp = np.linalg.norm(X_WB.translation() - X_WB_before.translation())
    R = X_WB_before.rotation().inverse().multiply(X_WB.rotation()).matrix()
    cos_theta = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    r = np.linalg.norm(np.maximum(np.abs(grid.lo_B), np.abs(grid.hi_B)))
    return float(dp + math.acos(cos_theta) * r)


def below_floor(grid, floor_z):
    """(n_leaves,) bool: leaves whose top is at or below the floor."""
    k = np.arange(grid.shape[2])
    top = grid.lo_B[2] + (k + 1) * grid.leaf_size
    column = top <= floor_z + 1e-9
    return np.broadcast_to(column, grid.shape).reshape(-1).copy()


def free_until(free_now, trusted, t_observed, grid, floor_z, human_speed):
    """(n_leaves,) [s]: the new expiry times.

    free_now: (n_leaves,) bool, seen free at ``t_observed`` [s] by a
      healthy sensor (or free by a stated assumption).
    trusted: (n_leaves,) [s], the previous expiry times, already shrunk
      for the base's motion (-inf: never trusted).
    """
    n = grid.n_leaves
    ground = below_floor(grid, floor_z)
    sources = ~(free_now | (trusted > t_observed) | ground)
    # Outside the box is a source, except below the floor.
    padded = np.ones(tuple(s + 2 for s in grid.shape), bool)
    if grid.lo_B[2] <= floor_z + 1e-9:
        padded[:, :, 0] = False
    padded[1:-1, 1:-1, 1:-1] = sources.reshape(grid.shape)
    d2 = squared_edt(dilate_26(padded))
    out = np.empty(n)
    _expiry_times(
        d2,
        free_now,
        np.asarray(trusted, float),
        ground,
        float(t_observed),
        float(grid.leaf_size),
        float(human_speed),
        out,
    )
    return out


@njit(cache=True)
def _expiry_times(d2, free_now, trusted, ground, t_o, h, v_h, out):
    """out = t_o + h sqrt(d2) / v_h where seen free (the larger of it and
    ``trusted``), ``trusted`` elsewhere, inf on the ground; ``d2``: the
    squared gap [cells²] on the grid padded by one cell (one pass, no
    temporaries)."""
    nx, ny, nz = d2.shape[0] - 2, d2.shape[1] - 2, d2.shape[2] - 2
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                f = (i * ny + j) * nz + k
                if ground[f]:  # the ground holds nothing
                    out[f] = np.inf
                elif free_now[f]:
                    new = t_o + h * np.sqrt(d2[i + 1, j + 1, k + 1]) / v_h
                    out[f] = max(trusted[f], new)
                else:
                    out[f] = trusted[f]
