"""The obstacle octree of the robot's close range from several depth sensors.

Seed §3.2 ("Obstacle octree"): for each sensor i, V_i (leaves in the field
of view), P_i (leaves holding an obstacle point), O_i (leaves occupied or
occluded by obstacle points), R_i (the same for robot points) and
F_i = V_i \\ (O_i ∪ R_i); fused with the close range C(t) into

    O(t) = ∪_i ( C(t) ∩ ( P_i ∪ O_i \\ ∪_{j≠i} F_j ) ).

Representation: the tree T is a *dense* grid of leaves over the bounding box
(in the robot base frame B) whose lower corner is snapped to a multiple of
the leaf size, so every leaf is exactly an OctoMap leaf at the same
resolution (the `.bt` export is a true octree). A dense grid makes every set
a flag byte per leaf and the fusion one linear pass, which is faster than
pointer chasing at these sizes (≤ 10^6 leaves).

Assumptions made explicit:
  * 2D laser scanners see one plane. As the seed does, we assume there are no
    overhanging objects beside the platform: a laser hit marks the vertical
    column of leaves through it (from ``floor_z`` to
    ``floor_z + laser_column_height``) as occupied, while a free beam frees
    only the leaves it crosses in its own plane.
  * INVALID rays never create free space; by default (``invalid_rays:
    occluded``) the leaves they cross count as occluded for that sensor,
    the cautious choice; ``unobserved`` only withholds them from F_i.
  * Every frame is checked before it may free space
    (:mod:`closerange.systems.mapping.sensor_health`: missing, bad time,
    robot state, invalid pose, stale, frozen, blind, inconsistent with the
    floor); a fault is latched until the sensor delivers good frames
    again and is reported on ``sensor_fault``. A faulted sensor frees
    nothing, keeps contributing its obstacles where its pose is usable,
    and every leaf of its field of view (its last good V_i) counts as
    occluded: space only it watched is in O(t) until another sensor frees
    it. A sensor that never delivered a frame contributes nothing.
  * Unobserved close-range space is reported on its own: U(t), the leaves
    of C(t) that are neither in O(t) nor seen free now nor still free by
    the expiry rule of
    :mod:`closerange.systems.mapping.free_space_expiry` (bodies move at
    most at ``human_speed``). It includes space hidden only by the robot
    and outside every sensor's field of view.
  * Without a close-range input, C(t) is the whole box (cautious), flagged;
    likewise for a reachability grid computed from invalid positions.

The fused :class:`ObstacleOctree` is immutable (read-only arrays), so the
abstract state, every output and every clone of a context share it safely.
"""

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import field
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    choice,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.mapping import _sensor_checks as sensor_checks
from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping import free_space_expiry as expiry
from closerange.systems.mapping import sensor_health as health
from closerange.systems.mapping._distance_transform import surface_cells
from closerange.systems.mapping.sensor_health import (  # noqa: F401
    SENSOR_BAD_TIME,
    SENSOR_BLIND,
    SENSOR_FAULT_NAMES,
    SENSOR_FROZEN,
    SENSOR_INCONSISTENT,
    SENSOR_INVALID_POSE,
    SENSOR_MISSING,
    SENSOR_OK,
    SENSOR_ROBOT_STATE,
    SENSOR_STALE,
    SensorHealth,
)
from closerange.systems.perception.classified_rays import ClassifiedRays

# Leaf labels of the fused tree.
UNKNOWN = np.uint8(0)
FREE = np.uint8(1)
OCCUPIED = np.uint8(2)
OCCLUDED = np.uint8(3)
OUTSIDE = np.uint8(255)  # label_at() of a point outside the box
LABEL_NAMES = {
    0: "unknown",
    1: "free",
    2: "occupied",
    3: "occluded",
    255: "outside",
}


@dataclasses.dataclass
class OctreeSensorConfig:
    """One sensor feeding the fuser.

    name: port suffix (``rays_<name>``, ``X_WS_<name>``).
    kind: ``camera`` (3D rays) or ``laser`` (planar scanner: column rule).
    frozen_check: a new frame with exactly the previous frame's ranges is
      ``frozen`` (true: every real sensor's noise makes that impossible;
      false only for a noise-free simulated sensor on a static scene).
    """

    name: str = "camera"
    kind: str = choice("camera", "laser")
    frozen_check: bool = True

    def validate(self):
        require(
            isinstance(self.name, str) and self.name.isidentifier(),
            self,
            "name",
            "must be a non-empty identifier",
        )
        require(
            isinstance(self.frozen_check, bool),
            self,
            "frozen_check",
            "must be true or false",
        )


