"""The evidence of docs/supervisor.md's supervised cell: the shipped
``supervised_cell`` run and randomized visits of it judged against the
simulation's ground truth (closerange.analysis.supervision_judge), and the
cycle time each speed policy loses (the IRB 140's skin experiment under
the seed's stop-on-level scaler, the supervisor's Table 1 policy and
SSM/PFL; the supervised cell under SSM/PFL).

The variants run the shipped scene, task, monitor chain and supervisor
with cheaper sensors (:func:`cheap`: cameras at 160 x 120 and 15 Hz, the
octree and C(t) at 15 Hz, lasers at 1 degree): the supervisor then sees a
slower monitor (its measured latency) through the same code. One diagram
is built; each variant swaps the person's trajectory
(TrajectorySource.UpdateTrajectory) and starts from a fresh context.

  python -m closerange.analysis.supervised_cell_study [--variants N]
  python -m closerange.analysis.evidence supervised_cell_study  # the docs

:func:`validation_block` writes docs/validation.md's block
``validation-supervised-cell`` from a ``closerange validate
supervised_cell_random`` results folder (the run is started by hand: make
evidence does not run it).
"""

import argparse
import dataclasses
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from closerange.analysis.supervision_judge import cycle_time_lost, judge
from closerange.diagrams import supervised_cell
from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.runner import collect_log, make_meshcat, run_scenario
from closerange.diagrams.scenario import load_scenario

IMAGES = Path(__file__).resolve().parents[1] / "docs" / "images"
IMAGE = "supervised_cell.png"
SEED = 18
VARIANTS = 20

#: The LWR's wrist positions a random reach aims at come from this many
#: seconds of the task's cycle (its keyframes span 5.6 s).
TASK_CYCLE = 5.6


def cheap(scenario):
    """The scenario with cheaper sensors (module docstring)."""
    rate = 15.0
    cameras = [
        dataclasses.replace(c, width=160, height=120, rate_hz=rate)
        for c in scenario.cameras
    ]
    lasers = [
        dataclasses.replace(s, resolution_deg=1.0, oversampling=2)
        for s in scenario.lasers
    ]
    octree = dataclasses.replace(scenario.octree, update_period=1.0 / rate)
    return dataclasses.replace(
        scenario,
        cameras=cameras,
        lasers=lasers,
        octree=octree,
        reachability_period=1.0 / rate,
        draw_period=1000.0,
    )


def visit_duration(visit, reach_time=1.5):
    """An upper bound [s] on the visit's end (walks, reach, hold, back)."""
    walk = math.dist(visit.start_xy, visit.stand_xy) + math.dist(
        visit.stand_xy, visit.leave_xy
    )
    return (
        visit.enter_time
        + walk / visit.walk_speed
        + 2 * reach_time
        + visit.hold_time
    )


