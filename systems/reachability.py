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

Boolean mode (seed: "the computational load can be further reduced") keeps
no times: a reachable cell reports 0 s, a valid lower bound.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, WeldJoint
from pydrake.systems.framework import LeafSystem, ValueProducer
from scipy.spatial import cKDTree

from systems import reachability_kernels as kernels
from systems.config import ConfigError, require, require_non_negative, \
    require_positive
from systems.surface_sampling import sample_shape_surface


@dataclasses.dataclass
class ReachabilityGridConfig:
    """Configuration of :class:`ReachabilityGridSystem` (all SI).

    Attributes:
      time_horizon: T [s]; seed: 0.5 s.
      resolution: edge of the world grid's cubic cells [m]; seed: 0.09 m.
      boolean_mode: keep only reachable / not reachable (reachable cells
        report 0 s) instead of minimum times.
      surface_sample_spacing: spacing of the link surface samples [m].
      internal_resolution: cell edge [m] of the per-link collapse grids.
      sweep_spacing: largest arc [m] between two sweep samples of a point.
      collapse_above_points: a link's accumulated cloud is collapsed into
        its collapse grid when it holds more points than this.
      margin: extra distance [m] added around every reachable point.
      velocity_limits: per-joint speed limit override, joint name ->
        [rad/s] (revolute) or [m/s] (prismatic); the plant's velocity limits
        are used otherwise and must be finite.
    """
    time_horizon: float = 0.5
    resolution: float = 0.09
    boolean_mode: bool = False
    surface_sample_spacing: float = 0.04
    internal_resolution: float = 0.03
    sweep_spacing: float = 0.03
    collapse_above_points: int = 4000
    margin: float = 0.0
    velocity_limits: dict[str, float] = dataclasses.field(
        default_factory=dict)

    def validate(self):
        require_positive(self, "time_horizon", "resolution",
                         "surface_sample_spacing", "internal_resolution",
                         "sweep_spacing")
        require_non_negative(self, "margin")
        require(isinstance(self.collapse_above_points, int)
                and not isinstance(self.collapse_above_points, bool)
                and self.collapse_above_points >= 1, self,
                "collapse_above_points", "must be an integer >= 1")
        for name, speed in self.velocity_limits.items():
            require(isinstance(speed, (int, float)) and math.isfinite(speed)
                    and speed > 0, self, "velocity_limits",
                    f"joint {name!r}: speed must be a finite number > 0")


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
    """
    resolution: float
    time_horizon: float
    lower_index: np.ndarray
    min_time: np.ndarray
    boolean_mode: bool = False
    covering_radius: float = 0.0
    time: float = 0.0

    @property
    def bounds(self):
        """(lower, upper) corners [m] in W of the stored block of cells.
        Points outside are outside the close range."""
        lower = self.lower_index * self.resolution
        upper = (self.lower_index + np.array(self.min_time.shape)) \
            * self.resolution
        return lower.astype(float), upper.astype(float)

    def cell_index(self, p_W):
        """(N, 3) int64 world cell indices of points p_W (N, 3) [m]."""
        return np.floor(np.asarray(p_W, float) / self.resolution).astype(
            np.int64)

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
        return self.num_reachable_cells() * self.resolution ** 3


@dataclasses.dataclass
class _Link:
    """One robot body and the joint to its parent, for the sweep."""
    body_index: object
    name: str
    parent_index: int          # position in the links list; -1: root
    parent_body_index: object  # the joint's parent body (may be outside)
    joint_name: str
    joint_kind: str            # "revolute", "prismatic", "weld"
    q_index: int               # index into the plant's positions, or -1
    axis_C: np.ndarray         # unit joint axis in the child body frame C
    origin_C: np.ndarray       # a point of the axis in C [m]
    lower: float
    upper: float
    speed: float
    p_CQ: np.ndarray           # own surface samples in C
    r_Q: np.ndarray            # their covering radii [m]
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
            raise ValueError("ReachabilityGridSystem: robot_model_instances "
                             f"{list(robot_model_instances)} hold no bodies")
        body_set = set(body_indices)
        joint_of_child = {}
        for joint_index in plant.GetJointIndices():
            joint = plant.get_joint(joint_index)
            joint_of_child[joint.child_body().index()] = joint
        world = plant.world_body().index()
        self.links = []
        position_of = {}
        # Bodies in topological order (parents before children).
        ordered = sorted(body_indices, key=lambda b: self._depth(
            plant, joint_of_child, b, world))
        for body_index in ordered:
            body = plant.get_body(body_index)
            joint = joint_of_child.get(body_index)
            if joint is None:
                raise ValueError(
                    f"ReachabilityGridSystem: body {body.name()!r} has no "
                    "joint to a parent (a free body); give it a joint")
            link = self._make_link(plant, inspector, body, joint, config)
            parent_body = joint.parent_body().index()
            if parent_body in body_set:
                link.parent_index = position_of[parent_body]
                self.links[link.parent_index].children.append(len(self.links))
            position_of[body_index] = len(self.links)
            self.links.append(link)
        # Leaves first: reverse topological order.
        self.post_order = list(range(len(self.links)))[::-1]
        self.roots = [i for i, link in enumerate(self.links)
                      if link.parent_index < 0]
        self.max_own_radius = max(
            (float(link.r_Q.max()) for link in self.links if len(link.r_Q)),
            default=0.0)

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
            kind = "revolute" if isinstance(joint, RevoluteJoint) \
                else "prismatic"
            axis_M = (joint.revolute_axis() if kind == "revolute"
                      else joint.translation_axis())
            axis_C = X_CM.rotation().matrix() @ np.asarray(axis_M, float)
            axis_C /= np.linalg.norm(axis_C)
            lower = float(joint.position_lower_limit())
            upper = float(joint.position_upper_limit())
            speed = config.velocity_limits.get(joint.name())
            if speed is None:
                speed = max(abs(float(joint.velocity_lower_limit())),
                            abs(float(joint.velocity_upper_limit())))
            if not (math.isfinite(speed) and speed > 0):
                raise ConfigError(
                    f"ReachabilityGridConfig.velocity_limits: joint "
                    f"{joint.name()!r} has speed limit {speed!r} in the "
                    "plant; give a finite speed > 0 in velocity_limits")
            q_index = joint.position_start()
        elif isinstance(joint, WeldJoint):
            kind = "weld"
        else:
            raise ValueError(
                f"ReachabilityGridSystem: joint {joint.name()!r} is a "
                f"{joint.type_name()}; only revolute, prismatic and weld "
                "joints are supported (model a mobile base as x, y "
                "prismatic + yaw revolute)")
        points, radii = [], []
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry_id)
            p_GQ, _ = sample_shape_surface(shape,
                                           config.surface_sample_spacing)
            X_CG = inspector.GetPoseInFrame(geometry_id)
            points.append(p_GQ @ X_CG.rotation().matrix().T
                          + X_CG.translation())
            radii.append(np.full(len(p_GQ), surface_covering_radius(
                shape, config.surface_sample_spacing)))
        p_CQ = np.vstack(points) if points else np.zeros((0, 3))
        r_Q = np.concatenate(radii) if radii else np.zeros(0)
        return _Link(body_index=body.index(), name=body.name(),
                     parent_index=-1,
                     parent_body_index=joint.parent_body().index(),
                     joint_name=joint.name(), joint_kind=kind,
                     q_index=q_index, axis_C=axis_C, origin_C=origin_C,
                     lower=lower, upper=upper, speed=float(speed),
                     p_CQ=p_CQ, r_Q=r_Q)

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

    def check_positions(self, q):
        """Raises ValueError naming the first robot joint whose position in
        the plant position vector ``q`` is not finite."""
        if np.all(np.isfinite(q)):
            return
        for link in self.links:
            if link.q_index >= 0 and not math.isfinite(q[link.q_index]):
                raise ValueError(
                    f"ReachabilityGridSystem: joint {link.joint_name!r} "
                    f"position is {q[link.q_index]!r}")
        raise ValueError("ReachabilityGridSystem: positions hold "
                         f"non-finite values {q!r}")

    def compute(self, plant_context, time=0.0):
        """The ReachabilityGrid for the plant positions in
        ``plant_context``."""
        plant = self.plant
        config = self.config
        q = plant.GetPositions(plant_context)
        X_W = [plant.EvalBodyPoseInWorld(plant_context,
                                         plant.get_body(link.body_index))
               for link in self.links]
        clouds = [None] * len(self.links)
        final_p, final_t, final_r = [], [], []
        for i in self.post_order:
            link = self.links[i]
            parts_p, parts_t, parts_r = [link.p_CQ], \
                [np.zeros(len(link.p_CQ))], [link.r_Q]
            for child in link.children:
                p, t, r = clouds[child]
                clouds[child] = None
                X_CK = X_W[i].inverse() @ X_W[child]
                parts_p.append(kernels.transform(
                    p, X_CK.rotation().matrix(), X_CK.translation()))
                parts_t.append(t)
                parts_r.append(r)
            p = np.vstack(parts_p)
            t = np.concatenate(parts_t)
            r = np.concatenate(parts_r)
            if len(p) > config.collapse_above_points:
                p, t, r = kernels.collapse(p, t, r,
                                           config.internal_resolution)
            if len(p) and link.joint_kind != "weld":
                d_lo, d_hi = self.displacement_range(link, q[link.q_index])
                if d_hi > d_lo:
                    if link.joint_kind == "revolute":
                        p, t, r = kernels.sweep_revolute(
                            p, t, r, link.origin_C, link.axis_C, d_lo, d_hi,
                            link.speed, config.sweep_spacing)
                    else:
                        p, t, r = kernels.sweep_prismatic(
                            p, t, r, link.axis_C, d_lo, d_hi, link.speed,
                            config.sweep_spacing)
            if link.parent_index >= 0:
                clouds[i] = (p, t, r)
            else:
                final_p.append(kernels.transform(
                    p, X_W[i].rotation().matrix(), X_W[i].translation()))
                final_t.append(t)
                final_r.append(r)
        p = np.vstack(final_p)
        t = np.concatenate(final_t)
        r = np.concatenate(final_r) + config.margin + 1e-9
        if config.boolean_mode:
            t = np.zeros_like(t)
        t = np.minimum(t, config.time_horizon)
        s = config.resolution
        if len(p) == 0:
            return ReachabilityGrid(
                resolution=s, time_horizon=config.time_horizon,
                lower_index=np.zeros(3, np.int64),
                min_time=np.full((0, 0, 0), np.inf),
                boolean_mode=config.boolean_mode, time=time)
        lo, hi = kernels.grid_index_bounds(p, r, s)
        grid = np.full(tuple(hi - lo + 1), np.inf)
        kernels.mark_balls(grid, lo, p, t, r, s)
        return ReachabilityGrid(
            resolution=s, time_horizon=config.time_horizon, lower_index=lo,
            min_time=grid, boolean_mode=config.boolean_mode,
            covering_radius=float(r.max()), time=time)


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
    world) is a root: it is swept about its own joint and posed by the plant.
    Positions outside the joint limits are allowed to stay where they are;
    NaN positions raise naming the joint.
    """

    def __init__(self, plant, scene_graph, robot_model_instances,
                 config=None):
        super().__init__()
        self._config = config if config is not None \
            else ReachabilityGridConfig()
        self._config.validate()
        self._plant = plant
        self._model = RobotSweepModel(plant, scene_graph,
                                      robot_model_instances, self._config)
        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions())
        self._plant_context_entry = self.DeclareCacheEntry(
            description="plant context posed at the input positions",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    plant.CreateDefaultContext()),
                calc=self._CalcPlantContext),
            prerequisites_of_calc={self.input_port_ticket(
                self._positions_port.get_index())})
        self._grid_port = self.DeclareAbstractOutputPort(
            "reachability_grid",
            lambda: AbstractValue.Make(ReachabilityGrid(
                resolution=self._config.resolution,
                time_horizon=self._config.time_horizon,
                lower_index=np.zeros(3, np.int64),
                min_time=np.full((0, 0, 0), np.inf))),
            self.CalcReachabilityGrid,
            prerequisites_of_calc={self.input_port_ticket(
                self._positions_port.get_index())})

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
        self._model.check_positions(q)
        self._plant.SetPositions(plant_context, q)

    def CalcReachabilityGrid(self, context, output):
        plant_context = self._plant_context_entry.Eval(context)
        output.set_value(self._model.compute(plant_context,
                                             time=context.get_time()))
