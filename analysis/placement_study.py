"""Sensor placement on the OmniRob + LWR (docs/placement.md): runs
``closerange place close_range_monitor --mounts
diagrams/scenarios/placement/omnirob_lwr_mounts.yaml`` and tabulates the
coverage of C(t) per sensor count against the scenario's own sensors.

    python -m closerange.analysis.placement_study [--out DIR]
"""

import argparse
import shutil
from pathlib import Path

import numpy as np

from closerange.diagrams.place import PlacementScene, place
from closerange.diagrams.scenario import load_scenario
from closerange.systems.placement.greedy import shares

ROOT = Path(__file__).resolve().parents[1]
MOUNTS = ROOT / "diagrams/scenarios/placement/omnirob_lwr_mounts.yaml"
IMAGE = "placement_omnirob_coverage_vs_sensor_count.png"


def table(rows):
    lines = [
        "| sensors | chosen | mean ≥ 1 | worst ≥ 1 | mean ≥ 2 |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n_sensors']} | {r['sensor']} | "
            f"{100 * r['mean_coverage']:.1f} % | "
            f"{100 * r['worst_coverage']:.1f} % | "
            f"{100 * r['mean_coverage_2']:.1f} % |"
        )
    return "\n".join(lines)


def run(out_dir):
    return place("close_range_monitor", MOUNTS, out_dir, progress=False)


def evidence(context):
    """Evidence producer of block ``placement_omnirob``."""
    result = run(context.out_dir / "placement_omnirob")
    context.images.mkdir(parents=True, exist_ok=True)
    shutil.copy(result["png"], context.images / IMAGE)
    rows = result["rows"]
    seed = rows[0]["mean_coverage"]
    best = rows[-1]["mean_coverage"]
    return (
        f"`closerange place close_range_monitor --mounts "
        f"{MOUNTS.relative_to(ROOT)}` ({len(result['times'])} instants of "
        f"the demo's motion; the first row is the scenario's own sensors). "
        f"Placed / seed mean coverage: {best / seed:.2f}x.\n\n"
        + table(rows)
        + "\n\n"
        + context.image_link(IMAGE, "coverage versus sensor count")
    )


def monitor_check(context):
    """Evidence producer of block ``placement_monitor_check``: the placed
    mounts of block ``placement_omnirob`` (its overlay under out/) in a
    full monitor run, its ``coverage`` output against the search's estimate
    at the search's instants."""
    from closerange.diagrams.runner import run_scenario

    overlay = context.out_dir / "placement_omnirob" / "placed.yaml"
    if not overlay.exists():
        raise FileNotFoundError(
            f"{overlay}: run the placement_omnirob block first"
        )
    _, scenario = load_scenario(str(overlay))
    scene = PlacementScene(scenario, "observed")
    sensors = scenario.cameras + scenario.lasers
    times = np.linspace(0.0, scenario.duration, 5)[1:]  # t = 0: no fusion yet
    estimate = []
    for t in times:
        C = scene.pose_at(t)  # pose first: the sets are of this instant
        estimate.append(
            shares(scene.observed(sensors).any(0)[None], C[None])[0]
        )
    run_dir = context.out_dir / "placement_monitor_check"
    run_scenario(str(overlay), run_dir, progress=False, replay=False)
    log = np.load(run_dir / "log.npz")
    t_log, coverage = log["t"], log["coverage"][:, 0]
    measured = [coverage[np.argmin(np.abs(t_log - t))] for t in times]
    lines = [
        "| t [s] | search estimate | monitor `coverage` | difference |",
        "|---|---|---|---|",
    ]
    for t, e, m in zip(times, estimate, measured):
        lines.append(
            f"| {t:.1f} | {100 * e:.1f} % | {100 * m:.1f} % | "
            f"{100 * (m - e):+.1f} pp |"
        )
    lines.append(
        f"| mean | {100 * np.mean(estimate):.1f} % | "
        f"{100 * np.mean(measured):.1f} % | "
        f"{100 * (np.mean(measured) - np.mean(estimate)):+.1f} pp |"
    )
    return (
        f"`closerange run {overlay.relative_to(context.root)}` (the placed "
        "mounts, Kinect noise and the padded self-filter on) against the "
        "search's estimate at the same instants:\n\n" + "\n".join(lines)
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="out/place/omnirob_lwr")
    args = parser.parse_args(argv)
    print(table(run(Path(args.out))["rows"]))


if __name__ == "__main__":
    main()
