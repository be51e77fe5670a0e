"""Evidence of the skin, safety-level and speed-scaling chain (seed §4).

Runs ``skin_speed_scaling`` once (its ``evidence.json`` holds the numbers),
copies its two plots into docs/images/ and screenshots its replay; the
functions below turn ``evidence.json`` into the blocks of docs/skin.md.

  python -m closerange.analysis.skin_evidence [--out out/skin_speed_scaling]
"""

import argparse
import json
import shutil
from pathlib import Path

from closerange.systems.skin.safety_levels import GRAY_CODE

SCENARIO = "skin_speed_scaling"
PLOTS = ("skin_speed_scaling.png", "skin_levels_gray_vs_binary.png")
REPLAY_IMAGE = "skin_speed_scaling_replay.png"


def run(out_dir, images=None):
    """Runs the scenario into ``out_dir``; returns its evidence.json. With
    ``images``, copies the plots there and screenshots the replay."""
    from closerange.analysis.screenshot import screenshot_html
    from closerange.diagrams.runner import run_scenario

    out_dir = Path(out_dir)
    run_scenario(SCENARIO, out_dir, progress=False)
    if images is not None:
        images = Path(images)
        images.mkdir(parents=True, exist_ok=True)
        for name in PLOTS:
            shutil.copy(out_dir / name, images / name)
        screenshot_html(out_dir / "replay.html", images / REPLAY_IMAGE)
    return json.loads((out_dir / "evidence.json").read_text())


def _evidence(context):
    return context.cached(
        SCENARIO,
        lambda: run(context.out_dir / SCENARIO, context.images),
    )


def _source():
    from closerange.diagrams.scenario import load_scenario

    seed = load_scenario(SCENARIO)[1].random_seed
    return (
        f"From `closerange run {SCENARIO}` (`evidence.json`, "
        f"`random_seed: {seed}`):"
    )


def levels_markdown(evidence):
    lines = [
        "| level | Gray | Table 1 [mm/s] | measured mean [mm/s] | relative "
        "error | worst sample deviation [mm/s] |",
        "|---|---|---|---|---|---|",
    ]
    for entry in evidence["steady_state"]:
        level = entry["level"]
        error = entry["relative_error"]
        lines.append(
            f"| {level} | {GRAY_CODE[level]:03b} "
            f"| {entry['table_speed_mm_s']:g} "
            f"| {entry['measured_mean_mm_s']:.3f} "
            f"| {'–' if error is None else f'{error:.2g}'} "
            f"| {entry['measured_worst_deviation_mm_s']:.2g} |"
        )
    worst = max((e["relative_error"] or 0.0) for e in evidence["steady_state"])
    lines += ["", f"Largest relative error over the levels: {worst:.2g}."]
    return "\n".join(lines)


def limits_markdown(evidence):
    lines = [
        "| phase | limit s̈ / s⃛ | commanded max \\|s̈\\| / \\|s⃛\\| "
        "| measured (5 ms differences) |",
        "|---|---|---|---|",
    ]
    for phase, entry in evidence["limits"].items():

        def get(key, digits, entry=entry):
            value = entry.get(key)
            return "–" if value is None else f"{value:.{digits}}"

        lines.append(
            f"| {phase.replace('_', ' ')} "
            f"| {entry['acceleration_limit']:g} m/s² / "
            f"{entry['jerk_limit']:g} m/s³ "
            f"| {get('max_abs_acceleration_commanded', '4g')} / "
            f"{get('max_abs_jerk_commanded', '4g')} "
            f"| {get('max_abs_acceleration_measured_5ms', '5g')} / "
            f"{get('max_abs_jerk_measured_5ms', '4g')} |"
        )
    return "\n".join(lines)


def stops_markdown(evidence):
    lines = [
        "| contact at | speed at contact [mm/s] | stop distance commanded / "
        "measured [mm] | allowed [mm] |",
        "|---|---|---|---|",
    ]
    for stop in evidence["stops"]:
        lines.append(
            f"| t = {stop['t_contact']:.2f} s "
            f"| {stop['speed_at_contact_mm_s']:.3g} "
            f"| {stop['stop_distance_commanded_mm']:.3g} / "
            f"{stop['stop_distance_measured_mm']:.3g} "
            f"| {stop['stop_distance_allowed_mm']:.3g} |"
        )
    lines.append(
        "| worst case the limits allow, from 400 mm/s | | | "
        f"{evidence['worst_case_stop_from_400mm_s_mm']:.3g} |"
    )
    latency = (
        evidence["stops"][0]["latency_bound_s"] if evidence["stops"] else None
    )
    if latency is not None:
        lines += [
            "",
            f"Allowed: the detection latency ({latency * 1e3:g} ms) at the "
            "running limits, then a jerk-limited stop at the stop limits.",
        ]
    return "\n".join(lines)


def transients_markdown(evidence):
    transients = evidence["decoded_level_transients"]
    lines = [
        "| decoder (same line skew) | samples showing neither the old nor "
        "the new level |",
        "|---|---|",
    ]
    labels = {
        "safety_level": "Gray code (the robot's)",
        "safety_level_binary": "natural binary (comparison)",
    }
    for key, entry in transients.items():
        lines.append(
            f"| {labels.get(key, key)} "
            f"| {entry['samples_not_old_or_new_level']} |"
        )
    return "\n".join(lines)


def steady_levels(context):
    """Evidence producer of block ``skin_levels`` (docs/skin.md); runs the
    scenario once per evidence run, with the plots and the replay image."""
    return _source() + "\n\n" + levels_markdown(_evidence(context))


def limits(context):
    """Evidence producer of block ``skin_limits``."""
    return _source() + "\n\n" + limits_markdown(_evidence(context))


def stops(context):
    """Evidence producer of block ``skin_stops``."""
    return _source() + "\n\n" + stops_markdown(_evidence(context))


def transients(context):
    """Evidence producer of block ``skin_gray_code``."""
    return _source() + "\n\n" + transients_markdown(_evidence(context))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=f"out/{SCENARIO}")
    args = parser.parse_args(argv)
    evidence = run(args.out)
    for table in (
        levels_markdown,
        limits_markdown,
        stops_markdown,
        transients_markdown,
    ):
        print(table(evidence), end="\n\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
