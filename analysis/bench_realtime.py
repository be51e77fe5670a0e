"""How fast the demo simulates: simulated seconds per wall second.

The demo diagram (``close_range_monitor``: two 640×480 Kinects at 30 Hz,
two lasers, the whole monitor) is built headless (no Meshcat, no replay)
and simulated for ``duration`` seconds after ``warmup`` seconds that are
not timed (first renders, caches). Keys:

* ``realtime_factor``: simulated s / wall s (≥ 1: faster than real time);
* ``realtime_factor_cpu``: simulated s / process CPU s (the steadier
  figure on a shared machine; above the wall figure when other processes
  take the cores, below it when threads run in parallel).

  python -m closerange.analysis.bench_realtime [--duration 2]
"""

import argparse
import time

from pydrake.systems.analysis import Simulator

from closerange.analysis.benchutil import print_table

WARMUP = 0.2  # [s] simulated, untimed
DURATION = 2.0  # [s] simulated, timed


def run(duration=DURATION, warmup=WARMUP):
    from closerange.diagrams.scenario import load_scenario

    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    built = module.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(warmup)
    w0, c0 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(warmup + duration)
    wall = time.perf_counter() - w0
    cpu = time.process_time() - c0
    result = {
        "realtime_factor": duration / wall,
        "realtime_factor_cpu": duration / cpu,
        "realtime_wall_s": wall,
        "realtime_simulated_s": duration,
    }
    print_table(
        f"close_range_monitor headless, {duration:g} s simulated",
        list(result.items()),
        columns=("key", "value"),
    )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=DURATION)
    run(parser.parse_args().duration)
