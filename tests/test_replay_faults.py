"""The scenario's ``faults:`` act on a replayed recording as on the live
run: the monitor records a short run of close_range_monitor, replays the
bag with a frozen camera and a dropped laser, and flags each within one
frame period of the first frame the fault touches (with the same codes as
live, tests/test_monitor_faults.py); robot signal faults on a replay are
refused naming the field."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed

from closerange.diagrams.recording import replay_scenario
from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario
from closerange.systems.common.config import ConfigError
from closerange.systems.mapping.sensor_health import (
    SENSOR_FROZEN,
    SENSOR_STALE,
)
from closerange.systems.perception.fault_injection import FaultConfig

DURATION = 0.7  # [s]
START = 0.3  # [s]


def _scenario():
    module, scenario = load_scenario("close_range_monitor")
    for camera in scenario.cameras:
        camera.width, camera.height = 80, 60
    scenario.duration = DURATION
    scenario.export_bt = "none"
    scenario.log_period = scenario.octree.update_period
    return scenario


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay_faults")
    path = root / "monitor.yaml"
    path.write_text(yaml_dump_typed(_scenario()))
    run_scenario(path, root / "live", progress=False, record=root / "run.mcap")
    return root


def test_faults_on_a_replay_are_flagged_within_one_frame(bag):
    scenario = _scenario()
    scenario.faults = [
        FaultConfig(target="kinect_left", kind="freeze", start=START),
        FaultConfig(target="laser_front", kind="drop", start=START),
    ]
    path = bag / "faulted.yaml"
    path.write_text(yaml_dump_typed(scenario))
    replay = replay_scenario(bag / "run", path, bag / "replay", progress=False)
    log = replay.log
    names = [s.name for s in scenario.octree.sensors]
    fused_at = log["t"] - scenario.octree.update_period
    for sensor, code, period in (
        ("kinect_left", SENSOR_FROZEN, 1.0 / 30.0),
        ("laser_front", SENSOR_STALE, 1.0 / 12.5),
    ):
        column = log["sensor_fault"][:, names.index(sensor)]
        assert not np.any(column[(fused_at > 0.1) & (fused_at < START)])
        first_frame = np.ceil(START / period - 1e-6) * period
        # (Before the first frames every sensor is missing: from START.)
        raised = np.flatnonzero((column > 0) & (fused_at >= START - 1e-9))
        assert len(raised), sensor
        k = raised[0]
        assert column[k] == code, sensor
        assert fused_at[k] - first_frame <= period + 1e-6, sensor


def test_robot_signal_faults_on_a_replay_are_refused(bag):
    scenario = _scenario()
    scenario.faults = [
        FaultConfig(target="robot_positions", kind="nan", start=START)
    ]
    path = bag / "robot_fault.yaml"
    path.write_text(yaml_dump_typed(scenario))
    with pytest.raises(ConfigError, match=r"faults\[0\].target"):
        replay_scenario(bag / "run", path, bag / "replay2", progress=False)
