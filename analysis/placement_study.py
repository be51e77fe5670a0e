"""Sensor placement on the OmniRob + LWR (docs/placement.md): runs
``closerange place close_range_monitor --mounts
diagrams/scenarios/placement/omnirob_lwr_mounts.yaml`` and tabulates the
coverage of C(t) per sensor count against the scenario's own sensors.

    python -m closerange.analysis.placement_study [--out DIR]
"""

import argparse
import shutil
from pathlib import Path

from closerange.diagrams.place import place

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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="out/place/omnirob_lwr")
    args = parser.parse_args(argv)
    print(table(run(Path(args.out))["rows"]))


if __name__ == "__main__":
    main()
