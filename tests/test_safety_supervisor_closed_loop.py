"""The supervisor closing the loop on a time-scaled path: a 1-DoF slider
drives towards an obstacle that a perfect monitor reports; the ground
truth is the slider's simulated position.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.common.config import ConfigError
from closerange.systems.supervisor.safety_supervisor import (
    MODE_NAMES,
    SafetySupervisor,
)
from closerange.systems.supervisor.time_scaled_path import (
    TimeScaledPath,
    TimeScaledPathConfig,
)
from tests.test_safety_supervisor import FACE, base_config, slider_plant

ROBOT_TIP = 0.1  # [m] the slider's closest point ahead of its origin


class ObstacleMonitor(LeafSystem):
    """A perfect monitor: an obstacle point at ``x_obstacle`` (a number or
    a function of time) on the slider's axis until ``leave_time``, then
    none (+inf)."""

    def __init__(self, body_index, x_obstacle, leave_time):
        super().__init__()
        self._x = x_obstacle
        self._leave = leave_time
        self._body = float(body_index)
        self._q = self.DeclareVectorInputPort("position", 1)
        self.DeclareVectorOutputPort("min_distance", 1, self._distance)
        self.DeclareVectorOutputPort("closest_points_W", 6, self._points)
        self.DeclareVectorOutputPort(
            "closest_body", 1, lambda c, o: o.SetAtIndex(0, self._body)
        )

    def _gone(self, context):
        return context.get_time() >= self._leave

    def _obstacle(self, context):
        t = context.get_time()
        return self._x(t) if callable(self._x) else self._x

    def _distance(self, context, output):
        x = self._q.Eval(context)[0] + ROBOT_TIP
        gap = self._obstacle(context) - x
        output.SetAtIndex(0, np.inf if self._gone(context) else gap)

    def _points(self, context, output):
        x = self._q.Eval(context)[0] + ROBOT_TIP
        output.SetFromVector(
            np.full(6, np.nan)
            if self._gone(context)
            else [x, 0, 0, self._obstacle(context), 0, 0]
        )


def closed_loop(x_obstacle=1.5, leave_time=4.0, duration=7.0):
    plant, instance, body = slider_plant()
    # 0 → 1.4 m in 2 s: 0.7 m/s at scale 1.
    path = PiecewisePolynomial.FirstOrderHold([0.0, 2.0], [[0.0, 1.4]])
    builder = DiagramBuilder()
    follower = builder.AddSystem(
        TimeScaledPath(path, TimeScaledPathConfig(period=0.005))
    )
    supervisor = builder.AddSystem(
        SafetySupervisor(plant, [instance], base_config(restart_delay=0.3))
    )
    monitor = builder.AddSystem(
        ObstacleMonitor(body.index(), x_obstacle, leave_time)
    )
    builder.Connect(
        follower.GetOutputPort("position"), monitor.GetInputPort("position")
    )
    for name in ("min_distance", "closest_points_W", "closest_body"):
        builder.Connect(
            monitor.GetOutputPort(name), supervisor.GetInputPort(name)
        )
    builder.Connect(
        follower.GetOutputPort("state"), supervisor.GetInputPort("robot_state")
    )
    builder.Connect(
        follower.GetOutputPort("nominal_velocity"),
        supervisor.GetInputPort("nominal_velocity"),
    )
    builder.Connect(
        supervisor.GetOutputPort("speed_scale"),
        follower.GetInputPort("speed_scale"),
    )
    for name, value in (
        ("monitor_latency", 0.1),
        ("sensor_fault", 0.0),
        ("unobserved_distance", np.inf),
        ("contact_detected", 0.0),
        ("body_region", float(FACE)),  # no transient contact: SSM only
    ):
        source = builder.AddSystem(ConstantVectorSource([value]))
        builder.Connect(
            source.get_output_port(), supervisor.GetInputPort(name)
        )
    logs = {}
    for name, port in (
        ("state", follower.GetOutputPort("state")),
        ("mode", supervisor.GetOutputPort("mode")),
        ("s_p", supervisor.GetOutputPort("s_p")),
    ):
        logs[name] = builder.AddSystem(VectorLogSink(port.size(), 0.005))
        builder.Connect(port, logs[name].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    out = {k: sink.FindLog(root) for k, sink in logs.items()}
    return {
        "t": out["state"].sample_times(),
        "x": out["state"].data()[0],
        "v": out["state"].data()[1],
        "mode": out["mode"].data()[0],
        "s_p": out["s_p"].data()[0],
    }


def test_slider_keeps_its_distance_to_an_obstacle_and_goes_on_after():
    log = closed_loop()
    t, x, v = log["t"], log["x"], log["v"]
    here = t < 4.0
    gap = 1.5 - (x + ROBOT_TIP)
    # Ground truth: the stopped slider's protective distance is
    # v_h T_r + C + Z_d + Z_r = 1.6 * 0.11 + 0.1 + 0.05 + 0.01 = 0.336 m;
    # the supervisor never lets the gap fall below it by more than one
    # period at the speed it then has (0.005 s * 0.7 m/s = 3.5 mm).
    assert gap[here].min() >= 0.336 - 0.0035
    # Separation monitoring slows it as the gap closes on that distance:
    # from 3 s on it creeps ever slower (the scale keeps S_p = gap).
    late = (t > 3.0) & here
    assert np.all(v[late] < 0.08) and np.all(np.diff(v[late]) <= 0)
    assert MODE_NAMES[int(log["mode"][late][-1])] == "ssm_reduced"
    # S_p of the speed the slider moves at never exceeds the gap the
    # supervisor saw when it chose that speed: two periods earlier (its
    # update at k + 1 sees the slider's v[k], which the path took at k
    # from the scale the supervisor fitted at k - 1 into gap[k - 2]).
    k = np.arange(2, len(t) - 1)
    moving = (v[k] > 0) & here[k]
    assert np.all(log["s_p"][k + 1][moving] <= gap[k - 2][moving] + 1e-9)
    # The obstacle leaves at 4 s: the slider goes on to the path's end.
    assert x[-1] == pytest.approx(1.4)


def test_slider_stops_for_an_approaching_obstacle_and_restarts_late():
    # At 1.0 s the obstacle appears at x = 0.8 m, 0.17 m ahead of the
    # slider's tip (at 0.63 m): closer than the stopped slider's 0.336 m, a
    # protective stop, held for the 0.3 s restart delay after the obstacle
    # leaves at 2.5 s.
    log = closed_loop(
        x_obstacle=lambda t: 2.0 if t < 1.0 else 0.8, leave_time=2.5
    )
    t, v, mode = log["t"], log["v"], log["mode"]
    names = [MODE_NAMES[int(m)] for m in mode]
    assert "protective_stop" in names
    stopped = t[(np.array(names) == "protective_stop") & (t > 0)]
    # The path takes the stop at its next update (one period later).
    assert np.all(v[np.isin(t, stopped[1:])] == 0.0)
    # Restart: no later than one restart delay (+ two periods) after the
    # obstacle left, never before.
    assert stopped[-1] >= 2.5 + 0.3 - 0.01
    assert stopped[-1] <= 2.5 + 0.3 + 0.01
    assert v[t > stopped[-1] + 0.05].max() > 0


def test_path_time_runs_at_the_applied_scale():
    path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], [[0.0, 2.0]])
    follower = TimeScaledPath(
        path, TimeScaledPathConfig(period=0.01, max_scale_rate=5.0)
    )
    context = follower.CreateDefaultContext()
    follower.GetInputPort("speed_scale").FixValue(context, [0.5])
    simulator = Simulator(follower, context)
    simulator.AdvanceTo(0.5 + 1e-9)
    # 51 updates at t = 0, 0.01, ..., 0.5; the applied scale rises by
    # 5/s * 0.01 s = 0.05 per update: 0.05, 0.10, ..., 0.5 over the first
    # ten (sum 2.75), then 41 at 0.5 (sum 20.5): s = 0.01 * 23.25 s.
    s = follower.GetOutputPort("path_time").Eval(context)[0]
    assert s == pytest.approx(0.2325, abs=1e-12)
    # v = q'(s) ṡ = 2 m/s * 0.5.
    np.testing.assert_allclose(
        follower.GetOutputPort("state").Eval(context), [2 * s, 1.0]
    )
    np.testing.assert_allclose(
        follower.GetOutputPort("nominal_velocity").Eval(context), [2.0]
    )
    # NaN stops the path at once.
    follower.GetInputPort("speed_scale").FixValue(context, [np.nan])
    simulator.AdvanceTo(0.6)
    assert follower.GetOutputPort("applied_scale").Eval(context)[0] == 0
    assert follower.GetOutputPort("path_time").Eval(context)[0] == s


def test_looping_path_counts_cycles_and_must_be_closed():
    closed = PiecewisePolynomial.FirstOrderHold(
        [0.0, 0.5, 1.0], [[0.0, 1.0, 0.0]]
    )
    follower = TimeScaledPath(
        closed, TimeScaledPathConfig(period=0.01, loop=True)
    )
    context = follower.CreateDefaultContext()
    follower.GetInputPort("speed_scale").FixValue(context, [1.0])
    Simulator(follower, context).AdvanceTo(3.5)
    assert follower.GetOutputPort("cycles").Eval(context)[0] == 3
    open_path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], [[0.0, 1.0]])
    with pytest.raises(ConfigError, match="loop"):
        TimeScaledPath(open_path, TimeScaledPathConfig(loop=True))
    with pytest.raises(ConfigError, match="max_scale_rate"):
        TimeScaledPath(closed, TimeScaledPathConfig(max_scale_rate=0))
