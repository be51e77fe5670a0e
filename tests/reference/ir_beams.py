"""Reference for ``ir_proximity.cast_beams``: every ray of every sensor
against every primitive (except those on the sensor's own body), with no
culling at all. The arithmetic per ray and primitive is written in the
same order as the production kernel, so the hits agree bit for bit."""

import numpy as np
from numba import njit

from closerange.systems.proximity.ir_proximity import _first_hit


@njit(cache=True)
def cast_beams_brute_force(
    p_WS,
    R_WS,
    ray_dirs_S,
    max_range,
    kinds,
    params,
    R_WG,
    p_WG,
    geometry_body,
    sensor_body,
):
    """(distance (N,) inf if nothing within range, direction_W (N, 3)) of
    the nearest hit of each sensor's ray fan; of equal distances the first
    ray (then the first primitive) wins, as in the production caster."""
    n = p_WS.shape[0]
    distance = np.full(n, np.inf)
    direction = np.zeros((n, 3))
    u_W = np.empty(3)
    d_G = np.empty(3)
    o_G = np.empty(3)
    u_G = np.empty(3)
    for k in range(n):
        for m in range(ray_dirs_S.shape[0]):
            for i in range(3):
                u_W[i] = (
                    R_WS[k, i, 0] * ray_dirs_S[m, 0]
                    + R_WS[k, i, 1] * ray_dirs_S[m, 1]
                    + R_WS[k, i, 2] * ray_dirs_S[m, 2]
                )
            for g in range(kinds.shape[0]):
                if geometry_body[g] == sensor_body[k]:
                    continue
                for i in range(3):
                    d_G[i] = p_WS[k, i] - p_WG[g, i]
                for i in range(3):
                    o_G[i] = (
                        R_WG[g, 0, i] * d_G[0]
                        + R_WG[g, 1, i] * d_G[1]
                        + R_WG[g, 2, i] * d_G[2]
                    )
                    u_G[i] = (
                        R_WG[g, 0, i] * u_W[0]
                        + R_WG[g, 1, i] * u_W[1]
                        + R_WG[g, 2, i] * u_W[2]
                    )
                t = _first_hit(kinds[g], params[g], o_G, u_G, max_range[k])
                if t < distance[k]:
                    distance[k] = t
                    for i in range(3):
                        direction[k, i] = u_W[i]
    return distance, direction
