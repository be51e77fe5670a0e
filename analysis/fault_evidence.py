"""The injected-fault table of docs/close_range_monitor.md: every fault of
tests/fixtures/fault_study.py on the shipped close_range_monitor scenario,
its measured detection delay, and what the outputs do, against the
simulated scene's ground truth; and the demo's false-alarm measures.

  python -m closerange.analysis.evidence fault_table   # writes the block
  python -m closerange.analysis.fault_evidence [--width 160]  # prints it
  python -m closerange.analysis.fault_evidence --false-alarms LOG.npz ...

(from the repository root; the last form reads the ``log.npz`` of
``closerange run close_range_monitor`` runs, e.g. of two branches).
"""

import argparse
import math
import tempfile
import time

import numpy as np

from tests.fixtures.fault_study import FAULT_START, cases, run_case

DURATION = 1.0  # [s]
# [s] the before/after runs of the deck cameras: the whole demo (the
# person comes near the robot from 2.5 s on).
LAYOUT_DURATION = 6.0
# [m] a real ToF camera's depth noise (about 1 % of the range) against the
# self-filter's Kinect-tuned tolerance.
TOF_SIGMA = 0.004

# False alarms of the demo: the monitored distance this far below the
# truth [m] (more than two leaf diagonals at 0.09 m), and a "stop" alarm:
# min_distance below STOP_DISTANCE while the truth is above CLEAR_DISTANCE.
FAR_BELOW = 0.3
STOP_DISTANCE = 0.1
CLEAR_DISTANCE = 0.3


def false_alarm_measures(log):
    """The demo's false-alarm numbers from a log.npz dictionary, over the
    samples after the first fusion (finite min_distance)."""
    d = np.asarray(log["min_distance"])[:, 0]
    truth = np.asarray(log["true_distance"])[:, 0]
    ok = np.isfinite(d)
    d, truth = d[ok], truth[ok]
    out = {
        "samples": int(len(d)),
        "median_gap_m": float(np.median(truth - d)),
        "share_far_below": float(np.mean(d < truth - FAR_BELOW)),
        "share_stop_alarm": stop_alarm_share(d, truth),
        "share_zero": float(np.mean(d <= 0.0)),
    }
    if "sensor_fault" in log:
        fault = np.asarray(log["sensor_fault"])[ok]
        out["share_sensor_fault"] = float(np.mean(np.any(fault > 0, axis=1)))
    if "unobserved_distance" in log:
        u = np.asarray(log["unobserved_distance"])[ok, 0]
        out["share_stop_alarm_with_unobserved"] = stop_alarm_share(
            np.fmin(d, u), truth
        )
        out["share_unobserved_positive"] = float(np.mean(u > 0))
        out["unobserved_distance_median_m"] = float(np.median(u))
    if "blind_spot" in log:
        out["share_blind_spot"] = float(
            np.mean(np.asarray(log["blind_spot"])[ok, 0] > 0)
        )
    return out


def _ms(x):
    return "—" if not math.isfinite(x) else f"{1000 * x:.0f}"


def what_the_outputs_do(r):
    """One line from the measured numbers of a case."""
    d, u = r["min_distance_median"], r["unobserved_distance_median"]
    blind = f"`blind_spot` on {r['blind_spot_share']:.0%} of samples"
    if r.get("code", "none") == "none":
        head = "no `sensor_fault`"
    else:
        head = f"`sensor_fault` {r['code']}, latched"
    if d == 0.0 and r.get("code", "none") != "none":
        what = "`min_distance` 0: the faulted view counts as occluded"
    elif d == 0.0:
        what = "`min_distance` 0: the robot's own body seen as obstacle"
    else:
        what = (
            f"`min_distance` {d:.2f} m, {r['worst_excess']:.2f} m above "
            f"the truth at worst; `unobserved_distance` {u:.2f} m"
        )
    return f"{head}; {what}; {blind}"


