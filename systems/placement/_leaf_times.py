"""The soonest reach time of the close-range leaves (numba kernel)."""

import numpy as np
from numba import njit

from closerange.systems.mapping._voxel_raycast import cube_extent_in_B


@njit(cache=True)
def min_time_in_leaves(centres_W, times, half_cell, R_BW, p_BW, g, out):
    """``out[leaf]`` = min(out[leaf], soonest time [s] of the world cells
    (centres c_W, ``times``) whose B-axis-aligned bounding box meets the
    leaf): the leaves ``mark_cells_in_leaves`` marks as C(t), with the
    reachability grid's minimum time of each."""
    lo, h, nx, ny, nz = g.lo, g.h, g.nx, g.ny, g.nz
    # The same boxes as mark_cells_in_leaves.
    ext = cube_extent_in_B(half_cell, R_BW, h)
    c = np.empty(3)
    for m in range(centres_W.shape[0]):
        for a in range(3):
            c[a] = (
                R_BW[a, 0] * centres_W[m, 0]
                + R_BW[a, 1] * centres_W[m, 1]
                + R_BW[a, 2] * centres_W[m, 2]
                + p_BW[a]
            )
        i0 = max(int(np.floor((c[0] - ext[0] - lo[0]) / h)), 0)
        i1 = min(int(np.ceil((c[0] + ext[0] - lo[0]) / h)) - 1, nx - 1)
        j0 = max(int(np.floor((c[1] - ext[1] - lo[1]) / h)), 0)
        j1 = min(int(np.ceil((c[1] + ext[1] - lo[1]) / h)) - 1, ny - 1)
        k0 = max(int(np.floor((c[2] - ext[2] - lo[2]) / h)), 0)
        k1 = min(int(np.ceil((c[2] + ext[2] - lo[2]) / h)) - 1, nz - 1)
        t = times[m]
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                base = (i * ny + j) * nz
                for k in range(k0, k1 + 1):
                    if t < out[base + k]:
                        out[base + k] = t
