"""Brute-force references for the obstacle octree (seed §3.2).

:func:`reference_sets` intersects *every* ray with *every* leaf box (slab
test) in numpy and applies the seed's set definitions literally; the fuser
walks rays with a numba DDA. A leaf touched by a ray along a length <= EPS
(a corner or face graze) may legitimately go either way, so each set comes
as (strict, loose): strict overlap (> EPS) and loose overlap (>= -EPS).

:func:`reference_fusion` is the seed's formula, per sensor with j != i, as
written: O(t) = U_i C ∩ (P_i ∪ O_i \\ U_{j≠i} F_j).
"""

import numpy as np

from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
)

# Overlap length [m] below which a ray only grazes a leaf: float64 DDA
# boundary crossings are exact to ~1e-15 m at these scales, so 1e-9 leaves a
# wide margin while being far below any leaf size.
EPS = 1e-9


def reference_sets(grid, rays, X_BS, column=None):
    """Brute force: dict of (strict, loose) bool (n_leaves,) arrays per set
    V, P, O, R, I (I: leaves crossed by an INVALID ray). ``column``:
    (k_bottom, k_top) of the laser column rule."""
    ijk = np.stack(np.unravel_index(np.arange(grid.n_leaves), grid.shape), 1)
    lo = grid.lo_B + ijk * grid.leaf_size
    hi = lo + grid.leaf_size
    o = X_BS.translation()
    d = rays.directions_S @ X_BS.rotation().matrix().T
    out = {
        k: [np.zeros(grid.n_leaves, bool), np.zeros(grid.n_leaves, bool)]
        for k in ("V", "O", "R", "I")
    }
    r = rays.ranges
    seg = {
        "V": (np.full(len(r), rays.min_range), np.full(len(r), rays.max_range))
    }
    cls = rays.classes
    for k, c in (("O", OBSTACLE), ("R", ROBOT), ("I", INVALID)):
        s0 = np.where(cls == c, r if c != INVALID else rays.min_range, np.inf)
        seg[k] = (
            np.nan_to_num(s0, nan=np.inf),
            np.where(cls == c, rays.max_range, -np.inf),
        )
    for start in range(0, len(d), 64):
        dd = d[start : start + 64, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[None] - o) / dd
            tb = (hi[None] - o) / dd
        par = dd == 0
        inside = (o >= lo[None]) & (o <= hi[None])
        ta = np.where(par, np.where(inside, -np.inf, np.inf), ta)
        tb = np.where(par, np.where(inside, np.inf, -np.inf), tb)
        a = np.max(np.minimum(ta, tb), axis=2)
        b = np.min(np.maximum(ta, tb), axis=2)
        for k, (s0, s1) in seg.items():
            ov = np.minimum(b, s1[start : start + 64, None]) - np.maximum(
                a, s0[start : start + 64, None]
            )
            out[k][0] |= np.any(ov > EPS, axis=0)
            out[k][1] |= np.any(ov >= -EPS, axis=0)
    p = o + d[cls == OBSTACLE] * r[cls == OBSTACLE, None]
    P = [np.zeros(grid.n_leaves, bool), np.zeros(grid.n_leaves, bool)]
    for start in range(0, len(p), 256):
        pp = p[start : start + 256, None, :]
        P[0] |= np.any(np.all((pp > lo + EPS) & (pp < hi - EPS), 2), 0)
        P[1] |= np.any(np.all((pp >= lo - EPS) & (pp <= hi + EPS), 2), 0)
    out["P"] = P
    if column is not None:
        kb, kt = column
        cols = ijk[P[0]][:, :2]
        col = np.zeros(grid.n_leaves, bool)
        for i, j in cols:
            col |= (
                (ijk[:, 0] == i)
                & (ijk[:, 1] == j)
                & (ijk[:, 2] >= kb)
                & (ijk[:, 2] <= kt)
            )
        for k in ("P", "O"):
            out[k][0] |= col
            out[k][1] |= col
    return out


def flag_sets(flags):
    """The sets V, P, O, R, I of per-leaf flag bytes (bool arrays)."""
    return {
        "V": flags & vr.FLAG_VIEW > 0,
        "P": flags & vr.FLAG_POINT > 0,
        "O": flags & vr.FLAG_OCCLUDED > 0,
        "R": flags & vr.FLAG_ROBOT > 0,
        "I": flags & vr.FLAG_INVALID > 0,
    }


def reference_fusion(flags, C, usable):
    """The seed's formula applied literally, per sensor with j ≠ i, on
    per-sensor flag bytes (n_sensors, n_leaves). ``usable[i]``: sensor i
    may free space. Returns (O(t), occupied, free, observed) bool arrays:
    occupied = C ∩ ∪ P_i, free = ∪ F_i \\ O(t), observed = in some usable
    V_i and not hidden by the robot or an invalid ray."""
    S = [flag_sets(f) for f in flags]
    F = [s["V"] & ~(s["O"] | s["R"] | s["I"]) & u for s, u in zip(S, usable)]
    O = np.zeros(len(C), bool)
    for i, s in enumerate(S):
        freed = np.zeros(len(C), bool)
        for j in range(len(S)):
            if j != i:
                freed |= F[j]
        O |= C & (s["P"] | (s["O"] & ~freed))
    occupied = C & np.any([s["P"] for s in S], axis=0)
    observed = np.any(
        [s["V"] & ~(s["R"] | s["I"]) & u for s, u in zip(S, usable)], axis=0
    )
    return O, occupied, np.any(F, axis=0) & ~O, observed
