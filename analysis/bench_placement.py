"""Benchmark of the placement objective: one coverage evaluation of the
close-range monitor scenario's sensor set (2 Kinects 640 x 480 + 2 lasers)
at one instant of its motion, render and per-sensor sets included, and as
the peer the monitor's fuser (ObstacleOctreeFuser.sensor_flags + fuse, the
production kernels, serial) on the identical rays, without rendering."""

import numpy as np
from pydrake.math import RigidTransform

from closerange.analysis.benchutil import median_wall_cpu, print_table
from closerange.diagrams.place import PlacementScene
from closerange.diagrams.scenario import load_scenario
from closerange.systems.mapping.obstacle_octree import ObstacleOctreeFuser
from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.placement.coverage import coverage_shares


def run(repeats=5):
    _, scenario = load_scenario("close_range_monitor")
    scene = PlacementScene(scenario, "observed")
    sensors = scenario.cameras + scenario.lasers
    C = scene.pose_at(3.0)

    def evaluate():
        return coverage_shares(scene.observed(sensors), C)

    wall, cpu = median_wall_cpu(evaluate, repeats=repeats)
    # The peer: the same rays through the monitor's fuser.
    query = scene.scene_graph.get_query_output_port().Eval(
        scene.scene_graph.GetMyContextFromRoot(scene.context)
    )
    ev = scene.evaluator
    X_BW = ev.X_WB(scene.plant_context).inverse()
    rays = []
    for s in sensors:
        if isinstance(s, DepthCameraConfig):
            r, X_WS = ev.camera_rays(query, scene.plant_context, s)
        else:
            r, X_WS = ev.laser_rays(query, scene.plant_context, s)
        rays.append((r, RigidTransform(X_BW @ X_WS)))
    fuser = ObstacleOctreeFuser(scenario.octree)

    def fuse():
        flags = np.stack(
            [fuser.sensor_flags(i, r, X)[0] for i, (r, X) in enumerate(rays)]
        )
        fault = np.zeros(len(rays), np.int64)
        return fuser.fuse(flags, fault, C, False, RigidTransform(), 0.0)

    peer_wall, peer_cpu = median_wall_cpu(fuse, repeats=repeats)
    rows = [
        ("coverage_eval_ms", 1e3 * wall, 1e3 * peer_wall, wall / peer_wall),
        ("coverage_eval_cpu_ms", 1e3 * cpu, 1e3 * peer_cpu, cpu / peer_cpu),
    ]
    print_table(
        "placement objective: 4 sensors, one instant (baseline: the "
        "fuser's sets + fusion on the same rays, serial, no render)",
        rows,
    )
    return {
        "coverage_eval_ms": 1e3 * wall,
        "coverage_eval_cpu_ms": 1e3 * cpu,
        "coverage_fuser_peer_ms": 1e3 * peer_wall,
    }


if __name__ == "__main__":
    run()
