"""Tests of the reachability grid (seed §3.2) against independent references:
an analytic single-joint case and a Monte Carlo of random motions posed by
Drake's forward kinematics."""

import numpy as np
import pytest
from pydrake.geometry import Sphere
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

from closerange.analysis.reachability_montecarlo import (
    monte_carlo_reached_points,
)
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGrid,
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)
from tests.reachability_fixtures import build_robot


def _eval_grid(system, q):
    context = system.CreateDefaultContext()
    system.get_positions_input_port().FixValue(context, q)
    return system.get_reachability_grid_output_port().Eval(context)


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
    # met by the ball at smaller angles, within (cell diagonal + ball
    # radius + covering radius) of arc, i.e. time slack <= that / (0.5 v),
    # plus one time quantum (times are rounded down to T / time_levels).
    plant, scene_graph, instance = _one_joint_plant("revolute")
    config = ReachabilityGridConfig(
        resolution=0.02,
        internal_resolution=0.01,
        sweep_spacing=0.005,
        surface_sample_spacing=0.01,
    )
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
        0.02 * np.sqrt(3) + 0.02 + grid.covering_radius
    ) / 0.5 + config.time_horizon / config.time_levels
    assert np.all(t_grid >= t_true - slack)
    # Beyond the horizon's arc (plus the same slack) nothing is reachable.
    phi_far = np.array([0.5 + slack * 1.5 + 0.1, -(0.5 + slack * 1.5 + 0.1)])
    far = np.column_stack(
        [0.5 * np.cos(phi_far), 0.5 * np.sin(phi_far), [0, 0]]
    )
    assert not np.any(grid.reachable_at(far))


def test_prismatic_joint_respects_position_limits():
    # Limits +-0.1 m, speed 1 m/s, T = 0.5 s: the ball (x = 0.5 + d) is
    # stopped by the limits (v T = 0.5 m would go further). Points beyond
    # the limit + ball radius + covering radius + one cell are unreachable;
    # points inside are reached no later than |d| / v.
    plant, scene_graph, instance = _one_joint_plant("prismatic", limit=0.1)
    config = ReachabilityGridConfig(
        resolution=0.02,
        internal_resolution=0.01,
        sweep_spacing=0.005,
        surface_sample_spacing=0.01,
    )
    grid = _eval_grid(
        ReachabilityGridSystem(plant, scene_graph, [instance], config),
        np.zeros(1),
    )
    d = np.linspace(-0.1, 0.1, 41)
    p_W = np.column_stack([0.5 + d, np.zeros_like(d), np.zeros_like(d)])
    assert np.all(grid.min_time_at(p_W) <= np.abs(d) + 1e-12)
    beyond = 0.1 + 0.02 + grid.covering_radius + 0.02 + 1e-6
    assert not np.any(
        grid.reachable_at([[0.5 + beyond, 0, 0], [0.5 - beyond, 0, 0]])
    )
    assert grid.covering_radius < 0.05  # the radii stay small here


@pytest.mark.parametrize(
    "prune_interior,sweep_polylines",
    [(False, True), (True, False), (True, True)],
)
def test_fixture_arm_on_base_conservative_with_and_without_pruning(
    prune_interior, sweep_polylines
):
    # The DH fixture (independent of the model files) on an x, y, yaw base:
    # 3000 random motions, every reached surface point within a cell whose
    # min_time_at <= its time. The real models get 10^4 motions each in
    # test_reachability_montecarlo.py. 1e-12: float rounding of times only.
    diagram, plant, scene_graph, instance = build_robot(mobile_base=True)
    config = ReachabilityGridConfig(
        prune_interior=prune_interior, sweep_polylines=sweep_polylines
    )
    system = ReachabilityGridSystem(plant, scene_graph, [instance], config)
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


def test_config_rejects_bad_values_naming_the_field():
    with pytest.raises(ConfigError, match="resolution"):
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


def test_joint_without_speed_limit_raises_unless_overridden():
    plant, scene_graph, instance = _one_joint_plant("revolute", speed=np.inf)
    with pytest.raises(ConfigError, match="'j'"):
        ReachabilityGridSystem(plant, scene_graph, [instance])
    config = ReachabilityGridConfig(velocity_limits={"j": 1.0})
    ReachabilityGridSystem(plant, scene_graph, [instance], config)
