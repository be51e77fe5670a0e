"""The body regions' mass-spring contact over one period (numba kernel of
:mod:`closerange.systems.contact.body_region_contact`)."""

from typing import NamedTuple

import numpy as np
from numba import njit


class RegionSprings(NamedTuple):
    """Constants per region (arrays of the region count)."""

    stiffness: np.ndarray  # k [N/m], the region's spring
    inverse_mass: np.ndarray  # 1 / m_H [1/kg]
    hold_stiffness: np.ndarray  # [N/m], the person holding the region
    hold_damping: np.ndarray  # [N s/m]


@njit(cache=True)
def advance_regions(springs, state, overlap_start, overlap_end, period, n):
    """Advances every region's displacement over one period in ``n``
    semi-implicit Euler substeps, the scripted overlap moving linearly from
    ``overlap_start`` to ``overlap_end`` [m] (the robot and the person move
    continuously between samples).

    ``state``: (n_regions, 2) displacement u [m] of the region's mass along
    the contact normal, away from the robot, and its rate [m/s]; updated in
    place. Returns (force at the end [N], largest force over the period
    [N]) per region; the force is k max(0, overlap − u).
    """
    n_regions = state.shape[0]
    force_end = np.zeros(n_regions)
    peak = np.zeros(n_regions)
    h = period / n
    for r in range(n_regions):
        u, w = state[r, 0], state[r, 1]
        a, b = overlap_start[r], overlap_end[r]
        if u == 0.0 and w == 0.0 and a <= 0.0 and b <= 0.0:
            continue  # apart and at rest: nothing moves
        k = springs.stiffness[r]
        force = 0.0
        for i in range(1, n + 1):
            overlap = a + (b - a) * (i / n)
            force = k * max(0.0, overlap - u)
            w += (
                h
                * springs.inverse_mass[r]
                * (
                    force
                    - springs.hold_stiffness[r] * u
                    - springs.hold_damping[r] * w
                )
            )
            u += h * w
            if force > peak[r]:
                peak[r] = force
        force = k * max(0.0, b - u)
        force_end[r] = force
        if force > peak[r]:
            peak[r] = force
        if abs(u) < 1e-12 and abs(w) < 1e-9 and b <= 0.0:
            u, w = 0.0, 0.0  # back at rest
        state[r, 0], state[r, 1] = u, w
    return force_end, peak
