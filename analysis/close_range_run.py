"""What one run of the ``close_range_monitor`` demo shows, from its log.

The monitored minimum distance against SceneGraph's true robot–obstacle
distance, the coverage of C(t), the size of O(t) and the sensor faults,
over the samples after every sensor has delivered its first frame.

  python -m closerange.analysis.close_range_run [--duration 6] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np

SCENARIO = "close_range_monitor"


def summarize(log):
    """Numbers of the run: ranges and medians over the samples after the
    first one at which no sensor is missing."""
    faults = log["sensor_fault"]
    ready = np.nonzero(np.all(faults < 2, axis=1))[0]
    first = int(ready[0]) if ready.size else len(faults)
    monitored = log["min_distance"][first:, 0]
    truth = log["true_distance"][first:, 0]
    finite = np.isfinite(monitored)
    gap = truth[finite] - monitored[finite]
    return {
        "samples": len(monitored),
        "t_first": float(log["t"][first]) if ready.size else float("nan"),
        "monitored_min": float(monitored[finite].min(initial=np.inf)),
        "monitored_max": float(monitored[finite].max(initial=-np.inf)),
        "true_min": float(truth.min(initial=np.inf)),
        "true_max": float(truth.max(initial=-np.inf)),
        "samples_without_obstacle": int(np.count_nonzero(~finite)),
        "samples_above_truth": int(np.count_nonzero(gap < -1e-9)),
        "gap_median": float(np.median(gap)) if gap.size else float("nan"),
        "gap_max": float(gap.max(initial=-np.inf)),
        "samples_at_zero": int(np.count_nonzero(monitored[finite] <= 0.0)),
        "coverage_median": float(np.median(log["coverage"][first:, 0])),
        "occupied_median": float(np.median(log["n_occupied"][first:, 0])),
        "occluded_median": float(np.median(log["n_occluded"][first:, 0])),
        "samples_with_fault": int(
            np.count_nonzero(np.any(faults[first:] > 0, axis=1))
        ),
    }


def markdown(summary, duration):
    s = summary
    rows = [
        ("samples (after every sensor's first frame)", f"{s['samples']}"),
        ("first such sample [s]", f"{s['t_first']:.2f}"),
        (
            "monitored minimum distance [m]",
            f"{s['monitored_min']:.2f}–{s['monitored_max']:.2f}",
        ),
        (
            "true robot–obstacle distance [m]",
            f"{s['true_min']:.2f}–{s['true_max']:.2f}",
        ),
        (
            "samples with the monitored distance above the truth",
            f"**{s['samples_above_truth']}**",
        ),
        (
            "truth − monitored, median / max [m]",
            f"{s['gap_median']:.3f} / {s['gap_max']:.3f}",
        ),
        ("samples reporting 0 m", f"{s['samples_at_zero']}"),
        ("samples with O(t) empty", f"{s['samples_without_obstacle']}"),
        ("coverage of C(t), median", f"{s['coverage_median']:.3f}"),
        (
            "occupied / occluded leaves of O(t), median",
            f"{s['occupied_median']:.0f} / {s['occluded_median']:.0f}",
        ),
        ("samples with a sensor fault", f"{s['samples_with_fault']}"),
    ]
    lines = [
        f"From `closerange run {SCENARIO} --duration {duration:g}` "
        "(the shipped scenario: default tiled ray traversal, leaves of "
        "0.09 m):",
        "",
        "| quantity | value |",
        "|---|---|",
    ]
    lines += [f"| {label} | {value} |" for label, value in rows]
    return "\n".join(lines)


def run(out_dir, duration=6.0):
    from closerange.diagrams.runner import run_scenario

    result = run_scenario(
        SCENARIO, out_dir, duration=duration, progress=False, plots=False
    )
    return summarize(result.log)


def evidence(context, duration=6.0):
    """Evidence producer of block ``monitor_demo_run``
    (docs/close_range_monitor.md)."""
    summary = run(context.out_dir / SCENARIO, duration)
    return markdown(summary, duration)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--out", default=f"out/{SCENARIO}")
    args = parser.parse_args(argv)
    print(markdown(run(Path(args.out), args.duration), args.duration))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
