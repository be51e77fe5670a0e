"""Evidence for the distributed proximity sensing experiments (seed §5.3).

Runs the five place-task scenarios and checks the seed's claims:
  - case 2 (planner disabled): the true robot-obstacle distance reaches <= 0;
  - cases 1, 3, 4: the true distance stays > 0 throughout and the end
    effector ends within 1 cm of the path's final target;
  - chattering: the high-frequency content of q-dot is lower with the
    sigmoid lambda (nsb_case3) than with the switch (nsb_case3_switch).

  python -m closerange.analysis.nsb_evidence --out out/nsb [--images
  docs/images]

Writes ``summary.json`` and prints a table; with ``--images`` copies the
Figure 16/18/19-like plots there. ``python -m closerange.analysis.evidence
nsb_results`` writes the table into docs/distributed_proximity.md, the plots
into docs/images/ and a screenshot of case 4's replay.
"""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from closerange.diagrams.nsb_place_task import task_metrics
from closerange.diagrams.runner import make_meshcat, run_scenario

SCENARIOS = [
    "nsb_case1",
    "nsb_case2",
    "nsb_case3",
    "nsb_case3_switch",
    "nsb_case4",
]
HIGH_FREQUENCY_CUTOFF_HZ = 5.0


def high_frequency_energy(t, qdot, cutoff_hz=HIGH_FREQUENCY_CUTOFF_HZ):
    """Energy of q-dot above ``cutoff_hz`` [(rad/s)^2 s], summed over the
    joints (one-sided periodogram of the uniformly sampled log)."""
    dt = float(np.median(np.diff(t)))
    centred = qdot - qdot.mean(axis=0)
    spectrum = np.fft.rfft(centred, axis=0)
    frequencies = np.fft.rfftfreq(len(t), dt)
    power = (np.abs(spectrum) ** 2) * dt / len(t)
    return float(power[frequencies > cutoff_hz].sum() * 2.0)


def evaluate(log):
    """task_metrics + the high-frequency energy of q-dot."""
    metrics = task_metrics(log)
    metrics["qdot_energy_above_5Hz"] = high_frequency_energy(
        log["t"], log["qdot"]
    )
    return metrics


def checks(results):
    """The seed's claims, evaluated on ``results``."""
    out = {
        "case2_contact": results["nsb_case2"]["min_true_distance"] <= 0.0,
    }
    for name in ("nsb_case1", "nsb_case3", "nsb_case4"):
        r = results[name]
        out[f"{name}_no_contact"] = r["min_true_distance"] > 0.0
        out[f"{name}_ee_within_1cm"] = r["final_ee_error"] <= 0.01
    switch, smooth = results["nsb_case3_switch"], results["nsb_case3"]
    out["chattering_tv_factor"] = (
        switch["qdot_total_variation_per_s"]
        / smooth["qdot_total_variation_per_s"]
    )
    out["chattering_energy_factor"] = switch["qdot_energy_above_5Hz"] / max(
        smooth["qdot_energy_above_5Hz"], 1e-300
    )
    out["smooth_lambda_less_chattering"] = out["chattering_tv_factor"] > 1.0
    return out


def markdown(summary):
    """The results table and the chattering factors."""
    lines = [
        "| scenario | min true distance [m] | final EE error [m] "
        "| max σ [m²] | TV of q̇ [rad/s per s] | q̇ energy > 5 Hz |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in summary["results"].items():
        distance = f"{r['min_true_distance']:.3f}"
        if r["min_true_distance"] <= 0:
            distance = f"**{distance}** (contact)"
        lines.append(
            f"| {name} | {distance} | {r['final_ee_error']:.2g} "
            f"| {r['max_sigma']:.2g} "
            f"| {r['qdot_total_variation_per_s']:.3g} "
            f"| {r['qdot_energy_above_5Hz']:.2g} |"
        )
    checks = summary.get("checks")
    if checks:
        lines += [
            "",
            "**Chattering:** with the switch (5.10), the total variation of "
            f"q̇ is **{checks['chattering_tv_factor']:.1f}×** what it is with "
            "the sigmoid (5.11), and the q̇ energy above 5 Hz is "
            f"**{checks['chattering_energy_factor']:.0f}×** (same seed, "
            "scene and gains).",
        ]
    return "\n".join(lines)


def evidence(context):
    """Evidence producer of block ``nsb_results``; writes the plots and
    ``nsb_case4_replay.png`` into docs/images/."""
    from closerange.analysis.screenshot import screenshot_html

    out = context.out_dir / "nsb"
    summary = main(["--out", str(out), "--images", str(context.images)])
    screenshot_html(
        out / "nsb_case4" / "replay.html",
        context.images / "nsb_case4_replay.png",
    )
    return (
        "From `python -m closerange.analysis.nsb_evidence` (`min true "
        "distance`: the minimum over the run of the SceneGraph signed "
        "distance between the robot and the props; final EE error: "
        "|x_d − k(q)| at the end):\n\n" + markdown(summary)
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/nsb")
    parser.add_argument(
        "--images", default=None, help="copy the plots to this folder"
    )
    parser.add_argument("--scenarios", nargs="*", default=SCENARIOS)
    args = parser.parse_args(argv)
    out = Path(args.out)
    meshcat = make_meshcat()
    results = {}
    for name in args.scenarios:
        run = run_scenario(name, out / name, meshcat=meshcat, progress=False)
        results[name] = evaluate(run.log)
        print(
            f"{name}: "
            + ", ".join(f"{k} = {v:.4g}" for k, v in results[name].items()),
            flush=True,
        )
        if args.images:
            images = Path(args.images)
            images.mkdir(parents=True, exist_ok=True)
            for png in ("nsb_sensors_sigma.png", "nsb_qdot.png"):
                shutil.copy(out / name / png, images / f"{name}_{png}")
    summary = {"results": results}
    if set(SCENARIOS) <= set(results):
        summary["checks"] = {
            k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
            for k, v in checks(results).items()
        }
        for key, value in summary["checks"].items():
            print(f"  {key}: {value}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
