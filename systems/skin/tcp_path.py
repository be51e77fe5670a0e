"""A closed joint-space path traversed at a commanded TCP speed, and a meter
of the TCP speed actually achieved (seed §4.3: "the robot is programmed to
follow a path at constant speed").

:class:`TcpPathFollower` turns the path parameter s (the TCP arc length [m],
from :class:`closerange.systems.skin.speed_scaler.SpeedScaler`) into the
robot's joint
positions. The path is a periodic cubic spline through joint-space waypoints;
it is re-parametrised by the arc length of the TCP point it produces
(forward kinematics on a dense grid), so ṡ *is* the TCP linear speed.

:class:`TcpSpeedMeter` measures the TCP speed from the posed scene
(SceneGraph poses, independent of the path's parametrisation) by finite
differences, with the tangential acceleration and jerk.
"""

import dataclasses
from dataclasses import field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_positive,
    validate_config,
)
from closerange.systems.common.pose_faults import is_non_finite_pose_error


@dataclasses.dataclass
class TcpPathConfig:
    """A closed path through joint-space waypoints."""

    #: Joint-position waypoints of the robot instance [rad, m], each a full
    #: position vector of the instance; the path closes (last → first).
    waypoints: list[list[float]] = field(default_factory=list)
    #: Name of the frame carrying the TCP, and the TCP in that frame [m].
    tcp_frame: str = ""
    p_FoTcp_F: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: Samples of the spline used for the arc-length table.
    num_samples: int = 20000

    def validate(self):
        require(
            len(self.waypoints) >= 3,
            self,
            "waypoints",
            "needs at least 3 waypoints for a closed path",
        )
        require(
            len({len(w) for w in self.waypoints}) == 1,
            self,
            "waypoints",
            "all waypoints need the same length",
        )
        require(bool(self.tcp_frame), self, "tcp_frame", "must name a frame")
        require(
            len(self.p_FoTcp_F) == 3,
            self,
            "p_FoTcp_F",
            "must be a 3-vector [m]",
        )
        require(self.num_samples >= 100, self, "num_samples", "must be >= 100")


@dataclasses.dataclass
class TcpSpeedMeterConfig:
    """Where the TCP is, and how often its speed is measured."""

    #: Name of the frame carrying the TCP, and the TCP in that frame [m].
    tcp_frame: str = ""
    p_FoTcp_F: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: Sampling period [s].
    period: float = 0.001

    def validate(self):
        require(bool(self.tcp_frame), self, "tcp_frame", "must name a frame")
        require(
            len(self.p_FoTcp_F) == 3 and np.all(np.isfinite(self.p_FoTcp_F)),
            self,
            "p_FoTcp_F",
            "must be 3 finite numbers [m]",
        )
        require_positive(self, "period")


def _tcp_frame(plant, model_instance, config):
    if not plant.HasFrameNamed(config.tcp_frame, model_instance):
        raise ConfigError(
            f"{type(config).__name__}.tcp_frame = {config.tcp_frame!r}: no "
            f"such frame in model instance "
            f"{plant.GetModelInstanceName(model_instance)!r}"
        )
    return plant.GetFrameByName(config.tcp_frame, model_instance)


class TcpPathFollower(LeafSystem):
    """Path parameter s (TCP arc length) → robot joint positions.

    .. pydrake_system::

        name: TcpPathFollower
        input_ports:
        - path_position
        output_ports:
        - positions

    - ``path_position`` (1,) [m]: s; taken modulo the path length.
    - ``positions`` (n,) [rad, m]: the robot instance's joint positions.

    Args:
      plant: finalized MultibodyPlant (used once, for the arc-length table).
      model_instance: the robot instance the waypoints are for.
      config: TcpPathConfig.
    """

    def __init__(self, plant, model_instance, config):
        super().__init__()
        validate_config(config)
        _tcp_frame(plant, model_instance, config)
        waypoints = np.asarray(config.waypoints, dtype=float)
        n = plant.num_positions(model_instance)
        require(
            waypoints.shape[1] == n,
            config,
            "waypoints",
            f"each waypoint needs {n} positions for instance "
            f"{plant.GetModelInstanceName(model_instance)!r}",
        )
        closed = np.vstack([waypoints, waypoints[:1]])
        # Knots spaced by joint-space distance (a centripetal-like choice
        # that keeps the spline from looping).
        steps = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        require(
            np.all(steps > 0),
            config,
            "waypoints",
            "consecutive waypoints must differ",
        )
        knots = np.concatenate([[0.0], np.cumsum(steps)])
        self._spline = (
            PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
                knots, closed.T, periodic_end_condition=True
            )
        )
        lam = np.linspace(0.0, knots[-1], config.num_samples)
        q = np.array([self._spline.value(x).ravel() for x in lam])
        p = tcp_positions(
            plant,
            model_instance,
            config.tcp_frame,
            np.asarray(config.p_FoTcp_F, dtype=float),
            q,
        )
        arc = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        )
        self._lambda = lam
        self._arc = arc
        self._q_table = q
        self.path_length = float(arc[-1])
        self.tcp_table_W = p
        self._s_port = self.DeclareVectorInputPort("path_position", 1)
        self.DeclareVectorOutputPort("positions", n, self.CalcPositions)

    def positions_at(self, s):
        """Joint positions (…, n) at arc lengths s [m] (vectorised)."""
        s = np.mod(np.asarray(s, dtype=float), self.path_length)
        lam = np.interp(s, self._arc, self._lambda)
        if np.ndim(lam) == 0:
            return self._spline.value(float(lam)).ravel()
        return np.array([self._spline.value(x).ravel() for x in lam])

    def CalcPositions(self, context, output):
        output.SetFromVector(self.positions_at(self._s_port.Eval(context)[0]))