@dataclasses.dataclass
class ObstacleOctreeConfig:
    """Configuration of :class:`ObstacleOctreeFuser` (SI units, frame B =
    the robot base frame the tree lives in).

    box_min_B, box_max_B: [m] bounding box of T in B: the box that holds the
      close range over all robot states (the lower corner is snapped down to
      a multiple of leaf_size).
    leaf_size: [m] leaf edge (the seed: 0.09).
    update_period: [s] fusion period (the cameras' 30 Hz by default).
    invalid_rays: ``occluded`` (cautious default: the leaves an INVALID ray
      crosses count as occluded for its sensor) or ``unobserved`` (they are
      only withheld from F_i).
    stale_margin: [s] a frame older than its sensor's period plus this is
      stale (>= 0).
    fault_clear_frames: consecutive good new frames that clear a latched
      sensor fault (>= 1).
    floor_checks: check every camera frame against the floor (a plane at
      floor_z under the whole box): ``blind`` and ``inconsistent`` faults
      (:mod:`closerange.systems.mapping.sensor_health`).
    blind_min_share: a camera frame is blind when fewer than this share of
      its rays that should meet the floor return anything (0..1).
    floor_tolerance, floor_tolerance_quadratic: [m], [1/m] τ(t) = tol +
      tol_q t², the depth noise at range t: a return farther than the
      floor + τ sees "through" it.
    floor_below_share: more returns than this share beyond the floor + τ:
      inconsistent (0..1).
    floor_window: [m] returns this close to the floor range are floor
      points; floor_offset_limit: [m] their median height beyond this:
      inconsistent (a mount that moved).
    human_speed: [m/s] the fastest body (ISO 13855: 1.6 walking, 2.0 an
      arm within 0.5 m) for the expiry of unobserved free space.
    laser_free_columns: the seed's no-overhang assumption for the
      unobserved space: the column above a free laser beam (floor_z to
      floor_z + laser_column_height) counts as free for U(t) (never for
      O(t)). An overhang beside the platform is then missed.
    robot_shadow: ``unobserved`` (default: space hidden only by the robot
      is in U(t)) or ``free`` (the seed's "space only occluded by the robot
      is not considered as obstacle", for U(t) too: an object in the
      robot's shadow is then missed).
    floor_z: [m] floor height in B (laser columns start here).
    laser_column_height: [m] height of the column a laser hit marks.
    floor_clearance: [m] points lower than floor_z + floor_clearance are the
      floor: they mark no leaf (0 = off, the cautious default). Set it above
      the depth noise at the floor; an object flatter than it is not seen.
    ray_threads: threads for one camera's rays (0 = numba's thread count;
      1 = serial). Rays are split into chunks marking private flag copies.
    sensor_threads: threads the sensors' sets of one fusion run on, each
      sensor's on one thread (1 = one sensor after another). The kernels
      release the GIL; every sensor's flags are independent of the others',
      so the result is the same for any count.
    ray_tile_px: camera pixel tile edge s for O_i / R_i / invalid leaves
      (P_i and V_i are always per ray, exact). 1 = every ray traced on its
      own (the tightest sets, about 4x the time of the auto tiles); s > 1 =
      each s×s tile of the image is traced as one
      conservative tube per class around its centre ray (a superset of the
      exact sets: never frees a leaf the exact path keeps occluded); 0 =
      auto: the largest s whose neighbouring tile centre rays are at most
      ``ray_tile_spacing`` leaves apart at the sensor's largest in-box
      range. Lasers are always traced per ray.
    ray_tile_spacing: [leaves] the auto rule's spacing bound (> 0).
    ray_tile_levels: quadtree levels a tile is split into where a class
      does not fill it or its depths spread over more than two leaves
      (silhouettes, depth edges): a narrower boundary layer for more time;
      0 (default) = one tube per tile and class, around the cone of that
      class's pixels. A class with at most 4 pixels in a tile (or node) is
      always walked per ray.
    ray_tile_tight: tubes mark a leaf only when the tube piece comes within
      its radius of it on all axes at once (instead of the piece's grown
      bounding box): about half the surplus leaves for about 1.25-1.35x the
      per-camera time (docs/close_range_monitor.md).
    sensors: the sensors, one input pair each.
    """

    box_min_B: list[float] = field(default_factory=lambda: [-2.0, -2.0, 0.0])
    box_max_B: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.2])
    leaf_size: float = 0.09
    update_period: float = 1.0 / 30.0
    invalid_rays: str = choice("occluded", "unobserved")
    stale_margin: float = 0.01
    fault_clear_frames: int = 2
    floor_checks: bool = True
    blind_min_share: float = 0.2
    floor_tolerance: float = 0.02
    floor_tolerance_quadratic: float = 0.005
    floor_below_share: float = 0.05
    floor_window: float = 0.15
    floor_offset_limit: float = 0.02
    human_speed: float = 1.6
    laser_free_columns: bool = False
    robot_shadow: str = choice("unobserved", "free")
    floor_z: float = 0.0
    laser_column_height: float = 2.0
    floor_clearance: float = 0.0
    ray_threads: int = 1
    sensor_threads: int = 1
    ray_tile_px: int = 0
    ray_tile_spacing: float = 1.0
    ray_tile_levels: int = 0
    ray_tile_tight: bool = False
    sensors: list[OctreeSensorConfig] = field(
        default_factory=lambda: [OctreeSensorConfig()]
    )

    def validate(self):
        require_positive(
            self,
            "leaf_size",
            "update_period",
            "laser_column_height",
            "human_speed",
            "floor_window",
        )
        require_non_negative(
            self,
            "stale_margin",
            "floor_tolerance",
            "floor_tolerance_quadratic",
            "floor_offset_limit",
        )
        for name in ("blind_min_share", "floor_below_share"):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float)) and 0 <= value <= 1,
                self,
                name,
                "must be a share in [0, 1]",
            )
        require(
            isinstance(self.fault_clear_frames, int)
            and not isinstance(self.fault_clear_frames, bool)
            and self.fault_clear_frames >= 1,
            self,
            "fault_clear_frames",
            "must be an integer >= 1",
        )
        for name in ("floor_checks", "laser_free_columns"):
            require(
                isinstance(getattr(self, name), bool),
                self,
                name,
                "must be true or false",
            )
        for name in ("box_min_B", "box_max_B"):
            value = getattr(self, name)
            require(
                len(value) == 3 and all(np.isfinite(value)),
                self,
                name,
                "must be 3 finite numbers [m]",
            )
        require(
            all(b > a for a, b in zip(self.box_min_B, self.box_max_B)),
            self,
            "box_max_B",
            "must exceed box_min_B on every axis",
        )
        require(
            isinstance(self.ray_threads, int) and self.ray_threads >= 0,
            self,
            "ray_threads",
            "must be an integer >= 0",
        )
        require(
            isinstance(self.sensor_threads, int)
            and not isinstance(self.sensor_threads, bool)
            and self.sensor_threads >= 1,
            self,
            "sensor_threads",
            "must be an integer >= 1",
        )
        require(
            isinstance(self.ray_tile_px, int) and self.ray_tile_px >= 0,
            self,
            "ray_tile_px",
            "must be an integer >= 0 (0 = auto)",
        )
        require(
            isinstance(self.ray_tile_levels, int)
            and 0 <= self.ray_tile_levels <= 16,
            self,
            "ray_tile_levels",
            "must be an integer in [0, 16]",
        )
        require(
            isinstance(self.ray_tile_tight, bool),
            self,
            "ray_tile_tight",
            "must be true or false",
        )
        require(
            np.isfinite(self.ray_tile_spacing) and self.ray_tile_spacing > 0,
            self,
            "ray_tile_spacing",
            "must be a finite number > 0 [leaves]",
        )
        require(
            len(self.sensors) >= 1,
            self,
            "sensors",
            "needs at least one sensor",
        )
        names = [s.name for s in self.sensors]
        require(
            len(set(names)) == len(names),
            self,
            "sensors",
            f"sensor names must be unique, got {names}",
        )
        require(np.isfinite(self.floor_z), self, "floor_z", "must be finite")
        require(
            np.isfinite(self.floor_clearance) and self.floor_clearance >= 0,
            self,
            "floor_clearance",
            "must be a finite number >= 0 [m]",
        )


