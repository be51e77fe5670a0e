"""Safety evidence for the obstacle octree on randomized scenes: the table
of docs/close_range_monitor.md (the study itself:
``tests/fixtures/safety_study.py``).

  python -m closerange.analysis.safety_monitor [--scenes 50]

(from the repository root) prints the table;
``python -m closerange.analysis.evidence safety_study`` writes it into
docs/close_range_monitor.md.
"""

import argparse

from tests.fixtures.safety_study import StudyConfig, run_study, summarize


def markdown(summary, study, n_scenes):
    """The study's settings and its summary as a Markdown table."""
    lines = [
        f"Randomized scenes: {n_scenes}, cameras {study.width}×"
        f"{study.height}, leaf {study.leaf_size} m, floor clearance "
        f"{study.floor_clearance} m; noisy run: Kinect σ(z) = 0.0012 + "
        f"0.0019 (z − 0.4)² m, laser σ = {study.laser_sigma} m.",
        "",
        "| quantity | value |",
        "|---|---|",
    ]
    lines += [
        f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
        for k, v in summary.items()
    ]
    return "\n".join(lines)


def _noisy_study(width=640, height=480):
    return StudyConfig(
        width=width, height=height, kinect_noise=True, laser_sigma=0.01
    )


def evidence(context, scenes=50):
    """Evidence producer of block ``safety_study``
    (docs/close_range_monitor.md)."""
    study = _noisy_study()
    rows = run_study(scenes, study=study)
    return markdown(summarize(rows), study, scenes)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", type=int, default=50)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    args = parser.parse_args()
    study = _noisy_study(args.width, args.height)
    rows = run_study(args.scenes, study=study)
    print(markdown(summarize(rows), study, args.scenes))


if __name__ == "__main__":
    main()
