"""Record a simulated close-range monitor run (``closerange run --record``)
and replay the bag through the same diagram (``closerange replay``): the
replay's O(t) leaf counts, coverage and fault flags equal the live run's,
and its minimum distance equals within 1e-9 m.

Where the replay is not bit for bit, and why: the bag's stamps are integer
nanoseconds, so two instants of different grids that are less than 1 ns
apart (a 30 Hz camera frame and a 0.05 s log sample meet at 0.3 s, one ulp
apart) share one joint-state message; the replayed robot at such an
instant is the other grid's, 1e-17 rad away. LaserScan ranges are float32
on the wire (our scanner's are float64); a beam whose point lies within
its rounding (< 1 um) of a leaf face or a classification threshold could
mark another leaf (none did in this run).

The scenario is the shipped monitor with smaller camera images (faster)
and the fusion and close-range periods set to exactly the cameras' 1/30 s
(the shipped 0.0333333333 s comes within 1 ns of the camera instants for
the first frames, where replayed poses then differ by 3e-11 s of motion).
"""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed

from closerange.diagrams.cli import main as cli_main
from closerange.diagrams.recording import replay_scenario
from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario

DURATION = 0.7  # [s] 21 camera frames, 9 scans per laser


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    root = tmp_path_factory.mktemp("round_trip")
    module, scenario = load_scenario("close_range_monitor")
    for camera in scenario.cameras:
        camera.width, camera.height = 160, 120
    scenario.octree.update_period = 1.0 / 30.0
    scenario.reachability_period = 1.0 / 30.0
    scenario.duration = DURATION
    scenario.export_bt = "none"
    path = root / "monitor.yaml"
    path.write_text(yaml_dump_typed(scenario))
    live = run_scenario(
        path, root / "live", progress=False, record=root / "run.mcap"
    )
    replay = replay_scenario(
        root / "run", path, root / "replay", progress=False
    )
    return live, replay, root


def test_replay_gives_the_live_runs_outputs(round_trip):
    live, replay, root = round_trip
    a, b = live.log, replay.log
    # The replay lasts the bag's span (0.7 s to the ns): it may log one
    # sample more (0.7 s) than the live run, whose 14 * 0.05 s is 1 ulp
    # past its duration.
    assert replay.scenario.duration == pytest.approx(DURATION)
    n = len(a["t"])
    assert len(b["t"]) in (n, n + 1) and n >= 14
    b = {key: value[:n] for key, value in b.items() if key != "t"}
    for key in ("n_occupied", "n_occluded", "coverage", "sensor_fault"):
        assert np.array_equal(a[key], b[key]), key
    assert np.all(a["n_occupied"][1:] > 100)  # the scene is seen
    # Ground truth: the person's recorded positions pose the same person.
    assert np.array_equal(a["true_distance"], b["true_distance"])
    assert np.array_equal(a["q_human"], b["q_human"])
    # The robot within 1e-15 rad (stamps shared by instants < 1 ns apart,
    # see the module docstring), the distance within 1e-9 m.
    assert np.max(np.abs(a["q_robot"] - b["q_robot"])) < 1e-15
    d_live, d_replay = a["min_distance"][:, 0], b["min_distance"][:, 0]
    assert np.array_equal(np.isfinite(d_live), np.isfinite(d_replay))
    finite = np.isfinite(d_live)
    assert np.all(np.abs(d_live[finite] - d_replay[finite]) < 1e-9)
    assert finite.sum() > len(d_live) - 2


