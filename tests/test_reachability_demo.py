"""The reachability_demo scenario runs and logs a grid that contains the
robot: every surface point of the robot at each logged state must be in a
cell reachable at time 0 (an independent check through Drake's kinematics)."""

import numpy as np

from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario


def test_reachability_demo_runs_and_logs(tmp_path):
    result = run_scenario(
        "reachability_demo", tmp_path, duration=0.4, progress=False, plots=True
    )
    log = result.log
    summary = log["reachability_summary"]
    assert summary.shape == (len(log["t"]), 4)
    # Volume = cells x 0.09^3, and the OmniRob + LWR close range over
    # 0.5 s is several cubic metres (platform 0.8 m/s, arm ~1 m reach).
    np.testing.assert_allclose(summary[:, 0], summary[:, 1] * 0.09**3)
    assert np.all(summary[:, 0] > 3.0)
    assert np.all((summary[:, 3] > 0) & (summary[:, 3] < 0.5))
    assert (tmp_path / "replay.html").stat().st_size > 0
    assert (tmp_path / "reachability_summary.png").exists()


def test_demo_grid_contains_the_robot_at_time_zero():
    from tests.reference.reachability_montecarlo import (
        random_surface_points,
    )

    module, scenario = load_scenario("reachability_demo")
    built = module.build(scenario, None)
    diagram = built.diagram
    context = diagram.CreateDefaultContext()
    system = diagram.GetSubsystemByName("reachability_grid")
    grid = system.GetOutputPort("reachability_grid").Eval(
        system.GetMyContextFromRoot(context)
    )
    plant = built.keep_alive[0]
    scene_graph = diagram.GetSubsystemByName("scene_graph")
    inspector = scene_graph.model_inspector()
    mux = diagram.GetSubsystemByName("position_mux")
    q = mux.get_output_port().Eval(mux.GetMyContextFromRoot(context))
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    rng = np.random.default_rng(0)
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    points = []
    for body_index in plant.GetBodyIndices(robot):
        body = plant.get_body(body_index)
        X_WB = plant.EvalBodyPoseInWorld(plant_context, body)
        for geometry_id in plant.GetCollisionGeometriesForBody(body):
            X_WG = X_WB @ inspector.GetPoseInFrame(geometry_id)
            p_GQ = random_surface_points(
                inspector.GetShape(geometry_id), 50, rng
            )
            points.append(
                p_GQ @ X_WG.rotation().matrix().T + X_WG.translation()
            )
    # Reached at t = 0 (no motion): min_time_at must be 0 exactly.
    assert np.all(grid.min_time_at(np.vstack(points)) == 0.0)
