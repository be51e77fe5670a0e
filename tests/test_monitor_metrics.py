"""The monitor's validation metrics (diagrams/close_range_monitor.py
``metrics``) on hand-made logs: detection delays and events computed here
by hand from the log's fault column and the scenario's frame periods."""

import math

import numpy as np
import pytest

from closerange.diagrams import close_range_monitor
from closerange.diagrams.scenario import load_scenario
from closerange.systems.perception.fault_injection import FaultConfig

PERIOD = 1.0 / 30.0  # the fusion period of the shipped monitor


@pytest.fixture(scope="module")
def scenario():
    _, scenario = load_scenario("close_range_monitor")
    # hand_log's column 0 is this camera's.
    assert scenario.octree.sensors[0].name == "kinect_left"
    return scenario


def hand_log(scenario, raised_from=None, column=0, false_alarm_at=None):
    """A 2 s log at the fusion period: distances 0.5 m (monitor) and 0.6 m
    (truth); sensor ``column`` faulted from the row fusing at
    ``raised_from`` [s]."""
    t = np.arange(1, 61) * PERIOD
    n_sensors = len(scenario.octree.sensors)
    fault = np.zeros((len(t), n_sensors))
    fused_at = t - PERIOD
    if raised_from is not None:
        fault[fused_at >= raised_from - 1e-9, column] = 3
    if false_alarm_at is not None:
        fault[np.argmin(abs(fused_at - false_alarm_at)), 1] = 1
    return {
        "t": t,
        "min_distance": np.full((len(t), 1), 0.5),
        "true_distance": np.full((len(t), 1), 0.6),
        "sensor_fault": fault,
    }


TIMING = {"sim_time_s": 2.0, "wall_time_s": 1.0, "cpu_time_s": 1.0}


def test_fault_detection_delay_from_the_first_frame_the_fault_touches(
    scenario,
):
    scenario.faults = [
        FaultConfig(target="kinect_left", kind="freeze", start=0.71)
    ]
    camera_period = 1.0 / scenario.cameras[0].rate_hz
    first_frame = math.ceil(0.71 / camera_period) * camera_period
    # Flagged in the tree fused two fusion periods after that frame.
    raised = first_frame + 2 * PERIOD
    out = close_range_monitor.metrics(
        hand_log(scenario, raised_from=raised), scenario, TIMING
    )
    k = np.argmax(np.arange(60) * PERIOD >= raised - 1e-9)
    assert out["fault_detection_delay_s"] == pytest.approx(
        k * PERIOD - first_frame
    )
    # Later than one camera frame: late.
    assert out["event_fault_late"] == 1.0
    # No false alarm: the only fault began at the injected one.
    assert out["event_fault_flag"] == 0.0


def test_a_fault_flagged_at_once_is_in_time_and_an_early_flag_is_false(
    scenario,
):
    scenario.faults = [
        FaultConfig(target="kinect_left", kind="blind", start=0.8)
    ]
    camera_period = 1.0 / scenario.cameras[0].rate_hz
    first_frame = math.ceil(0.8 / camera_period - 1e-6) * camera_period
    out = close_range_monitor.metrics(
        hand_log(scenario, raised_from=first_frame, false_alarm_at=0.4),
        scenario,
        TIMING,
    )
    assert out["fault_detection_delay_s"] <= camera_period + 1e-9
    assert out["event_fault_late"] == 0.0
    # Another sensor's fault at 0.4 s, before the injection: a false alarm.
    assert out["event_fault_flag"] == 1.0


def test_an_unclaimed_or_absent_fault_gives_no_event(scenario):
    # Lasers get no blind check (sensor_health): no claim, no event.
    scenario.faults = [
        FaultConfig(target="laser_front", kind="blind", start=0.5)
    ]
    out = close_range_monitor.metrics(hand_log(scenario), scenario, TIMING)
    assert math.isnan(out["fault_detection_delay_s"])
    assert math.isnan(out["event_fault_late"])
    # A fault scheduled after the run is no injection.
    scenario.faults = [
        FaultConfig(target="kinect_left", kind="freeze", start=1000.0)
    ]
    out = close_range_monitor.metrics(hand_log(scenario), scenario, TIMING)
    assert math.isnan(out["event_fault_late"])
    assert out["event_fault_flag"] == 0.0


def test_a_pose_fault_flagged_in_a_tree_of_older_frames_is_no_false_alarm(
    scenario,
):
    # The pose is read at the fusion: the tree fused at 1.3 s from frames
    # captured at 1.2667 s flags a NaN pose that began at 1.29 s.
    scenario.faults = [
        FaultConfig(target="kinect_left", kind="nan", start=1.29)
    ]
    out = close_range_monitor.metrics(
        hand_log(scenario, raised_from=1.3 - PERIOD), scenario, TIMING
    )
    assert out["event_fault_flag"] == 0.0
    assert out["fault_detection_delay_s"] == 0.0
    assert out["event_fault_late"] == 0.0
