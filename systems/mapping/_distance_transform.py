"""Exact distance transforms and morphology on the dense leaf grid (numba).

:func:`squared_edt` is Felzenszwalb and Huttenlocher's separable exact
Euclidean distance transform ("Distance Transforms of Sampled Functions",
Theory of Computing 8, 2012): the squared distance, in leaf units, from
every cell to the nearest source cell, one lower-envelope-of-parabolas pass
per axis, O(n). :func:`dilate_26` grows a set by one cell in the
26-neighbourhood. Together they give the gap between leaf *cubes*: for
cells offset by (a, b, c) the cubes are h·sqrt(Σ max(|a_i| − 1, 0)²) apart,
which is the Euclidean distance from the cell to the source set dilated by
one cell (see :mod:`closerange.systems.mapping.free_space_expiry`).
:func:`surface_cells` keeps the cells of a set on its boundary (where the
nearest point of the set to anything outside it lies).
"""

import numpy as np
from numba import njit

_FAR = 1e12  # "no source" (finite, so the envelope arithmetic stays finite)


@njit(cache=True)
def _envelope_1d(f, n, d, v, z):
    """d[q] = min_p (q − p)² + f[p] for q < n (f, d: 1D views)."""
    k = 0
    v[0] = 0
    z[0] = -np.inf
    z[1] = np.inf
    for q in range(1, n):
        p = v[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= z[k]:  # z[0] = -inf ends the loop
            k -= 1
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, inline="always")
def _all_zero(line):
    for x in line:
        if x != 0.0:
            return False
    return True


@njit(cache=True)
def squared_edt(sources):
    """(nx, ny, nz) float64: squared Euclidean distance [cells²] from each
    cell to the nearest True cell of ``sources`` (a 3D bool array); about
    1e12 where there is none."""
    nx, ny, nz = sources.shape
    g = np.empty((nx, ny, nz))
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                g[i, j, k] = 0.0 if sources[i, j, k] else _FAR
    m = max(nx, ny, nz)
    f = np.empty(m)
    d = np.empty(m)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1)
    # A line of sources only (d = 0: the common case where most of the
    # box is unobserved) is left as it is.
    for i in range(nx):  # along z
        for j in range(ny):
            if _all_zero(g[i, j, :]):
                continue
            for k in range(nz):
                f[k] = g[i, j, k]
            _envelope_1d(f, nz, d, v, z)
            for k in range(nz):
                g[i, j, k] = d[k]
    for i in range(nx):  # along y
        for k in range(nz):
            if _all_zero(g[i, :, k]):
                continue
            for j in range(ny):
                f[j] = g[i, j, k]
            _envelope_1d(f, ny, d, v, z)
            for j in range(ny):
                g[i, j, k] = d[j]
    for j in range(ny):  # along x
        for k in range(nz):
            if _all_zero(g[:, j, k]):
                continue
            for i in range(nx):
                f[i] = g[i, j, k]
            _envelope_1d(f, nx, d, v, z)
            for i in range(nx):
                g[i, j, k] = d[i]
    return g


@njit(cache=True)
def dilate_26(mask):
    """``mask`` (3D bool) grown by one cell in the 26-neighbourhood (three
    separable passes of a 3-cell maximum)."""
    nx, ny, nz = mask.shape
    a = mask.copy()
    b = np.empty_like(a)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                b[i, j, k] = (
                    a[i, j, k]
                    or (k > 0 and a[i, j, k - 1])
                    or (k + 1 < nz and a[i, j, k + 1])
                )
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                a[i, j, k] = (
                    b[i, j, k]
                    or (j > 0 and b[i, j - 1, k])
                    or (j + 1 < ny and b[i, j + 1, k])
                )
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                b[i, j, k] = (
                    a[i, j, k]
                    or (i > 0 and a[i - 1, j, k])
                    or (i + 1 < nx and a[i + 1, j, k])
                )
    return b


@njit(cache=True)
def surface_cells(mask):
    """The cells of ``mask`` (3D bool) with a face neighbour outside it or
    on the grid's boundary: the cells where the union of mask's cubes
    meets the rest of space."""
    nx, ny, nz = mask.shape
    out = np.zeros_like(mask)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not mask[i, j, k]:
                    continue
                out[i, j, k] = (
                    i == 0
                    or j == 0
                    or k == 0
                    or i == nx - 1
                    or j == ny - 1
                    or k == nz - 1
                    or not mask[i - 1, j, k]
                    or not mask[i + 1, j, k]
                    or not mask[i, j - 1, k]
                    or not mask[i, j + 1, k]
                    or not mask[i, j, k - 1]
                    or not mask[i, j, k + 1]
                )
    return out
