"""The close-range monitor's cycle, timed where it runs.

The demo diagram (``close_range_monitor``: two Kinects, two lasers) is
built headless inside :class:`~closerange.analysis.callback_timing.
CallbackTimers` and simulated one fusion period (1/30 s) at a time; each
period is one cycle. Every callback of the monitor's Python systems is
timed exclusively (see callback_timing) and charged to a stage:

* ``camera_self_filter`` / ``laser_self_filter``: the robot classifiers
  (their robot-only renders included);
* ``camera_sets`` / ``laser_sets``: the fuser's per-sensor occupied /
  occluded / free sets (``sensor_flags``);
* ``fusion``: the rest of the fuser (the fused O(t) in C(t));
* ``reachability``: the grid C(t) (``ReachabilityGridSystem``);
* ``distance``: robot ↔ O(t) (``ObstacleDistance``);
* ``glue``: every other monitor system in Python (poses, position holds
  and muxes, scan → rays).

Not charged (the simulated world and its sensors, what a robot gets from
its drivers): the camera and laser simulation (renders, KinectNoise,
LaserScanner), the scripted motion, the ground-truth distance, drawing.
``cycle`` is the sum of the stages per period. Keys per leaf size
(``""`` 0.09 m, ``"_5cm"`` 0.05 m): ``cycle{s}_ms`` (median wall),
``cycle{s}_p99_ms``, ``cycle{s}_mean_ms``, ``cycle{s}_cpu_ms`` and
``cycle{s}_cpu_p99_ms`` (process CPU: steadier on a shared machine), and
per stage ``cycle{s}_<stage>_ms`` / ``_cpu_ms`` (means over the cycles,
so the stages sum to ``cycle{s}_mean_ms``); ``s`` + ``"_2threads"``: the
same with the fuser's ``sensor_threads: 2`` (each sensor's sets on its own
thread; process CPU then counts both threads). The timers cost about 1 µs
per timed call.

  python -m closerange.analysis.monitor_cycle [--start 2.0] [--end 3.0]
"""

import argparse
import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from closerange.analysis.benchutil import print_table
from closerange.analysis.callback_timing import CallbackTimers

STAGES = (
    "camera_self_filter",
    "laser_self_filter",
    "camera_sets",
    "laser_sets",
    "fusion",
    "reachability",
    "distance",
    "glue",
)
# System types that simulate the world or draw it: not the monitor.
NOT_MONITOR = {
    "KinectNoise",
    "SimulationClock",
    "LaserScanner",
    "GroundTruthDistance",
    "CloseRangeMeshcatDrawer",
    "ReachabilityGridVisualizer",
    "CloudDrawer",
    "OctreeBtWriter",
}
LEAF_SIZES = {"": 0.09, "_5cm": 0.05}


def stage_of(key):
    """The stage a timed call ``(type, method, system)`` is charged to, or
    None (not the monitor). The fuser's per-sensor sets are split off by
    :func:`measure`."""
    type_name, method, _ = key
    if type_name in NOT_MONITOR:
        return None
    if type_name == "_DepthClassifier":
        return "camera_self_filter"
    if type_name == "_ScanClassifier":
        return "laser_self_filter"
    if type_name == "ObstacleOctreeFuser":
        # With sensor_threads > 1 the sensors' sets run on threads inside
        # sensors_flags (untimed there): its time is the sets' wall time,
        # the lasers' (a few % of it) included.
        return "camera_sets" if method == "sensors_flags" else "fusion"
    if type_name == "ReachabilityGridSystem":
        return "reachability"
    if type_name == "ObstacleDistance":
        return "distance"
    return "glue"


