"""Brute-force reference for the reachability grid's revolute sweeps: the
covering invariant checked against densely sampled true arcs."""

import numpy as np
from scipy.spatial import cKDTree


def rotate(p, o, a, d):
    """Rodrigues: points p (N, 3) rotated by angle d about the axis through
    o along unit a."""
    v = p - o
    c, s = np.cos(d), np.sin(d)
    return o + c * v + s * np.cross(a, v) + (1 - c) * (v @ a)[:, None] * a


def count_uncovered(cloud, sweep, collapsed):
    """Invariant (systems/reachability/reachability_grid.py): every swept
    position y of point i of ``cloud`` (a Cloud in the child frame) under
    ``sweep`` (a revolute JointSweep), reached at max(t_i, |d| / v), and
    every point within r_i of it, lie in the ball of a cell c of
    ``collapsed`` no later: |y - c| + r_i <= r_c and t_c <= max(t_i, |d| /
    v). Returns how many swept positions (sampled every ~1 mrad, far denser
    than the cells) break it; 1e-12 is float rounding only."""
    p, t, r = cloud
    o, a, R, x = sweep.origin_C, sweep.axis_C, sweep.R_PC, sweep.p_PC
    d_lo, d_hi, speed = sweep.d_lo, sweep.d_hi, sweep.speed
    centres, times, radii = collapsed
    angles = np.linspace(d_lo, d_hi, max(2, int((d_hi - d_lo) / 1e-3)))
    y = np.vstack([rotate(p, o, a, d) @ R.T + x for d in angles])
    t_y = np.concatenate([np.maximum(t, abs(d) / speed) for d in angles])
    r_y = np.tile(r, len(angles))
    tree = cKDTree(centres)
    # The 16 nearest centres first (vectorised); every position they leave
    # uncovered is checked against all centres within the largest radius.
    dist, index = tree.query(y, k=min(16, len(centres)))
    dist, index = dist.reshape(len(y), -1), index.reshape(len(y), -1)
    covered = np.any(
        (dist + r_y[:, None] <= radii[index] + 1e-12)
        & (times[index] <= t_y[:, None] + 1e-12),
        axis=1,
    )
    misses = 0
    for k in np.flatnonzero(~covered):
        near = np.asarray(tree.query_ball_point(y[k], radii.max()), int)
        gap = np.linalg.norm(centres[near] - y[k], axis=1)
        misses += not np.any(
            (gap + r_y[k] <= radii[near] + 1e-12)
            & (times[near] <= t_y[k] + 1e-12)
        )
    return misses
