"""No false contact detection in free motion with model errors.

Runs ``contact_free_motion`` (60 s of joint sinusoids peaking at 90 % of the
LWR's speed limits, no contact) with the observer's link masses off by ±5 %
in several sign patterns, and with the exact model, and reports per run the
largest residual norm max_t ‖r(t)‖ [N m]. The smallest threshold r_th that
avoids any false detection is the largest of these (over the ±5 % runs);
the scenario's documented threshold must exceed it.

  python -m closerange.analysis.contact_false_detection [--duration 60] [--out
  DIR]

``python -m closerange.analysis.evidence contact_false_detection`` writes
the table into docs/contact.md.
"""

import argparse
import json
from pathlib import Path

import numpy as np

PATTERNS = {
    "exact": [1.0] * 7,
    "alternating_+-": [1.05, 0.95, 1.05, 0.95, 1.05, 0.95, 1.05],
    "alternating_-+": [0.95, 1.05, 0.95, 1.05, 0.95, 1.05, 0.95],
    "all_+5%": [1.05] * 7,
    "all_-5%": [0.95] * 7,
}


def run(duration=60.0, out_dir="out/contact_false_detection", patterns=None):
    from closerange.diagrams import scenario as scenario_module

    results = {}
    patterns = patterns or PATTERNS
    threshold = None
    for name, scale in patterns.items():
        # Load the shipped scenario and override the mass error.
        module, scenario = scenario_module.load_scenario("contact_free_motion")
        scenario.observer_mass_scale = list(scale)
        scenario.duration = duration
        threshold = scenario.observer.residual_threshold
        result = _run_loaded(module, scenario, Path(out_dir) / name)
        log = result
        norm = np.linalg.norm(log["residual"], axis=1)
        peak_speed = np.abs(log["v"]).max(axis=0)
        results[name] = {
            "max_residual_norm_Nm": float(norm.max()),
            "p99_residual_norm_Nm": float(np.percentile(norm, 99)),
            "max_abs_residual_per_joint_Nm": np.abs(log["residual"])
            .max(axis=0)
            .round(3)
            .tolist(),
            "false_detections": int(
                np.count_nonzero(log["contact_detected"][:, 0] > 0.5)
            ),
            "peak_speed_rad_s": peak_speed.round(3).tolist(),
        }
        print(
            f"{name:16s} max ‖r‖ = {norm.max():6.3f} N m, detections at "
            f"r_th = {threshold}: {results[name]['false_detections']}",
            flush=True,
        )
    perturbed = [
        v["max_residual_norm_Nm"] for k, v in results.items() if k != "exact"
    ]
    summary = {
        "documented_threshold_Nm": threshold,
        "smallest_threshold_without_false_detection_Nm": float(max(perturbed))
        if perturbed
        else None,
        "runs": results,
    }
    print(json.dumps(summary, indent=2))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


PATTERN_LABELS = {
    "exact": "exact",
    "alternating_+-": "+5 % / −5 % alternating",
    "alternating_-+": "−5 % / +5 % alternating",
    "all_+5%": "all +5 %",
    "all_-5%": "all −5 %",
}


def markdown(summary, duration):
    runs = summary["runs"]
    speeds = np.array([r["peak_speed_rad_s"] for r in runs.values()])
    lines = [
        f"`contact_free_motion`, {duration:g} s of joint sinusoids, peak "
        f"joint speeds {speeds.min():.2f}–{speeds.max():.2f} rad/s:",
        "",
        "| masses in the model | max ‖r‖ [N m] | false detections at r_th |",
        "|---|---|---|",
    ]
    for name, result in runs.items():
        lines.append(
            f"| {PATTERN_LABELS.get(name, name)} "
            f"| {result['max_residual_norm_Nm']:.2f} "
            f"| {result['false_detections']} |"
        )
    lines += [
        "",
        "Smallest threshold without a false detection (±5 % runs): "
        f"{summary['smallest_threshold_without_false_detection_Nm']:.2f} "
        f"N m; documented r_th = {summary['documented_threshold_Nm']:g} N m.",
    ]
    return "\n".join(lines)


def evidence(context, duration=60.0):
    """Evidence producer of block ``contact_false_detection``
    (docs/contact.md)."""
    out = context.out_dir / "contact_false_detection"
    return (
        "From `python -m closerange.analysis.contact_false_detection "
        f"--duration {duration:g}`: " + markdown(run(duration, out), duration)
    )


def _run_loaded(module, scenario, out_dir):
    """Builds and simulates an already-loaded scenario (no Meshcat replay)."""
    from pydrake.systems.analysis import Simulator

    from closerange.diagrams.runner import collect_log

    built = module.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration)
    log = collect_log(built, simulator.get_context())
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / "log.npz", **log)
    return log


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--out", default="out/contact_false_detection")
    args = parser.parse_args(argv)
    run(args.duration, args.out)


if __name__ == "__main__":
    main()
