"""Is a sensor's frame fit to free space? The fuser's per-frame checks.

Every frame a sensor hands the fuser (:class:`ClassifiedRays`) carries its
capture time, its sequence number, the sensor's period and the self-filter's
fault code. At each fusion, per sensor, in this order (the first that
applies is the frame's verdict):

* ``missing``: the port is unconnected, or no frame has arrived yet
  (capture time -inf).
* ``bad_time``: the capture time is not finite, lies in the future, or went
  backwards; or the sequence number went backwards.
* ``robot_state``: the self-filter could not classify the frame (non-finite
  robot positions), or the fuser's ``robot_state_fault`` input says the
  measured positions are frozen
  (:mod:`closerange.systems.mapping.robot_state_watch`).
* ``invalid_pose``: the sensor's pose (X_WS, the self-filter's X_PS or the
  tree's X_WB) is not finite.
* ``stale``: the frame is older than one period plus ``stale_margin``.
* ``frozen``: a new frame (capture time or sequence changed) that repeats
  the previous one: the same sequence number with a new time, or exactly
  the same ranges (a real depth sensor's noise never repeats a frame with
  any valid return; ``OctreeSensorConfig.frozen_check`` turns this off for
  a noise-free simulated sensor watching a static scene).
* ``blind``: a camera frame in which fewer than ``blind_min_share`` of the
  rays that meet the floor within the sensor's range (at most 70° from the
  floor's normal, inside the box's x-y extent) return anything.
* ``inconsistent``: the floor is not where the sensor's pose puts it: more
  than ``floor_below_share`` of those rays return from farther than the
  floor (+ τ(t) = floor_tolerance + floor_tolerance_quadratic · t²), or the
  median height of the returns within ``floor_window`` of the floor is off
  by more than ``floor_offset_limit`` (a mount that moved up or down or
  tilted; a shift parallel to the floor does not show).

A fault is latched: the sensor's code stays until ``fault_clear_frames``
consecutive new frames pass every check. The floor checks assume a flat
floor at ``floor_z`` under the whole box; lasers (one horizontal plane) and
cameras that do not see the floor get no blind or floor check.
"""

import math
from typing import NamedTuple

import numpy as np

from closerange.systems.mapping import _sensor_checks as sc

SENSOR_OK = 0
SENSOR_STALE = 1
SENSOR_MISSING = 2
SENSOR_FROZEN = 3
SENSOR_BLIND = 4
SENSOR_INVALID_POSE = 5
SENSOR_BAD_TIME = 6
SENSOR_ROBOT_STATE = 7
SENSOR_INCONSISTENT = 8
SENSOR_FAULT_NAMES = {
    SENSOR_OK: "ok",
    SENSOR_STALE: "stale",
    SENSOR_MISSING: "missing",
    SENSOR_FROZEN: "frozen",
    SENSOR_BLIND: "blind",
    SENSOR_INVALID_POSE: "invalid_pose",
    SENSOR_BAD_TIME: "bad_time",
    SENSOR_ROBOT_STATE: "robot_state",
    SENSOR_INCONSISTENT: "inconsistent",
}
# The self-filter's FILTER_* codes (ClassifiedRays.fault) as sensor codes.
_FILTER_CODES = {1: SENSOR_ROBOT_STATE, 2: SENSOR_INVALID_POSE}

MAX_FLOOR_RAYS = 4096  # rays of a camera's floor sample
FLOOR_MAX_INCIDENCE_DEG = 70.0
_FUTURE = 1e-9  # [s] a capture time this far ahead is in the future


class HealthRules(NamedTuple):
    """The checks' thresholds (from ObstacleOctreeConfig)."""

    update_period: float  # [s] a sensor period when the frame has none
    stale_margin: float  # [s]
    clear_frames: int
    floor_checks: bool
    floor_z: float  # [m] in B
    blind_min_share: float
    floor_tolerance: float  # [m]
    floor_tolerance_quadratic: float  # [1/m]
    floor_below_share: float
    floor_window: float  # [m]
    floor_offset_limit: float  # [m]

    @classmethod
    def of(cls, config):
        return cls(
            float(config.update_period),
            float(config.stale_margin),
            int(config.fault_clear_frames),
            bool(config.floor_checks),
            float(config.floor_z),
            float(config.blind_min_share),
            float(config.floor_tolerance),
            float(config.floor_tolerance_quadratic),
            float(config.floor_below_share),
            float(config.floor_window),
            float(config.floor_offset_limit),
        )


class SensorHealth(NamedTuple):
    """What the fuser remembers of one sensor between fusions."""

    time: float = -math.inf  # [s] capture time of the last frame
    sequence: int = -1
    ranges: np.ndarray = None  # the last new frame's ranges (read-only)
    verdict: int = SENSOR_MISSING  # that frame's content verdict
    code: int = SENSOR_MISSING  # reported (latched)
    good_frames: int = 0  # good new frames since the last fault