def measure(leaf_size=0.09, start=2.0, end=3.0, sensor_threads=None):
    """Per-cycle stage times over the fusion periods in [start, end) of the
    demo at ``leaf_size`` (and the fuser's ``sensor_threads``; None: the
    scenario's): (stage → wall s per cycle, stage → process CPU s per
    cycle)."""
    from closerange.diagrams.scenario import load_scenario

    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    scenario.octree = dataclasses.replace(scenario.octree, leaf_size=leaf_size)
    if sensor_threads is not None:
        scenario.octree = dataclasses.replace(
            scenario.octree, sensor_threads=sensor_threads
        )
    camera_names = {c.name for c in scenario.cameras}
    period = scenario.octree.update_period
    with CallbackTimers() as timers:
        built = module.build(scenario, None)
        fuser = built.diagram.GetSubsystemByName("octree_fuser")
        sensor_names = [s.name for s in scenario.octree.sensors]
        original = type(fuser).sensor_flags
        charged = {"camera_sets": 0.0, "laser_sets": 0.0}
        charged_cpu = {"camera_sets": 0.0, "laser_sets": 0.0}

        def sensor_flags(self, i, *args, **kwargs):
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return original(self, i, *args, **kwargs)
            finally:
                kind = (
                    "camera_sets"
                    if sensor_names[i] in camera_names
                    else "laser_sets"
                )
                charged[kind] += time.perf_counter() - w0
                charged_cpu[kind] += time.process_time() - c0

        type(fuser).sensor_flags = sensor_flags
        try:
            simulator = Simulator(built.diagram)
            simulator.Initialize()
            simulator.AdvanceTo(start)
            timers.take()
            for kind in charged:
                charged[kind] = charged_cpu[kind] = 0.0
            walls = {stage: [] for stage in STAGES}
            cpus = {stage: [] for stage in STAGES}
            t = start
            while t < end - 1e-9:
                t += period
                simulator.AdvanceTo(t)
                wall = dict.fromkeys(STAGES, 0.0)
                cpu = dict.fromkeys(STAGES, 0.0)
                for key, (w, c, _) in timers.take().items():
                    stage = stage_of(key)
                    if stage is not None:
                        wall[stage] += w
                        cpu[stage] += c
                # sensor_flags ran inside the fuser's update (and calls no
                # timed system): move its time from fusion to the sets.
                for kind in charged:
                    wall["fusion"] -= charged[kind]
                    wall[kind] += charged[kind]
                    cpu["fusion"] -= charged_cpu[kind]
                    cpu[kind] += charged_cpu[kind]
                    charged[kind] = charged_cpu[kind] = 0.0
                for stage in STAGES:
                    walls[stage].append(wall[stage])
                    cpus[stage].append(cpu[stage])
        finally:
            type(fuser).sensor_flags = original
    return (
        {s: np.array(v) for s, v in walls.items()},
        {s: np.array(v) for s, v in cpus.items()},
    )


def run(start=2.0, end=3.0):
    result = {}
    runs = [(suffix, h, None) for suffix, h in LEAF_SIZES.items()]
    # The same cycle with the sensors' sets on two threads (A/B).
    runs += [(f"{suffix}_2threads", h, 2) for suffix, h in LEAF_SIZES.items()]
    for suffix, h, threads in runs:
        walls, cpus = measure(h, start, end, threads)
        cycle = sum(walls.values())
        cycle_cpu = sum(cpus.values())
        key = f"cycle{suffix}"
        result[f"{key}_ms"] = float(np.median(cycle)) * 1e3
        result[f"{key}_p99_ms"] = float(np.percentile(cycle, 99)) * 1e3
        result[f"{key}_mean_ms"] = float(np.mean(cycle)) * 1e3
        result[f"{key}_cpu_ms"] = float(np.median(cycle_cpu)) * 1e3
        result[f"{key}_cpu_p99_ms"] = float(np.percentile(cycle_cpu, 99)) * 1e3
        result[f"{key}_cycles"] = float(len(cycle))
        # Stage means: they sum to cycle_mean_ms (medians would not).
        for stage in STAGES:
            result[f"{key}_{stage}_ms"] = float(np.mean(walls[stage])) * 1e3
            result[f"{key}_{stage}_cpu_ms"] = float(np.mean(cpus[stage])) * 1e3
    print_table(
        "close-range monitor cycle in the running demo diagram (per "
        "1/30 s fusion period; cycle median/p99, stages mean)",
        list(result.items()),
        columns=("key", "value"),
    )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--start", type=float, default=2.0)
    parser.add_argument("--end", type=float, default=3.0)
    args = parser.parse_args()
    run(args.start, args.end)
