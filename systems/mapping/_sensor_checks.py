"""Per-frame sensor checks of the fuser (numba): a repeated frame, and the
floor seen where the sensor's pose says it is (see
:mod:`closerange.systems.mapping.sensor_health`)."""

from typing import NamedTuple

import numpy as np
from numba import njit


class FloorRays(NamedTuple):
    """A sample of a camera's rays that meet the floor plane within the
    sensor's range (fixed per sensor pose in B)."""

    index: np.ndarray  # (m,) int64 ray indices
    t_floor: np.ndarray  # (m,) [m] range along each ray to the floor
    dz_B: np.ndarray  # (m,) z component of each ray in B (< 0)


class FloorStatistics(NamedTuple):
    n_expected: int  # rays of the sample
    n_valid: int  # ... with a return (any class)
    n_below: int  # ... returning farther than the floor + tolerance
    n_near: int  # ... returning within ``window`` of the floor
    median_height: float  # [m] median height of those above the floor


@njit(cache=True)
def same_ranges(a, b):
    """True if the (N,) arrays are equal element by element, NaN equal to
    NaN (stops at the first difference: a noisy frame costs a few reads)."""
    if a.shape[0] != b.shape[0]:
        return False
    for k in range(a.shape[0]):
        x = a[k]
        y = b[k]
        if x != y and not (np.isnan(x) and np.isnan(y)):
            return False
    return True


@njit(cache=True)
def floor_statistics(ranges, floor, o_z, floor_z, tol, tol_q, window):
    """FloorStatistics of one frame's ``ranges`` (N,) [m] (NaN invalid) on
    the sampled floor rays ``floor`` (FloorRays), the sensor origin's height
    ``o_z`` and the floor's ``floor_z`` [m] in B. "Below": r > t_floor +
    τ(t_floor), τ(t) = tol + tol_q t²; "near": |r − t_floor| <= window, of
    which the median height o_z + dz r − floor_z is taken."""
    m = floor.index.shape[0]
    heights = np.empty(m)
    n_valid = 0
    n_below = 0
    n_near = 0
    for j in range(m):
        r = ranges[floor.index[j]]
        if not (r > 0.0):  # NaN: no return
            continue
        n_valid += 1
        t = floor.t_floor[j]
        if r > t + tol + tol_q * t * t:
            n_below += 1
        if abs(r - t) <= window:
            heights[n_near] = o_z + floor.dz_B[j] * r - floor_z
            n_near += 1
    median = np.median(heights[:n_near]) if n_near > 0 else np.nan
    return FloorStatistics(m, n_valid, n_below, n_near, median)


@njit(cache=True)
def bad_rays(ranges, classes):
    """One pass over a frame's ``ranges`` (N,) [m] and ``classes`` (N,)
    uint8 (0 INVALID, 1 ROBOT, 2 OBSTACLE, more: unknown): (index of the
    first non-INVALID ray whose range is not finite and > 0, or -1;
    whether some class is unknown). Branch-free (SIMD) count first; the
    index is looked for only in a malformed frame."""
    n_bad = 0
    top = 0
    for k in range(ranges.shape[0]):
        c = classes[k]
        r = ranges[k]
        top = max(top, c)
        # NaN fails both comparisons.
        n_bad += (c != 0) & ~((r > 0.0) & (r < np.inf))
    first = -1
    if n_bad > 0:
        for k in range(ranges.shape[0]):
            r = ranges[k]
            if classes[k] != 0 and not (r > 0.0 and r < np.inf):
                first = k
                break
    return first, top > 2
