"""The robot's braking models: stopping time T_s and stopping distance S_s
for the protective separation distance (ISO/TS 15066 clause 5.5.4,
ISO 10218-1 Annex B).

* **deceleration**: every joint brakes at its deceleration limit a_i along
  the current motion, all together (a stop along the path, as a
  time-scaled trajectory stops): T_s = max_i |v_i| / a_i, the joint speeds
  ramp down linearly, so a point moving at v_r towards the person travels
  S_s = v_r T_s / 2 (J constant over the stop).
* **stopping table**: measured per joint (ISO 10218-1 Annex B gives the
  stopping time and distance at 33 %, 66 % and 100 % of the joint's
  maximum speed): t_i(f) and θ_i(f) against the speed fraction
  f = |v_i| / v_max,i, linear between the entries (above the last entry
  times grow linearly and distances quadratically with speed). T_s =
  max_i t_i, and S_s = Σ_i |n·J_i| θ_i bounds the displacement towards the
  person (J_i the closest point's Jacobian column of joint i, n the unit
  vector to the person).

The models are :class:`BrakingModel` tuples evaluated by the supervisor's
kernel (:mod:`closerange.systems.supervisor._supervisor_kernel`).
"""

from typing import NamedTuple

import numpy as np

# Defined in the kernel's own file: numba's cache only tracks the file of a
# cached function, so constants it freezes must live there.
from closerange.systems.supervisor._supervisor_kernel import (
    BRAKING_DECELERATION,
    BRAKING_TABLE,
    TABLE_GRID,
)


class BrakingModel(NamedTuple):
    """A braking model's data (unused fields are empty arrays)."""

    kind: int  # BRAKING_DECELERATION or BRAKING_TABLE
    inverse_deceleration: np.ndarray  # (n,) 1 / a_i [s²/rad or s²/m]
    table_times: np.ndarray  # (n, TABLE_GRID + 1) [s]
    table_distances: np.ndarray  # (n, TABLE_GRID + 1) [rad or m]
    inverse_max_speed: np.ndarray  # (n,) 1 / v_max,i


def deceleration_braking(decelerations):
    """Path-synchronous braking at ``decelerations`` a_i > 0 (n,)."""
    a = np.asarray(decelerations, float)
    empty = np.zeros((a.size, 0))
    return BrakingModel(BRAKING_DECELERATION, 1.0 / a, empty, empty, 1.0 / a)


def table_braking(
    speed_fractions, stopping_times, stopping_distances, max_speeds
):
    """Braking from a stopping table per robot velocity: sequences of equal
    length (fractions increasing, the last ≥ 1; times [s] and distances
    [rad or m] non-decreasing; a (0, 0, 0) entry is added in front when the
    first fraction is above 0), and the speeds of fraction 1 (n,)."""
    n = len(max_speeds)
    f = np.linspace(0.0, 1.0, TABLE_GRID + 1)
    times = np.empty((n, TABLE_GRID + 1))
    distances = np.empty((n, TABLE_GRID + 1))
    for i in range(n):  # once per joint, at construction
        fi = np.asarray(speed_fractions[i], float)
        ti = np.asarray(stopping_times[i], float)
        di = np.asarray(stopping_distances[i], float)
        if fi[0] > 0.0:
            fi, ti, di = (np.r_[0.0, x] for x in (fi, ti, di))
        times[i] = np.interp(f, fi, ti)
        distances[i] = np.interp(f, fi, di)
    return BrakingModel(
        BRAKING_TABLE,
        np.zeros(n),
        times,
        distances,
        1.0 / np.asarray(max_speeds, float),
    )
