"""The reachability grid: the robot's close range C(t) over a time horizon.

Seed §3.2 (after Anderson-Sprecher & Simmons, ICRA 2012, extended to mobile
platforms): the close range is the space that some part of the robot can
reach within a time horizon T from the current state at maximum joint (and
platform) speeds. Each link is a cloud of balls covering its collision
surface. Starting at the leaves (the end effector), the accumulated cloud is
swept about (revolute) or along (prismatic) the link's joint through the
range reachable within T, bounded by the joint limits and speed; every swept
point keeps the minimum time to reach it. The swept cloud is collapsed into
cells keeping the per-cell minimum time, attached to the parent link's
cloud, and the process repeats down to the root. A mobile base modelled as
x, y prismatic + yaw revolute joints is three more joints of the chain; its
x, y are applied as exact cell translations of the world grid.

Over-approximations (all on the safe side): accelerations are ignored
(every joint may move at its speed limit from t = 0), and joints move
independently (a configuration q + d is reached at max_j |d_j| / v_j; self
collisions and joint coupling are not considered).

Why it is conservative (the Monte Carlo tests find zero misses). Every cloud
point carries a covering radius r_i besides its time t_i, with the
invariant: *for every truly reachable surface point x, reached at time t_x,
that the cloud stands for, some cloud point i has |x - p_i| <= r_i and t_i
<= t_x*.

* Link surfaces: the balls cover every surface point of the link's convex
  collision shapes (``_link_balls``).
* Revolute sweeps (``_sweep_kernels.polar_sweep_collapse``): each cloud is
  swept straight into a polar grid of its joint (rings x slabs x angular
  bins); a point keeps its distance to the axis and its height along it, so
  its arc stays in one ring and slab, every bin the arc meets gets the
  arc's earliest time in the bin, and the bin's representative a radius
  that holds every swept position of every member (law of cosines). Each
  sweep takes the finest cells whose estimated output fits the robot's
  cell budget, chosen once per robot so that every robot's grid costs
  about the same work (``CELL_BUDGETS``, ``WORK_BUDGET``).
* Prismatic sweeps (``sweep_points``): samples at most ``SWEEP_SPACING``
  apart, each bin's radius grown by half its length; large clouds are then
  collapsed into Cartesian cells (the radius grows by |p - c|).
* Rigid motions keep distances, so the invariant passes through the parent
  transforms.
* The last revolute sweep, where it turns about W's vertical (a fixed arm's
  first joint, a mobile base's yaw), is marked straight into the world grid
  (``_arc_kernels``): each member ball's swept tube, per (x, y) column,
  from lower bounds on the column-to-arc distance and on the first time it
  is met. Otherwise the last sweep is collapsed and its balls marked.
* Marking: every world cell that meets a ball B(p_i, r_i + margin) gets a
  time <= t_i (exact per-column z runs). Times are rounded down to
  multiples of T / time_levels.

So every reached point lies in a cell whose ``min_time_at`` is <= its time;
the radii are proven bounds, not tuned tolerances. The price is looseness:
the radii add up along the chain (docs/reachability.md measures it against
a converged Monte Carlo reference).

Boolean mode (seed: "the computational load can be further reduced") keeps
no times: a reachable cell reports 0 s, a valid lower bound.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, WeldJoint
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.surface_sampling import (
    SUPPORTED_SHAPES,
    unsupported_geometry_error,
)
from closerange.systems.reachability import _arc_kernels as arc_kernels
from closerange.systems.reachability import _sweep_kernels as kernels
from closerange.systems.reachability._arc_kernels import Arcs
from closerange.systems.reachability._link_balls import link_surface_balls
from closerange.systems.reachability._sweep_kernels import (
    CartesianCollapse,
    Cloud,
    GridTranslation,
    JointSweep,
    PolarSizing,
)

# Polar cell sizes [m] of the revolute sweeps. Below 0.01 m the growth of
# the radius (about 0.8 s per sweep) is lost in the link balls' own
# stick-out; above 0.1 m a sweep adds more than a world cell.
POLAR_MIN_RESOLUTION = 0.01
POLAR_MAX_RESOLUTION = 0.1
# A last sweep collapsed into the world (a mobile base's yaw whose arcs
# would cost more than WORLD_ARC_BUDGET) takes cells of at most 0.07 m: its
# balls are marked once, and more of them cost less than the looser grid.
WORLD_COLLAPSE_RESOLUTION = 0.07
# Each revolute sweep takes the finest cells whose estimated output cells
# fit the robot's cell budget (chosen once per robot, below) and whose
# estimated bin visits fit this cap (about 3.6 ms of one sweep). Capping the
# output is what keeps a sweep from being finer than the sweeps after it
# can afford: a small distal cloud swept at the finest cells would drown
# every later sweep, and the marking, in points.
POLAR_VISIT_CAP = 400000.0
# The cell budget is the largest of CELL_BUDGETS whose median estimated
# work over CALIBRATION_STATES random states of the robot fits WORK_BUDGET:
# a robot cheap to sweep gets finer cells, every robot about the same
# time. Work is counted in estimated polar bin visits (about 9 ns
# each); an arc-marking column visit costs about ARC_COLUMN_WORK of them,
# a ball-marking column BALL_COLUMN_WORK, a world grid cell per time level
# or per cell shift of a base's translation GRID_CELL_WORK, a point a
# gather moves or copies POINT_WORK. WORK_BUDGET puts every robot at about
# 9-11 ms of one core (OmniRob + LWR, LWR, youBot, the iiwa 14 with mesh
# collision, the UR3e: bench_reachability) and, at 0.09 m, under 1.6x the
# cells a converged Monte Carlo reference reaches; steps of 1.1 (steps of
# 1.2 left the iiwa's budget one step short of that bound: 1.63x), up to
# about 9000.
CELL_BUDGETS = tuple(round(1000 * 1.1**k) for k in range(24))
WORK_BUDGET = 1600000.0
ARC_COLUMN_WORK = 2.5
BALL_COLUMN_WORK = 1.0
GRID_CELL_WORK = 0.3
POINT_WORK = 10.0
CALIBRATION_STATES = 6
# Largest estimated column visits of the arc marking of the last sweep;
# above it the last sweep is collapsed instead, which is then cheaper.
WORLD_ARC_BUDGET = 500000.0
# Largest arc or segment [m] between the samples of a prismatic sweep.
SWEEP_SPACING = 0.04
# A prismatic gather with more samples than this is collapsed into
# Cartesian cells of PRISMATIC_RESOLUTION (fewer points to sweep further).
PRISMATIC_RESOLUTION = 0.04
COLLAPSE_ABOVE_POINTS = 4000
# A Cartesian collapse grid (dense int32 slots) larger than this is refused
# (1 GB).
MAX_COLLAPSE_CELLS = 1 << 28
# Added to every ball radius [m]: float rounding of the marking only.
_RADIUS_ROUNDING = 1e-9


@dataclasses.dataclass
class ReachabilityGridConfig:
    """Configuration of :class:`ReachabilityGridSystem` (all SI).

    Attributes:
      time_horizon: T [s], > 0; seed: 0.5 s.
      resolution: edge of the world grid's cubic cells [m], > 0; seed:
        0.09 m. Finer cells cost more time (about 2x at 0.045 m).
      boolean_mode: keep only reachable / not reachable (reachable cells
        report 0 s) instead of minimum times.
      margin: extra distance [m], >= 0, added around every reachable point.
      time_levels: integer >= 1; minimum times are rounded down to
        multiples of time_horizon / time_levels (a lower bound).
      velocity_limits: per-joint speed limit, joint name -> [rad/s]
        (revolute) or [m/s] (prismatic), finite and > 0; overrides the
        plant's limits, which are used otherwise and must then be finite.
        A lower limit than the robot can move at shrinks the close range:
        give one only where the controller enforces it.
    """

    time_horizon: float = 0.5
    resolution: float = 0.09
    boolean_mode: bool = False
    margin: float = 0.0
    time_levels: int = 10
    velocity_limits: dict[str, float] = dataclasses.field(default_factory=dict)

    def validate(self):
        require_positive(self, "time_horizon", "resolution")
        require_non_negative(self, "margin")
        require(
            isinstance(self.boolean_mode, bool),
            self,
            "boolean_mode",
            "must be true or false",
        )
        require(
            isinstance(self.time_levels, int)
            and not isinstance(self.time_levels, bool)
            and self.time_levels >= 1,
            self,
            "time_levels",
            "must be an integer >= 1",
        )
        for name, speed in self.velocity_limits.items():
            require(
                isinstance(speed, (int, float))
                and not isinstance(speed, bool)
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
      covering_radius: largest ball radius [m] marked (diagnostics).
      time: simulation time [s] at which it was computed from the robot
        state (the system recomputes it only when the positions
        change).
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

    @staticmethod
    def empty(resolution=1.0, time_horizon=1.0):
        """A grid with no reachable cell (a port's model value)."""
        return ReachabilityGrid(
            resolution=resolution,
            time_horizon=time_horizon,
            lower_index=np.zeros(3, np.int64),
            min_time=np.full((0, 0, 0), np.inf),
        )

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
    joint_name: str
    joint_kind: str  # "revolute", "prismatic", "weld"
    q_index: int  # index into the plant's positions, or -1
    axis_C: np.ndarray  # unit joint axis in the child body frame C
    origin_C: np.ndarray  # a point of the axis in C [m]
    lower: float
    upper: float
    speed: float
    balls_C: Cloud  # own surface balls in C, at time 0
    children: list = dataclasses.field(default_factory=list)


_KIND = {
    "revolute": kernels.REVOLUTE,
    "prismatic": kernels.PRISMATIC,
    "weld": kernels.WELD,
}
_ZERO = np.zeros(3)
# A link's own balls in its own frame.
_UNMOVED = JointSweep(
    kernels.WELD, _ZERO, _ZERO, 0.0, 0.0, 1.0, np.eye(3), _ZERO
)


def _empty_cloud():
    return Cloud(np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def _concatenate(clouds):
    return Cloud(
        np.vstack([c.p for c in clouds]),
        np.concatenate([c.t for c in clouds]),
        np.concatenate([c.r for c in clouds]),
    )


def _placed(cloud, sweep):
    """The cloud unmoved, mapped into the sweep's parent frame."""
    if sweep is _UNMOVED:  # a link's own balls: already in its frame
        return cloud
    return Cloud(cloud.p @ sweep.R_PC.T + sweep.p_PC, cloud.t, cloud.r)


class RobotSweepModel:
    """The robot's kinematic tree and link clouds, and the sweep that turns
    a robot state into its :class:`ReachabilityGrid` (``compute``).

    Built once from a finalized ``plant`` (registered with ``scene_graph``)
    and the robot's model instances: every body of those instances, its
    joint to its parent (revolute, prismatic or weld; any other joint type
    raises), position and speed limits, and its collision surface balls.
    Holds no per-evaluation state.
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
            key=lambda b: self._depth(joint_of_child, b, world),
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
        moving = {link.joint_name for link in self.links if link.q_index >= 0}
        unknown = sorted(set(config.velocity_limits) - moving)
        if unknown:
            raise ConfigError(
                "ReachabilityGridConfig.velocity_limits = "
                f"{config.velocity_limits!r}: {unknown} name no revolute or "
                f"prismatic joint of the robot (its joints: {sorted(moving)})"
            )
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
        self.cell_budget = self._calibrated_cell_budget()

    def _find_grid_translations(self):
        """A root chain of geometry-free bodies on prismatic (or weld)
        joints whose axes are world axes (a mobile base's x, y) is applied
        as exact cell translations of the world grid instead of sweeps:
        ``self.grid_translations`` lists (link index, world axis, sign) and
        ``self.sweep_roots`` the links whose clouds go to the world grid.
        The bodies above a sweep root only translate, so their rotations,
        and this test, hold at every q."""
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
                    or len(link.balls_C.p)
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
        for sweep_root in self.sweep_roots:
            i = sweep_root
            while self.links[i].parent_index >= 0:
                i = self.links[i].parent_index
                self.chain_links.add(i)

    @staticmethod
    def _depth(joint_of_child, body_index, world):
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
            if not isinstance(shape, SUPPORTED_SHAPES):
                raise unsupported_geometry_error(
                    "ReachabilityGridSystem",
                    body.name(),
                    inspector.GetName(geometry_id),
                    shape,
                )
            p_GQ, r_GQ = link_surface_balls(shape)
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
            joint_name=joint.name(),
            joint_kind=kind,
            q_index=q_index,
            axis_C=axis_C,
            origin_C=origin_C,
            lower=lower,
            upper=upper,
            speed=float(speed),
            balls_C=Cloud(p_CQ, np.zeros(len(p_CQ)), r_Q),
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

    def _joint_sweep(self, link, q, R_PC, p_PC):
        """The JointSweep of ``link``'s joint from positions q, placed by
        (R_PC, p_PC); a joint that cannot move is a weld."""
        kind, d_lo, d_hi = kernels.WELD, 0.0, 0.0
        if link.joint_kind != "weld":
            d_lo, d_hi = self.displacement_range(link, q[link.q_index])
            if d_hi > d_lo:
                kind = _KIND[link.joint_kind]
        return JointSweep(
            kind,
            link.origin_C,
            link.axis_C,
            float(d_lo),
            float(d_hi),
            link.speed,
            np.ascontiguousarray(R_PC),
            np.ascontiguousarray(p_PC, dtype=float),
        )

    def _gather(self, parts, sizing, work):
        """Sweeps every part (a child Cloud and its JointSweep) into the
        parent frame: revolute parts swept and collapsed in their joint's
        polar grid (cells by ``sizing``, a PolarSizing), the others placed,
        or sampled where one is prismatic. Times are rounded down to the
        time quantum. The sweeps' estimated work is added to work[0]."""
        parts = [(c, j) for c, j in parts if len(c.p)]
        if not parts:
            return _empty_cloud()
        clouds = []
        others = []
        for cloud, sweep in parts:
            if sweep.kind == kernels.REVOLUTE:
                try:
                    collapsed, visits = kernels.polar_sweep_collapse(
                        cloud, sweep, sizing
                    )
                    if work is not None:
                        work[0] += visits
                except ValueError:
                    raise ValueError(
                        "ReachabilityGridSystem: the polar grid of a sweep "
                        "is too large (a robot of more than about 100 m?)"
                    ) from None
                clouds.append(collapsed)
            else:
                others.append((cloud, sweep))
        if any(sweep.kind == kernels.PRISMATIC for _, sweep in others):
            clouds.append(self._sampled_gather(others, PRISMATIC_RESOLUTION))
        else:
            clouds += [_placed(cloud, sweep) for cloud, sweep in others]
        cloud = _concatenate(clouds)
        kernels.quantise_times(cloud.t, self.time_quantum)
        if work is not None:
            work[0] += POINT_WORK * (
                len(cloud.p) + sum(len(c.p) for c, _ in parts)
            )
        return cloud

    def _sampled_gather(self, parts, s):
        """Prismatic (and weld) parts swept by samples ``SWEEP_SPACING``
        apart, collapsed into Cartesian cells of edge ``s`` when they are
        more than ``COLLAPSE_ABOVE_POINTS``."""
        total = sum(
            kernels.count_samples(cloud, sweep, SWEEP_SPACING)
            for cloud, sweep in parts
        )
        if total <= COLLAPSE_ABOVE_POINTS:
            return _concatenate(
                [
                    kernels.sweep_points(cloud, sweep, SWEEP_SPACING)
                    for cloud, sweep in parts
                ]
            )
        lo = np.full(3, np.iinfo(np.int64).max, np.int64)
        hi = np.full(3, np.iinfo(np.int64).min, np.int64)
        for cloud, sweep in parts:
            kernels.swept_bounds(cloud, sweep, s, lo, hi)
        dims = hi - lo + 1
        size = int(np.prod(dims))
        if size > MAX_COLLAPSE_CELLS:
            raise ValueError(
                f"ReachabilityGridSystem: a collapse grid of {dims.tolist()} "
                f"cells of {s!r} m is too large"
            )
        capacity = min(2 * total, size)
        collapse = CartesianCollapse(
            s,
            lo,
            dims,
            np.full(size, -1, np.int32),
            np.empty(capacity, np.int64),
            np.empty(capacity),
            np.empty(capacity),
        )
        m = 0
        for cloud, sweep in parts:
            m = kernels.sweep_into_grid(
                cloud, sweep, SWEEP_SPACING, collapse, m
            )
        return kernels.collapsed_cloud(collapse, m)

    def _arc_marking_roots(self, X_W, q):
        """The fixed sweep roots (welded to the world) whose gathers are
        marked straight into the world grid, or None when the last sweeps
        do not all turn about W's vertical (then they are collapsed). A
        root with its own joint (a mobile base's yaw) must turn about the
        vertical itself."""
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

    def _final_balls_and_arcs(self, parts):
        """Splits the last parts (placed in W) into balls (the unmoved
        parts, a Cloud each) and Arcs (the revolute parts, about the
        vertical), or returns None when the arcs' estimated column visits
        exceed ``WORLD_ARC_BUDGET``."""
        balls, arcs = [], []
        visits = 0.0
        s = self.config.resolution
        for cloud, sweep in parts:
            if not len(cloud.p):
                continue
            if sweep.kind == kernels.WELD:
                balls.append(_placed(cloud, sweep))
                continue
            R, x = sweep.R_PC, sweep.p_PC
            o_W = R @ sweep.origin_C + x
            if (R @ sweep.axis_C)[2] > 0:
                e_lo, e_hi = sweep.d_lo, sweep.d_hi
            else:
                e_lo, e_hi = -sweep.d_hi, -sweep.d_lo
            rho, phi, z, part_visits = arc_kernels.arc_members(
                cloud, sweep, o_W, s, WORLD_ARC_BUDGET - visits
            )
            visits += part_visits
            if visits > WORLD_ARC_BUDGET:
                return None
            arcs.append(
                Arcs(
                    rho, phi, z, cloud.t, cloud.r, o_W, e_lo, e_hi, sweep.speed
                )
            )
        return balls, arcs

    def _sizings(self, cell_budget):
        """(per-link PolarSizing, world-collapse PolarSizing) of a cell
        budget."""
        return (
            PolarSizing(
                POLAR_MIN_RESOLUTION,
                POLAR_MAX_RESOLUTION,
                cell_budget,
                POLAR_VISIT_CAP,
            ),
            PolarSizing(
                POLAR_MIN_RESOLUTION,
                WORLD_COLLAPSE_RESOLUTION,
                cell_budget,
                POLAR_VISIT_CAP,
            ),
        )

    def _last_sweeps(self, X_W, q, cell_budget, work):
        """The chain swept from the leaves up to the sweep roots: (balls,
        arcs) for the world grid, in W; the estimated work is added to
        work[0]."""
        sizing, world_sizing = self._sizings(cell_budget)
        clouds = [None] * len(self.links)

        def part(child, R_PC, p_PC):
            """The child's cloud and its joint sweep, placed in P."""
            cloud, clouds[child] = clouds[child], None
            return cloud, self._joint_sweep(self.links[child], q, R_PC, p_PC)

        arc_roots = self._arc_marking_roots(X_W, q)
        fixed_parts = []
        for i in self.post_order:
            if i in self.chain_links:
                continue
            link = self.links[i]
            parts = [(link.balls_C, _UNMOVED)]
            for child in link.children:
                X_PC = X_W[i].inverse() @ X_W[child]
                parts.append(
                    part(child, X_PC.rotation().matrix(), X_PC.translation())
                )
            if arc_roots is not None and i in arc_roots:
                # A fixed root: its children's sweeps are the last ones and
                # go straight into the world grid.
                R_WP = X_W[i].rotation().matrix()
                p_WP = X_W[i].translation()
                fixed_parts += [
                    (
                        cloud,
                        sweep._replace(
                            R_PC=R_WP @ sweep.R_PC,
                            p_PC=R_WP @ sweep.p_PC + p_WP,
                        ),
                    )
                    for cloud, sweep in parts
                ]
                continue
            clouds[i] = self._gather(parts, sizing, work)
        moving_parts = [
            part(i, X_W[i].rotation().matrix(), X_W[i].translation())
            for i in self.sweep_roots
            if arc_roots is None or i not in arc_roots
        ]
        balls, arcs = [], []
        if arc_roots is not None:
            final = self._final_balls_and_arcs(fixed_parts + moving_parts)
            if final is not None:
                balls, arcs = final
        if not balls and not arcs:
            if fixed_parts:
                # As the fixed root's own gather, here in W.
                balls.append(self._gather(fixed_parts, sizing, work))
            if moving_parts:
                balls.append(self._gather(moving_parts, world_sizing, work))
        if work is None:
            return balls, arcs
        s = self.config.resolution
        for arc in arcs:
            work[0] += ARC_COLUMN_WORK * float(
                np.sum(
                    (arc.rho * (arc.e_hi - arc.e_lo) + 2 * arc.r + s)
                    * (2 * arc.r + s)
                )
                / (s * s)
            )
        for ball in balls:
            work[0] += BALL_COLUMN_WORK * float(
                np.sum((2 * ball.r / s + 1) ** 2)
            )
        return balls, arcs

    def _calibrated_cell_budget(self):
        """The largest of CELL_BUDGETS whose median estimated work fits
        WORK_BUDGET over CALIBRATION_STATES random states within the joint
        limits (fixed seed: the same robot always gets the same budget)."""
        plant = self.plant
        context = plant.CreateDefaultContext()
        rng = np.random.default_rng(0)
        lower = np.maximum(plant.GetPositionLowerLimits(), -math.pi)
        upper = np.minimum(plant.GetPositionUpperLimits(), math.pi)
        states = []
        for _ in range(CALIBRATION_STATES):
            q = lower + rng.random(len(lower)) * (upper - lower)
            plant.SetPositions(context, q)
            X_W = [
                plant.EvalBodyPoseInWorld(
                    context, plant.get_body(link.body_index)
                )
                for link in self.links
            ]
            states.append((X_W, q))

        def fits(cell_budget):
            works = []
            for X_W, q in states:
                work = [0.0]
                self._grid(X_W, q, cell_budget, 0.0, work)
                works.append(work[0])
            return np.median(works) <= WORK_BUDGET

        lo, hi = 0, len(CELL_BUDGETS) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if fits(CELL_BUDGETS[mid]):
                lo = mid
            else:
                hi = mid - 1
        return CELL_BUDGETS[lo]

    def compute(self, plant_context, time=0.0):
        """The ReachabilityGrid for the plant positions in
        ``plant_context``; ``time`` [s] is stamped on it."""
        plant = self.plant
        q = plant.GetPositions(plant_context)
        X_W = [
            plant.EvalBodyPoseInWorld(
                plant_context, plant.get_body(link.body_index)
            )
            for link in self.links
        ]
        return self._grid(X_W, q, self.cell_budget, time, None)

    def _grid(self, X_W, q, cell_budget, time, work):
        """The ReachabilityGrid for link poses X_W and positions q, with
        polar cells by ``cell_budget``; the estimated work is added to
        work[0] (work None: not estimated)."""
        config = self.config
        balls, arcs = self._last_sweeps(X_W, q, cell_budget, work)

        # Boolean mode reports 0 s; every radius grows by the margin.
        zero_times = config.boolean_mode
        widen = config.margin + _RADIUS_ROUNDING
        balls = [
            Cloud(b.p, np.zeros(len(b.t)) if zero_times else b.t, b.r + widen)
            for b in balls
            if len(b.p)
        ]
        arcs = [
            a._replace(
                t=np.zeros(len(a.t)) if zero_times else a.t, r=a.r + widen
            )
            for a in arcs
            if len(a.t)
        ]
        s = config.resolution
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
        for ball in balls:
            b_lo, b_hi = kernels.grid_index_bounds(ball.p, ball.r, s)
            lo, hi = np.minimum(lo, b_lo), np.maximum(hi, b_hi)
        ends = [arc_kernels.arc_ends(arc) for arc in arcs]
        for arc, arc_ends in zip(arcs, ends):
            arc_kernels.arc_index_bounds(arc, arc_ends, s, lo, hi)
        translations = []
        for i, axis, sign in self.grid_translations:
            link = self.links[i]
            d_lo, d_hi = self.displacement_range(link, q[link.q_index])
            D_lo, D_hi = sorted((sign * d_lo, sign * d_hi))
            translations.append(
                GridTranslation(axis, float(D_lo), float(D_hi), link.speed)
            )
            lo[axis] += int(np.floor(D_lo / s)) - 1
            hi[axis] += int(np.ceil(D_hi / s)) + 1
        lo, hi = lo - 1, hi + 1  # an unreachable border layer
        grid = np.full(tuple(hi - lo + 1), np.inf)
        diff = np.zeros(
            (len(self.time_levels), *grid.shape[:2], grid.shape[2] + 1),
            np.int32,
        )
        for ball in balls:
            level_of = kernels.time_level_indices(
                ball.t, self.time_quantum, len(self.time_levels)
            )
            kernels.accumulate_balls(diff, lo, s, ball, level_of)
        for arc, arc_ends in zip(arcs, ends):
            arc_kernels.accumulate_arcs(
                diff, lo, s, arc, arc_ends, self.time_levels
            )
        kernels.resolve_levels(grid, diff, self.time_levels)
        # Counted at the min-time levels in boolean mode too: a robot gets
        # one cell budget in both modes, so boolean mode marks exactly the
        # min-time grid's cells.
        if work is not None:
            work[0] += (
                GRID_CELL_WORK * grid.size * (self.config.time_levels + 1)
            )
        for translation in translations:
            if translation.D_hi > translation.D_lo:
                grid = kernels.dilate_along_axis(
                    grid, translation, s, self.time_quantum
                )
                if work is not None:
                    shifts = (translation.D_hi - translation.D_lo) / s + 3
                    work[0] += GRID_CELL_WORK * grid.size * shifts
        return ReachabilityGrid(
            resolution=s,
            time_horizon=config.time_horizon,
            lower_index=lo,
            min_time=grid,
            boolean_mode=config.boolean_mode,
            covering_radius=max(float(c.r.max()) for c in (*balls, *arcs)),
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
    instance (e.g. the arm and a separately modelled base). Positions
    outside the joint limits are allowed to stay where they are;
    non-finite positions give a grid with ``positions_valid`` false and no
    cells (a flagged fault: the close range is unknown, never empty to a
    consumer that checks the flag, as ObstacleOctreeFuser does).

    ``sweep_model`` is the :class:`RobotSweepModel` the output is computed
    with (``sweep_model.compute(plant_context)`` gives the same grid without
    the system and its cache, e.g. to time it).
    """

    def __init__(self, plant, scene_graph, robot_model_instances, config=None):
        super().__init__()
        self._config = validate_config(
            config if config is not None else ReachabilityGridConfig()
        )
        self._plant = plant
        self._model = RobotSweepModel(
            plant, scene_graph, robot_model_instances, self._config
        )
        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        ticket = self.input_port_ticket(self._positions_port.get_index())
        self._plant_context_entry = self.DeclareCacheEntry(
            description="plant context posed at the input positions",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    plant.CreateDefaultContext()
                ),
                calc=self._CalcPlantContext,
            ),
            prerequisites_of_calc={ticket},
        )
        self._grid_port = self.DeclareAbstractOutputPort(
            "reachability_grid",
            lambda: AbstractValue.Make(
                ReachabilityGrid.empty(
                    self._config.resolution, self._config.time_horizon
                )
            ),
            self.CalcReachabilityGrid,
            prerequisites_of_calc={ticket},
        )

    @property
    def sweep_model(self):
        return self._model

    def _CalcPlantContext(self, context, abstract_value):
        plant_context = abstract_value.get_mutable_value()
        q = self._positions_port.Eval(context)
        if np.all(np.isfinite(q)):  # else CalcReachabilityGrid flags it
            self._plant.SetPositions(plant_context, q)

    def CalcReachabilityGrid(self, context, output):
        if not np.all(np.isfinite(self._positions_port.Eval(context))):
            output.set_value(
                dataclasses.replace(
                    ReachabilityGrid.empty(
                        self._config.resolution, self._config.time_horizon
                    ),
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
            AbstractValue.Make(ReachabilityGrid.empty()),
        )
        self.DeclareVectorOutputPort(
            "summary",
            4,
            self.CalcSummary,
            prerequisites_of_calc={
                self.input_port_ticket(self._grid_port.get_index())
            },
        )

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
