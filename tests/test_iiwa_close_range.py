"""The iiwa_close_range scenario: the close-range monitor on Drake's iiwa 14
(mesh collision on links 6 and 7, glTF visuals), from its shipped YAML,
against the simulated scene's ground truth."""

import numpy as np
from pydrake.geometry import Role
from pydrake.systems.analysis import Simulator

from closerange.diagrams.runner import collect_log, make_meshcat
from closerange.diagrams.scenario import load_scenario
from closerange.systems.common.model_paths import DRAKE_MODELS_ENV
from tests.fixtures.third_party_robots import drake_models_dir

DURATION = 0.5


def test_obstacle_leaves_lie_on_true_obstacles_and_distance_is_below_truth(
    monkeypatch,
):
    monkeypatch.setenv(DRAKE_MODELS_ENV, str(drake_models_dir()))
    module, scenario = load_scenario("iiwa_close_range")
    built = module.build(scenario, make_meshcat())
    diagram = built.diagram
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(DURATION)
    context = simulator.get_context()

    fuser = diagram.GetSubsystemByName("octree_fuser")
    tree = fuser.GetOutputPort("octree").Eval(
        fuser.GetMyContextFromRoot(context)
    )
    assert not np.any(tree.sensor_fault)
    occupied_W = tree.occupied_centres_W()
    assert len(occupied_W) > 0

    # Every occupied leaf holds a surface of something that is not the
    # robot (the self-filter removed the iiwa's own pixels, mesh links
    # included): its centre lies within half a leaf diagonal (plus the
    # Kinect noise at that range) of the non-robot geometry.
    scene_graph = diagram.GetSubsystemByName("scene_graph")
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    inspector = query.inspector()
    robot_geometry = {
        geometry_id
        for geometry_id in inspector.GetAllGeometryIds(Role.kProximity)
        if inspector.GetName(inspector.GetFrameId(geometry_id)).startswith(
            "iiwa::"
        )
    }
    assert robot_geometry
    leaf = scenario.octree.leaf_size
    gap = []
    for p_WQ in occupied_W:
        distances = [
            d.distance
            for d in query.ComputeSignedDistanceToPoint(p_WQ, leaf)
            if d.id_G not in robot_geometry
        ]
        gap.append(min(distances, default=np.inf))
    assert np.max(gap) <= 0.5 * np.sqrt(3) * leaf + 0.03, np.max(gap)

    # The monitored distance is never above the true one (plus a leaf
    # diagonal) at any logged sample after the first fusion.
    log = collect_log(built, context)
    fused = np.isfinite(log["min_distance"][:, 0])
    assert fused.sum() >= 5
    monitored = log["min_distance"][fused, 0]
    true = log["true_distance"][fused, 0]
    assert np.all(monitored <= true + np.sqrt(3) * leaf)
    # With the person still 2 m away, the robot does not see itself: the
    # closest obstacle is the table behind it, not its own links.
    assert np.all(monitored > 0.1), monitored
