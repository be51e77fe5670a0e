import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.skin.tcp_path import (
    TcpPathConfig,
    TcpPathFollower,
    TcpSpeedMeter,
    TcpSpeedMeterConfig,
)

L1, L2 = 0.4, 0.3


def two_link_sdf():
    return f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="arm">
  <link name="l0"/>
  <link name="l1"><inertial><mass>1</mass></inertial>
    <collision name="c"><pose>{L1 / 2} 0 0 0 0 0</pose><geometry><box>
    <size>{L1} 0.02 0.02</size></box></geometry></collision></link>
  <link name="l2"><pose>{L1} 0 0 0 0 0</pose><inertial><mass>1</mass>
    </inertial></link>
  <joint name="world_weld" type="fixed"><parent>world</parent>
    <child>l0</child></joint>
  <joint name="j1" type="revolute"><parent>l0</parent><child>l1</child>
    <axis><xyz>0 0 1</xyz></axis></joint>
  <joint name="j2" type="revolute"><parent>l1</parent><child>l2</child>
    <pose relative_to="l2">0 0 0 0 0 0</pose>
    <axis><xyz>0 0 1</xyz></axis></joint>
  <frame name="tool" attached_to="l2"/>
</model></sdf>"""


def fk(q):
    """Analytic TCP of the planar arm (tool point L2 along link 2's x)."""
    q = np.atleast_2d(q)
    x = L1 * np.cos(q[:, 0]) + L2 * np.cos(q[:, 0] + q[:, 1])
    y = L1 * np.sin(q[:, 0]) + L2 * np.sin(q[:, 0] + q[:, 1])
    return np.column_stack([x, y, np.zeros_like(x)])


CONFIG = TcpPathConfig(
    waypoints=[[0.0, 0.5], [0.6, 0.9], [0.9, 0.2], [0.3, -0.3]],
    tcp_frame="tool",
    p_FoTcp_F=[L2, 0.0, 0.0],
    num_samples=20000,
)


def make(builder=None):
    builder = builder or DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    (arm,) = Parser(plant).AddModelsFromString(two_link_sdf(), "sdf")
    plant.Finalize()
    return builder, plant, scene_graph, arm


def test_path_parameter_is_tcp_arc_length():
    _, plant, _, arm = make()
    follower = TcpPathFollower(plant, arm, CONFIG)
    rng = np.random.default_rng(0)
    s = rng.uniform(0, follower.path_length, 200)
    h = 1e-4
    # Finite differences of the analytic FK: |dp/ds| = 1. The table's
    # chords are ~L/20000 ≈ 0.1 mm apart; linear interpolation of λ(s)
    # makes |dp/ds| deviate by O(curvature·chord) ≪ 1e-3.
    dp = fk(follower.positions_at(s + h)) - fk(follower.positions_at(s))
    assert np.allclose(np.linalg.norm(dp, axis=1) / h, 1.0, atol=1e-3)
    # Closed path through the waypoints.
    assert np.allclose(
        follower.positions_at(0.0),
        follower.positions_at(follower.path_length),
        atol=1e-9,
    )
    distances = [
        np.min(np.linalg.norm(follower._q_table - np.array(w), axis=1))
        for w in CONFIG.waypoints
    ]
    assert max(distances) < 1e-3


def test_meter_measures_the_commanded_speed():
    # A kinematic scene: SceneGraph poses from the follower's positions.
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    (arm,) = Parser(plant).AddModelsFromString(two_link_sdf(), "sdf")
    plant.Finalize()
    speed = 0.25  # m/s
    s_of_t = PiecewisePolynomial.FirstOrderHold(
        [0.0, 2.0], [[0.0, 2.0 * speed]]
    )
    follower = builder.AddSystem(TcpPathFollower(plant, arm, CONFIG))
    source = builder.AddSystem(TrajectorySource(s_of_t))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    builder.Connect(
        source.get_output_port(), follower.GetInputPort("path_position")
    )
    builder.Connect(
        follower.GetOutputPort("positions"), to_pose.get_input_port()
    )
    builder.Connect(
        to_pose.get_output_port(),
        scene_graph.get_source_pose_port(plant.get_source_id()),
    )
    period = 0.001
    meter = builder.AddSystem(
        TcpSpeedMeter(
            plant,
            arm,
            TcpSpeedMeterConfig(
                tcp_frame="tool", p_FoTcp_F=[L2, 0, 0], period=period
            ),
        )
    )
    builder.Connect(
        scene_graph.get_query_output_port(), meter.GetInputPort("query_object")
    )
    logs = {}
    for name in ("tcp_speed", "tcp_acceleration", "p_WTcp"):
        size = meter.GetOutputPort(name).size()
        logs[name] = builder.AddSystem(
            VectorLogSink(size, publish_period=0.01)
        )
        builder.Connect(meter.GetOutputPort(name), logs[name].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(1.5)
    root = simulator.get_context()
    data = {k: v.GetLog(v.GetMyContextFromRoot(root)) for k, v in logs.items()}
    measured = data["tcp_speed"].data()[0, 5:]
    # The arc-length table is good to 1e-3 (test above); a 0.25 mm chord
    # is shorter than its arc by ~1e-7 relative at these curvatures.
    assert np.allclose(measured, speed, rtol=2e-3)
    # Tangential acceleration of a constant-speed traversal: only the
    # table's interpolation ripple, far below the 1 m/s² limits.
    assert np.all(np.abs(data["tcp_acceleration"].data()[0, 5:]) < 0.05)
    # The measured position is the analytic FK of the follower's output;
    # a publish at t sees the sample taken at t - period... or at t when
    # the publish follows the update: accept the matching one.
    t = data["p_WTcp"].sample_times()
    k = 50
    p_logged = data["p_WTcp"].data()[:, k]
    candidates = [
        fk(follower.positions_at(speed * tk))[0]
        for tk in (t[k], t[k] - period)
    ]
    assert min(np.linalg.norm(p_logged - c) for c in candidates) < 1e-9
