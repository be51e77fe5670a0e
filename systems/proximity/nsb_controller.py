"""Null-space-based (NSB) flexible planner: follow the end-effector path and
keep the protective buffer empty (seed §5.2).

  q_g-dot = J_g^#(q) (x_d-dot + gamma_g (x_d - k(q)))                  (5.4)
  q_o-dot = J_o^+(q) (sigma_d-dot + gamma_o (sigma_d - sigma(q)))      (5.5)
  q-dot = (1 - lam) q_g-dot + lam (q_o-dot + (I - J_o^+ J_o) q_g-dot)   (5.8)
  d = min_k d_k                                                         (5.9)

J_g^# = W J_g^T (J_g W J_g^T + mu^2 I)^-1 is the weighted pseudo-inverse of
the seed's footnote (W diagonal, larger entries = joints that should move
more; the arm is favoured over the base by default), with an optional small
damping mu for singular configurations (mu = 0 is the seed's formula).
J_o^+ = J_o^T / (J_o J_o^T) is the Moore-Penrose pseudo-inverse of the row
J_o (0 when J_o = 0, i.e. no spring touched). sigma_d = 0 and
sigma_d-dot = 0 as in the seed. lam(d) is the switch (5.10), the sigmoid
(5.11) or the piecewise-linear ramp (5.12).

The task k(q) is the position in W of a point Q fixed on a frame E of the
plant (e.g. the gripper's grasp point); the controlled joints are named in
the config, so the system works on any plant with revolute / prismatic
joints. The command is scaled down uniformly (direction kept) when it would
exceed the joints' velocity limits; a ``saturated`` flag reports it.
"""