def fault_table(width, duration=DURATION):
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        for name in cases():
            result, log, scenario = run_case(name, width, duration, directory)
            rows.append((name, result))
            print(name, result, flush=True)
    header = (
        "| case | fault | code | delay from start [ms] | from the first "
        "touched frame [ms] | sensor period [ms] | samples safe | "
        "min_distance after [m] | unobserved_distance after [m] | "
        "what the outputs do |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = []
    for name, r in rows:
        safe = f"{r['samples'] - r['violations']} / {r['samples']}"
        lines.append(
            f"| {name} | {r['description']} | {r.get('code', '—')} | "
            f"{_ms(r.get('delay', math.nan))} | "
            f"{_ms(r.get('frame_delay', math.nan))} | "
            f"{_ms(r.get('period', math.nan))} | {safe} | "
            f"{r['min_distance_median']:.3f} | "
            f"{r['unobserved_distance_median']:.3f} | "
            f"{what_the_outputs_do(r)} |"
        )
    return header + "\n" + "\n".join(lines)


# The seed's two assumptions as options, on the fault-free scenario and on
# the shadow box: how much of C(t) stays unobserved, how near the robot it
# is, what a supervisor stopping on min(min_distance, unobserved_distance)
# would do, and whether the box is still covered.
ASSUMPTIONS = (
    ("none (default)", {}),
    ("robot_shadow: free", {"robot_shadow": "free"}),
    (
        "robot_shadow: free + laser_free_columns: true",
        {"robot_shadow": "free", "laser_free_columns": True},
    ),
)


def stop_alarm_share(distance, truth):
    """Share of samples where ``distance`` is below STOP_DISTANCE while
    the truth is above CLEAR_DISTANCE (a stop with no one near)."""
    return float(
        np.mean((distance < STOP_DISTANCE) & (truth > CLEAR_DISTANCE))
    )


# [m] in B: the OmniRob's deck top (0.60 m) plus one leaf; robot leaves
# below it are the platform's.
PLATFORM_TOP_B = 0.69


def next_to_robot_split(tree, robot_volume, z_max_B=None):
    """(n, n_outside_every_view) of the U(t) leaves that touch (face, edge
    or corner) a leaf the robot fills (with ``z_max_B`` [m]: a filled leaf
    whose centre lies below that height in B, e.g. the platform's): how
    many of them lie in no sensor's field of view at all, i.e. no rule
    that reads the sensors can ever see them free."""
    from scipy import ndimage

    shape = tree.grid.shape
    solid = np.asarray(robot_volume, bool).reshape(shape)
    source = solid
    if z_max_B is not None:
        k = np.arange(shape[2])
        centre_z = tree.grid.lo_B[2] + (k + 0.5) * tree.grid.leaf_size
        source = solid & (centre_z < z_max_B)[None, None, :]
    touching = ndimage.binary_dilation(source, np.ones((3, 3, 3), bool))
    near = tree.unobserved.reshape(shape) & touching & ~solid
    view = np.bitwise_or.reduce(tree.sensor_flags, axis=0) & 1  # FLAG_VIEW
    outside = near & (view.reshape(shape) == 0)
    return int(np.count_nonzero(near)), int(np.count_nonzero(outside))


def enclosed_not_free(tree, robot_volume):
    """(leaves, components) of the not-free space (not seen free, not
    trusted by the expiry rule, not filled by the robot, no O(t) leaf)
    that is enclosed: 26-connected components touching neither the box's
    sides or top nor an O(t) leaf. Only such space could a rule clear by
    "nothing can have entered it" (the laser plane and free space around
    it); the rest connects to where bodies come from."""
    from scipy import ndimage

    shape = tree.grid.shape
    solid = np.asarray(robot_volume, bool).reshape(shape)
    labels = tree.labels.reshape(shape)
    trusted = tree.free_until.reshape(shape) > tree.time
    not_free = ~((labels == 1) | trusted | solid)
    parts, n = ndimage.label(not_free, np.ones((3, 3, 3), bool))
    edge = np.zeros(shape, bool)
    edge[[0, -1]] = edge[:, [0, -1]] = edge[:, :, -1] = True
    open_ids = np.unique(parts[(edge | (labels >= 2)) & not_free])
    enclosed = not_free & ~np.isin(parts, open_ids)
    n_enclosed = len(np.unique(parts[enclosed]))
    return int(np.count_nonzero(enclosed)), n_enclosed


def box_share_in_unobserved(tree, n=5):
    """Share of an n³ lattice of points of the shadow box (world frame)
    whose leaf is in U(t): the box's own space is reported, not only some
    other blind spot nearer the robot."""
    from tests.fixtures.fault_study import SHADOW_BOX_CENTRE, SHADOW_BOX_SIZE

    axes = [
        c + np.linspace(-0.49, 0.49, n) * s
        for c, s in zip(SHADOW_BOX_CENTRE, SHADOW_BOX_SIZE)
    ]
    p_W = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p_B = tree.X_WB.inverse().multiply(p_W.T).T
    flat = tree.grid.flat_index_B(p_B)
    inside = flat >= 0
    return float(np.mean(inside & tree.unobserved[np.maximum(flat, 0)]))


def blind_spot_table(width, duration=DURATION):
    import dataclasses

    from tests.fixtures.fault_study import evaluate, scenario_for, simulate

    lines = [
        "| assumptions | unobserved_share (median) | unobserved_distance "
        "median / max [m] | samples with unobserved_distance > 0 | "
        "stop alarms, min_distance alone | stop alarms, min(min_distance, "
        "unobserved_distance) | U(t) leaves touching the robot's filled "
        "leaves: in no sensor's field of view | shadow box: samples safe | "
        "shadow box: share of its points in U(t) at the end | not-free "
        "leaves enclosed by the robot and free space (components) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as directory:
        for label, options in ASSUMPTIONS:
            runs = {}
            for name in ("frozen_camera", "shadow_box"):
                scenario, _, _ = scenario_for(name, width, directory)
                scenario.faults = []
                scenario.octree = dataclasses.replace(
                    scenario.octree, **options
                )
                runs[name] = (
                    simulate(scenario, duration, keep_tree=True),
                    scenario,
                )
            log, scenario = runs["frozen_camera"]
            after = np.isfinite(log["min_distance"][:, 0])
            d = log["min_distance"][after, 0]
            u = log["unobserved_distance"][after, 0]
            truth = log["true_distance"][after, 0]
            share = np.median(log["unobserved_share"][after, 0])
            near, outside = next_to_robot_split(
                log["tree"], log["robot_volume"]
            )
            box = evaluate(*runs["shadow_box"], None)
            safe = f"{box['samples'] - box['violations']} / {box['samples']}"
            in_u = box_share_in_unobserved(runs["shadow_box"][0]["tree"])
            enclosed, parts = enclosed_not_free(
                log["tree"], log["robot_volume"]
            )
            lines.append(
                f"| {label} | {share:.3f} | {np.median(u):.3f} / "
                f"{np.max(u):.3f} | {np.mean(u > 0):.0%} | "
                f"{stop_alarm_share(d, truth):.0%} | "
                f"{stop_alarm_share(np.fmin(d, u), truth):.0%} | "
                f"{outside} of {near} | {safe} | "
                f"{in_u:.0%} | {enclosed} ({parts}) |"
            )
            print(lines[-1], flush=True)
    return "\n".join(lines)


def layout_runs(width, duration, deck):
    """(demo log with its last tree after ``duration`` [s], shadow-box log
    after DURATION, scenario) of the fault-free scenario with the demo's
    layout or the deck cameras."""
    from tests.fixtures.fault_study import scenario_for, simulate

    logs = []
    with tempfile.TemporaryDirectory() as directory:
        # The box case for the fault study's duration: later the platform
        # drives into the box (it stands 0.07-0.15 m in front of the deck
        # for the first second).
        for name, t in (("frozen_camera", duration), ("shadow_box", DURATION)):
            scenario, _, _ = scenario_for(
                name, width, directory, FAULT_START, deck=deck
            )
            scenario.faults = []
            logs.append(simulate(scenario, t, keep_tree=True))
    return logs[0], logs[1], scenario


def layout_measures(width, duration, deck):
    """The before/after numbers of the deck cameras (see layout_table)."""
    from tests.fixtures.fault_study import evaluate

    demo, box, scenario = layout_runs(width, duration, deck)
    alarms = false_alarm_measures(demo)
    near, outside = next_to_robot_split(demo["tree"], demo["robot_volume"])
    near_p, outside_p = next_to_robot_split(
        demo["tree"], demo["robot_volume"], PLATFORM_TOP_B
    )
    r = evaluate(box, scenario, None)
    return {
        "near": near,
        "outside": outside,
        "near_platform": near_p,
        "outside_platform": outside_p,
        "stop": alarms["share_stop_alarm"],
        "stop_with_unobserved": alarms["share_stop_alarm_with_unobserved"],
        "unobserved_positive": alarms["share_unobserved_positive"],
        "box_seen": r["distance_ok_share"],
        "box_safe": f"{r['samples'] - r['violations']} / {r['samples']}",
        "box_excess": r["worst_excess"],
        "samples": alarms["samples"],
        "coverage": float(
            np.median(np.asarray(demo["coverage"])[demo["t"] > 0.1, 0])
        ),
    }


def layout_table(width, duration):
    """The demo's layout against the deck cameras' (markdown rows)."""
    lines = [
        "| layout | `coverage` of C(t) (median) | U(t) leaves touching the "
        "robot's filled leaves: in no "
        "sensor's field of view | of them touching the platform | samples "
        "with unobserved_distance > 0 | stop alarms, min_distance alone | "
        "stop alarms, min(min_distance, unobserved_distance) | shadow box: "
        "samples with min_distance <= truth + leaf diagonal | shadow box: "
        "samples safe | shadow box: min_distance − truth, worst [m] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, deck in (
        ("2 Kinects + 2 lasers (the demo)", False),
        ("+ 5 deck ToF cameras", True),
        (
            f"+ 5 deck ToF cameras, σ {1000 * TOF_SIGMA:.0f} mm (1 % at "
            f"{TOF_SIGMA / 0.01:.1f} m)",
            TOF_SIGMA,
        ),
    ):
        m = layout_measures(width, duration, deck)
        lines.append(
            f"| {label} | {m['coverage']:.3f} | "
            f"{m['outside']} of {m['near']} | "
            f"{m['outside_platform']} of {m['near_platform']} | "
            f"{m['unobserved_positive']:.0%} | {m['stop']:.0%} | "
            f"{m['stop_with_unobserved']:.0%} | {m['box_seen']:.0%} | "
            f"{m['box_safe']} | {m['box_excess']:.3f} |"
        )
        print(lines[-1], flush=True)
    return "\n".join(lines)


def period_cpu(scenario, start, end):
    """(n,) [s] process CPU of each fusion period in [start, end) of the
    whole simulation of ``scenario`` (renders, noise, the monitor, the
    scripted scene; no Meshcat)."""
    from pydrake.systems.analysis import Simulator

    module = __import__(
        "closerange.diagrams.close_range_monitor", fromlist=["build"]
    )
    built = module.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(start)
    period = scenario.octree.update_period
    out = []
    t = start
    while t < end - 1e-9:
        t += period
        c0 = time.process_time()
        simulator.AdvanceTo(t)
        out.append(time.process_time() - c0)
    return np.array(out)


def deck_camera_cost(start=1.0, end=1.5):
    """[ms] per fusion period, process CPU medians, the demo as shipped
    (640x480 Kinects) without and with the deck cameras, both in this
    process: the monitor's cycle (analysis/monitor_cycle.py: self-filters,
    sets, fusion, C(t), distance, glue) and the whole simulated period
    (adds the renders, the noise model, the scripted scene)."""
    import closerange.diagrams.scenario as scenario_module
    from closerange.analysis import monitor_cycle
    from tests.fixtures.fault_study import add_deck_cameras

    load = scenario_module.load_scenario
    out = {}
    for label, deck in (("demo", False), ("deck", True)):

        def patched(name, _deck=deck):
            module, scenario = load(name)
            scenario.export_bt = "none"
            if _deck:
                add_deck_cameras(scenario)
            return module, scenario

        scenario_module.load_scenario = patched
        try:
            _, cpus = monitor_cycle.measure(0.09, start, end)
            whole = period_cpu(patched("close_range_monitor")[1], start, end)
        finally:
            scenario_module.load_scenario = load
        cycle = sum(cpus.values())
        out[f"{label}_cycle_cpu_ms"] = float(np.median(cycle)) * 1e3
        out[f"{label}_camera_stages_cpu_ms"] = 1e3 * float(
            np.median(cpus["camera_self_filter"] + cpus["camera_sets"])
        )
        out[f"{label}_period_cpu_ms"] = float(np.median(whole)) * 1e3
    return out


def cost_lines(cost, start=1.0, end=1.5):
    added_cycle = cost["deck_cycle_cpu_ms"] - cost["demo_cycle_cpu_ms"]
    added = cost["deck_period_cpu_ms"] - cost["demo_period_cpu_ms"]
    return (
        "Cost of the deck cameras, the demo as shipped (640×480 Kinects), "
        f"fusion periods in [{start}, {end}) s, process CPU medians per "
        "period, both layouts in one process on a shared machine: the "
        f"monitor's cycle {cost['demo_cycle_cpu_ms']:.1f} → "
        f"{cost['deck_cycle_cpu_ms']:.1f} ms (+{added_cycle:.1f}; camera "
        f"self-filters + sets {cost['demo_camera_stages_cpu_ms']:.1f} → "
        f"{cost['deck_camera_stages_cpu_ms']:.1f} ms); the whole simulated "
        f"period {cost['demo_period_cpu_ms']:.1f} → "
        f"{cost['deck_period_cpu_ms']:.1f} ms (+{added:.1f}; the renders "
        "and the noise model of the five cameras are about "
        f"{added - added_cycle:.1f} ms of it)."
    )


def markdown(width, duration=DURATION):
    """The block: the fault table and the U(t)-under-assumptions table."""
    return (
        f"The shipped scenario with {width}×{width * 3 // 4} cameras, "
        f"{duration} s, faults from {FAULT_START} s, one log sample per "
        "fusion. *Delay*: from the fault's start (or from the first frame "
        "it touches) to the first fusion whose `sensor_fault` entry of the "
        "faulted sensor is not 0. *Samples safe*: `min_distance` <= true "
        "distance + one leaf diagonal, or `unobserved_distance` <= true "
        "distance with a fault or `blind_spot` set. *After*: medians from "
        "the fault's start.\n\n"
        + fault_table(width, duration)
        + "\n\nU(t) without faults, under the seed's assumptions "
        f"(`ObstacleOctreeConfig`), {width}×{width * 3 // 4} cameras, "
        f"{duration} s. *Stop alarms*: samples below {STOP_DISTANCE} m "
        f"while the truth is above {CLEAR_DISTANCE} m. *Shadow box*: the "
        "same run with the box, samples where `min_distance` <= truth + "
        "one leaf diagonal or `unobserved_distance` <= truth with "
        "`blind_spot` set.\n\n"
        + blind_spot_table(width, duration)
        + "\n\nThe deck cameras (tests/fixtures/fault_study.py "
        "`DECK_CAMERA_POSES`), fault-free, "
        f"{width}×{width * 3 // 4} Kinects and 176×132 ToF cameras, "
        f"{LAYOUT_DURATION} s: the same measures, and whether the shadow "
        "box is seen.\n\n"
        + layout_table(width, LAYOUT_DURATION)
        + "\n\n"
        + cost_lines(deck_camera_cost())
    )


def evidence(context, width=160):
    """Evidence producer of block ``fault_table``
    (docs/close_range_monitor.md)."""
    return markdown(width)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--false-alarms", nargs="+", metavar="LOG")
    args = parser.parse_args()
    if args.false_alarms:
        for name in args.false_alarms:
            print(name, false_alarm_measures(dict(np.load(name))))
        return
    print(markdown(args.width))


if __name__ == "__main__":
    main()
