"""The close_range_monitor scenario end to end (short run): it builds from
its YAML, logs the documented keys, and its .bt export holds O(t)."""

import numpy as np
import pytest

from closerange.diagrams.runner import run_scenario

KEYS = (
    "t",
    "min_distance",
    "closest_body",
    "closest_points_W",
    "per_body_distance",
    "true_distance",
    "n_occupied",
    "n_occluded",
    "coverage",
    "sensor_fault",
    "q_robot",
    "q_human",
    "per_body_names",
    "sensor_names",
    "body_indices",
)


def test_scenario_runs_logs_keys_and_exports_bt(tmp_path):
    octomap = pytest.importorskip("octomap")
    from closerange.diagrams.scenario import resolve_scenario_path

    # The shipped scenario, exporting every fused tree.
    text = resolve_scenario_path("close_range_monitor").read_text()
    assert "export_bt: last" in text
    yaml = tmp_path / "close_range_monitor_every_frame.yaml"
    yaml.write_text(text.replace("export_bt: last", "export_bt: every_frame"))
    result = run_scenario(
        yaml, tmp_path, duration=0.12, progress=False, plots=True
    )
    log = result.log
    for key in KEYS:
        assert key in log, key
    n = len(log["t"])
    assert log["sensor_fault"].shape == (n, 4)
    # After the first fusion every sensor has fresh data.
    assert np.all(log["sensor_fault"][log["t"] > 0.05] == 0)
    assert np.all(log["n_occupied"][log["t"] > 0.05] > 0)
    d = log["min_distance"][log["t"] > 0.05, 0]
    assert np.all(np.isfinite(d)) and np.all(d >= 0)
    # The closest point pair is as far apart as the reported distance.
    p = log["closest_points_W"][log["t"] > 0.05]
    np.testing.assert_allclose(
        np.linalg.norm(p[:, :3] - p[:, 3:], axis=1), d, atol=1e-6
    )
    tree = octomap.OcTree(0.1)
    assert tree.readBinary(str(tmp_path / "octree_last.bt").encode())
    occupied = sum(
        1
        for leaf in tree.begin_leafs()
        if tree.isNodeOccupied(leaf)
        for _ in range(int(round(leaf.getSize() / 0.09)) ** 3)
    )
    assert occupied == log["final_n_obstacle_leaves"][0] > 0
    assert (tmp_path / "close_range_distance.png").exists()
    # One .bt per fusion (every 1/30 s from t = 0), the last one the final
    # tree.
    names = sorted(p.name for p in (tmp_path / "bt").iterdir())
    assert names == [
        "octree_0000_0.000.bt",
        "octree_0001_0.033.bt",
        "octree_0002_0.067.bt",
        "octree_0003_0.100.bt",
    ]
    last = (tmp_path / "bt" / names[-1]).read_bytes()
    assert last == (tmp_path / "octree_last.bt").read_bytes()


def test_held_close_range_covers_the_full_horizon_at_every_fusion():
    """The fuser reads a reachability grid up to one reachability_period
    old; that grid must still reach T = reachability.time_horizon beyond
    the instant it is used at: grid.time + grid.time_horizon >= t + T.
    And it must contain the grid computed fresh at that instant with the
    horizon T (what a grid recomputed at every fusion would give): every
    state x(t) was reached from x(t0), so R(x(t), T) lies in
    R(x(t0), T + (t - t0)) (the reference: the same sweep model at the
    fusion's own positions)."""
    from pydrake.systems.analysis import Simulator

    from closerange.diagrams.runner import make_meshcat
    from closerange.diagrams.scenario import load_scenario
    from closerange.systems.reachability.reachability_grid import (
        ReachabilityGridSystem,
    )

    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    built = module.build(scenario, make_meshcat())
    diagram = built.diagram
    fuser = diagram.GetSubsystemByName("octree_fuser")
    reach = diagram.GetSubsystemByName("reachability")
    plant = built.keep_alive[0]
    fresh = ReachabilityGridSystem(
        plant,
        diagram.GetSubsystemByName("scene_graph"),
        [plant.GetModelInstanceByName(scenario.robot_instance)],
        scenario.reachability,
    ).sweep_model
    plant_context = plant.CreateDefaultContext()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    T = scenario.reachability.time_horizon
    ages, fresh_cells = [], 0
    period = scenario.octree.update_period
    # Every fusion over the first 0.35 s (the arm and the base move), read
    # just after it: between and at grid samples.
    for t in np.arange(1, 11) * period + 1e-4:
        simulator.AdvanceTo(t)
        grid = fuser.GetInputPort("close_range").Eval(
            fuser.GetMyContextFromRoot(root)
        )
        ages.append(t - grid.time)
        assert grid.time + grid.time_horizon >= t + T - 1e-9, (t, grid.time)
        q = reach.GetInputPort("positions").Eval(
            reach.GetMyContextFromRoot(root)
        )
        plant.SetPositions(plant_context, q)
        now = fresh.compute(plant_context, time=t)
        assert now.resolution == grid.resolution  # one lattice in W
        held = {tuple(c) for c in grid.cell_index(grid.reachable_cells()[0])}
        cells = now.cell_index(now.reachable_cells()[0])
        missing = [tuple(c) for c in cells if tuple(c) not in held]
        assert not missing, (t, len(missing), len(cells))
        fresh_cells += len(cells)
    assert max(ages) > 0.5 * scenario.reachability_period  # grids were held
    assert fresh_cells > 0
