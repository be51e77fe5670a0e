"""Record a close-range monitor run, replay the bag, compare the logs.

For the shipped ``close_range_monitor`` (6 s, full-size cameras) and for
the same scenario with the fusion and close-range periods at exactly the
cameras' 1/30 s (the shipped 0.0333333333 s comes within 1 ns of the
camera instants for the first frames, and the bag's stamps are integer
nanoseconds). Per logged signal: the samples where live and replay differ
and the largest difference.

  python -m closerange.analysis.recording_round_trip [--duration S]
  python -m closerange.analysis.evidence recording_round_trip
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from closerange.diagrams.recording import replay_scenario
from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario

KEYS = (
    "min_distance",
    "n_occupied",
    "n_occluded",
    "coverage",
    "sensor_fault",
    "true_distance",
    "q_robot",
)


def round_trip(scenario_path, work, duration=None):
    """(live log, replay log) of one recorded and replayed run."""
    work = Path(work)
    live = run_scenario(
        scenario_path,
        work / "live",
        duration=duration,
        progress=False,
        record=work / "run.mcap",
    )
    replay = replay_scenario(
        work / "run", scenario_path, work / "replay", progress=False
    )
    return live.log, replay.log


def differences(a, b):
    """{key: (samples differing, samples, max |difference|)} over the
    samples both logs have."""
    n = min(len(a["t"]), len(b["t"]))
    out = {}
    for key in KEYS:
        x, y = a[key][:n], b[key][:n]
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        rows = ~np.all(same, axis=1)
        both = np.isfinite(x) & np.isfinite(y)
        diff = np.abs(np.where(both & ~same, x - y, 0.0))
        out[key] = (int(rows.sum()), n, float(diff.max()) if n else 0.0)
    return out


def exact_period_variant(path):
    """The shipped scenario with fusion and close range at 1/30 s."""
    module, scenario = load_scenario("close_range_monitor")
    scenario.octree.update_period = 1.0 / 30.0
    scenario.reachability_period = 1.0 / 30.0
    Path(path).write_text(yaml_dump_typed(scenario))
    return path


def table(results):
    lines = [
        "| signal | "
        + " | ".join(
            f"{name}: samples differing, max diff" for name in results
        )
        + " |",
        "|---|" + "---|" * len(results),
    ]
    for key in KEYS:
        cells = []
        for diff in results.values():
            rows, n, worst = diff[key]
            cells.append(f"{rows} of {n}, {worst:.2g}")
        lines.append(f"| `{key}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run_all(duration=None):
    results = {}
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        variants = {
            "shipped (fusion 0.0333333333 s)": "close_range_monitor",
            "fusion and close range at 1/30 s": exact_period_variant(
                work / "exact.yaml"
            ),
        }
        for k, (name, scenario) in enumerate(variants.items()):
            a, b = round_trip(scenario, work / f"v{k}", duration)
            results[name] = differences(a, b)
    return results


def evidence(context, duration=3.0):
    """Evidence producer of block ``recording_round_trip``
    (docs/recording.md): the first ``duration`` [s] of each run."""
    return (
        f"First {duration:g} s of each run, live against replayed:\n\n"
        + table(run_all(duration))
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=None)
    args = parser.parse_args(argv)
    print(table(run_all(args.duration)))


if __name__ == "__main__":
    main()