def floor_rays(directions_B, directions_S, p_BS, kind, rays, grid, floor_z):
    """FloorRays of a camera at p_BS (None for a laser, or when fewer than
    20 rays meet the floor): rays pointing at least cos(70°) down that meet
    the plane z = floor_z within [1.05 min, 0.95 max] of the sensor's range
    (z depth for a camera) and inside the box's x-y extent; at most
    MAX_FLOOR_RAYS, evenly spread."""
    if kind != "camera":
        return None
    dz = directions_B[:, 2]
    down = dz < -math.cos(math.radians(FLOOR_MAX_INCIDENCE_DEG))
    t = np.full(len(dz), np.inf)
    t[down] = (floor_z - p_BS[2]) / dz[down]
    depth = t * directions_S[:, 2]
    ok = (
        down
        & (t > 0)
        & (depth >= 1.05 * rays.min_range)
        & (depth <= 0.95 * rays.max_range)
    )
    p = p_BS[:2] + directions_B[:, :2] * np.where(ok, t, 0.0)[:, None]
    ok &= np.all((p >= grid.lo_B[:2]) & (p <= grid.hi_B[:2]), axis=1)
    index = np.flatnonzero(ok)
    if len(index) < 20:
        return None
    if len(index) > MAX_FLOOR_RAYS:
        index = index[
            np.linspace(0, len(index) - 1, MAX_FLOOR_RAYS).astype(int)
        ]
    arrays = (index.astype(np.int64), t[index], dz[index].copy())
    for a in arrays:
        a.setflags(write=False)
    return sc.FloorRays(*arrays)


def frame_verdict(rays, previous, t, rules, pose_finite):
    """(verdict, new) from what the frame says about itself: presence,
    time, the self-filter's fault, the pose and the age (the content checks
    come after tracing, :func:`content_verdict`). ``new``: the frame was
    not seen at the previous fusion."""
    if rays is None:
        return SENSOR_MISSING, False
    time, sequence = float(rays.time), int(rays.sequence)
    if time == -math.inf:
        return SENSOR_MISSING, False
    new = time != previous.time or sequence != previous.sequence
    known = previous.time > -math.inf
    if (
        not math.isfinite(time)
        or time > t + _FUTURE
        or (known and time < previous.time)
        or (known and 0 <= sequence < previous.sequence)
    ):
        return SENSOR_BAD_TIME, new
    if rays.fault:
        return _FILTER_CODES.get(int(rays.fault), SENSOR_INVALID_POSE), new
    if not pose_finite:
        return SENSOR_INVALID_POSE, new
    period = float(rays.period)
    if not (math.isfinite(period) and period > 0):
        period = rules.update_period
    if t - time > period + rules.stale_margin:
        return SENSOR_STALE, new
    if new and known and sequence >= 0 and sequence == previous.sequence:
        return SENSOR_FROZEN, new  # a repeated message, restamped
    return SENSOR_OK, new


def content_verdict(rays, previous, floor, o_z, rules, frozen_check):
    """The verdict of a new frame's data: frozen, blind, inconsistent or
    ok (see the module doc). ``floor``: the sensor's FloorRays or None;
    ``o_z``: its origin's height in B [m]."""
    ranges = rays.ranges
    stats = None
    if rules.floor_checks and floor is not None:
        stats = sc.floor_statistics(
            ranges,
            floor,
            o_z,
            rules.floor_z,
            rules.floor_tolerance,
            rules.floor_tolerance_quadratic,
            rules.floor_window,
        )
        if stats.n_valid < rules.blind_min_share * stats.n_expected:
            return SENSOR_BLIND, stats
    if (
        frozen_check
        and previous.ranges is not None
        and np.any(rays.classes != 0)
        and sc.same_ranges(ranges, previous.ranges)
    ):
        return SENSOR_FROZEN, stats
    if stats is not None and stats.n_valid > 0:
        if stats.n_below > rules.floor_below_share * stats.n_valid:
            return SENSOR_INCONSISTENT, stats
        if (
            stats.n_near >= 20
            and abs(stats.median_height) > rules.floor_offset_limit
        ):
            return SENSOR_INCONSISTENT, stats
    return SENSOR_OK, stats


def latched(previous, verdict, new, rules):
    """(code, good_frames): a fault stays until ``clear_frames`` new good
    frames in a row; a sensor's first frame needs no recovery."""
    if verdict != SENSOR_OK:
        return verdict, 0
    if previous.code == SENSOR_OK or (
        previous.code == SENSOR_MISSING and previous.time == -math.inf
    ):
        return SENSOR_OK, 0
    good = previous.good_frames + (1 if new else 0)
    if good >= rules.clear_frames:
        return SENSOR_OK, 0
    return previous.code, good