import dataclasses
import math
from dataclasses import field

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import (
    ConfigError,
    choice,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.kinematics import TreeKinematics
from closerange.systems.proximity.protective_buffer import all_finite


@dataclasses.dataclass
class NsbControllerConfig:
    """Gains and structure of :class:`NsbController`.

    Attributes:
      joints: names of the controlled joints, in command order (the youBot:
        base_x, base_y, base_yaw, arm_joint_1..5).
      model_instance: model instance of the joints and of ``task_frame``
        (empty: names are unique in the plant).
      task_frame: frame E carrying the task point.
      p_EQ: task point Q in E [m].
      joint_weights: diagonal of W per joint (empty: all 1).
      gamma_g: CLIK gain of the path task [1/s].
      gamma_o: CLIK gain of the buffer task [1/s].
      lambda_type: "switch" (5.10), "sigmoid" (5.11) or "ramp" (5.12).
      activation_distance: f [m].
      sigmoid_slope: K [1/m] of (5.11).
      ramp_width: Delta [m] of (5.12).
      avoidance_enabled: False = "planner disabled" (lam = 0: pure path
        following, the seed's second case study).
      damping: mu of the weighted pseudo-inverse [m].
      velocity_limit_scale: fraction of the plant's velocity limits the
        command may use (<= 1).
      sensor_max_ranges: per-sensor maximum range [m] (empty: not used). A
        sensor reading at least ``no_obstacle_fraction`` of its maximum
        range sees nothing, and is left out of d = min_k d_k (5.9): with
        mixed sensor types (80 cm and 30 cm) an idle short-range sensor
        would otherwise always be "the closest". If every sensor is idle,
        d is the largest maximum range.
      no_obstacle_fraction: see sensor_max_ranges.
      joint_limit_margin: a joint within this distance [rad or m] of a
        position limit, commanded further towards it, is frozen: its weight
        in W and its entry of J_o are zeroed and the command recomputed,
        so the other joints take over its share (fail-safe: the kinematic
        robot never leaves its joint ranges).
    """

    joints: list[str] = field(default_factory=list)
    model_instance: str = ""
    task_frame: str = ""
    p_EQ: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    joint_weights: list[float] = field(default_factory=list)
    gamma_g: float = 2.0
    gamma_o: float = 2.0
    lambda_type: str = choice("sigmoid", "switch", "ramp")
    activation_distance: float = 0.25
    sigmoid_slope: float = 40.0
    ramp_width: float = 0.1
    avoidance_enabled: bool = True
    damping: float = 1e-3
    velocity_limit_scale: float = 1.0
    sensor_max_ranges: list[float] = field(default_factory=list)
    no_obstacle_fraction: float = 0.95
    joint_limit_margin: float = 0.02

    def validate(self):
        require(
            len(self.joints) > 0,
            self,
            "joints",
            "must name the controlled joints",
        )
        require(
            bool(self.task_frame),
            self,
            "task_frame",
            "must name the task frame",
        )
        require(
            len(self.p_EQ) == 3 and all(map(math.isfinite, self.p_EQ)),
            self,
            "p_EQ",
            "must be 3 finite numbers [m]",
        )
        require(
            not self.joint_weights
            or (
                len(self.joint_weights) == len(self.joints)
                and all(math.isfinite(w) and w > 0 for w in self.joint_weights)
            ),
            self,
            "joint_weights",
            "must be empty or one finite weight > 0 per joint",
        )
        require_positive(
            self,
            "gamma_g",
            "activation_distance",
            "sigmoid_slope",
            "ramp_width",
        )
        require_non_negative(self, "gamma_o", "damping", "joint_limit_margin")
        require(
            0 < self.velocity_limit_scale <= 1,
            self,
            "velocity_limit_scale",
            "must be in (0, 1]",
        )
        require(
            all(math.isfinite(r) and r > 0 for r in self.sensor_max_ranges),
            self,
            "sensor_max_ranges",
            "must be finite numbers > 0 [m]",
        )
        require(
            0 < self.no_obstacle_fraction <= 1,
            self,
            "no_obstacle_fraction",
            "must be in (0, 1]",
        )


def weighting(d, config):
    """lam(d) (5.10)-(5.12) for a distance d [m] (scalar math: this runs
    every step)."""
    f = config.activation_distance
    if config.lambda_type == "switch":
        return 1.0 if d <= f else 0.0
    if config.lambda_type == "sigmoid":
        return math.atan(-config.sigmoid_slope * (d - f)) / math.pi + 0.5
    delta = config.ramp_width
    if d <= f - delta / 2:
        return 1.0
    if d >= f + delta / 2:
        return 0.0
    return 0.5 - (d - f) / delta


def closest_obstacle_distance(
    distance, idle_threshold=None, idle_distance=None
):
    """d (5.9): min_k d_k over the sensors that see something (d_k below
    ``idle_threshold``, if given); ``idle_distance`` when none does."""
    distance = np.asarray(distance)
    if idle_threshold is None:
        return float(distance.min())
    seeing = distance < idle_threshold
    if not np.any(seeing):
        return float(idle_distance)
    return float(distance[seeing].min())


@njit(cache=True)
def nsb_command(
    J_g,
    error,
    xdot_d,
    w,
    J_o,
    sigma,
    lam,
    gamma_g,
    gamma_o,
    damping,
    q,
    lower,
    upper,
    velocity_limits,
):
    """(5.4), (5.5), (5.8) with joint-limit freezing and velocity scaling
    (the controller's hot path; ``tests/reference/nsb_reference.py`` writes
    the seed's formulas out in numpy, the reference it is tested against).

    Returns (qdot, saturated (0/1), number of frozen joints)."""
    n = J_g.shape[1]
    r = J_g.shape[0]
    weights = w.copy()
    J_o_free = J_o.copy()
    frozen = np.zeros(n, dtype=np.bool_)
    target = xdot_d + gamma_g * error
    qdot = np.zeros(n)
    for _ in range(n):
        JW = J_g * weights
        A = JW @ J_g.T + damping * damping * np.eye(r)
        qdot_g = JW.T @ np.linalg.solve(A, target)
        norm2 = 0.0
        for i in range(n):
            norm2 += J_o_free[i] * J_o_free[i]
        if lam == 0.0 or norm2 == 0.0:
            qdot = qdot_g
        else:
            along = 0.0
            for i in range(n):
                along += J_o_free[i] * qdot_g[i]
            qdot = np.empty(n)
            for i in range(n):
                pinv = J_o_free[i] / norm2
                qdot[i] = (1.0 - lam) * qdot_g[i] + lam * (
                    pinv * (-gamma_o * sigma) + qdot_g[i] - pinv * along
                )
        pushing = False
        for i in range(n):
            if frozen[i]:
                qdot[i] = 0.0
            elif (q[i] <= lower[i] and qdot[i] < 0.0) or (
                q[i] >= upper[i] and qdot[i] > 0.0
            ):
                frozen[i] = True
                weights[i] = 0.0
                J_o_free[i] = 0.0
                pushing = True
        if not pushing:
            break
    for i in range(n):
        if frozen[i]:
            qdot[i] = 0.0
    ratio = 0.0
    for i in range(n):
        ratio = max(ratio, abs(qdot[i]) / velocity_limits[i])
    saturated = 0.0
    if ratio > 1.0:
        saturated = 1.0
        qdot = qdot / ratio
    return qdot, saturated, float(frozen.sum())


class NsbController(LeafSystem):
    """Joint velocity command of the NSB flexible planner (seed §5.2).

    .. pydrake_system::

        name: NsbController
        input_ports:
        - positions
        - x_d
        - xdot_d
        - sigma
        - J_o
        - distance
        - upstream_fault (optional)
        output_ports:
        - qdot
        - lambda
        - d_min
        - sigma
        - x
        - ee_error
        - saturated
        - joints_at_limit
        - fault

    Ports (n = len(config.joints), N sensors, plant velocities n_v):
      positions: the plant's full q [m, rad].
      x_d, xdot_d: (3,) desired task point position [m] / velocity [m/s] in W.
      sigma: (1,) buffer energy [m^2] (ProtectiveBuffer.sigma).
      J_o: (n_v,) d sigma / d q over the plant's full v (ProtectiveBuffer.J_o);
        the controlled joints' entries are used.
      distance: (N,) sensor distances d_k [m]; d = min_k d_k (5.9).
      upstream_fault: optional, (1,) the buffer's (or the sensors') fault
        flag; nonzero (or NaN) stops the robot like a non-finite input.
      qdot: (n,) commanded joint velocities [m/s, rad/s], config order.
      lambda: (1,) lam(d) used (0 when avoidance is disabled).
      d_min: (1,) d [m].
      sigma: (1,) sigma [m^2] (pass-through, for logging next to lambda).
      x: (3,) task point position k(q) [m] in W.
      ee_error: (3,) x_d - k(q) [m] in W.
      saturated: (1,) 1.0 when the command was scaled to velocity limits.
      joints_at_limit: (1,) number of joints frozen at a position limit.

      fault: (1,) 1.0 when an input holds NaN or inf or
        ``upstream_fault`` is raised. The command is then
        a stop: qdot = 0, with lambda = 1, d_min = 0 (an obstacle at the
        sensor), saturated = joints_at_limit = 0, sigma passed through and
        x, ee_error from q when q is finite (NaN when it is not). The
        command resumes as soon as every input is finite again.

    Kinematics: k(q) and J_g come from
    :class:`closerange.systems.common.kinematics.TreeKinematics` (one numba
    kernel from q, checked against Drake at construction) when the task
    frame's chain has joints the kernel models; for other chains the
    generic fallback is Drake's CalcPointsPositions and
    CalcJacobianTranslationalVelocity on a per-context plant context.
    """

    def __init__(self, plant, config, num_sensors):
        super().__init__()
        self._plant = plant
        self._config = validate_config(config)
        instance = None
        if config.model_instance:
            if not plant.HasModelInstanceNamed(config.model_instance):
                raise ConfigError(
                    f"NsbControllerConfig.model_instance = "
                    f"{config.model_instance!r}: no such model instance"
                )
            instance = plant.GetModelInstanceByName(config.model_instance)
        where = (
            f"in model instance {config.model_instance!r}"
            if instance is not None
            else "in the plant"
        )
        self._velocity_indices = []
        self._position_indices = []
        lower, upper = [], []
        limits = []
        for name in config.joints:
            try:
                joint = (
                    plant.GetJointByName(name, instance)
                    if instance is not None
                    else plant.GetJointByName(name)
                )
            except RuntimeError as e:
                raise ConfigError(
                    f"NsbControllerConfig.joints: no joint {name!r} {where}"
                ) from e
            if joint.num_velocities() != 1 or joint.num_positions() != 1:
                raise ConfigError(
                    f"NsbControllerConfig.joints: {name!r} has "
                    f"{joint.num_positions()} positions / "
                    f"{joint.num_velocities()} velocities; need 1-DoF joints"
                )
            self._velocity_indices.append(joint.velocity_start())
            self._position_indices.append(joint.position_start())
            lower.append(joint.position_lower_limits()[0])
            upper.append(joint.position_upper_limits()[0])
            limits.append(
                min(
                    -joint.velocity_lower_limits()[0],
                    joint.velocity_upper_limits()[0],
                )
            )
        if plant.num_positions() != plant.num_velocities():
            raise ConfigError("NsbController: the plant needs q-dot = v")
        self._velocity_indices = np.array(self._velocity_indices)
        self._position_indices = np.array(self._position_indices)
        self._lower = np.array(lower) + config.joint_limit_margin
        self._upper = np.array(upper) - config.joint_limit_margin
        self._velocity_limits = config.velocity_limit_scale * np.array(limits)
        try:
            self._task_frame = (
                plant.GetFrameByName(config.task_frame, instance)
                if instance is not None
                else plant.GetFrameByName(config.task_frame)
            )
        except RuntimeError as e:
            raise ConfigError(
                f"NsbControllerConfig.task_frame = {config.task_frame!r}: no "
                f"such frame {where}"
            ) from e
        self._p_EQ = np.array(config.p_EQ, dtype=float)
        self._kinematics = TreeKinematics.create(
            plant, [self._task_frame], [self._p_EQ]
        )
        n = len(config.joints)
        self._n = n
        self._weights = (
            np.array(config.joint_weights, dtype=float)
            if config.joint_weights
            else np.ones(n)
        )

        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        self._x_d_port = self.DeclareVectorInputPort("x_d", 3)
        self._xdot_d_port = self.DeclareVectorInputPort("xdot_d", 3)
        self._sigma_port = self.DeclareVectorInputPort("sigma", 1)
        self._J_o_port = self.DeclareVectorInputPort(
            "J_o", plant.num_velocities()
        )
        self._distance_port = self.DeclareVectorInputPort(
            "distance", num_sensors
        )
        self._upstream_fault_port = self.DeclareVectorInputPort(
            "upstream_fault", 1
        )
        if config.sensor_max_ranges:
            require(
                len(config.sensor_max_ranges) == num_sensors,
                config,
                "sensor_max_ranges",
                f"must have one entry per sensor ({num_sensors})",
            )
            self._idle_threshold = config.no_obstacle_fraction * np.array(
                config.sensor_max_ranges
            )
            self._idle_distance = max(config.sensor_max_ranges)
        else:
            self._idle_threshold = None
            self._idle_distance = None
        self._plant_context_cache = self.DeclareCacheEntry(
            "plant_context",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    plant.CreateDefaultContext()
                ),
                calc=self._calc_plant_context,
            ),
            prerequisites_of_calc={self._positions_port.ticket()},
        )
        self._command_cache = self.DeclareCacheEntry(
            "command",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(dict()),
                calc=self._calc_command,
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        deps = {self._command_cache.ticket()}
        self._qdot_port = self.DeclareVectorOutputPort(
            "qdot", self._n, self._output("qdot"), prerequisites_of_calc=deps
        )
        for name, size in [
            ("lambda", 1),
            ("d_min", 1),
            ("sigma", 1),
            ("x", 3),
            ("ee_error", 3),
            ("saturated", 1),
            ("joints_at_limit", 1),
            ("fault", 1),
        ]:
            self.DeclareVectorOutputPort(
                name, size, self._output(name), prerequisites_of_calc=deps
            )

    def uses_kinematics_kernel(self):
        """True when k(q) and J_g come from the numba kernel, False on
        Drake's generic fallback."""
        return self._kinematics is not None

    def controlled_velocity_indices(self):
        return self._velocity_indices.copy()

    def _output(self, name):
        def calc(context, output):
            output.SetFromVector(
                np.atleast_1d(self._command_cache.Eval(context)[name])
            )

        return calc

    def _calc_plant_context(self, context, abstract_value):
        self._plant.SetPositions(
            abstract_value.get_mutable_value(),
            self._positions_port.Eval(context),
        )

    def _calc_command(self, context, abstract_value):
        config = self._config
        x_d = self._x_d_port.Eval(context)
        xdot_d = self._xdot_d_port.Eval(context)
        sigma = float(self._sigma_port.Eval(context)[0])
        J_o_full = self._J_o_port.Eval(context)
        distance = self._distance_port.Eval(context)
        q_full = self._positions_port.Eval(context)
        q_finite = all_finite(q_full)
        if q_finite:
            x, J_g = self._task_point_and_jacobian(context, q_full)
        upstream_healthy = (
            not self._upstream_fault_port.HasValue(context)
            or self._upstream_fault_port.Eval(context)[0] == 0.0
        )
        if not (
            q_finite
            and upstream_healthy
            and all_finite(x_d)
            and all_finite(xdot_d)
            and math.isfinite(sigma)
            and all_finite(J_o_full)
            and all_finite(distance)
        ):
            # No command is safer than a wrong one: stop.
            x = x if q_finite else np.full(3, np.nan)
            abstract_value.set_value(
                dict(
                    qdot=np.zeros(self._n),
                    **{"lambda": 1.0},
                    d_min=0.0,
                    sigma=sigma,
                    x=x,
                    ee_error=x_d - x,
                    saturated=0.0,
                    joints_at_limit=0.0,
                    fault=1.0,
                )
            )
            return
        J_o = J_o_full[self._velocity_indices]
        d_min = closest_obstacle_distance(
            distance, self._idle_threshold, self._idle_distance
        )
        lam = weighting(d_min, config) if config.avoidance_enabled else 0.0
        error = x_d - x
        q = q_full[self._position_indices]
        qdot, saturated, frozen = nsb_command(
            J_g,
            error,
            xdot_d,
            self._weights,
            J_o,
            sigma,
            lam,
            config.gamma_g,
            config.gamma_o,
            config.damping,
            q,
            self._lower,
            self._upper,
            self._velocity_limits,
        )
        abstract_value.set_value(
            dict(
                qdot=qdot,
                **{"lambda": lam},
                d_min=d_min,
                sigma=sigma,
                x=x,
                ee_error=error,
                saturated=saturated,
                joints_at_limit=frozen,
                fault=0.0,
            )
        )

    def _task_point_and_jacobian(self, context, q_full):
        """k(q) (3,) in W and J_g (3, n) over the controlled joints."""
        if self._kinematics is not None:
            p_WQ, Jv_WQ = self._kinematics.points_and_jacobians(q_full)
            return p_WQ[0], Jv_WQ[0][:, self._velocity_indices]
        plant = self._plant
        plant_context = self._plant_context_cache.Eval(context)
        world = plant.world_frame()
        x = plant.CalcPointsPositions(
            plant_context, self._task_frame, self._p_EQ, world
        ).ravel()
        J_g = plant.CalcJacobianTranslationalVelocity(
            plant_context,
            JacobianWrtVariable.kV,
            self._task_frame,
            self._p_EQ,
            world,
            world,
        )[:, self._velocity_indices]
        return x, J_g