class LeafGrid:
    """The leaves of T: a dense axis-aligned grid in frame B."""

    def __init__(self, box_min_B, box_max_B, leaf_size):
        h = float(leaf_size)
        lo = np.floor(np.asarray(box_min_B, float) / h) * h
        shape = np.ceil((np.asarray(box_max_B, float) - lo) / h - 1e-9)
        self.leaf_size = h
        self.shape = tuple(int(s) for s in shape)
        self.lo_B = lo
        self.hi_B = lo + h * np.array(self.shape)
        self.n_leaves = int(np.prod(self.shape))
        for a in (self.lo_B, self.hi_B):
            a.setflags(write=False)
        # The kernels' view of the same lattice.
        self.lattice = vr.LeafLattice(self.lo_B, self.hi_B, h, *self.shape)

    def centres_B(self, flat_indices=None):
        """(N, 3) leaf centres in B, of all leaves or of ``flat_indices``."""
        if flat_indices is None:
            flat_indices = np.arange(self.n_leaves)
        ijk = np.stack(np.unravel_index(flat_indices, self.shape), axis=1)
        return self.lo_B + (ijk + 0.5) * self.leaf_size

    def flat_index_B(self, p_B):
        """Flat leaf index of each (N, 3) point in B; -1 outside the box."""
        g = np.floor((np.asarray(p_B, float) - self.lo_B) / self.leaf_size)
        g = g.astype(np.int64)
        n = np.array(self.shape)
        inside = np.all((g >= 0) & (g < n), axis=1)
        flat = np.full(len(g), -1, np.int64)
        gi = g[inside]
        flat[inside] = (gi[:, 0] * n[1] + gi[:, 1]) * n[2] + gi[:, 2]
        return flat


class ObstacleOctree:
    """The fused, labelled tree of one update (an abstract value).

    Attributes:
      grid: the :class:`LeafGrid` (frame B).
      X_WB: pose of the tree frame B in the world at the update.
      labels: (n_leaves,) uint8 UNKNOWN / FREE / OCCUPIED / OCCLUDED.
      in_close_range: (n_leaves,) bool, C(t).
      observed: (n_leaves,) bool, in some healthy V_i and not hidden by
        the robot or an invalid ray.
      sensor_flags: (n_sensors, n_leaves) uint8 per-sensor set flags
        (``closerange.systems.mapping._voxel_raycast.FLAG_*``), for inspection.
      sensor_fault: (n_sensors,) int, the ``SENSOR_*`` codes
        (:mod:`closerange.systems.mapping.sensor_health`).
      close_range_missing: C(t) was not given (the whole box was used).
      time: [s] simulation time of the update.
      unobserved: (n_leaves,) bool, U(t): leaves of C(t) neither in O(t),
        nor seen free now, nor free by the expiry rule until the next
        update.
      free_until: (n_leaves,) [s] until when each leaf is free by the
        expiry rule (-inf: never seen free).
      observed_time: [s] the oldest capture time of the healthy sensors'
        frames (NaN when no sensor is healthy).
    """

    def __init__(
        self,
        grid,
        X_WB,
        labels,
        in_close_range,
        observed,
        sensor_flags,
        sensor_fault,
        close_range_missing,
        time,
        sensor_names=(),
        unobserved=None,
        free_until=None,
        observed_time=math.nan,
    ):
        self.grid = grid
        self.X_WB = X_WB
        self.labels = _read_only(labels)
        self.in_close_range = _read_only(in_close_range)
        self.observed = _read_only(observed)
        self.sensor_flags = _read_only(sensor_flags)
        self.sensor_fault = _read_only(sensor_fault)
        self.close_range_missing = close_range_missing
        self.time = time
        self.sensor_names = tuple(sensor_names)
        n = grid.n_leaves
        if unobserved is None:  # nothing seen: all of C(t) is unobserved
            unobserved = self.in_close_range & (self.labels == UNKNOWN)
        self.unobserved = _read_only(unobserved)
        self.free_until = _read_only(
            np.full(n, -np.inf) if free_until is None else free_until
        )
        self.observed_time = float(observed_time)

    def __deepcopy__(self, memo):
        # Immutable (read-only arrays): Drake clones abstract state on every
        # update and with every context; sharing keeps that cheap and safe.
        return self

    @classmethod
    def empty(cls, grid, sensor_names):
        """The tree before the first fusion: nothing known, every sensor
        missing, C(t) missing, time -inf."""
        n, n_s = grid.n_leaves, len(sensor_names)
        return cls(
            grid,
            RigidTransform(),
            np.zeros(n, np.uint8),
            np.zeros(n, bool),
            np.zeros(n, bool),
            np.zeros((n_s, n), np.uint8),
            np.full(n_s, SENSOR_MISSING),
            True,
            -np.inf,
            sensor_names,
        )

    # Queries ---------------------------------------------------------------
    def label_at(self, p_W):
        """Label of the leaf holding each (N, 3) world point; OUTSIDE for
        points outside the box."""
        p_W = np.atleast_2d(np.asarray(p_W, float))
        p_B = self.X_WB.inverse().multiply(p_W.T).T
        flat = self.grid.flat_index_B(p_B)
        out = np.full(len(flat), OUTSIDE, np.uint8)
        out[flat >= 0] = self.labels[flat[flat >= 0]]
        return out

    def indices(self, label):
        return np.flatnonzero(self.labels == label)

    def obstacle_indices(self):
        """Flat indices of O(t) (occupied and occluded leaves)."""
        return np.flatnonzero(self.labels >= OCCUPIED)

    def unobserved_indices(self, surface=False):
        """Flat indices of U(t), the unobserved close-range leaves; with
        ``surface``, only those on U(t)'s boundary (a face neighbour not in
        U(t)): the nearest point of U(t) to anything outside it lies in one
        of them."""
        if not surface:
            return np.flatnonzero(self.unobserved)
        cells = surface_cells(self.unobserved.reshape(self.grid.shape))
        return np.flatnonzero(cells.reshape(-1))

    def centres_W(self, label):
        return self.X_WB.multiply(self.grid.centres_B(self.indices(label)).T).T

    def occupied_centres_W(self):
        return self.centres_W(OCCUPIED)

    def occluded_centres_W(self):
        return self.centres_W(OCCLUDED)

    @property
    def n_occupied(self):
        return int(np.count_nonzero(self.labels == OCCUPIED))

    @property
    def n_occluded(self):
        return int(np.count_nonzero(self.labels == OCCLUDED))

    @property
    def n_free(self):
        return int(np.count_nonzero(self.labels == FREE))

    @property
    def n_unobserved(self):
        return int(np.count_nonzero(self.unobserved))

    @property
    def unobserved_share(self):
        """Share of C(t) that is U(t) (0 when C(t) is empty)."""
        n_c = np.count_nonzero(self.in_close_range)
        return 0.0 if n_c == 0 else self.n_unobserved / float(n_c)

    @property
    def coverage(self):
        """Share of C(t) that some healthy sensor observes."""
        n_c = np.count_nonzero(self.in_close_range)
        if n_c == 0:
            return 1.0
        return float(
            np.count_nonzero(self.in_close_range & self.observed) / n_c
        )

    def write_bt(self, filename):
        """Writes the tree as an OctoMap binary (``.bt``) file in frame B:
        occupied = O(t), free = the free leaves (∪ F_i minus O(t)) inside
        the box, everything else unknown. Needs ``octomap-python``."""
        import octomap  # optional dependency, only for export

        tree = octomap.OcTree(self.grid.leaf_size)
        occupied = self.grid.centres_B(self.obstacle_indices())
        free = self.grid.centres_B(self.indices(FREE))
        if len(free):
            tree.updateNodes(free, False)
        if len(occupied):
            tree.updateNodes(occupied, True)
        tree.updateInnerOccupancy()
        if not tree.writeBinary(str(filename).encode()):
            raise OSError(f"ObstacleOctree.write_bt: cannot write {filename}")


