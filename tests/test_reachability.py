"""Tests of the reachability grid system (seed §3.2) against independent
references (an analytic single-joint case, a Monte Carlo of random motions
posed by Drake's forward kinematics), of its configuration checks and
errors, and of its state living in the context."""

import numpy as np
import pytest
from pydrake.geometry import HalfSpace, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
)
from pydrake.multibody.tree import (
    BallRpyJoint,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGrid,
    ReachabilityGridConfig,
    ReachabilityGridSummary,
    ReachabilityGridSystem,
)
from closerange.systems.reachability.reachability_meshcat import (
    ReachabilityGridVisualizer,
    ReachabilityVisualizerConfig,
)
from tests.fixtures.reachability_dh_robot import build_robot
from tests.fixtures.side_by_side import run_side_by_side
from tests.reference.reachability_montecarlo import (
    monte_carlo_reached_points,
)


def _eval_grid(system, q):
    context = system.CreateDefaultContext()
    system.GetInputPort("positions").FixValue(context, q)
    return system.GetOutputPort("reachability_grid").Eval(context)


def _one_joint_plant(kind, radius=0.02, arm=0.5, limit=3.0, speed=1.0):
    """A sphere of ``radius`` on a revolute joint about world z at distance
    ``arm`` from the axis (or on a prismatic joint along x)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = plant.AddModelInstance("one")
    body = plant.AddRigidBody(
        "ball",
        instance,
        SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1)),
    )
    if kind == "revolute":
        joint = RevoluteJoint(
            "j",
            plant.world_frame(),
            body.body_frame(),
            [0, 0, 1],
            -limit,
            limit,
        )
    else:
        joint = PrismaticJoint(
            "j",
            plant.world_frame(),
            body.body_frame(),
            [1, 0, 0],
            -limit,
            limit,
        )
    plant.AddJoint(joint).set_velocity_limits([-speed], [speed])
    plant.RegisterCollisionGeometry(
        body,
        RigidTransform([arm, 0, 0]),
        Sphere(radius),
        "ball",
        CoulombFriction(0.5, 0.5),
    )
    plant.Finalize()
    builder.Build()
    return plant, scene_graph, instance


def test_single_revolute_joint_min_time_is_a_tight_lower_bound():
    # Ball centre at radius 0.5 m, v = 1 rad/s, T = 0.5 s: the centre at
    # angle phi is reached at |phi| / v exactly. The grid must report <=
    # that (conservative) and not much less: the cell of the point is also
    # met by the ball at smaller angles, within (cell diagonal + covering
    # radius) of arc, i.e. time slack <= that / (0.5 v), plus one time
    # quantum (times are rounded down to T / time_levels).
    plant, scene_graph, instance = _one_joint_plant("revolute")
    config = ReachabilityGridConfig(resolution=0.02)
    grid = _eval_grid(
        ReachabilityGridSystem(plant, scene_graph, [instance], config),
        np.zeros(1),
    )
    phi = np.linspace(-0.5, 0.5, 201)
    p_W = np.column_stack(
        [0.5 * np.cos(phi), 0.5 * np.sin(phi), np.zeros_like(phi)]
    )
    t_true = np.abs(phi)
    t_grid = grid.min_time_at(p_W)
    assert np.all(t_grid <= t_true + 1e-12)
    slack = (
        0.02 * np.sqrt(3) + grid.covering_radius
    ) / 0.5 + config.time_horizon / config.time_levels
    assert np.all(t_grid >= t_true - slack)
    # Beyond the horizon's arc (plus the same slack) nothing is reachable.
    phi_far = np.array([0.5 + slack * 1.5 + 0.1, -(0.5 + slack * 1.5 + 0.1)])
    far = np.column_stack(
        [0.5 * np.cos(phi_far), 0.5 * np.sin(phi_far), [0, 0]]
    )
    assert not np.any(grid.reachable_at(far))
    # The ball itself (radius 0.02 m) is covered with little excess: its
    # covering ball sticks out by the surface sampling's few millimetres.
    assert 0.02 <= grid.covering_radius < 0.03


def test_prismatic_joint_respects_position_limits():
    # Limits +-0.1 m, speed 1 m/s, T = 0.5 s: the ball (x = 0.5 + d) is
    # stopped by the limits (v T = 0.5 m would go further). Points beyond
    # the limit + covering radius + one cell are unreachable; points inside
    # are reached no later than |d| / v.
    plant, scene_graph, instance = _one_joint_plant("prismatic", limit=0.1)
    config = ReachabilityGridConfig(resolution=0.02)
    grid = _eval_grid(
        ReachabilityGridSystem(plant, scene_graph, [instance], config),
        np.zeros(1),
    )
    d = np.linspace(-0.1, 0.1, 41)
    p_W = np.column_stack([0.5 + d, np.zeros_like(d), np.zeros_like(d)])
    assert np.all(grid.min_time_at(p_W) <= np.abs(d) + 1e-12)
    beyond = 0.1 + grid.covering_radius + 0.02 + 1e-6
    assert not np.any(
        grid.reachable_at([[0.5 + beyond, 0, 0], [0.5 - beyond, 0, 0]])
    )
    # The ball, plus half a sample spacing of the sampled prismatic sweep.
    assert grid.covering_radius < 0.05


def test_dh_arm_on_a_mobile_base_has_no_monte_carlo_miss():
    # The DH fixture (built in code, independent of the model files) on an
    # x, y, yaw base: 3000 random motions, every reached surface point
    # within a cell whose min_time_at <= its time. 1e-12: float rounding of
    # times only.
    diagram, plant, scene_graph, instance = build_robot(mobile_base=True)
    system = ReachabilityGridSystem(plant, scene_graph, [instance])
    rng = np.random.default_rng(4)
    q0 = np.zeros(plant.num_positions())
    q0[-7:] = rng.uniform(-1.5, 1.5, 7)
    q0[:3] = rng.uniform(-1, 1, 3)
    grid = _eval_grid(system, q0)
    p_W, t = monte_carlo_reached_points(
        plant, scene_graph, [instance], q0, 0.5, 3000, 3, rng
    )
    misses = grid.min_time_at(p_W) > t + 1e-12
    assert not np.any(misses), p_W[misses][:5]


def test_grid_queries_outside_bounds_are_unreachable():
    grid = ReachabilityGrid(
        resolution=0.1,
        time_horizon=0.5,
        lower_index=np.array([0, 0, 0]),
        min_time=np.full((2, 2, 2), np.inf),
    )
    grid.min_time[1, 0, 1] = 0.25
    lower, upper = grid.bounds
    np.testing.assert_allclose(lower, [0, 0, 0])
    np.testing.assert_allclose(upper, [0.2, 0.2, 0.2])
    t = grid.min_time_at(
        [[0.15, 0.05, 0.15], [0.05, 0.05, 0.05], [-0.01, 0, 0], [5, 5, 5]]
    )
    np.testing.assert_array_equal(t, [0.25, np.inf, np.inf, np.inf])
    centres, times = grid.reachable_cells()
    np.testing.assert_allclose(centres, [[0.15, 0.05, 0.15]])
    np.testing.assert_allclose(times, [0.25])


def test_yaml_config_rejects_bad_values_naming_the_field():
    with pytest.raises(ConfigError, match="resolution = 0"):
        load_config(ReachabilityGridConfig, data="resolution: 0")
    with pytest.raises(ConfigError, match="time_horizonn"):
        load_config(ReachabilityGridConfig, data="time_horizonn: 0.5")
    with pytest.raises(ConfigError, match="velocity_limits"):
        load_config(
            ReachabilityGridConfig, data="velocity_limits: {joint_1: -1.0}"
        )
    config = load_config(
        ReachabilityGridConfig, data="resolution: 0.045\nboolean_mode: true"
    )
    assert config.resolution == 0.045 and config.boolean_mode


@pytest.mark.parametrize(
    "field,value",
    [
        ("time_horizon", -0.5),
        ("resolution", float("nan")),
        ("boolean_mode", "yes"),
        ("margin", -0.01),
        ("time_levels", 0),
        ("time_levels", 2.5),
        ("velocity_limits", {"j": float("inf")}),
        ("velocity_limits", {"no_such_joint": 1.0}),
    ],
)
def test_grid_system_rejects_a_bad_config_naming_field_and_value(field, value):
    plant, scene_graph, instance = _one_joint_plant("revolute")
    config = ReachabilityGridConfig(**{field: value})
    with pytest.raises(ConfigError) as error:
        ReachabilityGridSystem(plant, scene_graph, [instance], config)
    message = str(error.value)
    assert f"ReachabilityGridConfig.{field}" in message
    assert repr(value) in message


@pytest.mark.parametrize(
    "field,value", [("style", "voxels"), ("period", 0.0), ("path", "")]
)
def test_visualizer_rejects_a_bad_config_naming_field_and_value(field, value):
    from pydrake.geometry import Meshcat, MeshcatParams

    config = ReachabilityVisualizerConfig(**{field: value})
    with pytest.raises(ConfigError) as error:
        ReachabilityGridVisualizer(
            Meshcat(MeshcatParams(host="localhost")), config
        )
    message = str(error.value)
    assert f"ReachabilityVisualizerConfig.{field} = {value!r}" in message


def test_unsupported_joint_raises_and_nan_positions_flag_the_grid():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = plant.AddModelInstance("ball_joint_robot")
    body = plant.AddRigidBody(
        "b",
        instance,
        SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1)),
    )
    plant.AddJoint(
        BallRpyJoint("ball", plant.world_frame(), body.body_frame())
    )
    plant.Finalize()
    with pytest.raises(ValueError, match="ball"):
        ReachabilityGridSystem(plant, scene_graph, [instance])
    plant, scene_graph, instance = _one_joint_plant("revolute")
    system = ReachabilityGridSystem(plant, scene_graph, [instance])
    # NaN positions: a flagged grid without cells, not an abort.
    grid = _eval_grid(system, np.array([np.nan]))
    assert not grid.positions_valid and grid.num_reachable_cells() == 0
    assert _eval_grid(system, np.array([0.1])).positions_valid


def test_unsupported_collision_shape_names_body_and_geometry():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = plant.AddModelInstance("robot")
    body = plant.AddRigidBody(
        "paddle",
        instance,
        SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1)),
    )
    plant.AddJoint(
        RevoluteJoint("j", plant.world_frame(), body.body_frame(), [0, 0, 1])
    ).set_velocity_limits([-1.0], [1.0])
    plant.RegisterCollisionGeometry(
        body,
        RigidTransform(),
        HalfSpace(),
        "floor_plane",
        CoulombFriction(0.5, 0.5),
    )
    plant.Finalize()
    with pytest.raises(ValueError) as error:
        ReachabilityGridSystem(plant, scene_graph, [instance])
    message = str(error.value)
    assert "paddle" in message and "floor_plane" in message
    assert "HalfSpace" in message


def test_joint_without_speed_limit_raises_unless_overridden():
    plant, scene_graph, instance = _one_joint_plant("revolute", speed=np.inf)
    with pytest.raises(ConfigError, match="'j'"):
        ReachabilityGridSystem(plant, scene_graph, [instance])
    config = ReachabilityGridConfig(velocity_limits={"j": 1.0})
    ReachabilityGridSystem(plant, scene_graph, [instance], config)


def test_two_simulators_side_by_side_give_the_grids_of_each_alone():
    # The state lives in the context: one diagram, two simulators with
    # their own contexts and different robot states, advanced in turn
    # (and clones of their contexts), give the grids (and summaries) of
    # each alone (tests/fixtures/side_by_side.py), and those grids are the
    # ones a separately built system computes from the same state.
    diagram_, plant, scene_graph, instance = build_robot(mobile_base=True)
    builder = DiagramBuilder()
    grid_system = builder.AddSystem(
        ReachabilityGridSystem(plant, scene_graph, [instance])
    )
    summary = builder.AddSystem(ReachabilityGridSummary())
    builder.Connect(
        grid_system.GetOutputPort("reachability_grid"),
        summary.GetInputPort("reachability_grid"),
    )
    builder.ExportInput(grid_system.GetInputPort("positions"), "positions")
    builder.ExportOutput(
        grid_system.GetOutputPort("reachability_grid"), "grid"
    )
    builder.ExportOutput(summary.GetOutputPort("summary"), "summary")
    diagram = builder.Build()
    rng = np.random.default_rng(8)
    states = [rng.uniform(-1.0, 1.0, plant.num_positions()) for _ in range(2)]

    def setup(q):
        return lambda context: diagram.GetInputPort("positions").FixValue(
            context, q
        )

    def read(context):
        grid = diagram.GetOutputPort("grid").Eval(context)
        return (
            grid.lower_index.copy(),
            grid.min_time.copy(),
            diagram.GetOutputPort("summary").Eval(context).copy(),
        )

    alone = run_side_by_side(
        diagram, [setup(q) for q in states], [0.1, 0.2, 0.3], read
    )
    for q, trace in zip(states, alone):
        _, *robot = build_robot(mobile_base=True)
        grid = _eval_grid(ReachabilityGridSystem(*robot[:2], [robot[2]]), q)
        np.testing.assert_array_equal(trace[-1][0], grid.lower_index)
        np.testing.assert_array_equal(trace[-1][1], grid.min_time)
    assert alone[0][-1][1].shape != alone[1][-1][
        1
    ].shape or not np.array_equal(alone[0][-1][1], alone[1][-1][1])
