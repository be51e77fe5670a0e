"""Throughput of ``closerange validate`` on this machine: samples per hour
of the randomized monitor scenario (``close_range_monitor_random``, 6 s
simulated per sample, headless: no replay, no Meshcat), through the local
process pool with one worker per core, as a user runs it (worker start-up,
every sample's build, simulation, metrics and the results file included).

Peer, same process: the same first sample simulated serially in this
process (``simulate_sample``: no pool, no worker start-up, the same build
and metrics), as samples per hour of one core. ``pool_efficiency`` is the
pool's rate over (workers x the peer's rate): 1 when the workers scale
perfectly, less when they share cores with other work or with each other.

Keys: ``validate_samples_per_hour`` (the pool), ``serial_samples_per_hour``
(the peer), ``pool_efficiency``, per-sample medians from the pool's
records ``sample_build_s``, ``sample_sim_wall_s``, ``sample_cpu_s``, and
``workers``. The machine is shared: wall-time figures are noisy.

  python -m closerange.analysis.bench_validate [--samples-per-worker 2]
      [--duration 6]
"""

import argparse
import os
import statistics
import tempfile
import time

from closerange.analysis.benchutil import print_table

SCENARIO = "close_range_monitor_random"
DURATION = 6.0  # [s] simulated per sample


def measure(samples_per_worker=2, duration=DURATION, workers=None):
    from closerange.diagrams.validate import (
        prepare,
        run_validation,
        simulate_sample,
    )

    workers = int(workers or os.cpu_count() or 1)
    n = samples_per_worker * workers
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = run_validation(
            SCENARIO,
            n,
            out,
            workers=workers,
            duration=duration,
            progress=False,
            report=False,
        )
        pool_wall = time.perf_counter() - start
    ok = [r for r in result.records if r["status"] == "ok"]
    if len(ok) != n:
        errors = [r.get("error") for r in result.records if r not in ok]
        raise RuntimeError(f"bench_validate: samples failed: {errors}")

    _, setup = prepare(SCENARIO, duration)
    start = time.perf_counter()
    simulate_sample(setup.diagram, setup.scenario_yaml, 0, setup.duration)
    serial_wall = time.perf_counter() - start

    pool_rate = 3600.0 * n / pool_wall
    serial_rate = 3600.0 / serial_wall
    return {
        "validate_samples_per_hour": pool_rate,
        "serial_samples_per_hour": serial_rate,
        "pool_efficiency": pool_rate / (workers * serial_rate),
        "sample_build_s": statistics.median(r["build_time_s"] for r in ok),
        "sample_sim_wall_s": statistics.median(r["wall_time_s"] for r in ok),
        "sample_cpu_s": statistics.median(r["cpu_time_s"] for r in ok),
        "workers": float(workers),
    }


def _print(results, duration):
    print_table(
        f"closerange validate {SCENARIO}, {duration:g} s per sample "
        "(peer: the same sample serially in this process)",
        [
            (
                "samples per hour",
                results["validate_samples_per_hour"],
                results["serial_samples_per_hour"],
                results["pool_efficiency"],
            ),
            ("workers", results["workers"], 1, ""),
            ("sample build [s]", results["sample_build_s"], "", ""),
            (
                "sample simulation wall [s]",
                results["sample_sim_wall_s"],
                "",
                "",
            ),
            ("sample simulation CPU [s]", results["sample_cpu_s"], "", ""),
        ],
        columns=("metric", "pool", "serial peer", "efficiency"),
    )


def run():
    results = measure()
    _print(results, DURATION)
    return results


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples-per-worker", type=int, default=2)
    parser.add_argument("--duration", type=float, default=DURATION)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    results = measure(args.samples_per_worker, args.duration, args.workers)
    _print(results, args.duration)


if __name__ == "__main__":
    main()