def _read_only(array):
    """``array`` with its write flag cleared (shared by contexts)."""
    array.setflags(write=False)
    return array


def _kept(array):
    """``array`` itself if read-only (a self-filter's rays: nothing writes
    them), else a read-only copy."""
    if isinstance(array, np.ndarray) and not array.flags.writeable:
        return array
    return _read_only(np.array(array))


def close_range_mask(close_range, grid, X_WB):
    """C(t) on the leaves. ``close_range`` is

    * a bool array over the leaves (flat or grid-shaped);
    * a reachability grid with ``reachable_cells()`` → (centres_W, times)
      and ``resolution``: a leaf is in C(t) if it meets a reachable cell
      (cautious: the cell's bounding box in B is used when B is rotated);
    * any object with ``reachable_at(p_W)``, evaluated at the leaf centres.

    Returns (mask, missing)."""
    if close_range is None:
        return np.ones(grid.n_leaves, bool), True
    if isinstance(close_range, np.ndarray):
        if close_range.size != grid.n_leaves or close_range.dtype != bool:
            raise ValueError(
                f"close_range mask: shape {close_range.shape} dtype "
                f"{close_range.dtype}, expected bool with {grid.n_leaves} "
                f"leaves {grid.shape}"
            )
        return np.array(close_range.reshape(-1)), False  # the tree's copy
    if hasattr(close_range, "reachable_cells") and hasattr(
        close_range, "resolution"
    ):
        centres_W = np.ascontiguousarray(
            close_range.reachable_cells()[0], float
        ).reshape(-1, 3)
        X_BW = X_WB.inverse()
        mask = np.zeros(grid.n_leaves, bool)
        vr.mark_cells_in_leaves(
            centres_W,
            0.5 * float(close_range.resolution),
            X_BW.rotation().matrix(),
            X_BW.translation(),
            grid.lattice,
            mask,
        )
        return mask, False
    p_W = X_WB.multiply(grid.centres_B().T).T
    mask = np.array(close_range.reachable_at(p_W), bool).reshape(-1)
    if mask.size != grid.n_leaves:
        raise ValueError(
            f"close_range.reachable_at returned {mask.size} "
            f"values for {grid.n_leaves} points"
        )
    return mask, False


