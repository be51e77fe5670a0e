"""Safety evidence for the obstacle octree on randomized scenes: the table
of docs/close_range_monitor.md (the study itself:
``tests/fixtures/safety_study.py``).

  python -m closerange.analysis.safety_monitor [--scenes 50] [--write-docs]

(from the repository root).
"""

import argparse
from pathlib import Path

from tests.fixtures.safety_study import StudyConfig, run_study, summarize

BEGIN = "<!-- safety:begin -->"
END = "<!-- safety:end -->"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", type=int, default=50)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    study = StudyConfig(
        width=args.width,
        height=args.height,
        kinect_noise=True,
        laser_sigma=0.01,
    )
    rows = run_study(args.scenes, study=study)
    summary = summarize(rows)
    lines = [
        f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
        for k, v in summary.items()
    ]
    table = "| quantity | value |\n|---|---|\n" + "\n".join(lines)
    print(table)
    if args.write_docs:
        path = (
            Path(__file__).resolve().parents[1]
            / "docs"
            / "close_range_monitor.md"
        )
        block = (
            f"{BEGIN}\n<!-- written by `python -m "
            f"closerange.analysis.safety_monitor --scenes {args.scenes} "
            "--write-docs` "
            f"-->\nRandomized scenes: {args.scenes}, cameras {args.width}×"
            f"{args.height}, leaf {study.leaf_size} m, floor clearance "
            f"{study.floor_clearance} m; noisy run: Kinect σ(z) = 0.0012 + "
            f"0.0019 (z − 0.4)² m, laser σ = {study.laser_sigma} m.\n\n"
            + table
            + f"\n{END}"
        )
        text = path.read_text() if path.exists() else f"{BEGIN}\n{END}\n"
        if BEGIN not in text:
            text += f"\n{BEGIN}\n{END}\n"
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        path.write_text(head + block + tail)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
