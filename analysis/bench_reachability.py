"""Benchmark of the reachability grid (seed §3.2).

``reachability_ms``: OmniRob + LWR (10 DoF), 0.09 m, 0.5 s horizon, minimum
times, median over >= 20 random start states (each timed three times), one
core (numba kernels are
single-threaded). The seed reports 120 ms (12 Hz) on a 2013 quad-core i7.
Every key has a ``_cpu_ms`` twin: the median process (CPU) time, which the
other users of the shared machine disturb much less than wall time.
Baselines measured in the same process: the second pass's defaults
(``SECOND_PASS``: fixed polar cells centred in their cells, key
``reachability_fixed_polar_ms``), the third pass's (``THIRD_PASS``: the
last sweep with ``polar_cell_budget``, key ``reachability_third_pass_ms``;
``reachability_youbot_ms`` / ``reachability_youbot_third_pass_ms`` the
youBot, whose yaw sweep the fourth pass refines; the fourth pass's, before
the fifth's inward balls, per-shape spacing and arc marking:
``reachability_fourth_pass_ms``, ``reachability_youbot_fourth_pass_ms``,
``reachability_lwr_fourth_pass_ms``; the fifth pass's, before the last
collapse cell went from 0.06 m to 0.07 m: ``reachability_fifth_pass_ms``;
``reachability_budget40k_ms`` is the
tighter ``polar_cell_budget: 40000``), the implementation before the
second performance pass (``compute(previous=True)`` at its defaults,
``BEFORE_THIS_PASS``: sampled sweeps instead of polar ones, 0.04 m surface
samples, cell-wise x/y dilation; key
``reachability_sampled_ms``), the previous implementation
(``RobotSweepModel.compute(reference=True)`` at ``PREVIOUS_DEFAULTS``:
per-ball marking, per-level fills, shell pruning with one global radius
floor, 0.03 m internal cells, sweep spacing and last collapse), the tighter
0.03 m internal cells, the same robot in boolean mode (with and without
shell pruning), at 0.045 m, with shell pruning (off by default), with
polyline sweeps, and without the LeafSystem around it (its overhead).

  python -m closerange.analysis.bench_reachability [--states 20]
"""

import argparse
import itertools
import time

import numpy as np

from closerange.analysis.benchutil import median_wall_cpu, print_table
from closerange.analysis.reachability_robots import make_robot
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)

# Without the fifth pass (inward surface balls, per-shape spacing, arc
# marking of the last sweep) and with the last collapse cell of every pass
# from the first to the fifth: part of every earlier pass's defaults.
BEFORE_FIFTH = dict(
    inward_surface_balls=False,
    surface_stick_out=0.0,
    world_arc_marking=False,
    world_collapse_resolution=0.06,
)
# The defaults before the performance pass.
PREVIOUS_DEFAULTS = ReachabilityGridConfig(
    internal_resolution=0.03,
    sweep_spacing=0.03,
    prune_interior=True,
    polar_sweeps=False,
    surface_sample_spacing=0.04,
    **{**BEFORE_FIFTH, "world_collapse_resolution": 0.0},
)
# The defaults before the second performance pass (run with
# compute(previous=True)).
BEFORE_THIS_PASS = ReachabilityGridConfig(
    polar_sweeps=False, surface_sample_spacing=0.04, **BEFORE_FIFTH
)
# The defaults of the second performance pass (fixed polar cells centred in
# their cells), before the third (tightness) pass.
SECOND_PASS = ReachabilityGridConfig(
    polar_cell_budget=0, polar_representative="centre", **BEFORE_FIFTH
)
# The defaults of the third pass, before the fourth (last-sweep budget).
THIRD_PASS = ReachabilityGridConfig(
    world_polar_cell_budget=-1, fixed_root_world_budget=False, **BEFORE_FIFTH
)
# The defaults of the fourth pass, before the fifth.
FOURTH_PASS = ReachabilityGridConfig(**BEFORE_FIFTH)
# The defaults of the fifth pass, before the last collapse cell went from
# 0.06 m to 0.07 m.
FIFTH_PASS = ReachabilityGridConfig(world_collapse_resolution=0.06)


def _timer(robot, config, states):
    system = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    )
    context = system.CreateDefaultContext()
    port_in = system.get_positions_input_port()
    port_out = system.get_reachability_grid_output_port()
    cycle = itertools.cycle(states)

    def compute():
        port_in.FixValue(context, next(cycle))
        return port_out.Eval(context)

    return compute