def random_visit(
    rng, plant, robot, task, approach=(0.6, 1.2), hold=(0.2, 1.0)
):
    """A visit whose palm reaches near the LWR's wrist at a random instant
    of the task, from a random side of it: the person walks ``approach``
    [m] (uniform) to a stand 0.45-0.6 m from the target at up to 1.6 m/s,
    reaches with either arm at 0.4-1.0 m/s, holds ``hold`` [s], leaves."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(
        context, robot, task.value(rng.uniform(0, TASK_CYCLE))[:, 0]
    )
    wrist = plant.EvalBodyPoseInWorld(
        context, plant.GetBodyByName("lwr_link_5", robot)
    ).translation()
    target = wrist + rng.uniform(-0.05, 0.05, 3)
    base_xy = np.array([0.35, 0.0])
    outward = target[:2] - base_xy
    angle = math.atan2(outward[1], outward[0]) + rng.uniform(-0.5, 0.5)
    direction = np.array([math.cos(angle), math.sin(angle)])
    stand = target[:2] + direction * rng.uniform(0.45, 0.6)
    # Keep the person's feet out of the platform (1.2 x 0.6 m).
    while abs(stand[0]) < 0.85 and abs(stand[1]) < 0.55:
        stand = stand + 0.05 * direction
    start = stand + direction * rng.uniform(*approach)
    return supervised_cell.PersonVisit(
        start_xy=start.tolist(),
        stand_xy=stand.tolist(),
        leave_xy=start.tolist(),
        yaw=angle + math.pi,
        enter_time=float(rng.uniform(0.3, 0.8)),
        walk_speed=float(rng.uniform(0.4, 1.6)),
        arm=str(rng.choice(["right", "left"])),
        reach_target_W=target.tolist(),
        reach_speed=float(rng.uniform(0.4, 1.0)),
        hold_time=float(rng.uniform(*hold)),
    )


def build_cheap_cell(**overrides):
    """(cheap scenario with ``overrides`` of its fields, its BuiltScenario,
    the scene's plant)."""
    _, scenario = load_scenario("supervised_cell")
    scenario = dataclasses.replace(cheap(scenario), **overrides)
    built = supervised_cell.build(scenario, make_meshcat())
    return scenario, built, built.keep_alive[0]


def run_visit(cell, visit, duration):
    """(scenario with the visit, log) of one run of ``cell``."""
    scenario, built, plant = cell
    scenario = dataclasses.replace(scenario, person=visit)
    human = plant.GetModelInstanceByName(scenario.human_instance)
    motion = dataclasses.replace(
        scenario.human_motion,
        interpolation="linear",
        keyframes=supervised_cell.visit_keyframes(plant, human, visit),
    )
    built.diagram.GetSubsystemByName("person_motion").UpdateTrajectory(
        keyframe_trajectory(plant, human, motion)
    )
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    log = collect_log(built, root)
    log.update(built.finish(simulator, root, None))
    return scenario, log


def judged(log, scenario):
    """The judge's result plus whether the person entered C(t) and the
    cycle time lost."""
    result = judge(log, scenario)
    result["visited_close_range"] = bool(
        np.any(log["person_in_close_range"][:, 0] > 0.5)
    )
    result["cycle_time_lost_s"] = cycle_time_lost(log)
    result["duration_s"] = float(log["t"][-1])
    return result


def random_visits(cell, count, seed=SEED, tail=None, **visit_ranges):
    """[(visit, result)] of ``count`` seeded random visits (random_visit's
    ``visit_ranges``). Each runs until restart_delay + 1 s after a bound
    on the visit's end (visit_duration), or, with ``tail`` [s], until
    restart_delay + tail after its last keyframe."""
    scenario, _, plant = cell
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    human = plant.GetModelInstanceByName(scenario.human_instance)
    task = keyframe_trajectory(plant, robot, scenario.robot_motion)
    rng = np.random.default_rng(seed)
    results = []
    for _ in range(count):
        visit = random_visit(rng, plant, robot, task, **visit_ranges)
        if tail is None:
            end, after = visit_duration(visit), 1.0
        else:
            keyframes = supervised_cell.visit_keyframes(plant, human, visit)
            end, after = keyframes[-1].time, tail
        duration = end + scenario.supervisor.restart_delay + after
        variant, log = run_visit(cell, visit, duration)
        results.append((visit, judged(log, variant)))
    return results


# --------------------------------------------------------------------------
# Cycle time per policy.


def skin_cycle_time_lost(log, scenario):
    """[s] the IRB 140's path time behind the same path at level 0's speed
    from t = 0 (the seed's scaler: path_position; the supervisor's
    time-scaled path: its own unsupervised run, whose start-up ramp both
    share)."""
    if "unsupervised_progress" in log:
        return cycle_time_lost(log)
    v0 = scenario.scaler.level_speeds_mm_s[0] * 1e-3
    return float(log["t"][-1] - log["path_position"][-1, 0] / v0)


def policy_rows(out_dir, images=IMAGES):
    """([(scenario, policy, run [s], cycle time lost [s])], the shipped
    supervised_cell run's judged result); copies its plot to
    ``images``/supervised_cell.png."""
    rows = []
    for name, policy in (
        ("skin_speed_scaling", "seed: stop on level (SpeedScaler)"),
        ("skin_speed_scaling_supervised", "supervisor: Table 1 (skin_table)"),
        ("skin_speed_scaling_ssm", "supervisor: SSM/PFL (ideal monitor)"),
    ):
        result = run_scenario(name, out_dir / name, progress=False)
        rows.append(
            (
                name,
                policy,
                float(result.log["t"][-1]),
                skin_cycle_time_lost(result.log, result.scenario),
            )
        )
    result = run_scenario("supervised_cell", out_dir / "cell", progress=False)
    Path(images).mkdir(parents=True, exist_ok=True)
    shutil.copy(out_dir / "cell" / IMAGE, Path(images) / IMAGE)
    shipped = judged(result.log, result.scenario)
    rows.append(
        (
            "supervised_cell",
            "supervisor: SSM/PFL (close-range monitor)",
            shipped["duration_s"],
            shipped["cycle_time_lost_s"],
        )
    )
    return rows, shipped


# --------------------------------------------------------------------------
# The docs block.


def _judge_row(label, r):
    margin = r["worst_separation_margin_m"]
    margin = "-" if math.isinf(margin) else f"{margin:.3f}"
    return (
        f"| {label} | {r['duration_s']:.1f} | "
        f"{'yes' if r['visited_close_range'] else 'no'} | "
        f"{r['max_true_approach_speed']:.3f} | "
        f"{r['samples_faster_than_pfl']} | {r['separation_violations']} | "
        f"{margin} | {r['contact_samples']} | {r['peak_force_N']:.1f} | "
        f"{r['peak_force_ratio']:.2f} | {r['force_violations']} | "
        f"{r['stopped_samples']} | {r['stuck_stops']} | "
        f"{r['cycle_time_lost_s']:.2f} |"
    )


def block(rows, shipped, variants):
    lines = [
        "`python -m closerange.analysis.supervised_cell_study`",
        "",
        "Cycle time lost: path time behind the same task run without the "
        "supervisor (the IRB 140's closed TCP path at level 0's 400 mm/s; "
        "the supervised cell's pick-and-place at speed scale 1), at the end "
        "of each shipped run.",
        "",
        "| scenario | speed policy | run [s] | cycle time lost [s] | "
        "lost [%] |",
        "|---|---|---|---|---|",
    ]
    for name, policy, duration, lost in rows:
        lines.append(
            f"| {name} | {policy} | {duration:.1f} | {lost:.2f} | "
            f"{100 * lost / duration:.1f} |"
        )
    lines += [
        "",
        "Ground truth (closerange.analysis.supervision_judge) on the "
        f"shipped run (its own sensors) and {len(variants)} seeded random "
        f"visits (seed {SEED}: the person's path and side, walking speed "
        "0.4-1.6 m/s, reach target near the wrist at a random instant of "
        "the cycle, either arm; cheaper sensors, see the module; each row "
        "names the walking speed and arm). v_true: the robot's "
        "largest true speed towards the person; fast: samples where it "
        "exceeds the true nearest region's v_max; violations: of those, "
        "true separation < S_p - one leaf diagonal; margin: the smallest "
        "true separation - (S_p - leaf diagonal) among the fast samples; "
        "F/F_max: the peak true force over its region's transient limit; "
        "stuck: samples stopped longer than the restart delay after the "
        "person left C(t).",
        "",
        "| run | run [s] | in C(t) | v_true [m/s] | fast | violations | "
        "margin [m] | contact samples | peak F [N] | F/F_max | "
        "force violations | stopped samples | stuck | cycle time lost [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        _judge_row("shipped", shipped),
    ]
    for k, (visit, r) in enumerate(variants):
        lines.append(
            _judge_row(f"{k} ({visit.walk_speed:.2f} m/s, {visit.arm})", r)
        )
    total = [shipped] + [r for _, r in variants]
    lines += [
        "",
        f"Totals over {len(total)} runs: "
        f"{sum(r['separation_violations'] for r in total)} separation "
        f"violations, {sum(r['force_violations'] for r in total)} force "
        f"violations, {sum(r['stuck_stops'] for r in total)} stuck stops; "
        f"{sum(r['visited_close_range'] for r in total)} runs brought the "
        "person into C(t).",
    ]
    return "\n".join(lines)


def evidence(context, variants=VARIANTS):
    """Evidence producer of block ``supervised_cell_study``
    (docs/supervisor.md); writes docs/images/supervised_cell.png."""
    with tempfile.TemporaryDirectory() as tmp:
        rows, shipped = policy_rows(Path(tmp), context.images)
    results = random_visits(build_cheap_cell(), variants)
    return block(rows, shipped, results)


# --------------------------------------------------------------------------
# The validation block (closerange validate supervised_cell_random).

VALIDATION_RESULTS = "out/validate_supervised_cell_4s"
VALIDATION_FIGURE = "validation_supervised_cell.png"
#: The metrics the block summarises (METRIC_NOTES has their meaning).
VALIDATION_SUMMARY = (
    ("separation_shortfall_m", "S_p − true separation, worst fast instant"),
    ("max_force_ratio", "true contact force / region's limit"),
    ("reaction_delay_s", "person in C(t) at full speed → slower mode"),
    ("monitor_latency_max_s", "largest measured monitor latency"),
    ("fast_share", "share of instants faster than PFL"),
    ("cycle_time_lost_s", "task time lost to the supervisor"),
)


def _g(value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if math.isinf(value):
        return "inf"
    return f"{value:.3g}"


def validation_block(
    context,
    results=VALIDATION_RESULTS,
    planned=20,
    workers=1,
    priority="nice 10",
):
    """Evidence producer of block ``validation-supervised-cell``
    (docs/validation.md), from the results folder ``results`` (relative to
    the repository) of ``closerange validate supervised_cell_random``;
    ``planned``, ``workers``, ``priority``: how the run was started."""
    import json
    import os
    import time

    from closerange.analysis.evidence import EvidenceError
    from closerange.diagrams.validate import (
        RESULTS_FILE,
        RUN_FILE,
        ResultsFile,
        ValidationSetup,
        final_records,
    )
    from closerange.diagrams.validation_report import (
        event_rates,
        metric_summary,
        replay_command,
        worst_samples,
        write_report,
    )

    folder = Path(context.root) / results
    if not (folder / RUN_FILE).exists():
        raise EvidenceError(
            f"{folder} holds no validation: run `closerange validate "
            f"supervised_cell_random --samples {planned} --duration 4 "
            f"--workers {workers} --out {results}` first"
        )
    run = json.loads((folder / RUN_FILE).read_text())
    setup = ValidationSetup(
        **{k: run[k] for k in ValidationSetup.__dataclass_fields__}
    )
    records = ResultsFile(folder / RESULTS_FILE).read()
    seeds = sorted({int(r["seed"]) for r in records})
    final = final_records(records, seeds)
    ok = [r for r in final if r["status"] == "ok"]
    worst_key = supervised_cell.METRICS_WORST
    visits = sum(r["metrics"]["visited_close_range"] > 0.5 for r in ok)
    write_report(folder, setup, final, worst_key)
    lines = [
        f"Run: `closerange validate {setup.scenario} --samples {planned} "
        f"--seed 0 --duration {setup.duration:g} --workers {workers} "
        f"--out {results}` in the background ({priority}) on this 2-core "
        "machine while a 1000-sample validation held both cores at nice 0 "
        f"(load average {os.getloadavg()[1]:.1f} over the last 5 min when "
        f"this block was written), at code {run.get('code_version', '?')}. "
        f"State at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: "
        f"**{len(final)} samples done** ({len(ok)} ok, "
        f"{len(final) - len(ok)} failed on every attempt) of the "
        f"{planned} planned; {visits} "
        "brought the person into C(t).",
        "",
        "| event | k | n | rate | 95 % upper bound |",
        "|---|---|---|---|---|",
    ]
    for key, (k, n, rate, upper) in event_rates(final).items():
        lines.append(f"| `{key}` | {k} | {n} | {_g(rate)} | < {upper:.2g} |")
    summary = metric_summary(final)
    lines += [
        "",
        "| metric | what | samples with a value | median | max |",
        "|---|---|---|---|---|",
    ]
    for key, label in VALIDATION_SUMMARY:
        if key not in summary:
            continue
        n_finite, _, median, largest, n_inf, _ = summary[key]
        lines.append(
            f"| `{key}` | {label} | {n_finite + n_inf} | {_g(median)} | "
            f"{_g(math.inf if n_inf else largest)} |"
        )
    cpu = [r["cpu_time_s"] + r["build_time_s"] for r in ok]
    if cpu:
        lines.append(
            f"| CPU per sample [s] | build + simulation | {len(cpu)} | "
            f"{_g(float(np.median(cpu)))} | {_g(max(cpu))} |"
        )
    lines += [
        "",
        f"Worst samples by `{worst_key}` (replay each with the command):",
        "",
        "| seed | walking speed [m/s] | F/F_max | shortfall [m] | events "
        "| replay |",
        "|---|---|---|---|---|---|",
    ]
    for r in worst_samples(final, worst_key, 5):
        m = r["metrics"]
        events = ", ".join(
            k.removeprefix("event_")
            for k, v in m.items()
            if k.startswith("event_") and v > 0.5
        )
        speed = r.get("values", {}).get("person.walk_speed", math.nan)
        lines.append(
            f"| {r['seed']} | {_g(speed)} | {_g(m['max_force_ratio'])} | "
            f"{_g(m['separation_shortfall_m'])} | {events or '–'} | "
            f"`{replay_command(setup, r['seed'])}` |"
        )
    _validation_figure(ok, context.images / VALIDATION_FIGURE)
    lines += [
        "",
        context.image_link(
            VALIDATION_FIGURE,
            f"largest contact force over its limit, {len(ok)} samples",
        ),
        "",
        f"The full report: `{results}/report.html`.",
    ]
    return "\n".join(lines)


def _validation_figure(ok, path):
    """Per sample: the largest true contact force over its body region's
    limit (0: no contact)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratio = np.array([r["metrics"]["max_force_ratio"] for r in ok], float)
    fig, ax = plt.subplots(figsize=(6.5, 3.0))
    ax.hist(ratio, bins=np.linspace(0.0, 1.2, 25), color="C0")
    ax.axvline(1.0, color="C3", ls="--", label="the region's force limit")
    ax.set_xlabel("largest true contact force / its region's limit")
    ax.set_ylabel("samples")
    n_contact = int(np.count_nonzero(ratio > 0))
    ax.set_title(
        f"supervised_cell_random: {len(ok)} samples, {n_contact} with a "
        "contact",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variants", type=int, default=VARIANTS)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rows, shipped = policy_rows(Path(tmp))
    variants = random_visits(build_cheap_cell(), args.variants)
    print(block(rows, shipped, variants))


if __name__ == "__main__":
    main()
