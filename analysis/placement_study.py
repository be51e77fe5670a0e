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
#: The sensor-count studies: scenario, mounts file (greedy only, many
#: places), what to call the cell.
SENSOR_COUNT = {
    "omnirob": (
        "close_range_monitor",
        ROOT / "diagrams/scenarios/placement/omnirob_lwr_sensor_count.yaml",
        "the OmniRob + LWR",
    ),
    "iiwa": (
        "iiwa_close_range",
        ROOT / "diagrams/scenarios/placement/iiwa_cell_sensor_count.yaml",
        "the iiwa cell",
    ),
}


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


def sensors_needed(rows, target):
    """The first greedy row (after the scenario's own, before a refined
    one) whose mean coverage reaches ``target``, or None."""
    for r in rows[1:]:
        if r["sensor"].startswith("refined"):
            break
        if r["mean_coverage"] >= target:
            return r
    return None


def sensor_count(context, cell, target=0.8):
    """Evidence producer of blocks ``placement_sensor_count_<cell>``: how
    many sensors (and which) the greedy search needs for ``target`` mean
    coverage of C(t), or what it reaches with the most it places."""
    scenario, mounts, what = SENSOR_COUNT[cell]
    result = place(
        scenario,
        mounts,
        context.out_dir / f"placement_sensor_count_{cell}",
        progress=False,
        replay=False,
    )
    rows = result["rows"]
    greedy = [r for r in rows[1:] if not r["sensor"].startswith("refined")]
    hit = sensors_needed(rows, target)
    kinds = {}
    for r in greedy[: hit["n_sensors"] if hit else len(greedy)]:
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    listed = " + ".join(
        f"{n} {k}{'s' if n > 1 else ''}" for k, n in kinds.items()
    )
    if hit is not None:
        verdict = (
            f"**{hit['n_sensors']} sensors** ({listed}) reach "
            f"{100 * target:.0f} % mean coverage of C(t) on {what}: "
            f"{100 * hit['mean_coverage']:.1f} % (the scenario's own "
            f"{rows[0]['n_sensors']}: {100 * rows[0]['mean_coverage']:.1f} %)."
        )
    else:
        last = greedy[-1]
        verdict = (
            f"The search does **not** reach {100 * target:.0f} % on {what}: "
            f"with the most sensors tried, {last['n_sensors']} ({listed}), "
            f"it reaches {100 * last['mean_coverage']:.1f} % mean coverage "
            f"of C(t) (the scenario's own {rows[0]['n_sensors']}: "
            f"{100 * rows[0]['mean_coverage']:.1f} %)."
        )
    return (
        f"`closerange place {scenario} --mounts "
        f"{mounts.relative_to(ROOT)}` ({len(result['times'])} instants, "
        "greedy picks without refinement, so the count is what greedy "
        "needs, an upper bound on the fewest over these candidates). "
        + verdict
        + "\n\n"
        + table(rows)
    )


def random_scenes(context, samples=8, instants=5):
    """Evidence producer of block ``placement_random_scenes``: the placed
    mounts of block ``placement_omnirob`` (its overlay under out/) and the
    seed's sensors on samples 0 .. ``samples`` - 1 of
    ``close_range_monitor_random`` (people, props and arm motions the
    placement never saw), the same frames and evaluator as the search."""
    from closerange.diagrams.place import SceneSpec, evaluate_frames
    from closerange.diagrams.scenario import resolve_scenario_path
    from closerange.systems.placement.mounts import Candidate

    overlay = context.out_dir / "placement_omnirob" / "placed.yaml"
    if not overlay.exists():
        raise FileNotFoundError(
            f"{overlay}: run the placement_omnirob block first"
        )
    _, placed = load_scenario(str(overlay))
    sensors = placed.cameras + placed.lasers
    path = resolve_scenario_path("close_range_monitor_random").resolve()
    _, scenario = load_scenario(str(path))
    specs = [
        SceneSpec(str(path), k, "observed", "kinect") for k in range(samples)
    ]
    times = np.linspace(0.0, scenario.duration, instants)
    frames = [(k, float(t)) for k in range(samples) for t in times]
    records = evaluate_frames(
        specs,
        frames,
        None,
        [Candidate(s.__class__.__name__, "placed", s) for s in sensors],
        {},
        None,
    )
    n = len(records[0]["weight"])
    per = {"placed": np.zeros(len(frames)), "seed": np.zeros(len(frames))}
    for j, r in enumerate(records):
        C = np.unpackbits(r["C"], count=n).astype(bool)
        sets = np.unpackbits(r["observed"], axis=1, count=n).astype(bool)
        k = len(sensors)
        per["placed"][j] = shares(sets[:k].any(0)[None], C[None])[0]
        per["seed"][j] = shares(sets[k:].any(0)[None], C[None])[0]
    lines = [
        "| sample | seed's sensors, mean ≥ 1 | placed, mean ≥ 1 | placed, "
        "worst instant |",
        "|---|---|---|---|",
    ]
    for k in range(samples):
        rows = [j for j, (kk, _) in enumerate(frames) if kk == k]
        lines.append(
            f"| {k} | {100 * per['seed'][rows].mean():.1f} % | "
            f"{100 * per['placed'][rows].mean():.1f} % | "
            f"{100 * per['placed'][rows].min():.1f} % |"
        )
    lines.append(
        f"| all | {100 * per['seed'].mean():.1f} % | "
        f"{100 * per['placed'].mean():.1f} % | "
        f"{100 * per['placed'].min():.1f} % |"
    )
    return (
        f"The placed mounts of the block above ("
        f"`{overlay.relative_to(context.root)}`) and the seed's sensors on "
        f"samples 0-{samples - 1} of `close_range_monitor_random` "
        f"({instants} instants each; `closerange run "
        "close_range_monitor_random --seed K` shows sample K). Placed / "
        f"seed mean coverage: "
        f"{per['placed'].mean() / per['seed'].mean():.2f}x.\n\n"
        + "\n".join(lines)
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