class SensorFrameSets:
    """Computes one sensor's flags for one frame (the per-sensor step).
    Holds only what the config fixes: safe to share between contexts."""

    def __init__(self, grid, kind, config):
        self.grid = grid
        self.kind = kind
        self.rules = vr.TraceRules(
            int(
                vr.FLAG_INVALID | vr.FLAG_OCCLUDED
                if config.invalid_rays == "occluded"
                else vr.FLAG_INVALID
            ),
            float(
                config.floor_z + config.floor_clearance
                if config.floor_clearance > 0
                else -np.inf
            ),
        )
        self.ray_threads = (
            config.ray_threads
            if config.ray_threads > 0
            else numba.get_num_threads()
        )
        self.ray_tile_px = config.ray_tile_px
        self.ray_tile_spacing = config.ray_tile_spacing
        self.ray_tile_levels = config.ray_tile_levels
        self.ray_tile_tight = bool(config.ray_tile_tight)
        self.floor_checks = bool(config.floor_checks)
        self.floor_z = float(config.floor_z)
        self.laser_free_columns = bool(config.laser_free_columns)
        h = grid.leaf_size
        self.k_bottom = int(
            np.clip(
                np.floor((config.floor_z - grid.lo_B[2]) / h),
                0,
                grid.shape[2] - 1,
            )
        )
        self.k_top = int(
            np.clip(
                np.floor(
                    (
                        config.floor_z
                        + config.laser_column_height
                        - grid.lo_B[2]
                    )
                    / h
                    - 1e-9
                ),
                0,
                grid.shape[2] - 1,
            )
        )

    def view(self, rays, X_BS):
        """V_i of a sensor pose: a :class:`SensorView` (flags with
        FLAG_VIEW, the rays in B and their in-box intervals)."""
        g = self.grid
        flags = np.zeros(g.n_leaves, np.uint8)
        d_B = np.empty((len(rays.ranges), 3))
        vr.rotate_directions(
            np.ascontiguousarray(rays.directions_S, float),
            np.ascontiguousarray(X_BS.rotation().matrix()),
            d_B,
        )
        n = len(d_B)
        t_enter = np.empty(n)
        t_exit = np.empty(n)
        vr.trace_view(
            X_BS.translation(),
            d_B,
            float(rays.min_range),
            float(rays.max_range),
            g.lattice,
            flags,
            t_enter,
            t_exit,
        )
        tiles = None
        s = self.tile_px(rays, X_BS)
        if s > 1:
            height, width = (int(v) for v in rays.image_shape)
            n_t = ((height + s - 1) // s) * ((width + s - 1) // s)
            tile_dirs = np.empty((n_t, 3))
            tile_beta = np.empty(n_t)
            vr.tile_setup(d_B, height, width, s, tile_dirs, tile_beta)
            tiles = vr.PixelTiles(
                height,
                width,
                s,
                _read_only(tile_dirs),
                _read_only(tile_beta),
                int(self.ray_tile_levels),
                self.ray_tile_tight,
            )
        floor = (
            health.floor_rays(
                d_B,
                rays.directions_S,
                X_BS.translation(),
                self.kind,
                rays,
                g,
                self.floor_z,
            )
            if self.floor_checks
            else None
        )
        return SensorView(
            X_BS=_read_only(X_BS.GetAsMatrix4()),
            directions_S=rays.directions_S,
            ranges=(float(rays.min_range), float(rays.max_range)),
            flags=_read_only(flags),
            directions_B=_read_only(d_B),
            dz_B=_read_only(np.ascontiguousarray(d_B[:, 2])),
            t_enter=_read_only(t_enter),
            t_exit=_read_only(t_exit),
            tiles=tiles,
            floor=floor,
        )

    def tile_px(self, rays, X_BS):
        """The pixel tile edge s used for this camera and pose (1 = every
        ray traced on its own): ``ray_tile_px`` if set, else the auto
        rule."""
        shape = tuple(int(v) for v in rays.image_shape)
        if (
            self.kind != "camera"
            or len(shape) != 2
            or shape[0] < 2
            or shape[1] < 2
            or shape[0] * shape[1] != len(rays.ranges)
        ):
            return 1
        if self.ray_tile_px >= 1:
            return min(self.ray_tile_px, max(shape))
        return auto_tile_px(
            rays.directions_S.reshape(*shape, 3),
            X_BS.translation(),
            self.grid,
            float(rays.max_range),
            self.ray_tile_spacing,
        )

    def measurements(self, rays, X_BS, view):
        """V_i | P_i | O_i | R_i | invalid flags of one frame."""
        g = self.grid.lattice
        flags = view.flags.copy()
        frame = vr.SensorFrame(
            np.ascontiguousarray(X_BS.translation()),
            view.directions_B,
            view.dz_B,
            view.t_enter,
            view.t_exit,
            rays.ranges,
            rays.classes,
        )
        threaded = self.ray_threads > 1
        if view.tiles is not None:
            if threaded and len(view.tiles.beta) >= 4000:
                vr.trace_tiles_parallel(
                    frame, self.rules, view.tiles, g, flags, self.ray_threads
                )
            else:
                vr.trace_tiles(frame, self.rules, view.tiles, g, flags)
        elif threaded and len(rays.ranges) >= 20000:
            vr.trace_measurements_parallel(
                frame, self.rules, g, flags, self.ray_threads
            )
        else:
            vr.trace_measurements(frame, self.rules, g, flags)
        if self.kind == "laser":
            vr.mark_columns(frame, g, self.k_bottom, self.k_top, flags)
            if self.laser_free_columns:
                self.mark_assumed_free(flags)
        return flags

    def mark_assumed_free(self, flags):
        """The seed's no-overhang assumption: FLAG_ASSUMED_FREE on the
        column (k_bottom..k_top) above every leaf the scan frees."""
        blocked = vr.FLAG_OCCLUDED | vr.FLAG_ROBOT | vr.FLAG_INVALID
        grid_flags = flags.reshape(self.grid.shape)
        free = ((grid_flags & vr.FLAG_VIEW) != 0) & (
            (grid_flags & blocked) == 0
        )
        column = np.any(free, axis=2)
        k = slice(self.k_bottom, self.k_top + 1)
        grid_flags[:, :, k] |= np.where(
            column[:, :, None], vr.FLAG_ASSUMED_FREE, np.uint8(0)
        )


@dataclasses.dataclass(frozen=True)
class SensorView:
    """V_i of one sensor pose in B and what it lets each frame reuse
    (immutable: shared by the contexts that hold it)."""

    X_BS: np.ndarray  # 4x4 pose the view was traced for
    directions_S: np.ndarray  # the ray directions it was traced for
    ranges: tuple  # (min_range, max_range)
    flags: np.ndarray  # FLAG_VIEW per leaf
    directions_B: np.ndarray  # (N, 3) rays in B
    dz_B: np.ndarray  # (N,) directions_B[:, 2], contiguous
    t_enter: np.ndarray  # (N,) [m] in-box interval of each ray
    t_exit: np.ndarray
    tiles: vr.PixelTiles = None  # the camera's tiling (None: per ray)
    floor: object = None  # the camera's FloorRays sample (None: no check)

    @property
    def tile_px(self):
        """Pixel tile edge s (1: every ray traced on its own)."""
        return 1 if self.tiles is None else self.tiles.s

    def __deepcopy__(self, memo):
        return self  # immutable: share, don't copy

    def matches(self, rays, X_BS):
        return (
            (
                self.directions_S is rays.directions_S
                or np.array_equal(self.directions_S, rays.directions_S)
            )
            and self.ranges == (float(rays.min_range), float(rays.max_range))
            and np.allclose(self.X_BS, X_BS.GetAsMatrix4(), rtol=0, atol=1e-9)
        )


def auto_tile_px(directions_img, p_BS, grid, max_range, spacing):
    """Auto tile edge: the largest s >= 1 with s * alpha * R <= spacing * h,
    where alpha is the largest chord between neighbouring pixel rays (rows
    and columns of the (H, W, 3) image of unit directions, ≈ the angle
    [rad]), R the largest in-box range (max_range, or the farthest box
    corner if nearer) and h the leaf size: neighbouring tile centre rays are
    then at most ``spacing`` leaves apart wherever they are in the box."""
    d = np.asarray(directions_img, float)
    alpha = float(
        vr.max_neighbour_chord(
            np.ascontiguousarray(d.reshape(-1, 3)), d.shape[0], d.shape[1]
        )
    )
    corners = np.array(
        [
            [x, y, z]
            for x in (grid.lo_B[0], grid.hi_B[0])
            for y in (grid.lo_B[1], grid.hi_B[1])
            for z in (grid.lo_B[2], grid.hi_B[2])
        ]
    )
    R = min(max_range, float(np.max(np.linalg.norm(corners - p_BS, axis=1))))
    if alpha <= 0 or R <= 0:
        return 1
    s = int(np.floor(spacing * grid.leaf_size / (alpha * R) + 1e-9))
    return int(np.clip(s, 1, min(d.shape[0], d.shape[1])))


def check_rays(rays, sensor_name):
    """Raises ValueError naming the sensor for malformed ClassifiedRays."""
    if not isinstance(rays, ClassifiedRays):
        raise ValueError(
            f"rays_{sensor_name}: expected ClassifiedRays, got "
            f"{type(rays).__name__}"
        )
    # One branch-free numba pass: numpy masks make four passes and copy.
    bad, unknown = sensor_checks.bad_rays(
        np.ascontiguousarray(rays.ranges, float),
        np.ascontiguousarray(rays.classes),
    )
    if bad >= 0:
        raise ValueError(
            f"rays_{sensor_name}: a ROBOT/OBSTACLE ray has range "
            f"{rays.ranges[bad]!r}; such rays must be INVALID"
        )
    if not (0 <= rays.min_range < rays.max_range):
        raise ValueError(
            f"rays_{sensor_name}: min_range {rays.min_range} / "
            f"max_range {rays.max_range} not 0 <= min < max"
        )
    if unknown:
        raise ValueError(
            f"rays_{sensor_name}: unknown ray class {int(rays.classes.max())}"
        )


class TracedFrame(NamedTuple):
    """One sensor frame's sets and what identifies the frame (immutable:
    its arrays read-only), so that a frame read again by a later fusion
    is not traced again."""

    time: float  # [s] capture time
    sequence: int
    ranges: np.ndarray  # (N,) [m], NaN where invalid
    classes: np.ndarray  # (N,) uint8
    X_BS: np.ndarray  # 4 × 4 pose the sets were traced for
    flags: np.ndarray  # (n_leaves,) uint8 the sets

    @classmethod
    def of(cls, rays, X_BS, flags):
        return cls(
            float(rays.time),
            int(rays.sequence),
            _kept(rays.ranges),
            _kept(rays.classes),
            _read_only(X_BS.GetAsMatrix4()),
            _read_only(flags),
        )

    def matches(self, rays, X_BS):
        """The same frame (time, sequence, ranges and classes) in the same
        sensor pose."""
        return (
            float(rays.time) == self.time
            and int(rays.sequence) == self.sequence
            and np.array_equal(rays.classes, self.classes)
            and np.array_equal(rays.ranges, self.ranges, equal_nan=True)
            and np.array_equal(X_BS.GetAsMatrix4(), self.X_BS)
        )


class FuserMemory(NamedTuple):
    """What one fusion hands the next (immutable, in the fuser's abstract
    state): per sensor its V_i (:class:`SensorView`, None = not traced) and
    :class:`SensorHealth`, the previous tree (None before the first
    fusion) and the C(t) it used: (close_range input, its ``time``, X_WB
    as 4 × 4, mask, missing), reused while the same held grid is read with
    B where it was, and per sensor the :class:`TracedFrame` of its last
    traced frame."""

    views: tuple
    health: tuple
    tree: object = None
    close_range: tuple = None
    traced: tuple = None  # per sensor its last TracedFrame (or None)

    @classmethod
    def initial(cls, n_sensors):
        return cls((None,) * n_sensors, (SensorHealth(),) * n_sensors, None)

    def __deepcopy__(self, memo):
        return self  # immutable: share, don't copy


class ObstacleOctreeFuser(LeafSystem):
    """Fuses the classified rays of any number of cameras and laser scanners
    into the labelled obstacle tree of the close range (seed §3.2), checks
    every frame (:mod:`closerange.systems.mapping.sensor_health`) and
    bounds the unobserved close-range space
    (:mod:`closerange.systems.mapping.free_space_expiry`).

    .. pydrake_system::

        name: ObstacleOctreeFuser
        input_ports:
        - X_WB
        - close_range
        - rays_<sensor> (one per sensor)
        - X_WS_<sensor> (one per sensor)
        - robot_volume (optional)
        - robot_state_fault (optional)
        output_ports:
        - octree
        - occupied_centres_W
        - occluded_centres_W
        - n_occupied
        - n_occluded
        - n_unobserved
        - coverage
        - unobserved_share
        - sensor_fault
        - monitor_latency

    Inputs:
      X_WB: abstract RigidTransform, pose of the tree frame B (robot base)
        in the world (unconnected: identity, for a robot whose base is the
        world frame). Not finite: every sensor is ``invalid_pose`` and the
        tree keeps the previous X_WB.
      close_range: abstract, C(t): a bool array over the leaves, a
        reachability grid (``reachable_cells()`` + ``resolution``: leaves
        meeting a reachable cell), any object with ``reachable_at(p_W)``
        (evaluated at leaf centres), or None.
        Unconnected, None or a grid whose ``positions_valid`` is false: the
        whole box (cautious) — see ``ObstacleOctree.close_range_missing``.
      rays_<sensor>: abstract ClassifiedRays in the sensor frame S
        (unconnected = missing).
      X_WS_<sensor>: abstract RigidTransform, pose of S in the world
        (unconnected = missing).
      robot_volume: abstract (n_leaves,) bool, the leaves the robot's own
        geometry fills (``RobotVolume``): no body hides or starts there,
        so they are not in U(t). Unconnected: none.
      robot_state_fault: [1] nonzero when the measured robot positions
        the self-filters and C(t) read are not trustworthy
        (``RobotStateWatch``: frozen): every sensor's frame is then
        ``robot_state`` and C(t) the whole box. Unconnected: trusted.

    Outputs (all from the state written by the periodic update):
      octree: abstract :class:`ObstacleOctree`.
      occupied_centres_W, occluded_centres_W: abstract (N, 3) arrays [m].
      n_occupied, n_occluded, n_unobserved: [1] leaf counts of O(t), U(t).
      coverage: [1] share of C(t) observed by some healthy sensor.
      unobserved_share: [1] share of C(t) in U(t).
      sensor_fault: [n_sensors] the ``SENSOR_*`` code of each sensor (0 ok,
        1 stale, 2 missing, 3 frozen, 4 blind, 5 invalid pose, 6 bad time,
        7 robot state, 8 inconsistent).
      monitor_latency: [1] s, now minus the oldest capture time of the
        healthy sensors' frames in the tree (NaN when none is healthy):
        the sensing part of a supervisor's reaction time.

    V_i is traced once per sensor and reused while the sensor's pose in B
    and its ray directions do not change (sensors on the platform); it is
    recomputed when they do (a camera in the world with a moving base).
    The sensors' sets of one fusion run in numba one sensor after another,
    or one sensor per thread with ``sensor_threads`` > 1 (the kernels
    release the GIL; the same flags either way).
    """

    def __init__(self, config: ObstacleOctreeConfig):
        super().__init__()
        validate_config(config)
        self._config = config
        self.grid = LeafGrid(
            config.box_min_B, config.box_max_B, config.leaf_size
        )
        n_s = len(config.sensors)
        self._sensors = [
            SensorFrameSets(self.grid, s.kind, config) for s in config.sensors
        ]
        self._names = [s.name for s in config.sensors]
        self._rules = health.HealthRules.of(config)
        self._X_WB_port = self.DeclareAbstractInputPort(
            "X_WB", AbstractValue.Make(RigidTransform())
        )
        self._close_range_port = self.DeclareAbstractInputPort(
            "close_range", AbstractValue.Make(object())
        )
        self._rays_ports = [
            self.DeclareAbstractInputPort(
                f"rays_{name}", AbstractValue.Make(object())
            )
            for name in self._names
        ]
        self._X_WS_ports = [
            self.DeclareAbstractInputPort(
                f"X_WS_{name}", AbstractValue.Make(RigidTransform())
            )
            for name in self._names
        ]
        self._robot_volume_port = self.DeclareAbstractInputPort(
            "robot_volume", AbstractValue.Make(np.zeros(0, bool))
        )
        self._robot_state_port = self.DeclareVectorInputPort(
            "robot_state_fault", 1
        )
        empty = ObstacleOctree.empty(self.grid, self._names)
        self._octree_state = self.DeclareAbstractState(
            AbstractValue.Make(empty)
        )
        self._memory_state = self.DeclareAbstractState(
            AbstractValue.Make(FuserMemory.initial(n_s))
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            config.update_period, 0.0, self._UpdateOctree
        )
        state_ticket = {self.abstract_state_ticket(self._octree_state)}
        self._octree_port = self.DeclareAbstractOutputPort(
            "octree",
            lambda: AbstractValue.Make(empty),
            self.CalcOctree,
            prerequisites_of_calc=state_ticket,
        )
        for label in ("occupied", "occluded"):
            self.DeclareAbstractOutputPort(
                f"{label}_centres_W",
                lambda: AbstractValue.Make(np.zeros((0, 3))),
                lambda c, o, label=label: o.set_value(
                    getattr(self._tree(c), f"{label}_centres_W")()
                ),
                prerequisites_of_calc=state_ticket,
            )
        for name in (
            "n_occupied",
            "n_occluded",
            "n_unobserved",
            "coverage",
            "unobserved_share",
        ):
            self.DeclareVectorOutputPort(
                name,
                1,
                lambda c, o, name=name: o.SetAtIndex(
                    0, getattr(self._tree(c), name)
                ),
                prerequisites_of_calc=state_ticket,
            )
        self.DeclareVectorOutputPort(
            "sensor_fault",
            n_s,
            lambda c, o: o.SetFromVector(
                self._tree(c).sensor_fault.astype(float)
            ),
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareVectorOutputPort(
            "monitor_latency",
            1,
            lambda c, o: o.SetAtIndex(
                0, c.get_time() - self._tree(c).observed_time
            ),
            prerequisites_of_calc=state_ticket | {self.time_ticket()},
        )

    @property
    def config(self):
        return self._config

    def _tree(self, context):
        return context.get_abstract_state(int(self._octree_state)).get_value()

    def CalcOctree(self, context, output):
        output.set_value(self._tree(context))

    def _UpdateOctree(self, context, state):
        memory = context.get_abstract_state(
            int(self._memory_state)
        ).get_value()
        tree, memory = self.compute(context, memory)
        state.get_mutable_abstract_state(int(self._octree_state)).set_value(
            tree
        )
        state.get_mutable_abstract_state(int(self._memory_state)).set_value(
            memory
        )

    def compute(self, context, memory=None):
        """One fusion step from the inputs in ``context`` (the periodic
        update's calc; also for benchmarks and tests). ``memory``: the
        :class:`FuserMemory` the previous step returned (None: a first
        step: every V_i traced anew, no sensor history, nothing trusted
        free). Returns (tree, memory) for the next step."""
        n_s = len(self._names)
        memory = memory or FuserMemory.initial(n_s)
        views, healths = list(memory.views), list(memory.health)
        previous = memory.tree
        t = context.get_time()
        # A copy: Eval returns the source's cached value, which Drake
        # overwrites in place when the source is evaluated at a later time
        # (the tree keeps X_WB of its own update).
        X_WB = (
            RigidTransform(self._X_WB_port.Eval(context))
            if self._X_WB_port.HasValue(context)
            else RigidTransform()
        )
        base_ok = _pose_is_finite(X_WB)
        if not base_ok:
            X_WB = (
                previous.X_WB
                if previous is not None and _pose_is_finite(previous.X_WB)
                else RigidTransform()
            )
        X_BW = X_WB.inverse()
        flags = np.zeros((n_s, self.grid.n_leaves), np.uint8)
        fault = np.zeros(n_s, np.int64)
        captures = []
        # Robot positions the self-filters cannot trust (RobotStateWatch):
        # every frame is robot_state, C(t) the whole box.
        robot_state_bad = self._robot_state_port.HasValue(context) and not (
            self._robot_state_port.Eval(context)[0] == 0
        )
        # Per sensor: its frame and verdict; the sets of the frames to
        # trace are computed after, all at once (on sensor_threads).
        frames = []
        for i, name in enumerate(self._names):
            rays = (
                self._rays_ports[i].Eval(context)
                if self._rays_ports[i].HasValue(context)
                else None
            )
            connected = rays is not None and self._X_WS_ports[i].HasValue(
                context
            )
            if connected:
                check_rays(rays, name)
                X_WS = self._X_WS_ports[i].Eval(context)
                pose_ok = base_ok and _pose_is_finite(X_WS)
            else:
                rays, pose_ok = None, False
            verdict, new = health.frame_verdict(
                rays, healths[i], t, self._rules, pose_ok
            )
            if robot_state_bad and verdict not in (
                SENSOR_MISSING,
                SENSOR_BAD_TIME,
            ):
                verdict = SENSOR_ROBOT_STATE
            traced = pose_ok and verdict not in (
                SENSOR_MISSING,
                SENSOR_ROBOT_STATE,
            )
            X_BS = X_BW.multiply(X_WS) if traced else None
            frames.append((rays, verdict, new, X_BS))
        # A frame the previous fusion traced (a laser scan is read by 2-3
        # fusions) keeps its sets; the others are traced.
        traced = list(memory.traced or (None,) * n_s)
        jobs = []
        for i, (rays, _, _, X_BS) in enumerate(frames):
            if X_BS is None:
                continue
            if traced[i] is not None and traced[i].matches(rays, X_BS):
                flags[i] = traced[i].flags
            else:
                jobs.append((i, rays, X_BS, views[i]))
        for (i, rays, X_BS, _), (flags_i, view) in zip(
            jobs, self.sensors_flags(jobs)
        ):
            flags[i], views[i] = flags_i, view
            traced[i] = TracedFrame.of(rays, X_BS, flags_i)
        for i, (rays, verdict, new, X_BS) in enumerate(frames):
            before = healths[i]
            content = before.verdict
            ranges = before.ranges
            if X_BS is not None and new:
                content, _ = health.content_verdict(
                    rays,
                    before,
                    views[i].floor,
                    X_BS.translation()[2],
                    self._rules,
                    self._config.sensors[i].frozen_check,
                )
                ranges = rays.ranges
            if verdict == SENSOR_OK:
                verdict = content
            code, good = health.latched(before, verdict, new, self._rules)
            if (
                rays is not None
                and verdict != SENSOR_MISSING
                and math.isfinite(rays.time)
            ):
                healths[i] = SensorHealth(
                    float(rays.time),
                    int(rays.sequence),
                    ranges,
                    content,
                    code,
                    good,
                )
            else:
                healths[i] = before._replace(code=code, good_frames=good)
            fault[i] = code
            if code == SENSOR_OK:
                captures.append(float(rays.time))
            elif views[i] is not None:
                # What only a faulted sensor watched stays an obstacle.
                in_view = (views[i].flags & vr.FLAG_VIEW) != 0
                flags[i] |= np.where(
                    in_view, vr.FLAG_VIEW | vr.FLAG_OCCLUDED, np.uint8(0)
                )
        close_range = (
            self._close_range_port.Eval(context)
            if self._close_range_port.HasValue(context)
            else None
        )
        if (
            getattr(close_range, "positions_valid", True) is False
            or robot_state_bad
        ):
            close_range = None
        # A held reachability grid (the same object, of the same time) read
        # again with B where it was: the same C(t) as at the previous
        # fusion.
        held = memory.close_range
        X_WB_matrix = X_WB.GetAsMatrix4()
        stamp = getattr(close_range, "time", None)
        if (
            held is not None
            and close_range is not None
            and not isinstance(close_range, np.ndarray)
            and held[0] is close_range
            and held[1] == stamp
            and np.array_equal(held[2], X_WB_matrix)
        ):
            C, missing = held[3], held[4]
        else:
            C, missing = close_range_mask(close_range, self.grid, X_WB)
            C.setflags(write=False)
        t_observed = min(captures) if captures else math.nan
        solid = None
        if self._robot_volume_port.HasValue(context):
            solid = np.asarray(self._robot_volume_port.Eval(context), bool)
            if solid.shape != (self.grid.n_leaves,):
                raise ValueError(
                    f"robot_volume: shape {solid.shape}, expected "
                    f"({self.grid.n_leaves},)"
                )
        tree = self.fuse(
            flags, fault, C, missing, X_WB, t, previous, t_observed, solid
        )
        return tree, FuserMemory(
            tuple(views),
            tuple(healths),
            tree,
            (close_range, stamp, X_WB_matrix, C, missing),
            tuple(traced),
        )

    def _assumed_free(self, usable_flags):
        return _assumed_free_of(
            usable_flags,
            self._config.laser_free_columns,
            self._config.robot_shadow == "free",
        )

    def sensor_flags(self, i, rays, X_BS, view=None):
        """(flags, view) of sensor i for one frame: ``view`` (its V_i) is
        reused if it was traced for this pose and these rays, else traced
        anew."""
        return _frame_flags(self._sensors[i], rays, X_BS, view)

    def sensors_flags(self, jobs):
        """[(flags, view)] of :meth:`sensor_flags` for each job (i, rays,
        X_BS, view), on up to ``sensor_threads`` threads."""
        threads = min(self._config.sensor_threads, len(jobs))
        if threads <= 1:
            return [self.sensor_flags(*job) for job in jobs]
        # A pool per fusion (no executor kept on the system): each thread
        # runs whole sensors in the GIL-free kernels.
        with ThreadPoolExecutor(threads) as pool:
            return list(
                pool.map(
                    lambda job: _frame_flags(self._sensors[job[0]], *job[1:]),
                    jobs,
                )
            )

    def fuse(
        self,
        flags,
        fault,
        C,
        close_range_missing,
        X_WB,
        t,
        previous=None,
        t_observed=None,
        robot_volume=None,
    ):
        """The fusion step: labels from per-sensor flags (n_sensors,
        n_leaves) uint8, faults (n_sensors,) and C(t) (n_leaves,) bool, and
        the unobserved space from ``previous`` (the previous tree, for the
        expiry times; None: nothing trusted) and ``t_observed`` [s] (the
        oldest healthy capture time; None: t; NaN: no healthy sensor), and
        ``robot_volume`` (leaves the robot fills; None: none). The tree
        keeps these arrays and makes them read-only: pass arrays that
        are not written afterwards (copies, if they are)."""
        n = self.grid.n_leaves
        config = self._config
        labels = np.empty(n, np.uint8)
        observed = np.empty(n, bool)
        free_now = np.empty(n, bool)
        usable = fault == SENSOR_OK
        vr.fuse(flags, usable, C, labels, observed, free_now)
        assumed = self._assumed_free(flags[usable])
        if assumed is not None:
            point = np.bitwise_or.reduce(flags, axis=0) & vr.FLAG_POINT
            free_now |= assumed & (point == 0) & (labels < OCCUPIED)
        if t_observed is None:
            t_observed = t
        if previous is None or previous.grid is not self.grid:
            trusted = np.full(n, -np.inf)
        else:
            shift = expiry.base_shift(previous.X_WB, X_WB, self.grid)
            trusted = previous.free_until - shift / config.human_speed
        # No body is inside the robot: not a source, not unobserved.
        solid = np.zeros(n, bool) if robot_volume is None else robot_volume
        if math.isnan(t_observed):  # no healthy sensor: nothing seen free
            free_until = trusted
            free_now[:] = False
        else:
            free_until = expiry.free_until(
                free_now | solid,
                trusted,
                t_observed,
                self.grid,
                config.floor_z,
                config.human_speed,
            )
        # Reported until the next update: expiring before it counts now.
        unobserved = (
            C
            & (labels == UNKNOWN)
            & ~free_now
            & ~solid
            & (free_until <= t + config.update_period)
        )
        return ObstacleOctree(
            self.grid,
            X_WB,
            labels,
            C,
            observed,
            flags,
            fault,
            close_range_missing,
            t,
            self._names,
            unobserved=unobserved,
            free_until=free_until,
            observed_time=t_observed,
        )


def _frame_flags(sets, rays, X_BS, view):
    """(flags, view) of one frame of the sensor ``sets`` (a
    SensorFrameSets); ``view`` reused if it was traced for this pose and
    these rays."""
    if view is None or not view.matches(rays, X_BS):
        view = sets.view(rays, X_BS)
    return sets.measurements(rays, X_BS, view), view


def _assumed_free_of(flags, laser_columns, robot_shadow):
    """Leaves free only by the configured assumptions, from the usable
    sensors' flags (n, n_leaves): laser columns (FLAG_ASSUMED_FREE) and,
    with ``robot_shadow``, the robot's shadow (V_i minus O_i and the
    invalid leaves). None when no assumption is made."""
    if not (laser_columns or robot_shadow) or len(flags) == 0:
        return None
    out = np.zeros(flags.shape[1], bool)
    for f in flags:
        if laser_columns:
            out |= (f & vr.FLAG_ASSUMED_FREE) != 0
        if robot_shadow:
            out |= ((f & vr.FLAG_VIEW) != 0) & (
                (f & (vr.FLAG_OCCLUDED | vr.FLAG_INVALID)) == 0
            )
    return out


def _pose_is_finite(X):
    return bool(np.all(np.isfinite(X.GetAsMatrix4())))


class OctreeBtWriter(LeafSystem):
    """Writes every fused tree as an OctoMap binary file (``.bt``, see
    :meth:`ObstacleOctree.write_bt`), like Drake's ``ImageWriter``: a
    periodic publish event, no state.

    .. pydrake_system::

        name: OctreeBtWriter
        input_ports:
        - octree
        output_ports: []

    Every ``period`` [s] (the fuser's update period), half a period after
    each fusion, the input tree is written to
    ``directory/octree_<k>_<time>.bt`` with k = round(time / period), the
    fusion's number: a name that only the tree decides, so a tree seen
    twice is written to the same file. Trees before the first fusion (time
    -inf) are skipped. Needs ``octomap-python``.
    """

    def __init__(self, directory, period):
        super().__init__()
        self._directory = Path(directory)
        self._period = float(period)
        self._port = self.DeclareAbstractInputPort(
            "octree", AbstractValue.Make(object())
        )
        self.DeclarePeriodicPublishEvent(period, period / 2, self._Write)

    def file_name(self, tree):
        k = int(round(tree.time / self._period))
        return self._directory / f"octree_{k:04d}_{tree.time:.3f}.bt"

    def _Write(self, context):
        tree = self._port.Eval(context)
        if np.isfinite(tree.time):
            self._directory.mkdir(parents=True, exist_ok=True)
            tree.write_bt(self.file_name(tree))