def _direct_timer(robot, config, states, reference, previous=False):
    """RobotSweepModel.compute on pre-posed plant contexts (no LeafSystem)."""
    system = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    )
    plant_contexts = []
    for q in states:
        plant_context = robot.plant.CreateDefaultContext()
        robot.plant.SetPositions(plant_context, q)
        plant_contexts.append(plant_context)
    cycle = itertools.cycle(plant_contexts)
    return lambda: system.sweep_model.compute(
        next(cycle), reference=reference, previous=previous
    )


def run(num_states=20):
    rng = np.random.default_rng(2024)
    omnirob = make_robot("omnirob_lwr")
    lwr = make_robot("lwr")
    omnirob_states = [omnirob.random_state(rng) for _ in range(num_states)]
    lwr_states = [lwr.random_state(rng) for _ in range(num_states)]
    youbot = make_robot("youbot")
    youbot_states = [youbot.random_state(rng) for _ in range(num_states)]
    default = ReachabilityGridConfig()
    cases = {
        "reachability_ms": _timer(omnirob, default, omnirob_states),
        "reachability_reference_ms": _direct_timer(
            omnirob, PREVIOUS_DEFAULTS, omnirob_states, reference=True
        ),
        # Today's defaults before the second performance pass (sampled
        # sweeps, cell-wise dilation: compute(previous=True)), without the
        # LeafSystem.
        "reachability_sampled_ms": _direct_timer(
            omnirob,
            BEFORE_THIS_PASS,
            omnirob_states,
            reference=False,
            previous=True,
        ),
        "reachability_fixed_polar_ms": _timer(
            omnirob, SECOND_PASS, omnirob_states
        ),
        "reachability_third_pass_ms": _timer(
            omnirob, THIRD_PASS, omnirob_states
        ),
        "reachability_fourth_pass_ms": _timer(
            omnirob, FOURTH_PASS, omnirob_states
        ),
        "reachability_fifth_pass_ms": _timer(
            omnirob, FIFTH_PASS, omnirob_states
        ),
        "reachability_youbot_ms": _timer(youbot, default, youbot_states),
        "reachability_youbot_fourth_pass_ms": _timer(
            youbot, FOURTH_PASS, youbot_states
        ),
        "reachability_youbot_third_pass_ms": _timer(
            youbot, THIRD_PASS, youbot_states
        ),
        "reachability_budget40k_ms": _timer(
            omnirob,
            ReachabilityGridConfig(polar_cell_budget=40000),
            omnirob_states,
        ),
        "reachability_internal003_ms": _timer(
            omnirob,
            ReachabilityGridConfig(
                internal_resolution=0.03, sweep_spacing=0.03
            ),
            omnirob_states,
        ),
        "reachability_boolean_ms": _timer(
            omnirob, ReachabilityGridConfig(boolean_mode=True), omnirob_states
        ),
        "reachability_lwr_ms": _timer(lwr, default, lwr_states),
        "reachability_lwr_fourth_pass_ms": _timer(
            lwr, FOURTH_PASS, lwr_states
        ),
        "reachability_0045_ms": _timer(
            omnirob, ReachabilityGridConfig(resolution=0.045), omnirob_states
        ),
        "reachability_boolean_pruned_ms": _timer(
            omnirob,
            ReachabilityGridConfig(boolean_mode=True, prune_interior=True),
            omnirob_states,
        ),
        "reachability_pruned_ms": _timer(
            omnirob,
            ReachabilityGridConfig(prune_interior=True),
            omnirob_states,
        ),
        "reachability_polyline_ms": _timer(
            omnirob,
            ReachabilityGridConfig(sweep_polylines=True),
            omnirob_states,
        ),
        # The LeafSystem's own overhead: the same states through
        # RobotSweepModel.compute directly (plant context set outside).
        "reachability_direct_ms": _direct_timer(
            omnirob, default, omnirob_states, reference=False
        ),
    }
    results = {}
    for key, fn in cases.items():
        # Each state three times (in turn): a steadier median on the shared
        # machine.
        wall, cpu = median_wall_cpu(fn, repeats=3 * num_states, warmup=3)
        results[key] = 1e3 * wall
        results[key.replace("_ms", "_cpu_ms")] = 1e3 * cpu
    labels = {
        "reachability_ms": "OmniRob+LWR 0.09 m, min times",
        "reachability_reference_ms": "previous implementation",
        "reachability_sampled_ms": "before this pass (sampled sweeps)",
        "reachability_fixed_polar_ms": "second pass (fixed polar cells)",
        "reachability_third_pass_ms": "third pass (last-sweep budget = "
        "polar_cell_budget)",
        "reachability_fourth_pass_ms": "fourth pass (no inward balls, no "
        "arc marking)",
        "reachability_fifth_pass_ms": "fifth pass (0.06 m last collapse)",
        "reachability_youbot_ms": "youBot 0.09 m",
        "reachability_youbot_fourth_pass_ms": "youBot, fourth pass",
        "reachability_youbot_third_pass_ms": "youBot, third pass",
        "reachability_budget40k_ms": "polar_cell_budget 40000 (tighter)",
        "reachability_internal003_ms": "0.03 m internals (tighter)",
        "reachability_boolean_ms": "boolean mode",
        "reachability_lwr_ms": "LWR alone 0.09 m",
        "reachability_lwr_fourth_pass_ms": "LWR alone, fourth pass",
        "reachability_0045_ms": "OmniRob+LWR 0.045 m",
        "reachability_boolean_pruned_ms": "boolean mode, shell pruning",
        "reachability_pruned_ms": "shell pruning (prune_interior)",
        "reachability_polyline_ms": "polyline sweeps",
        "reachability_direct_ms": "without the LeafSystem",
    }
    base_cpu = results["reachability_cpu_ms"]
    rows = [
        (
            "OmniRob+LWR 0.09 m, min times: CPU [ms] vs the seed's 120",
            base_cpu,
            120.0,
            base_cpu / 120.0,
        ),
        (
            "OmniRob+LWR 0.09 m, min times: CPU [ms] vs previous",
            base_cpu,
            results["reachability_reference_cpu_ms"],
            base_cpu / results["reachability_reference_cpu_ms"],
        ),
        (
            "OmniRob+LWR 0.09 m, min times: CPU [ms] vs before this pass",
            base_cpu,
            results["reachability_sampled_cpu_ms"],
            base_cpu / results["reachability_sampled_cpu_ms"],
        ),
        (
            "OmniRob+LWR 0.09 m, min times: CPU [ms] vs the second pass",
            base_cpu,
            results["reachability_fixed_polar_cpu_ms"],
            base_cpu / results["reachability_fixed_polar_cpu_ms"],
        ),
    ]
    for key, label in labels.items():
        cpu = results[key.replace("_ms", "_cpu_ms")]
        rows.append(
            (
                f"{label}: CPU [ms] (wall {results[key]:.1f})",
                cpu,
                base_cpu,
                cpu / base_cpu,
            )
        )
    print_table(
        f"Reachability grid, median of {num_states} random states, "
        "one core (baseline: first row's CPU time unless named)",
        rows,
    )
    results.update(
        interleaved(
            {
                "OmniRob+LWR": (omnirob, omnirob_states),
                "LWR": (lwr, lwr_states),
                "youBot": (youbot, youbot_states),
            }
        )
    )
    return results


