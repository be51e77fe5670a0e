"""The tightness tables of docs/reachability.md, as evidence producers.

Each function runs one of ``reachability_tightness``'s studies and returns
its table in the page's layout: grid volume over Monte Carlo-reached
volume per robot and start state, with the misses (which must be 0).
"""

import numpy as np

ROBOTS = {"lwr": "LWR", "omnirob_lwr": "OmniRob + LWR", "youbot": "youBot"}


def _misses_sentence(misses):
    total = sum(misses)
    if total == 0:
        return "0 misses in every entry."
    return f"**{total} misses** in all (every entry should have 0)."


def reference_tightness(context):
    """Evidence producer of block ``reachability_reference_tightness``:
    each configuration of ``against_reference`` against the converged,
    cached Monte Carlo reference (160 000 motions × 32 points per link;
    computing a missing reference takes minutes per start state)."""
    from closerange.analysis.reachability_tightness import against_reference

    rows, columns = against_reference(skip_missing=False)
    labels = [c for c in columns[4:-2] if c not in ("misses", "CPU ms")]
    lines = [
        "From `python -m closerange.analysis.reachability_tightness "
        "--reference` (grid cells / reached cells at 0.09 m; reference "
        "cached under `out/reachability_reference`):",
        "",
        "| robot, start | reached cells (½ of the motions) | "
        + " | ".join(labels)
        + " | default at 0.045 m |",
        "|---|---|" + "---|" * (len(labels) + 1),
    ]
    misses = []
    for row in rows:
        name, start, reached, half = row[:4]
        per_config = row[4:-2]
        ratios = per_config[0::3]
        misses += [int(m) for m in per_config[1::3]] + [int(row[-1])]
        lines.append(
            f"| {ROBOTS.get(name, name)}, {start} | {reached} ({half}) | "
            + " | ".join(str(r) for r in ratios)
            + f" | {row[-2]} |"
        )
    return "\n".join(lines + ["", _misses_sentence(misses)])


def sampled_tightness(context):
    """Evidence producer of block ``reachability_tightness``: the default
    run of ``reachability_tightness`` (20 000 motions × 4 points per link
    per start state, two start states per robot, seed 7)."""
    from closerange.analysis.reachability_tightness import main

    rows = main([])
    by_label = {}
    for name, start, label, *_, ratio, misses, _ms in rows:
        by_label.setdefault(label, {}).setdefault(name, []).append(
            (ratio, misses)
        )
    robots = [r for r in ROBOTS if any(r in v for v in by_label.values())]
    lines = [
        "From `python -m closerange.analysis.reachability_tightness` "
        "(ratio per start state, misses in parentheses):",
        "",
        "| grid | " + " | ".join(ROBOTS[r] for r in robots) + " |",
        "|---|" + "---|" * len(robots),
    ]
    for label, per_robot in by_label.items():
        cells = []
        for robot in robots:
            entries = per_robot.get(robot, [])
            ratios = ", ".join(f"{r:.2f}" for r, _ in entries)
            missed = ", ".join(str(m) for _, m in entries)
            cells.append(f"{ratios} ({missed})" if entries else "")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    medians = [
        f"{np.median(ratios):.2f} at {resolution}"
        for resolution in ("0.09 m", "0.045 m")
        if (ratios := [row[6] for row in rows if row[2] == resolution])
    ]
    if medians:
        lines += ["", f"Median ratio of the defaults: {', '.join(medians)}."]
    return "\n".join(lines)


def convergence(context, motions=160000, starts=2):
    """Evidence producer of block ``reachability_convergence``: the default
    grid's ratio against 1/8 … all of the motions."""
    from closerange.analysis.reachability_tightness import main

    rows = main(
        ["--convergence", "--motions", str(motions), "--starts", str(starts)]
    )
    lines = [
        "From `python -m closerange.analysis.reachability_tightness "
        f"--convergence --motions {motions} --starts {starts}` (default grid "
        "at 0.09 m, 4 points per link, start states drawn with seed 7 per "
        "robot):",
        "",
        "| robot, start | "
        + " | ".join(f"{motions // f} motions" for f in (8, 4, 2, 1))
        + " | misses |",
        "|---|---|---|---|---|---|",
    ]
    for name, start, _cells, misses, *ratios in rows:
        lines.append(
            f"| {ROBOTS.get(name, name)}, {start} | "
            + " | ".join(f"{r:.2f}" for r in ratios)
            + f" | {misses} |"
        )
    return "\n".join(lines)
