"""Faults injected into the shipped close_range_monitor scenario through
its ``faults:`` section, against the simulated scene's ground truth
(tests/fixtures/fault_study.py; the table of docs/close_range_monitor.md
is the same study at a higher resolution, analysis/fault_evidence.py).

For each case: no fault is flagged before the fault starts; the faulted
sensor's ``sensor_fault`` rises, with the expected code, within one frame
period of the first frame the fault touches; and at every logged sample
``min_distance`` <= true distance + one leaf diagonal, or
``unobserved_distance`` <= true distance with a fault or the blind-spot
flag set."""

import dataclasses

import numpy as np
import pytest

from closerange.analysis.fault_evidence import (
    PLATFORM_TOP_B,
    next_to_robot_split,
)
from tests.fixtures.fault_study import (
    evaluate,
    run_case,
    scenario_for,
    simulate,
)

# Small cameras (80x60) and a short run keep each case a few seconds; the
# checks do not depend on the resolution (the floor sample needs >= 20
# rays, a 80x60 camera has hundreds on the floor).
WIDTH = 80
START = 0.3  # [s] the fault's start (the first fusions come at 0.067 s)
DURATION = 0.6  # [s]

CASES = [
    ("frozen_camera", "frozen"),
    ("blinded_camera", "blind"),
    ("dropped_laser", "stale"),
    ("delayed_camera", "bad_time"),
    ("shifted_mount", "inconsistent"),
    ("nan_robot_positions", "robot_state"),
    ("frozen_robot_positions", "robot_state"),
]


@pytest.mark.parametrize("name,code", CASES)
def test_fault_is_flagged_within_one_frame_and_the_monitor_stays_safe(
    name, code, tmp_path
):
    result, log, scenario = run_case(
        name, WIDTH, DURATION, tmp_path, start=START
    )
    assert not result["flag_before_start"], result
    assert result["code"] == code, result
    # Detected at the first fusion after the first touched frame (a
    # fusion runs every camera period; 1e-6: the stamps' rounding).
    assert result["frame_delay"] <= result["period"] + 1e-6, result
    assert result["violations"] == 0, result


def test_box_in_the_robot_shadow_is_reported_as_a_blind_spot(tmp_path):
    """The case of issue #15: a box hidden from both cameras by the deck
    and above the laser plane. The monitor cannot see it, so min_distance
    is above the truth; the unobserved-space output must cover it."""
    result, log, scenario = run_case(
        "shadow_box", WIDTH, DURATION, tmp_path, start=START
    )
    assert not result["flag_before_start"], result
    # The monitored distance really misses the box (the case is real) ...
    assert result["worst_excess"] > 0.2, result
    # ... and at every sample the blind-spot output bounds the truth.
    assert result["violations"] == 0, result


def test_a_fault_that_ends_clears_after_good_frames_and_the_monitor_recovers(
    tmp_path,
):
    """Latched, not forever: a 0.2 s freeze is flagged while it lasts and
    for fault_clear_frames good frames after, then the monitor reports the
    distance it reported before the fault."""
    scenario, _, _ = scenario_for("frozen_camera", WIDTH, tmp_path, START)
    scenario.faults = [dataclasses.replace(scenario.faults[0], duration=0.2)]
    log = simulate(scenario, 1.0)
    period = scenario.octree.update_period
    fused_at = log["t"] - period  # the tree each sample shows
    column = [s.name for s in scenario.octree.sensors].index("kinect_left")
    flagged = log["sensor_fault"][:, column] > 0
    end = START + 0.2
    clear = end + (scenario.octree.fault_clear_frames + 1) * period
    during = (fused_at >= START + period) & (fused_at < end)
    assert np.all(flagged[during])
    after = fused_at > clear + 1e-6
    assert np.any(after) and not np.any(flagged[after])
    d = log["min_distance"][:, 0]
    before = (fused_at > 0.1) & (fused_at < START)
    # Before and after the fault the same healthy sensors see the same
    # slowly moving scene: the distance is back within one leaf.
    h = scenario.octree.leaf_size
    assert np.all(d[after] > 0)
    assert abs(np.median(d[after]) - np.median(d[before])) < h


def test_the_shadow_box_leaves_no_trace_in_what_the_monitor_reads(tmp_path):
    """Why no blind-spot rule can both cover the shadow box and let the
    demo's robot move (docs/close_range_monitor.md, *What a rule can
    claim*): with and without the box, every sensor's sets and every
    monitor output are identical at every sample, while the true distance
    differs. Any rule is a function of what the sensors deliver, so a rule
    that covers the box reports, in the demo without it, unobserved space
    at most the box's distance from the robot."""
    runs = {}
    for name in ("shadow_box", "frozen_camera"):
        scenario, _, _ = scenario_for(name, WIDTH, tmp_path, START)
        scenario.faults = []  # the plain demo, with and without the box
        runs[name] = simulate(scenario, 0.3, keep_tree=True)
    box, demo = runs["shadow_box"], runs["frozen_camera"]
    assert np.array_equal(box["tree"].sensor_flags, demo["tree"].sensor_flags)
    for key in (
        "min_distance",
        "unobserved_distance",
        "n_unobserved",
        "sensor_fault",
    ):
        assert np.array_equal(box[key], demo[key]), key
    after = box["t"] > 0.1
    # The box is really there: the truth differs by more than 0.3 m.
    gap = demo["true_distance"][after, 0] - box["true_distance"][after, 0]
    assert np.all(gap > 0.3)


def test_deck_cameras_see_the_shadow_box(tmp_path):
    """The layout that covers the shadow box (tests/fixtures/fault_study.py
    DECK_CAMERA_POSES: five short-range ToF cameras watching the deck's
    sides and the rear deck): the box is *seen*, so ``min_distance`` <=
    truth + one leaf diagonal at every sample (not only bounded by an
    unobserved distance of 0), and no U(t) leaf touching the platform's
    filled leaves lies outside every sensor's field of view (without them
    the box is missed, test_box_in_the_robot_shadow_is_reported_as_a_
    blind_spot, and most such leaves lie outside every view: the fault
    table of docs/close_range_monitor.md)."""
    scenario, _, _ = scenario_for(
        "shadow_box", WIDTH, tmp_path, START, deck=True
    )
    scenario.faults = []
    log = simulate(scenario, DURATION, keep_tree=True)
    result = evaluate(log, scenario, None, START)
    assert result["samples"] > 10 and not result["flag_before_start"]
    assert result["distance_ok_share"] == 1.0, result
    near, outside = next_to_robot_split(
        log["tree"], log["robot_volume"], PLATFORM_TOP_B
    )
    assert near > 0 and outside == 0, (near, outside)