def interleaved(robots, repeats=3):
    """The defaults against the fifth, fourth and second passes, timed in
    turn on every state (CPU time), so that the machine's drifting speed
    hits all alike; the sequential keys above are exposed to it."""
    configs = {
        "default": ReachabilityGridConfig(),
        "fifth": FIFTH_PASS,
        "fourth": FOURTH_PASS,
        "second": SECOND_PASS,
    }
    rows, results = [], {}
    for label, (robot, states) in robots.items():
        models = {
            key: ReachabilityGridSystem(
                robot.plant, robot.scene_graph, [robot.instance], config
            ).sweep_model
            for key, config in configs.items()
        }
        context = robot.plant.CreateDefaultContext()
        times = {key: [] for key in configs}
        for q in states:
            robot.plant.SetPositions(context, q)
            for _ in range(repeats):
                for key, model in models.items():
                    begin = time.process_time()
                    model.compute(context)
                    times[key].append(time.process_time() - begin)
        median = {
            key: 1e3 * float(np.median(value[repeats:]))
            for key, value in times.items()
        }
        for key in configs:
            results[f"reachability_interleaved_{label}_{key}_cpu_ms"] = median[
                key
            ]
        rows.append(
            (
                f"{label}: defaults vs fourth pass, CPU [ms]",
                median["default"],
                median["fourth"],
                median["default"] / median["fourth"],
            )
        )
        rows.append(
            (
                f"{label}: fifth pass (0.06 m last collapse) vs fourth "
                "pass, CPU [ms]",
                median["fifth"],
                median["fourth"],
                median["fifth"] / median["fourth"],
            )
        )
        rows.append(
            (
                f"{label}: second pass vs fourth pass, CPU [ms]",
                median["second"],
                median["fourth"],
                median["second"] / median["fourth"],
            )
        )
    print_table(
        "Interleaved (each state timed with every configuration in "
        f"turn, {repeats}x): baseline the fourth pass",
        rows,
    )
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=20)
    run(parser.parse_args().states)