def tcp_positions(plant, model_instance, frame_name, p_FoTcp_F, q_table):
    """World positions (K, 3) of the TCP for joint positions (K, n) of
    ``model_instance`` (others at their defaults)."""
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(frame_name, model_instance)
    points = np.empty((len(q_table), 3))
    for k, q in enumerate(q_table):  # offline, once per path
        plant.SetPositions(context, model_instance, q)
        points[k] = plant.CalcPointsPositions(
            context, frame, p_FoTcp_F.reshape(3, 1), plant.world_frame()
        ).ravel()
    return points


class TcpSpeedMeter(LeafSystem):
    """Measured TCP speed, tangential acceleration and jerk from the scene.

    .. pydrake_system::

        name: TcpSpeedMeter
        input_ports:
        - query_object
        output_ports:
        - tcp_speed
        - tcp_acceleration
        - tcp_jerk
        - p_WTcp

    Every ``config.period`` the TCP position p_WTcp [m, W] is read from
    SceneGraph (pose of the TCP frame's body ⊗ the fixed offset) and stored
    with the three previous ones. ``tcp_speed`` [m/s] = |Δp|/Δt of the last
    interval, ``tcp_acceleration`` [m/s²] and ``tcp_jerk`` [m/s³] are the
    first and second differences of the last three speeds (each lags by
    half a period per difference). Until four samples exist the outputs are
    NaN. A NaN/inf pose in the SceneGraph (Drake's RuntimeError on reading
    the query) is a sample without a measurement: ``p_WTcp`` is NaN, and so
    are the speed, acceleration and jerk until 2, 3 and 4 good samples
    follow.

    Args:
      plant: finalized MultibodyPlant; model_instance: the robot instance
        holding ``config.tcp_frame``; config: TcpSpeedMeterConfig.
    """

    def __init__(self, plant, model_instance, config):
        super().__init__()
        validate_config(config)
        frame = _tcp_frame(plant, model_instance, config)
        self._frame_id = plant.GetBodyFrameIdOrThrow(frame.body().index())
        X_BF = frame.GetFixedPoseInBodyFrame()
        self._p_BTcp = X_BF.multiply(np.asarray(config.p_FoTcp_F, dtype=float))
        period = config.period
        self._period = period
        self._query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        # State: the last four TCP positions (newest first), 12 values.
        self._state_index = self.DeclareDiscreteState(np.full(12, np.nan))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Sample)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort(
            "tcp_speed", 1, self.CalcSpeed, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "tcp_acceleration",
            1,
            self.CalcAcceleration,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "tcp_jerk", 1, self.CalcJerk, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "p_WTcp", 3, self.CalcPosition, prerequisites_of_calc=ticket
        )

    def _Sample(self, context, discrete_state):
        query = self._query_port.Eval(context)
        try:
            X_WB = query.GetPoseInWorld(self._frame_id)
            p = X_WB.multiply(self._p_BTcp)
        except RuntimeError as error:
            if not is_non_finite_pose_error(error):
                raise
            p = np.full(3, np.nan)  # no measurement, not a made-up one
        old = context.get_discrete_state(self._state_index).value()
        discrete_state.set_value(
            self._state_index, np.concatenate([p, old[:9]])
        )

    def _speeds(self, context):
        p = context.get_discrete_state(self._state_index).value().reshape(4, 3)
        return np.linalg.norm(p[:-1] - p[1:], axis=1) / self._period

    def CalcSpeed(self, context, output):
        output.SetAtIndex(0, self._speeds(context)[0])

    def CalcAcceleration(self, context, output):
        v = self._speeds(context)
        output.SetAtIndex(0, (v[0] - v[1]) / self._period)

    def CalcJerk(self, context, output):
        v = self._speeds(context)
        output.SetAtIndex(0, (v[0] - 2 * v[1] + v[2]) / self._period**2)

    def CalcPosition(self, context, output):
        output.SetFromVector(
            context.get_discrete_state(self._state_index).value()[:3]
        )
