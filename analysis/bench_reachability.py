"""Benchmark of the reachability grid (seed §3.2).

``reachability_ms``: the OmniRob + LWR (10 DoF), 0.09 m cells, 0.5 s
horizon, minimum times, evaluated through the ``ReachabilityGridSystem``'s
output port as a diagram does (the plant context posed from the input
positions, then the grid), median over 20 random start states, each timed
three times, one core (the numba kernels are single-threaded). The seed
reports 120 ms (12 Hz) on a 2013 quad-core i7. Every key has a ``_cpu_ms``
twin: the median process (CPU) time, which the other users of a shared
machine disturb much less than wall time.

The peer, on the identical states in the same process and interleaved with
it: ``reachability_direct_ms``, the same computation called directly
(``RobotSweepModel.compute`` on pre-posed plant contexts, no system, no
cache), i.e. the system's own overhead. The other keys time the same system
on the other robots (the LWR alone, the youBot; robots no one here tuned
for: ``reachability_iiwa_ms``, the iiwa 14 with mesh collision everywhere,
``reachability_ur3e_ms``, the UR3e with cylinder collision, and its sphere
variant), in boolean mode and at 0.045 m.

``reachability_iiwa_tightness``, ``reachability_ur3e_tightness`` (and
``reachability_ur3e_spheres_tightness``): the largest, over the four start
states of ``closerange.analysis.reachability_tightness``, of the grid's
cells over the cells the converged Monte Carlo reference reaches
(deterministic given the reference, which is cached under
``out/reachability_reference`` and built on first use: a few minutes).
The third-party keys are left out where ../shared is absent.

  python -m closerange.analysis.bench_reachability [--states 20]

docs/reachability.md shows the keys of ``out/bench.json`` (block
``reachability_timing``, written by ``make evidence``).
"""

import argparse
import itertools
import time

import numpy as np
import pytest

from closerange.analysis.benchutil import print_table
from closerange.analysis.reachability_tightness import tightness
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)
from tests.fixtures.reachability_robots import make_robot

SEED_MS = 120.0


def _system_timer(robot, config, states):
    """One output-port evaluation per call, cycling through the states."""
    system = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    )
    context = system.CreateDefaultContext()
    port_in = system.GetInputPort("positions")
    port_out = system.GetOutputPort("reachability_grid")
    cycle = itertools.cycle(states)

    def compute():
        port_in.FixValue(context, next(cycle))
        return port_out.Eval(context)

    return compute


def _direct_timer(robot, config, states):
    """RobotSweepModel.compute on pre-posed plant contexts (no system)."""
    model = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    ).sweep_model
    plant_contexts = []
    for q in states:
        plant_context = robot.plant.CreateDefaultContext()
        robot.plant.SetPositions(plant_context, q)
        plant_contexts.append(plant_context)
    cycle = itertools.cycle(plant_contexts)
    return lambda: model.compute(next(cycle))


def interleaved(timers, calls, warmup=3):
    """(median wall, median CPU) [s] per key of ``timers`` (functions of no
    argument), calling them in turn ``calls`` times each after ``warmup``
    untimed rounds, so the machine's drifting speed hits all alike."""
    for _ in range(warmup):
        for fn in timers.values():
            fn()
    wall = {key: [] for key in timers}
    cpu = {key: [] for key in timers}
    for _ in range(calls):
        for key, fn in timers.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            cpu[key].append(time.process_time() - c0)
            wall[key].append(time.perf_counter() - w0)
    return {
        key: (float(np.median(wall[key])), float(np.median(cpu[key])))
        for key in timers
    }


THIRD_PARTY = {
    # bench key stem: robot
    "iiwa": "iiwa14_mesh",
    "ur3e": "ur3e_cylinders",
    "ur3e_spheres": "ur3e_spheres",
}


def run(num_states=20):
    rng = np.random.default_rng(2024)
    robots = {name: make_robot(name) for name in ("omnirob_lwr", "lwr")}
    robots["youbot"] = make_robot("youbot")
    third_party = {}
    for key, name in THIRD_PARTY.items():
        try:
            third_party[key] = robots[name] = make_robot(name)
        except pytest.skip.Exception as why:
            print(f"bench_reachability: {name} skipped ({why})")
    states = {
        name: [robot.random_state(rng) for _ in range(num_states)]
        for name, robot in robots.items()
    }
    default = ReachabilityGridConfig()
    omnirob = robots["omnirob_lwr"]
    cases = {
        "reachability_ms": (
            "OmniRob+LWR 0.09 m, min times (system)",
            _system_timer(omnirob, default, states["omnirob_lwr"]),
        ),
        "reachability_direct_ms": (
            "peer: the same, RobotSweepModel.compute directly",
            _direct_timer(omnirob, default, states["omnirob_lwr"]),
        ),
        "reachability_boolean_ms": (
            "OmniRob+LWR, boolean mode",
            _system_timer(
                omnirob,
                ReachabilityGridConfig(boolean_mode=True),
                states["omnirob_lwr"],
            ),
        ),
        "reachability_0045_ms": (
            "OmniRob+LWR at 0.045 m",
            _system_timer(
                omnirob,
                ReachabilityGridConfig(resolution=0.045),
                states["omnirob_lwr"],
            ),
        ),
        "reachability_lwr_ms": (
            "LWR alone",
            _system_timer(robots["lwr"], default, states["lwr"]),
        ),
        "reachability_youbot_ms": (
            "youBot",
            _system_timer(robots["youbot"], default, states["youbot"]),
        ),
    }
    for key, robot in third_party.items():
        cases[f"reachability_{key}_ms"] = (
            robot.name,
            _system_timer(robot, default, states[robot.name]),
        )
    # Each state three times (in turn): a steadier median.
    timing = interleaved(
        {key: fn for key, (_, fn) in cases.items()}, calls=3 * num_states
    )
    results = {}
    for key, (wall, cpu) in timing.items():
        results[key] = 1e3 * wall
        results[key.replace("_ms", "_cpu_ms")] = 1e3 * cpu
    base = results["reachability_cpu_ms"]
    rows = [
        (
            "OmniRob+LWR 0.09 m: CPU [ms] vs the seed's 120 ms",
            base,
            SEED_MS,
            base / SEED_MS,
        )
    ]
    for key, (label, _) in cases.items():
        cpu = results[key.replace("_ms", "_cpu_ms")]
        rows.append(
            (
                f"{label}: CPU [ms] (wall {results[key]:.1f})",
                cpu,
                base,
                cpu / base,
            )
        )
    print_table(
        f"Reachability grid, 0.5 s horizon, median of {num_states} random "
        "states x 3, all keys interleaved, one core (baseline: "
        "reachability_ms CPU unless named)",
        rows,
    )
    rows = []
    for key, robot in third_party.items():
        ratios = [row[4] for row in tightness(robot)]
        results[f"reachability_{key}_tightness"] = max(ratios)
        rows.append((f"{robot.name}: largest ratio", max(ratios), 1.6))
    if rows:
        print_table(
            "Grid cells / converged Monte Carlo reached cells, four start "
            "states (target 1.6)",
            rows,
            columns=("metric", "value", "target"),
        )
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=20)
    args = parser.parse_args()
    run(args.states)