def test_the_recording_has_every_stream(round_trip):
    from closerange.systems.recording.bag_file import BagReader

    _, _, root = round_trip
    with BagReader(root / "run") as reader:
        topics = reader.topics
        counts = {}
        for topic, _, _ in reader.messages(list(topics)):
            counts[topic] = counts.get(topic, 0) + 1

    # Frames captured before the end (k * P < 0.7 s: the update at the
    # end instant itself never runs), each written once.
    def captured(period):
        return sum(1 for k in range(1000) if k * period < DURATION - 1e-9)

    for camera in ("kinect_left", "kinect_right"):
        assert counts[f"/{camera}/depth"] == captured(1 / 30) == 21
        assert counts[f"/{camera}/depth/labels"] == 21
        assert topics[f"/{camera}/depth/camera_info"].endswith("CameraInfo")
    for laser in ("laser_front", "laser_rear"):
        assert counts[f"/{laser}/scan"] == captured(0.08) == 9
    # Signals of time at their instants k * P <= 0.7 s (14 * 0.05 s is 1
    # ulp past 0.7).
    assert counts["/closerange/true_distance"] == 14
    assert counts["/tf"] >= 21
    assert "/closerange/human/joint_states" in topics


def test_replay_cli_errors_are_one_line(round_trip, tmp_path, capsys):
    _, _, root = round_trip
    code = cli_main(
        [
            "replay",
            str(tmp_path / "missing.mcap"),
            "--scenario",
            str(root / "monitor.yaml"),
            "--out",
            str(tmp_path / "x"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "missing.mcap" in err
    code = cli_main(
        [
            "run",
            str(root / "monitor.yaml"),
            "--record",
            str(root / "run.mcap"),
            "--out",
            str(tmp_path / "y"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "exists" in err and len(err.splitlines()) == 1
    # A playback config naming a sensor the scenario does not have: the
    # message names the playback file and both sensor lists.
    playback = tmp_path / "playback.yaml"
    playback.write_text("sensors:\n- {name: kinect, topic: /k/depth}\n")
    code = cli_main(
        [
            "replay",
            str(root / "run"),
            "--scenario",
            str(root / "monitor.yaml"),
            "--playback",
            str(playback),
            "--out",
            str(tmp_path / "z"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert str(playback) in err and "['kinect']" in err
    assert "kinect_left" in err
    # A bad field in it: named with its value, before anything is built.
    playback.write_text(
        "sensors:\n- {name: kinect_left, topic: /kinect_left/depth}\n"
        "gap_tolerance: -1\n"
    )
    code = cli_main(
        [
            *["replay", str(root / "run")],
            "--scenario",
            str(root / "monitor.yaml"),
            "--playback",
            str(playback),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert str(playback) in err and "gap_tolerance" in err and "-1" in err


def test_reading_the_base_pose_leaves_the_fused_tree_alone():
    """The /tf recorder reads X_WB between fusions. The fuser's tree keeps
    its own copy of X_WB: Eval returns the source's cached value, which
    Drake overwrites in place when the source is evaluated at a later time
    (before the copy, reading the base pose moved the tree and changed the
    distance by up to 1.3 mm in this scenario)."""
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from closerange.systems.mapping.obstacle_octree import (
        ObstacleOctreeConfig,
        ObstacleOctreeFuser,
    )

    builder = DiagramBuilder()
    fuser = builder.AddSystem(ObstacleOctreeFuser(ObstacleOctreeConfig()))
    source = builder.AddSystem(
        ConstantValueSource(AbstractValue.Make(RigidTransform([1, 2, 3])))
    )
    builder.Connect(source.get_output_port(), fuser.GetInputPort("X_WB"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    fuser_context = fuser.GetMyContextFromRoot(context)
    tree, _ = fuser.compute(fuser_context)
    cached = source.get_output_port().Eval(
        source.GetMyContextFromRoot(context)
    )
    cached.set_translation([9, 9, 9])  # what a later evaluation does
    assert np.array_equal(tree.X_WB.translation(), [1, 2, 3])


def copy_bag_without(source, target, drop):
    """Copies a bag, leaving out the messages ``drop(topic, t [s])``
    selects (and keeping the recorded periods)."""
    from closerange.systems.recording.bag_file import BagReader, BagWriter

    with BagReader(source) as reader, BagWriter(target) as writer:
        for topic, period in reader.periods().items():
            writer.set_period(topic, period)
        for topic, time_ns, message in reader.messages(list(reader.topics)):
            if not drop(topic, time_ns * 1e-9):
                writer.write(topic, message, time_ns)
    return writer.path


def test_a_gap_in_a_replayed_camera_is_a_sensor_fault(round_trip):
    """kinect_left's frames of (0.2 s, 0.6 s) lost: the monitor flags the
    camera stale (SENSOR_STALE) from the fusion where its newest frame (0.2
    s) is older than its period + stale_margin, latched until
    fault_clear_frames new frames after the gap, as it would a live camera
    that stopped; the other sensors stay healthy and the run up to the gap
    is the live run's."""
    from closerange.systems.mapping.obstacle_octree import SENSOR_STALE

    live, _, root = round_trip
    bag = copy_bag_without(
        root / "run",
        root / "gap",
        lambda topic, t: topic.startswith("/kinect_left/") and 0.2 < t < 0.6,
    )
    replay = replay_scenario(
        bag, root / "monitor.yaml", root / "replay_gap", progress=False
    )
    # Sample 0 precedes the first fusion: every sensor is missing, live
    # and replayed; compare from sample 1.
    assert np.array_equal(
        live.log["sensor_fault"][0], replay.log["sensor_fault"][0]
    )
    t = live.log["t"][1:]
    fault = replay.log["sensor_fault"][1 : len(t) + 1]
    assert np.all(live.log["sensor_fault"][1:] == 0)
    # Fusions at k / 30 s; the log at t shows the last fusion at or before
    # t, which sees the frames stamped before it (a frame arrives 1 us after
    # its stamp). Stale once the 0.2 s frame is older than one period +
    # stale_margin; cleared at the fusion that has seen fault_clear_frames
    # frames after the gap (0.6 s, 0.633 s, ...).
    octree = load_scenario(root / "monitor.yaml")[1].octree
    period = 1.0 / 30.0
    fused = np.floor(t / period + 1e-6) * period
    clear = 0.6 + octree.fault_clear_frames * period
    stale = (fused - 0.2 > period + octree.stale_margin) & (
        fused < clear - 1e-6
    )
    assert stale.sum() >= 7
    assert np.array_equal(fault[:, 0], np.where(stale, SENSOR_STALE, 0))
    assert np.all(fault[:, 1:] == 0)
    before = live.log["t"] <= 0.2 + 1e-9
    for key in ("n_occupied", "n_occluded", "min_distance"):
        a, b = live.log[key][before], replay.log[key][: len(before)][before]
        assert np.allclose(a, b, rtol=0, atol=1e-9, equal_nan=True), key


def test_the_recording_converted_to_ros1_replays_the_same(round_trip):
    """rosbags' own converter turns our MCAP bag into a ROS 1 .bag (the
    periods in the MCAP metadata are lost: the playback fits them to the
    stamps); its replay gives the MCAP replay's outputs."""
    from rosbags.convert import convert

    from closerange.systems.recording import ros_messages as rm

    _, replay, root = round_trip
    ros1 = root / "run_ros1.bag"
    convert(
        [root / "run"],
        ros1,
        dst_storage="",
        dst_version=None,
        compress=None,
        compress_mode="",
        default_typestore=rm.typestore("ros2"),
        typestore=rm.typestore("ros1"),
        exclude_topics=[],
        include_topics=[],
        exclude_msgtypes=[],
        include_msgtypes=[],
    )
    from closerange.systems.recording.bag_file import BagReader

    with BagReader(ros1) as reader:
        assert reader.dialect == "ros1" and ros1.is_file()
        assert reader.periods() == {}  # ROS 1 has no custom metadata
        assert "/kinect_left/depth" in reader.topics
    again = replay_scenario(
        ros1, root / "monitor.yaml", root / "replay_ros1", progress=False
    )
    a, b = replay.log, again.log
    n = min(len(a["t"]), len(b["t"]))
    for key in ("n_occupied", "n_occluded", "coverage", "sensor_fault"):
        assert np.array_equal(a[key][:n], b[key][:n]), key
    assert np.allclose(
        a["min_distance"][:n], b["min_distance"][:n], rtol=0, atol=1e-9
    )
