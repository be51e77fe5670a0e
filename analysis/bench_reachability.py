"""Benchmark of the reachability grid (seed §3.2, issue 4).

``reachability_ms``: OmniRob + LWR (10 DoF), 0.09 m, 0.5 s horizon, minimum
times, median over >= 20 random start states, one core (numba kernels are
single-threaded). The seed reports 120 ms (12 Hz) on a 2013 quad-core i7.
Baselines measured in the same process: the same robot in boolean mode, at
0.045 m, without shell pruning (every collapsed cell swept), with polyline
instead of sampled sweeps (tighter), and without the LeafSystem around it (its
overhead).

  python -m analysis.bench_reachability [--states 20]
"""

import argparse
import itertools

import numpy as np

from analysis.benchutil import median_time, print_table
from analysis.reachability_robots import make_robot
from systems.reachability import ReachabilityGridConfig, \
    ReachabilityGridSystem


def _timer(robot, config, states):
    system = ReachabilityGridSystem(robot.plant, robot.scene_graph,
                                    [robot.instance], config)
    context = system.CreateDefaultContext()
    port_in = system.get_positions_input_port()
    port_out = system.get_reachability_grid_output_port()
    cycle = itertools.cycle(states)

    def compute():
        port_in.FixValue(context, next(cycle))
        return port_out.Eval(context)
    return compute


def run(num_states=20):
    rng = np.random.default_rng(2024)
    omnirob = make_robot("omnirob_lwr")
    lwr = make_robot("lwr")
    omnirob_states = [omnirob.random_state(rng) for _ in range(num_states)]
    lwr_states = [lwr.random_state(rng) for _ in range(num_states)]
    cases = {
        "reachability_ms": (omnirob, ReachabilityGridConfig(),
                            omnirob_states),
        "reachability_boolean_ms": (
            omnirob, ReachabilityGridConfig(boolean_mode=True),
            omnirob_states),
        "reachability_lwr_ms": (lwr, ReachabilityGridConfig(), lwr_states),
        "reachability_0045_ms": (
            omnirob, ReachabilityGridConfig(resolution=0.045),
            omnirob_states),
        "reachability_unpruned_ms": (
            omnirob, ReachabilityGridConfig(prune_interior=False),
            omnirob_states),
        "reachability_polyline_ms": (
            omnirob, ReachabilityGridConfig(sweep_polylines=True),
            omnirob_states),
    }
    results = {}
    for key, (robot, config, states) in cases.items():
        results[key] = 1e3 * median_time(_timer(robot, config, states),
                                         repeats=len(states), warmup=5)
    # The LeafSystem's own overhead: the same states through
    # RobotSweepModel.compute directly (plant context set outside the timer).
    system = ReachabilityGridSystem(omnirob.plant, omnirob.scene_graph,
                                    [omnirob.instance],
                                    ReachabilityGridConfig())
    plant_contexts = []
    for q in omnirob_states:
        plant_context = omnirob.plant.CreateDefaultContext()
        omnirob.plant.SetPositions(plant_context, q)
        plant_contexts.append(plant_context)
    cycle = itertools.cycle(plant_contexts)
    results["reachability_direct_ms"] = 1e3 * median_time(
        lambda: system.sweep_model.compute(next(cycle)),
        repeats=num_states, warmup=2)
    base = results["reachability_ms"]
    rows = [
        ("OmniRob+LWR 0.09 m, min times [ms]", base, 120.0, base / 120.0),
        ("OmniRob+LWR boolean mode [ms]", results["reachability_boolean_ms"],
         base, results["reachability_boolean_ms"] / base),
        ("LWR alone 0.09 m [ms]", results["reachability_lwr_ms"], base,
         results["reachability_lwr_ms"] / base),
        ("OmniRob+LWR 0.045 m [ms]", results["reachability_0045_ms"], base,
         results["reachability_0045_ms"] / base),
        ("OmniRob+LWR no shell pruning [ms]",
         results["reachability_unpruned_ms"], base,
         results["reachability_unpruned_ms"] / base),
    ]
    rows.append(("OmniRob+LWR polyline sweeps [ms]",
                 results["reachability_polyline_ms"], base,
                 results["reachability_polyline_ms"] / base))
    rows.append(("OmniRob+LWR without the LeafSystem [ms]",
                 results["reachability_direct_ms"], base,
                 results["reachability_direct_ms"] / base))
    print_table(f"Reachability grid, median of {num_states} random states "
                "(first row's baseline: the seed's 120 ms; others: first "
                "row)", rows)
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=20)
    run(parser.parse_args().states)
