"""The reachability grid: the robot's close range C(t) over a time horizon.

Seed §3.2 (after Anderson-Sprecher & Simmons, ICRA 2012, extended to mobile
platforms): the close range is the space that some part of the robot can
reach within a time horizon T from the current state at maximum joint (and
platform) speeds. Each link is a point cloud sampled on its collision
geometry. Starting at the leaves (the end effector), the accumulated cloud is
swept about (revolute) or along (prismatic) the link's joint through the
range reachable within T, bounded by the joint limits and speed; every swept
point keeps the minimum time to reach it. The swept cloud is collapsed into
a voxel grid keeping the per-cell minimum time, attached to the parent
link's cloud, and the process repeats down to the root. A mobile base
modelled as x, y prismatic + yaw revolute joints (the OmniRob and youBot
models) is just three more joints of the chain.

Over-approximations (all on the safe side):

* Accelerations are ignored: every joint may move at its speed limit from
  t = 0 (infinite acceleration), so the true reachable set at time t is a
  subset of the computed one.
* Joints move independently: a configuration q + d is reached at time
  max_j |d_j| / v_j (all joints move together), self-collisions and joint
  coupling are not considered.

Conservativeness of the discretisation (why the Monte Carlo test has zero
misses). Every cloud point carries a covering radius r_i besides its time
t_i, with the invariant: *for every truly reachable surface point x, reached
at time t_x, that the cloud stands for, some cloud point i has
|x - p_i| <= r_i and t_i <= t_x*. It holds for the link samples with r_i the
sampling's covering radius (measured against a sampling eight times denser,
plus that spacing). A sweep bin of angular width w emits the point rotated
by the bin centre; every angle of the bin is within w / 2 of it, so the
radius grows by the chord 2 rho sin(w / 4) (rho: distance to the axis) and
the time is the bin's smallest |d| / v; a prismatic bin adds w / 2. Rigid
motions keep distances, so the invariant passes through the parent
transforms. Collapsing a cell replaces its members by the centre c with the
members' minimum time and radius max(|p_i - c| + r_i). Finally every world
cell that meets a ball B(p_i, r_i + margin) gets a time <= t_i. So every
reached point lies in a cell whose ``min_time_at`` is <= its time; the
radii are exact bounds, not tuned tolerances.

These refinements keep that bound:

* Adaptive polar cells (``polar_cell_budget``, the default since the
  third pass, ``reachability_kernels.polar_sweep_collapse_adaptive``): each
  revolute sweep picks its own polar cell size s_j in [polar_min_resolution,
  internal_resolution] from a budget of arc-bin visits, so the small distal
  clouds (the wrist) get cells of 0.01-0.02 m while LWR joint 1 and the
  platform yaw keep the coarse ones, and every revolute sweep is collapsed
  (no sample chord anywhere). The argument below holds for any s_j > 0, so
  the radius sum is sum_j (growth at s_j), smaller where the cells are
  finer. Cell representatives are fitted (``polar_representative``): a
  cell's point sits at the middle of the rho / along ranges of the arcs
  that met it (radius r_max + sqrt(h_z^2 + h_rho^2 + 4 rho_hi rho_c
  sin^2(dphi / 4))) or at its (ring, slab) pair's fitted point (each
  member's exact law-of-cosines distance), whichever bound is smaller; each
  term of the law of cosines is bounded separately, so every swept
  position of every member lies in the cell's ball.

* Polar sweeps (``polar_sweeps``, the default): a cloud that is to be
  collapsed after a revolute sweep is swept straight into that joint's
  polar grid (rings x slabs x angular bins of about the collapse cell
  size, ``reachability_kernels.polar_sweep_collapse``). A point keeps its
  distance rho_i to the axis and its position along it, so its arc stays in
  one ring and slab; each angular bin the arc meets gets the smallest |d|
  over the arc's part in the bin (time) and, as radius, r_i plus the
  largest distance from the bin's centre to any point of that ring, slab
  and bin at rho_i (law of cosines). No samples, so no chord term: the
  radii grow by the polar cell's half diagonal only.
* Polyline sweeps (``sweep_polylines``, optional): when a cloud is collapsed,
  each point's swept arc is kept as a polyline through the bin edges and
  every cell it passes through is marked, with radius the distance from
  the cell centre to the polyline's part in the cell plus the arc's
  sagitta rho (1 - cos(w / 2)) (the arc lies that close to its chord):
  no sample gaps and no chord error (about 11 % less volume, about 2x
  the time; off by default to keep the seed's rate).

* Shell pruning (``prune_interior``, off by default; it pays a little in
  boolean mode only): after each collapse only the cells
  with an empty or later 26-neighbour are kept (times are first rounded
  down to multiples of T / time_levels, and one-cell holes are closed);
  the world grid is then flood-filled per time level. The kept balls
  enclose the dropped ones (proof in ``reachability_kernels.
  prune_interior``; a kept ball's radius is raised only by the dropped
  balls near enough to need it), and sweeping a solid's boundary bounds the
  boundary of the swept solid, so the filled grid still contains every
  reached point.
* Inward surface balls (fifth pass, ``inward_surface_balls``,
  ``inward_covering_balls``): each link sample's ball is centred deeper in
  its convex shape, radius sqrt(h^2 + delta^2) (convexity keeps every
  surface point within it), so it sticks out of the link less; per shape
  the sampling is refined to a mean stick-out of ``surface_stick_out``.
* Arc marking (fifth pass, ``world_arc_marking``,
  ``closerange.systems.reachability._arc_kernels``): when the chain's last
  revolute sweeps
  turn about W's vertical, each member ball's swept tube is marked straight
  into the world grid (per column one z run, from lower bounds on the
  column-to-arc distance and on the first time the ball meets the column),
  so the last collapse and its radius growth are gone. Used when estimated
  to cost at most ``world_arc_budget`` column visits.
* A mobile base's x, y joints (a root chain of geometry-free bodies on
  prismatic joints along world axes) are applied as exact cell translations
  of the world grid (``reachability_kernels.dilate_along_axis``): a point
  anywhere in cell i lands in cell i + k only for displacements within
  [(k - 1) s, (k + 1) s].

Fast paths (``compute(previous=True)`` runs the sampled sweeps instead of
the polar ones, tests/test_reachability_polar.py; ``compute(reference=
True)`` runs the previous marking and fill kernels; those grids are
identical, tests/test_reachability_fast.py): the final marking
writes each ball's per-column z run as two entries of a per-level
difference array (``mark_balls_levels``), and the per-level flood fills
are one widest-path pass (``fill_enclosed_bottleneck``).

The price of the guarantee is looseness: the radii add up along the chain
(with the adaptive cells 0.006-0.016 m per wrist joint and about 0.03 m
for the big sweeps at 0.04 m cells; about 0.03 m per joint with fixed polar
cells, 0.035-0.045 m with sampled sweeps), see docs/reachability.md for the
measured tightness and the time / tightness trade-off.

Boolean mode (seed: "the computational load can be further reduced") keeps
no times: a reachable cell reports 0 s, a valid lower bound.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, WeldJoint
from pydrake.systems.framework import LeafSystem, ValueProducer
from scipy.spatial import cKDTree

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
    require_positive,
)
from closerange.systems.common.surface_sampling import sample_shape_surface
from closerange.systems.reachability import _arc_kernels as arc_kernels
from closerange.systems.reachability import _sweep_kernels as kernels

# Largest angle [rad] between two vertices of a swept point's polyline.
_MAX_SEGMENT_ANGLE = 0.5
# A collapse grid (dense int32 slots) larger than this is refused (1 GB).
_MAX_COLLAPSE_CELLS = 1 << 28
# polar_representative -> polar_sweep_collapse_adaptive's fit.
_POLAR_REPRESENTATIVES = {
    "centre": 0,
    "cell_fit": 1,
    "slab_fit": 2,
    "best_fit": 3,
}
# Block edge [cells] of prune_interior's local radius floors (0: global).
_PRUNE_BLOCK = 2


@dataclasses.dataclass
class ReachabilityGridConfig:
    """Configuration of :class:`ReachabilityGridSystem` (all SI).

    Attributes:
      time_horizon: T [s]; seed: 0.5 s.
      resolution: edge of the world grid's cubic cells [m]; seed: 0.09 m.
      boolean_mode: keep only reachable / not reachable (reachable cells
        report 0 s) instead of minimum times.
      surface_sample_spacing: spacing of the link surface samples [m]
        (default 0.03: with polar sweeps about 1-2 % fewer cells than 0.04
        for about 0.1 ms; docs/reachability.md).
      inward_surface_balls: True (default, fifth pass): each surface
        sample's covering ball is centred deeper inside its convex shape
        (``inward_covering_balls``), so the balls stick out of the link
        less (a capsule's balls sit on its axis); False: centred on the
        samples (the fourth pass). Both cover every surface point.
      surface_stick_out: > 0 (with inward balls): per shape, the coarsest
        of surface_sample_spacing / (1, 1.5, 2, 3) whose balls stick out by
        at most this on average [m] (default 0.003); 0: surface_sample_spacing
        everywhere (the fifth pass before this option).
      surface_max_balls: a finer spacing is only taken while the shape's
        balls number at most this (default 1500), so large shapes (a
        mobile base's body) stay at surface_sample_spacing.
      internal_resolution: cell edge [m] of the per-link collapse grids.
      sweep_spacing: largest arc [m] between two sweep samples of a point.
      sweep_polylines: collapse each swept point's path as a polyline
        (every cell it passes through, radius grown by the arc's sagitta
        only) instead of as samples (radius grown by half the sample chord):
        tighter, about 1.5-2x slower.
      collapse_above_points: a link's accumulated cloud is collapsed into
        its collapse grid when it holds more points than this (with
        ``polar_cell_budget`` > 0 every revolute polar gather is collapsed).
      world_collapse_resolution: cell edge [m] of the last collapse, in W,
        before the world grid is marked; 0: internal_resolution. Coarser
        marks fewer, larger balls: faster, a little looser. Default 0.07
        (0.06 until the fifth pass: on the OmniRob + LWR 0.07 is 8 % faster
        for 1-2 % more cells; docs/reachability.md has the measured trade).
        Not used where the last sweep is arc-marked (``world_arc_marking``).
      world_sweep_spacing: ``sweep_spacing`` [m] of the last sweep (the
        sweep roots' joints, into W); 0: sweep_spacing.
      margin: extra distance [m] added around every reachable point.
      time_levels: minimum times are rounded down to multiples of
        time_horizon / time_levels (a lower bound; it lets equal-time
        interior cells be pruned).
      prune_interior: sweep only the shell of each collapsed cloud and
        flood-fill the enclosed cells of the world grid (see
        ``reachability_kernels.prune_interior`` for why this is safe).
        Off by default: with minimum times nearly every cell borders a
        later one, so little is pruned, and the radius floors it needs make
        the grid looser (2.6 vs 2.35 on the OmniRob) and no faster. In
        boolean mode it is a little faster and a little looser.
      polar_sweeps: sweep each collapsed cloud about a revolute joint
        straight into that joint's polar grid (rings x slabs x angular
        bins of about ``internal_resolution``, or
        ``world_collapse_resolution`` for the last sweep;
        ``reachability_kernels.polar_sweep_collapse``) instead of emitting
        samples every ``sweep_spacing`` and collapsing them into Cartesian
        cells: no sample chord in the radii (tighter) and no per-sample
        work (faster). Not used with ``sweep_polylines`` or
        ``prune_interior``, or for a gather with a prismatic joint (the
        sampled path is). ``sweep_spacing`` then only sets, with
        ``collapse_above_points``, which clouds are collapsed.
      polar_cell_budget: adaptive polar cells (third performance pass):
        each revolute sweep's polar cell size is the smallest in
        [polar_min_resolution, internal_resolution] (the last sweep:
        world_collapse_resolution) whose estimated arc-bin visits stay
        within this budget (``reachability_kernels.
        polar_sweep_collapse_adaptive``), and every revolute sweep is
        collapsed (``collapse_above_points`` no longer applies to polar
        gathers), so small distal clouds get fine cells. Default 20000:
        15-25 % fewer cells than fixed cells at about the same time. 0 (with
        ``polar_representative: centre``): the fixed cells of the second
        pass.
      polar_min_resolution: smallest adaptive polar cell [m] (0.01).
      world_polar_cell_budget: ``polar_cell_budget`` of the last sweep (into
        W); -1: ``polar_cell_budget``. Default 80000 (fourth pass): the
        youBot's yaw sweep gets finer cells (about 7 % fewer grid cells),
        while the OmniRob's yaw sweep (the benchmark) keeps cells of
        world_collapse_resolution and its time (its visits exceed this
        budget at any finer size).
      fixed_root_world_budget: True (default): a sweep root welded to the
        world (a fixed-base arm's base link) collapses its gather, which
        holds the chain's last revolute sweep, with
        ``world_polar_cell_budget``; False: with ``polar_cell_budget`` (the
        third pass).
      world_arc_marking: True (default, fifth pass): when the chain's last
        revolute sweeps (a fixed arm's first joint, a mobile base's yaw)
        turn about W's vertical, their member balls are swept and marked
        straight into the world grid
        (``closerange.systems.reachability._arc_kernels``): no
        last collapse, so no collapse term in the final radius. False, or
        any other last joint: the last polar collapse (fourth pass).
      world_arc_budget: largest estimated column visits of the arc marking
        (per member: cells along its arc plus 2 r, times 2 r); above it the
        last polar collapse is used instead (it is then cheaper). Default
        500000 (about 10 ms here): the fixed LWR and the youBot use the arcs,
        the OmniRob + LWR's yaw sweep mostly the polar collapse.
      polar_visit_budget: 0 (default): the budget above counts estimated
        visits. > 0: ``polar_cell_budget`` bounds the estimated occupied
        polar cells and this the estimated visits, and the cell size is
        searched (s_max 0.85^k): tighter on the youBot (about 9 %), about
        1 % on the LWR arms, and slower.
      polar_arc_ratio: angular bin arc / polar cell size (1.0). Smaller
        values give finer angular bins; measured: no gain for the time.
      polar_representative: where a polar cell's representative sits:
        ``centre`` (the cell's middle, the second pass), ``cell_fit`` (the
        middle of the rho and along ranges of the arcs that met the cell),
        ``slab_fit`` (the middle of the (ring, slab) pair's members, with
        each member's exact distance) or ``best_fit`` (default: per cell the
        tighter of the two fits). All keep the bound (proof in
        ``polar_sweep_collapse_adaptive``).
      velocity_limits: per-joint speed limit override, joint name ->
        [rad/s] (revolute) or [m/s] (prismatic); the plant's velocity limits
        are used otherwise and must be finite.
    """

    time_horizon: float = 0.5
    resolution: float = 0.09
    boolean_mode: bool = False
    surface_sample_spacing: float = 0.03
    inward_surface_balls: bool = True
    surface_stick_out: float = 0.003
    surface_max_balls: int = 1500
    internal_resolution: float = 0.04
    sweep_spacing: float = 0.04
    collapse_above_points: int = 4000
    sweep_polylines: bool = False
    world_collapse_resolution: float = 0.07
    world_sweep_spacing: float = 0.0
    margin: float = 0.0
    time_levels: int = 10
    prune_interior: bool = False
    polar_sweeps: bool = True
    polar_cell_budget: int = 20000
    polar_min_resolution: float = 0.01
    polar_representative: str = "best_fit"
    world_polar_cell_budget: int = 80000
    fixed_root_world_budget: bool = True
    world_arc_marking: bool = True
    world_arc_budget: float = 500000.0
    polar_arc_ratio: float = 1.0
    polar_visit_budget: int = 0
    velocity_limits: dict[str, float] = dataclasses.field(default_factory=dict)

    def validate(self):
        require_positive(
            self,
            "time_horizon",
            "resolution",
            "surface_sample_spacing",
            "internal_resolution",
            "sweep_spacing",
        )
        require_non_negative(
            self,
            "margin",
            "world_collapse_resolution",
            "world_sweep_spacing",
            "world_arc_budget",
            "surface_stick_out",
        )
        require(
            isinstance(self.time_levels, int)
            and not isinstance(self.time_levels, bool)
            and self.time_levels >= 1,
            self,
            "time_levels",
            "must be an integer >= 1",
        )
        require(
            isinstance(self.polar_visit_budget, int)
            and not isinstance(self.polar_visit_budget, bool)
            and self.polar_visit_budget >= 0,
            self,
            "polar_visit_budget",
            "must be an integer >= 0",
        )
        for name in ("polar_cell_budget", "world_polar_cell_budget"):
            value = getattr(self, name)
            require(
                isinstance(value, int)
                and not isinstance(value, bool)
                and value >= (0 if name == "polar_cell_budget" else -1),
                self,
                name,
                "must be an integer >= 0 (world: >= -1)",
            )
        require_positive(self, "polar_min_resolution", "polar_arc_ratio")
        require(
            self.polar_representative in _POLAR_REPRESENTATIVES,
            self,
            "polar_representative",
            f"must be one of {sorted(_POLAR_REPRESENTATIVES)}",
        )
        require(
            isinstance(self.surface_max_balls, int)
            and not isinstance(self.surface_max_balls, bool)
            and self.surface_max_balls >= 1,
            self,
            "surface_max_balls",
            "must be an integer >= 1",
        )
        require(
            isinstance(self.collapse_above_points, int)
            and not isinstance(self.collapse_above_points, bool)
            and self.collapse_above_points >= 1,
            self,
            "collapse_above_points",
            "must be an integer >= 1",
        )
        for name, speed in self.velocity_limits.items():
            require(
                isinstance(speed, (int, float))
                and math.isfinite(speed)
                and speed > 0,
                self,
                "velocity_limits",
                f"joint {name!r}: speed must be a finite number > 0",
            )


@dataclasses.dataclass
class ReachabilityGrid:
    """Cells of the world frame W reachable by the robot within a horizon.

    The cells are the cubes [i s, (i+1) s) x [j s, (j+1) s) x [k s, (k+1) s)
    of W (s = ``resolution``), i.e. the lattice is anchored at W's origin, so
    grids of different times share cells. ``min_time`` holds, for the block
    of cells starting at index ``lower_index``, a lower bound on the time [s]
    at which any part of the robot can reach the cell (``inf``: not within
    ``time_horizon``).

    Attributes:
      resolution: cell edge s [m].
      time_horizon: T [s].
      lower_index: (3,) int64 world index of cell ``min_time[0, 0, 0]``.
      min_time: (nx, ny, nz) float64 [s].
      boolean_mode: times are 0 in every reachable cell.
      covering_radius: largest dilation [m] used (diagnostics).
      time: simulation time [s] of the robot state it was computed from.
      positions_valid: false when the positions were not finite: the grid
        holds no cell and the close range is unknown (a fuser then takes
        its whole box).
    """

    resolution: float
    time_horizon: float
    lower_index: np.ndarray
    min_time: np.ndarray
    boolean_mode: bool = False
    covering_radius: float = 0.0
    time: float = 0.0
    positions_valid: bool = True

    @property
    def bounds(self):
        """(lower, upper) corners [m] in W of the stored block of cells.
        Points outside are outside the close range."""
        lower = self.lower_index * self.resolution
        upper = (
            self.lower_index + np.array(self.min_time.shape)
        ) * self.resolution
        return lower.astype(float), upper.astype(float)

    def cell_index(self, p_W):
        """(N, 3) int64 world cell indices of points p_W (N, 3) [m]."""
        return np.floor(np.asarray(p_W, float) / self.resolution).astype(
            np.int64
        )

    def min_time_at(self, p_W):
        """Lower bound on the time [s] at which the robot can reach the cell
        of each point of ``p_W`` (N, 3) [m] in W; ``inf`` if not within the
        horizon (which includes every point outside ``bounds``)."""
        p_W = np.asarray(p_W, float).reshape(-1, 3)
        index = self.cell_index(p_W) - self.lower_index
        shape = np.array(self.min_time.shape)
        inside = np.all((index >= 0) & (index < shape), axis=1)
        result = np.full(len(p_W), np.inf)
        i = index[inside]
        result[inside] = self.min_time[i[:, 0], i[:, 1], i[:, 2]]
        return result

    def reachable_at(self, p_W):
        """(N,) bool: the robot can reach the cell of each point within the
        horizon."""
        return np.isfinite(self.min_time_at(p_W))

    def reachable_cells(self):
        """(centres_W (M, 3) [m], min_times (M,) [s]) of reachable cells."""
        index = np.argwhere(np.isfinite(self.min_time))
        times = self.min_time[index[:, 0], index[:, 1], index[:, 2]]
        centres = (index + self.lower_index + 0.5) * self.resolution
        return centres, times

    def num_reachable_cells(self):
        return int(np.count_nonzero(np.isfinite(self.min_time)))

    def reachable_volume(self):
        """Volume [m^3] of the reachable cells."""
        return self.num_reachable_cells() * self.resolution**3


@dataclasses.dataclass
class _Link:
    """One robot body and the joint to its parent, for the sweep."""

    body_index: object
    name: str
    parent_index: int  # position in the links list; -1: root
    parent_body_index: object  # the joint's parent body (may be outside)
    joint_name: str
    joint_kind: str  # "revolute", "prismatic", "weld"
    q_index: int  # index into the plant's positions, or -1
    axis_C: np.ndarray  # unit joint axis in the child body frame C
    origin_C: np.ndarray  # a point of the axis in C [m]
    lower: float
    upper: float
    speed: float
    p_CQ: np.ndarray  # own surface samples in C
    r_Q: np.ndarray  # their covering radii [m]
    children: list = dataclasses.field(default_factory=list)


def surface_covering_radius(shape, spacing):
    """Largest distance [m] from any point of ``shape``'s surface to the
    nearest sample of ``sample_shape_surface(shape, spacing)``: the nearest-
    sample distance of a sampling eight times denser, plus that denser
    spacing (which bounds how far the dense samples leave any point)."""
    coarse, _ = sample_shape_surface(shape, spacing)
    dense, _ = sample_shape_surface(shape, spacing / 8)
    distance, _ = cKDTree(coarse).query(dense)
    return float(distance.max() + spacing / 8)


def _interior_depth(shape, p_GQ):
    """Distance [m] from each point of ``p_GQ`` (N, 3) in the geometry frame
    to the surface of ``shape``, negative outside (exact for boxes, spheres,
    cylinders and capsules; a lower bound for ellipsoids). It only steers
    ``inward_covering_balls``' choice of depth, not its proof."""
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.min(half - np.abs(p_GQ), axis=1)
    if isinstance(shape, Sphere):
        return shape.radius() - np.linalg.norm(p_GQ, axis=1)
    if isinstance(shape, Cylinder):
        return np.minimum(
            shape.radius() - np.linalg.norm(p_GQ[:, :2], axis=1),
            shape.length() / 2 - np.abs(p_GQ[:, 2]),
        )
    if isinstance(shape, Capsule):
        z = np.clip(p_GQ[:, 2], -shape.length() / 2, shape.length() / 2)
        offset = p_GQ.copy()
        offset[:, 2] -= z
        return shape.radius() - np.linalg.norm(offset, axis=1)
    if isinstance(shape, Ellipsoid):
        radii = np.array([shape.a(), shape.b(), shape.c()])
        return radii.min() * (1 - np.linalg.norm(p_GQ / radii, axis=1))
    raise TypeError(f"unsupported shape {type(shape).__name__}")


def inward_covering_balls(shape, p_GQ, n_GQ, h):
    """Balls that cover the surface of the convex ``shape`` and stick out
    of it little: (centres (M, 3) [m] in the geometry frame G, radii (M,)).

    ``p_GQ``, ``n_GQ`` are surface samples with outward unit normals (of a
    supporting plane) and ``h`` bounds the distance from any surface point
    to its nearest sample. Sample Q's ball is centred at c = Q - delta n
    with radius sqrt(h^2 + delta^2), for any depth delta >= 0: a surface
    point y with |y - Q| <= h satisfies (y - Q) . n <= 0 (convexity), so
    |y - c|^2 = |y - Q|^2 + 2 delta (y - Q) . n + delta^2 <= h^2 + delta^2.
    delta = 0 is the plain sample ball. The depth is chosen per sample,
    among multiples of h and the shape's own radii and half sizes, to
    minimise how far the ball sticks out, sqrt(h^2 + delta^2) minus the
    centre's depth below the surface (~ h^2 / (2 delta) on a face, instead
    of h). Balls whose centres coincide (a capsule's ring samples all go to
    its axis) are merged, keeping the largest radius."""
    candidates = [k * h for k in (0.5, 1, 1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32)]
    if isinstance(shape, (Sphere, Capsule, Cylinder)):
        candidates.append(shape.radius())
    if isinstance(shape, Cylinder):
        candidates.append(shape.length() / 2)
    if isinstance(shape, Box):
        candidates += [
            shape.width() / 2,
            shape.depth() / 2,
            shape.height() / 2,
        ]
    centres = p_GQ.copy()
    radii = np.full(len(p_GQ), float(h))
    stick_out = np.full(len(p_GQ), float(h))
    for delta in candidates:
        c = p_GQ - delta * n_GQ
        radius = math.sqrt(h * h + delta * delta)
        out = radius - _interior_depth(shape, c)
        better = out < stick_out
        centres[better], radii[better], stick_out[better] = (
            c[better],
            radius,
            out[better],
        )
    key = np.round(centres, 9)
    unique, first, inverse = np.unique(
        key, axis=0, return_index=True, return_inverse=True
    )
    merged = np.zeros(len(unique))
    np.maximum.at(merged, inverse.ravel(), radii)
    return centres[first], merged


def link_surface_balls(shape, config):
    """Covering balls of one collision shape's surface, in its frame G:
    (centres (N, 3) [m], radii (N,) [m]). With ``inward_surface_balls`` and
    ``surface_stick_out`` > 0, the spacing is the coarsest of
    ``surface_sample_spacing`` / (1, 1.5, 2, 3) whose balls stick out of the
    shape by at most ``surface_stick_out`` on average (a sphere keeps the
    coarse spacing: its one ball is exact)."""
    divisors = (
        (1.0, 1.5, 2.0, 3.0)
        if (config.inward_surface_balls and config.surface_stick_out > 0)
        else (1.0,)
    )
    best = None
    for divisor in divisors:
        spacing = config.surface_sample_spacing / divisor
        p_GQ, n_GQ = sample_shape_surface(shape, spacing)
        h = surface_covering_radius(shape, spacing)
        if not config.inward_surface_balls:
            return p_GQ, np.full(len(p_GQ), h)
        centres, radii = inward_covering_balls(shape, p_GQ, n_GQ, h)
        if best is not None and len(centres) > config.surface_max_balls:
            break  # Too many balls for this shape: keep the coarser ones.
        best = centres, radii
        stick_out = radii - _interior_depth(shape, centres)
        if np.mean(stick_out) <= config.surface_stick_out:
            break
    return best


class RobotSweepModel:
    """The robot's kinematic tree and link clouds, as the sweep needs them.

    Built once from a finalized ``plant`` (registered with ``scene_graph``)
    and the robot's model instances: every body of those instances, its
    joint to its parent (revolute, prismatic or weld; any other joint type
    raises), position and speed limits, and its collision surface samples.
    """

    def __init__(self, plant, scene_graph, robot_model_instances, config):
        self.plant = plant
        self.config = config
        inspector = scene_graph.model_inspector()
        body_indices = []
        for instance in robot_model_instances:
            body_indices.extend(plant.GetBodyIndices(instance))
        if not body_indices:
            raise ValueError(
                "ReachabilityGridSystem: robot_model_instances "
                f"{list(robot_model_instances)} hold no bodies"
            )
        body_set = set(body_indices)
        joint_of_child = {}
        for joint_index in plant.GetJointIndices():
            joint = plant.get_joint(joint_index)
            joint_of_child[joint.child_body().index()] = joint
        world = plant.world_body().index()
        self.links = []
        position_of = {}
        # Bodies in topological order (parents before children).
        ordered = sorted(
            body_indices,
            key=lambda b: self._depth(plant, joint_of_child, b, world),
        )
        for body_index in ordered:
            body = plant.get_body(body_index)
            joint = joint_of_child.get(body_index)
            if joint is None:
                raise ValueError(
                    f"ReachabilityGridSystem: body {body.name()!r} has no "
                    "joint to a parent (a free body); give it a joint"
                )
            link = self._make_link(plant, inspector, body, joint, config)
            parent_body = joint.parent_body().index()
            if parent_body in body_set:
                link.parent_index = position_of[parent_body]
                self.links[link.parent_index].children.append(len(self.links))
            position_of[body_index] = len(self.links)
            self.links.append(link)
        # Leaves first: reverse topological order.
        self.post_order = list(range(len(self.links)))[::-1]
        self.roots = [
            i for i, link in enumerate(self.links) if link.parent_index < 0
        ]
        self._find_grid_translations()
        if config.boolean_mode:
            self.time_quantum = 2.0 * config.time_horizon
            self.time_levels = np.zeros(1)
        else:
            self.time_quantum = config.time_horizon / config.time_levels
            self.time_levels = self.time_quantum * np.arange(
                config.time_levels + 1
            )
        # Block edge [cells] of prune_interior's local radius floors (0:
        # one global floor, the reference).
        self.prune_block = _PRUNE_BLOCK
        self.max_own_radius = max(
            (float(link.r_Q.max()) for link in self.links if len(link.r_Q)),
            default=0.0,
        )

    def _find_grid_translations(self):
        """A root chain of geometry-free bodies on prismatic (or weld)
        joints whose axes are world axes (a mobile base's x, y) is applied
        as exact cell translations of the world grid instead of sweeps:
        ``self.grid_translations`` lists (link index, world axis, sign) and
        ``self.sweep_roots`` the links whose clouds go to the world grid."""
        plant = self.plant
        context = plant.CreateDefaultContext()
        self.grid_translations = []
        self.sweep_roots = []
        for root in self.roots:
            i = root
            while True:
                link = self.links[i]
                if (
                    link.joint_kind not in ("prismatic", "weld")
                    or len(link.p_CQ)
                    or len(link.children) != 1
                ):
                    break
                if link.joint_kind == "prismatic":
                    R_WC = (
                        plant.EvalBodyPoseInWorld(
                            context, plant.get_body(link.body_index)
                        )
                        .rotation()
                        .matrix()
                    )
                    axis_W = R_WC @ link.axis_C
                    axis = int(np.argmax(np.abs(axis_W)))
                    if abs(abs(axis_W[axis]) - 1.0) > 1e-12:
                        break
                    self.grid_translations.append(
                        (i, axis, float(np.sign(axis_W[axis])))
                    )
                i = link.children[0]
            self.sweep_roots.append(i)
        self.chain_links = set()
        for root, sweep_root in zip(self.roots, self.sweep_roots):
            i = sweep_root
            while self.links[i].parent_index >= 0:
                i = self.links[i].parent_index
                self.chain_links.add(i)
        # The rotations of these chains are constant: the bodies above a
        # sweep root only translate, so the test above holds at every q.

    @staticmethod
    def _depth(plant, joint_of_child, body_index, world):
        depth = 0
        while body_index != world and body_index in joint_of_child:
            body_index = joint_of_child[body_index].parent_body().index()
            depth += 1
        return depth

    @staticmethod
    def _make_link(plant, inspector, body, joint, config):
        X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
        axis_C = np.zeros(3)
        origin_C = X_CM.translation().copy()
        lower, upper, speed, q_index = 0.0, 0.0, 1.0, -1
        if isinstance(joint, (RevoluteJoint, PrismaticJoint)):
            kind = (
                "revolute" if isinstance(joint, RevoluteJoint) else "prismatic"
            )
            axis_M = (
                joint.revolute_axis()
                if kind == "revolute"
                else joint.translation_axis()
            )
            axis_C = X_CM.rotation().matrix() @ np.asarray(axis_M, float)
            axis_C /= np.linalg.norm(axis_C)
            lower = float(joint.position_lower_limit())
            upper = float(joint.position_upper_limit())
            speed = config.velocity_limits.get(joint.name())
            if speed is None:
                speed = max(
                    abs(float(joint.velocity_lower_limit())),
                    abs(float(joint.velocity_upper_limit())),
                )
            if not (math.isfinite(speed) and speed > 0):
                raise ConfigError(
                    f"ReachabilityGridConfig.velocity_limits: joint "
                    f"{joint.name()!r} has speed limit {speed!r} in the "
                    "plant; give a finite speed > 0 in velocity_limits"
                )
            q_index = joint.position_start()
        elif isinstance(joint, WeldJoint):
            kind = "weld"
        else:
            raise ValueError(
                f"ReachabilityGridSystem: joint {joint.name()!r} is a "
                f"{joint.type_name()}; only revolute, prismatic and weld "
                "joints are supported (model a mobile base as x, y "
                "prismatic + yaw revolute)"
            )
        points, radii = [], []
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry_id)
            p_GQ, r_GQ = link_surface_balls(shape, config)
            X_CG = inspector.GetPoseInFrame(geometry_id)
            points.append(
                p_GQ @ X_CG.rotation().matrix().T + X_CG.translation()
            )
            radii.append(r_GQ)
        p_CQ = np.vstack(points) if points else np.zeros((0, 3))
        r_Q = np.concatenate(radii) if radii else np.zeros(0)
        return _Link(
            body_index=body.index(),
            name=body.name(),
            parent_index=-1,
            parent_body_index=joint.parent_body().index(),
            joint_name=joint.name(),
            joint_kind=kind,
            q_index=q_index,
            axis_C=axis_C,
            origin_C=origin_C,
            lower=lower,
            upper=upper,
            speed=float(speed),
            p_CQ=p_CQ,
            r_Q=r_Q,
        )

    def displacement_range(self, link, q):
        """[d_lo, d_hi] of the joint displacement reachable within the
        horizon from position q: |d| <= v T, within the limits (a position
        already beyond a limit may stay where it is)."""
        reach = link.speed * self.config.time_horizon
        d_lo = max(min(link.lower - q, 0.0), -reach)
        d_hi = min(max(link.upper - q, 0.0), reach)
        if link.joint_kind == "revolute" and d_hi - d_lo > 2 * math.pi:
            d_lo, d_hi = -math.pi, math.pi
        return d_lo, d_hi

    def _gather(
        self,
        parts,
        resolution=None,
        spacing=None,
        prune_block=0,
        previous=False,
        world=False,
    ):
        """Sweeps every part (cloud, joint, parent transform) into the
        parent frame; collapses the result into the internal grid when it
        holds more than ``collapse_above_points`` samples: into each
        revolute joint's polar grid (``polar_sweeps``, the default, unless
        ``previous``) or into one Cartesian grid (sampled sweeps)."""
        config = self.config
        s = resolution or config.internal_resolution
        spacing = spacing or config.sweep_spacing
        # Every nonempty part gives at least one sample (_num_bins >= 1).
        if not any(len(part[0]) for part in parts):
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        all_welds = all(part[3] == kernels.WELD for part in parts)
        polar = (
            config.polar_sweeps
            and not previous
            and not config.sweep_polylines
            and not config.prune_interior
            and all(part[3] != kernels.PRISMATIC for part in parts)
        )
        budget = config.polar_cell_budget
        if world and config.world_polar_cell_budget >= 0:
            budget = config.world_polar_cell_budget
        if (
            polar
            and not all_welds
            and (budget > 0 or config.polar_representative != "centre")
        ):
            # Adaptive polar cells: every revolute sweep is collapsed (the
            # sample count below is not needed).
            return self._gather_polar(parts, s, budget)
        total = 0
        for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts:
            if len(p):
                total += kernels.count_samples(
                    p, kind, o, a, d_lo, d_hi, spacing
                )
        if total <= config.collapse_above_points or all_welds:
            swept = [
                kernels.sweep_points(
                    p, t, r, kind, o, a, d_lo, d_hi, speed, spacing, R, x
                )
                for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts
                if len(p)
            ]
            return (
                np.vstack([c[0] for c in swept]),
                np.concatenate([c[1] for c in swept]),
                np.concatenate([c[2] for c in swept]),
            )
        if (
            config.polar_sweeps
            and not previous
            and not config.sweep_polylines
            and not config.prune_interior
            and all(part[3] != kernels.PRISMATIC for part in parts)
        ):
            return self._gather_polar(parts, s)
        lo = np.full(3, np.iinfo(np.int64).max, np.int64)
        hi = np.full(3, np.iinfo(np.int64).min, np.int64)
        for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts:
            if len(p):
                kernels.swept_bounds(
                    p, r, kind, o, a, d_lo, d_hi, R, x, s, lo, hi
                )
        dims = hi - lo + 1
        if int(np.prod(dims)) > _MAX_COLLAPSE_CELLS:
            raise ConfigError(
                f"ReachabilityGridConfig.internal_resolution = {s!r}: a "
                f"collapse grid of {dims.tolist()} cells is too large; use "
                "a coarser internal_resolution"
            )
        slot = np.full(int(np.prod(dims)), -1, np.int32)
        bound = total
        if config.sweep_polylines:
            bound = sum(
                kernels.count_segment_cells(
                    p,
                    kind,
                    o,
                    a,
                    d_lo,
                    d_hi,
                    spacing,
                    _MAX_SEGMENT_ANGLE,
                    R,
                    x,
                    s,
                )
                for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts
                if len(p)
            )
        capacity = min(2 * bound, int(np.prod(dims)))
        cell_key = np.empty(capacity, np.int64)
        cell_t = np.empty(capacity)
        cell_r = np.empty(capacity)
        m = 0
        for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts:
            if not len(p):
                continue
            if config.sweep_polylines:
                m = kernels.sweep_segments_into_grid(
                    p,
                    t,
                    r,
                    kind,
                    o,
                    a,
                    d_lo,
                    d_hi,
                    speed,
                    spacing,
                    _MAX_SEGMENT_ANGLE,
                    R,
                    x,
                    s,
                    lo,
                    dims,
                    slot,
                    cell_key,
                    cell_t,
                    cell_r,
                    m,
                )
            else:
                m = kernels.sweep_into_grid(
                    p,
                    t,
                    r,
                    kind,
                    o,
                    a,
                    d_lo,
                    d_hi,
                    speed,
                    spacing,
                    R,
                    x,
                    s,
                    lo,
                    dims,
                    slot,
                    cell_key,
                    cell_t,
                    cell_r,
                    m,
                )
        kernels.quantise_times(cell_t, m, self.time_quantum)
        if config.prune_interior:
            m = kernels.close_holes(
                slot, lo, dims, cell_key, cell_t, cell_r, m, s
            )
            m = kernels.prune_interior(
                slot, lo, dims, cell_key, cell_t, cell_r, m, s, prune_block
            )
        return (
            kernels.cell_centres(cell_key, m, lo, dims, s),
            cell_t[:m].copy(),
            cell_r[:m].copy(),
        )

    def _gather_polar(self, parts, s, budget=None):
        """The collapsing ``_gather`` with polar sweeps: each revolute
        part is swept and collapsed in its own axis' polar grid of cell
        size ``s`` (``kernels.polar_sweep_collapse``: no sample chord);
        weld parts are mapped into the parent frame unchanged. Times are
        rounded down to ``time_quantum``."""
        clouds = []
        for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts:
            if not len(p):
                continue
            if kind == kernels.REVOLUTE:
                try:
                    if budget is None:
                        clouds.append(
                            kernels.polar_sweep_collapse(
                                p,
                                t,
                                r,
                                o,
                                a,
                                d_lo,
                                d_hi,
                                speed,
                                R,
                                x,
                                s,
                                _MAX_COLLAPSE_CELLS,
                            )
                        )
                    else:
                        clouds.append(
                            kernels.polar_sweep_collapse_adaptive(
                                p,
                                t,
                                r,
                                o,
                                a,
                                d_lo,
                                d_hi,
                                speed,
                                R,
                                x,
                                s,
                                min(s, self.config.polar_min_resolution),
                                budget,
                                _POLAR_REPRESENTATIVES[
                                    self.config.polar_representative
                                ],
                                _MAX_COLLAPSE_CELLS,
                                self.config.polar_arc_ratio,
                                self.config.polar_visit_budget,
                            )[:3]
                        )
                except ValueError:
                    raise ConfigError(
                        f"ReachabilityGridConfig: a polar collapse grid of "
                        f"cell size {s!r} (internal_resolution or "
                        "world_collapse_resolution) holds more than "
                        f"{_MAX_COLLAPSE_CELLS} cells; use a coarser one"
                    ) from None
            else:
                clouds.append((p @ R.T + x, t, r))
        p = np.vstack([c[0] for c in clouds])
        t = np.concatenate([c[1] for c in clouds])
        r = np.concatenate([c[2] for c in clouds])
        kernels.quantise_times(t, len(t), self.time_quantum)
        return p, t, r

    def _arc_marking_roots(self, X_W, q):
        """The fixed sweep roots (welded to the world) whose gathers are
        marked straight into the world grid (``world_arc_marking``), or None
        when the last sweeps do not all turn about W's vertical (then the
        polar collapse is used). A root with its own joint (a mobile base's
        yaw) must turn about the vertical itself."""
        fixed = set()
        for i in self.sweep_roots:
            link = self.links[i]
            if link.joint_kind == "weld":
                joints = link.children
                fixed.add(i)
            else:
                joints = [i]
            for j in joints:
                child = self.links[j]
                if child.joint_kind == "weld":
                    continue
                d_lo, d_hi = self.displacement_range(child, q[child.q_index])
                if d_hi <= d_lo:
                    continue
                if child.joint_kind != "revolute":
                    return None
                axis_W = X_W[j].rotation().matrix() @ child.axis_C
                if abs(abs(axis_W[2]) - 1.0) > 1e-9:
                    return None
        return fixed

    def _final_balls_and_arcs(self, parts, budget):
        """Splits the last parts (in W) into balls (weld parts: (p_W, t,
        r)) and arcs (revolute parts about the vertical: ((rho, phi, z), t,
        r, o_W, e_lo, e_hi, speed), rotation about +z in [e_lo, e_hi]), or
        returns None when the arcs' estimated column visits exceed
        ``budget`` (``world_arc_budget``)."""
        balls, arcs = [], []
        visits = 0.0
        s = self.config.resolution
        for p, t, r, kind, o, a, d_lo, d_hi, speed, R, x in parts:
            if not len(p):
                continue
            if kind == kernels.WELD:
                balls.append((p @ R.T + x, t, r))
                continue
            o_W = R @ o + x
            if (R @ a)[2] > 0:
                e_lo, e_hi = d_lo, d_hi
            else:
                e_lo, e_hi = -d_hi, -d_lo
            rho, phi, z, part_visits = arc_kernels.arc_members(
                p, R, x, o_W, r, e_hi - e_lo, s, budget - visits
            )
            visits += part_visits
            if visits > budget:
                return None
            arcs.append(((rho, phi, z), t, r, o_W, e_lo, e_hi, speed))
        return balls, arcs

    def compute(
        self,
        plant_context,
        time=0.0,
        inflate=True,
        reference=False,
        previous=False,
    ):
        """The ReachabilityGrid for the plant positions in
        ``plant_context``.

        ``reference=True`` runs the previous implementation, kept for
        comparison: the per-ball ``mark_balls``, the per-level
        ``fill_enclosed``, the cell-wise ``dilate_along_axis_cellwise`` and
        the global radius floor of ``prune_interior``. With
        ``prune_block = 0`` the fast kernels give exactly its grid
        (tests/test_reachability_fast.py); the local floors
        (``prune_block`` > 0, the default) are tighter, with the same proof.

        ``previous=True`` runs the implementation before the second
        performance pass, kept to time and test against: the sampled sweeps
        collapsed into Cartesian cells (whatever ``polar_sweeps`` says) and
        the cell-wise dilation (the same grid as the row-ordered one). The
        two flags combine; ``reference`` alone keeps the configured
        sweeps.

        ``inflate=False`` is for analysis only: it marks just the cells that
        hold the final cloud's points (the method as published, without the
        covering radii), which is NOT conservative; the tightness script
        uses it to show what the guarantee costs."""
        plant = self.plant
        config = self.config
        prune_block = 0 if reference else self.prune_block
        q = plant.GetPositions(plant_context)
        X_W = [
            plant.EvalBodyPoseInWorld(
                plant_context, plant.get_body(link.body_index)
            )
            for link in self.links
        ]
        identity_R, zero = np.eye(3), np.zeros(3)
        clouds = [None] * len(self.links)

        def contribution(child, R_PC, p_PC):
            """The child's cloud swept about its joint, mapped into P."""
            link = self.links[child]
            p, t, r = clouds[child]
            clouds[child] = None
            kind, d_lo, d_hi = kernels.WELD, 0.0, 0.0
            if link.joint_kind != "weld":
                d_lo, d_hi = self.displacement_range(link, q[link.q_index])
                if d_hi > d_lo:
                    kind = (
                        kernels.REVOLUTE
                        if link.joint_kind == "revolute"
                        else kernels.PRISMATIC
                    )
            return (
                p,
                t,
                r,
                kind,
                link.origin_C,
                link.axis_C,
                d_lo,
                d_hi,
                link.speed,
                R_PC,
                p_PC,
            )

        arc_roots = (
            self._arc_marking_roots(X_W, q)
            if config.world_arc_marking
            and not reference
            and not previous
            and not config.prune_interior
            else None
        )
        root_parts = {}
        for i in self.post_order:
            if i in self.chain_links:
                continue
            link = self.links[i]
            parts = [
                (
                    link.p_CQ,
                    np.zeros(len(link.p_CQ)),
                    link.r_Q,
                    kernels.WELD,
                    zero,
                    zero,
                    0.0,
                    0.0,
                    1.0,
                    identity_R,
                    zero,
                )
            ]
            for child in link.children:
                X_PC = X_W[i].inverse() @ X_W[child]
                parts.append(
                    contribution(
                        child, X_PC.rotation().matrix(), X_PC.translation()
                    )
                )
            if arc_roots is not None and i in arc_roots:
                # A fixed root: its children's sweeps are the last ones and
                # go straight into the world grid.
                R_WP = X_W[i].rotation().matrix()
                p_WP = X_W[i].translation()
                root_parts[i] = [
                    part[:9] + (R_WP @ part[9], R_WP @ part[10] + p_WP)
                    for part in parts
                ]
                continue
            # A sweep root welded to the world (a fixed-base arm's base
            # link): its gather holds the chain's last collapse, so it gets
            # the budget of the last sweep (fixed_root_world_budget).
            last = (
                config.fixed_root_world_budget
                and i in self.sweep_roots
                and link.joint_kind == "weld"
            )
            clouds[i] = self._gather(
                parts, prune_block=prune_block, previous=previous, world=last
            )
        # The last parts, in W: a fixed root's own samples and its children's
        # sweeps (fixed), the other roots swept about their own joints.
        fixed_parts = [
            part
            for i in self.sweep_roots
            if i in root_parts
            for part in root_parts[i]
        ]
        moving_parts = [
            contribution(i, X_W[i].rotation().matrix(), X_W[i].translation())
            for i in self.sweep_roots
            if i not in root_parts
        ]
        s = config.resolution
        balls, arcs = [], []
        if arc_roots is not None:
            # None when too costly: then the polar last collapse.
            balls, arcs = self._final_balls_and_arcs(
                fixed_parts + moving_parts, config.world_arc_budget
            ) or ([], [])
        if not balls and not arcs:
            if fixed_parts:
                # As the fixed root's own gather (internal cells, the last
                # sweep's budget), here in W.
                balls.append(
                    self._gather(
                        fixed_parts,
                        prune_block=prune_block,
                        previous=previous,
                        world=config.fixed_root_world_budget,
                    )
                )
            if moving_parts:
                balls.append(
                    self._gather(
                        moving_parts,
                        config.world_collapse_resolution or None,
                        config.world_sweep_spacing or None,
                        prune_block,
                        previous,
                        world=True,
                    )
                )
        # The analysis-only, non-conservative inflate=False keeps no radii.
        balls = [
            (
                p,
                np.zeros(len(t)) if config.boolean_mode else t,
                (r if inflate else np.zeros_like(r)) + config.margin + 1e-9,
            )
            for p, t, r in balls
            if len(p)
        ]
        arcs = [
            (
                m,
                np.zeros(len(t)) if config.boolean_mode else t,
                (r if inflate else np.zeros_like(r)) + config.margin + 1e-9,
                o,
                e_lo,
                e_hi,
                speed,
            )
            for m, t, r, o, e_lo, e_hi, speed in arcs
            if len(t)
        ]
        if not balls and not arcs:
            return ReachabilityGrid(
                resolution=s,
                time_horizon=config.time_horizon,
                lower_index=np.zeros(3, np.int64),
                min_time=np.full((0, 0, 0), np.inf),
                boolean_mode=config.boolean_mode,
                time=time,
            )
        lo = np.full(3, np.iinfo(np.int64).max, np.int64)
        hi = np.full(3, np.iinfo(np.int64).min, np.int64)
        for p, t, r in balls:
            b_lo, b_hi = kernels.grid_index_bounds(p, r, s)
            lo, hi = np.minimum(lo, b_lo), np.maximum(hi, b_hi)
        for (rho, phi, z), t, r, o, e_lo, e_hi, speed in arcs:
            arc_kernels.arc_index_bounds(
                rho, phi, z, r, o, e_lo, e_hi, s, lo, hi
            )
        shifts = []
        for i, axis, sign in self.grid_translations:
            link = self.links[i]
            d_lo, d_hi = self.displacement_range(link, q[link.q_index])
            D_lo, D_hi = sorted((sign * d_lo, sign * d_hi))
            shifts.append((axis, D_lo, D_hi, link.speed))
            lo[axis] += int(np.floor(D_lo / s)) - 1
            hi[axis] += int(np.ceil(D_hi / s)) + 1
        lo, hi = lo - 1, hi + 1  # an unreachable border layer for the fill
        grid = np.full(tuple(hi - lo + 1), np.inf)
        if arcs or len(balls) > 1:
            diff = np.zeros(
                (len(self.time_levels), *grid.shape[:2], grid.shape[2] + 1),
                np.int32,
            )
            for p, t, r in balls:
                t = t.copy()
                kernels.quantise_times(t, len(t), self.time_quantum)
                level_of = kernels.level_indices(
                    np.minimum(t, self.time_levels[-1]), self.time_levels
                )
                if len(level_of) and level_of[0] < 0:
                    raise AssertionError("quantised times are not levels")
                kernels.accumulate_balls(diff, lo, p, level_of, r, s)
            for (rho, phi, z), t, r, o, e_lo, e_hi, speed in arcs:
                arc_kernels.accumulate_arcs(
                    diff,
                    lo,
                    rho,
                    phi,
                    z,
                    r,
                    t,
                    o,
                    e_lo,
                    e_hi,
                    speed,
                    s,
                    self.time_levels,
                )
            kernels.resolve_levels(grid, diff, self.time_levels)
        else:
            ((p, t, r),) = balls
            if reference or not kernels.mark_balls_levels(
                grid, lo, p, t, r, s, self.time_levels
            ):
                kernels.mark_balls(grid, lo, p, t, r, s)
        dilate = (
            kernels.dilate_along_axis_cellwise
            if reference or previous
            else kernels.dilate_along_axis
        )
        for axis, D_lo, D_hi, speed in shifts:
            if D_hi > D_lo:
                grid = dilate(
                    grid, axis, D_lo, D_hi, speed, s, self.time_quantum
                )
        if config.prune_interior and (
            reference
            or not kernels.fill_enclosed_bottleneck(grid, self.time_levels)
        ):
            kernels.fill_enclosed(grid, self.time_levels)
        return ReachabilityGrid(
            resolution=s,
            time_horizon=config.time_horizon,
            lower_index=lo,
            min_time=grid,
            boolean_mode=config.boolean_mode,
            covering_radius=max(
                float(r.max()) for _, _, r, *_ in balls + arcs
            ),
            time=time,
        )


class ReachabilityGridSystem(LeafSystem):
    """Computes the robot's reachability grid (its close range, seed §3.2)
    from the plant positions.

    .. pydrake_system::

        name: ReachabilityGridSystem
        input_ports:
        - positions
        output_ports:
        - reachability_grid

    Input ``positions``: the full position vector q of ``plant``
    (``plant.num_positions()``; rad for revolute, m for prismatic joints),
    e.g. the vector a kinematic scene feeds ``MultibodyPositionToGeometryPose``
    or the first ``num_positions`` entries of a plant's state. Velocities are
    not needed: accelerations are taken as infinite.

    Output ``reachability_grid``: AbstractValue of :class:`ReachabilityGrid`,
    axis-aligned cells in the world frame W with the minimum time [s] to
    reach each within ``config.time_horizon``.

    The robot is every body of ``robot_model_instances``; its joints must be
    revolute, prismatic or weld (a mobile base as x, y prismatic + yaw
    revolute). A body whose joint parent is outside the robot (e.g. the
    world) is a root: it is swept about its own joint and posed by the plant;
    a parent outside the robot is taken as fixed, so list every moving
    instance (e.g. the arm and a separately modelled base).
    Positions outside the joint limits are allowed to stay where they are;
    non-finite positions give a grid with ``positions_valid`` false and no
    cells (a flagged fault: the close range is unknown, never empty to a
    consumer that checks the flag, as ObstacleOctreeFuser does).
    """

    def __init__(self, plant, scene_graph, robot_model_instances, config=None):
        super().__init__()
        self._config = (
            config if config is not None else ReachabilityGridConfig()
        )
        self._config.validate()
        self._plant = plant
        self._model = RobotSweepModel(
            plant, scene_graph, robot_model_instances, self._config
        )
        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        self._plant_context_entry = self.DeclareCacheEntry(
            description="plant context posed at the input positions",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    plant.CreateDefaultContext()
                ),
                calc=self._CalcPlantContext,
            ),
            prerequisites_of_calc={
                self.input_port_ticket(self._positions_port.get_index())
            },
        )
        self._grid_port = self.DeclareAbstractOutputPort(
            "reachability_grid",
            lambda: AbstractValue.Make(
                ReachabilityGrid(
                    resolution=self._config.resolution,
                    time_horizon=self._config.time_horizon,
                    lower_index=np.zeros(3, np.int64),
                    min_time=np.full((0, 0, 0), np.inf),
                )
            ),
            self.CalcReachabilityGrid,
            prerequisites_of_calc={
                self.input_port_ticket(self._positions_port.get_index())
            },
        )

    @property
    def sweep_model(self):
        return self._model

    def get_positions_input_port(self):
        return self._positions_port

    def get_reachability_grid_output_port(self):
        return self._grid_port

    def _CalcPlantContext(self, context, abstract_value):
        plant_context = abstract_value.get_mutable_value()
        q = self._positions_port.Eval(context)
        if np.all(np.isfinite(q)):  # else CalcReachabilityGrid flags it
            self._plant.SetPositions(plant_context, q)

    def CalcReachabilityGrid(self, context, output):
        if not np.all(np.isfinite(self._positions_port.Eval(context))):
            output.set_value(
                ReachabilityGrid(
                    resolution=self._config.resolution,
                    time_horizon=self._config.time_horizon,
                    lower_index=np.zeros(3, np.int64),
                    min_time=np.full((0, 0, 0), np.inf),
                    time=context.get_time(),
                    positions_valid=False,
                )
            )
            return
        plant_context = self._plant_context_entry.Eval(context)
        output.set_value(
            self._model.compute(plant_context, time=context.get_time())
        )


class ReachabilityGridSummary(LeafSystem):
    """Vector summary of a ReachabilityGrid, for logging.

    .. pydrake_system::

        name: ReachabilityGridSummary
        input_ports:
        - reachability_grid
        output_ports:
        - summary

    Output ``summary`` (4,): [reachable volume [m^3], number of reachable
    cells, largest covering radius used [m], mean minimum time over the
    reachable cells [s]].
    """

    def __init__(self):
        super().__init__()
        self._grid_port = self.DeclareAbstractInputPort(
            "reachability_grid",
            AbstractValue.Make(
                ReachabilityGrid(
                    resolution=1.0,
                    time_horizon=1.0,
                    lower_index=np.zeros(3, np.int64),
                    min_time=np.full((0, 0, 0), np.inf),
                )
            ),
        )
        self.DeclareVectorOutputPort(
            "summary",
            4,
            self.CalcSummary,
            prerequisites_of_calc={
                self.input_port_ticket(self._grid_port.get_index())
            },
        )

    def get_reachability_grid_input_port(self):
        return self._grid_port

    def CalcSummary(self, context, output):
        grid = self._grid_port.Eval(context)
        _, times = grid.reachable_cells()
        output.SetFromVector(
            [
                grid.reachable_volume(),
                len(times),
                grid.covering_radius,
                float(times.mean()) if len(times) else 0.0,
            ]
        )
