"""Recording a running diagram to a bag and playing it back: the playback's
outputs equal what the live sensors gave the systems that read them, bit
for bit where the wire format keeps the bits (float32 depth, float64 joint
positions), within float32 rounding where it does not (LaserScan ranges).

The live values are read at the sensors' own sample times, where the
systems that consume them (the fuser) run: KinectNoise draws the noise of
frame floor(t * rate) of the *evaluation* time t, so between two frames a
reader sees the held frame with another noise draw than at the frame time.
"""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from closerange.diagrams.scene import add_kinematic_scene
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.common.frame_pose import FramePoseInWorld
from closerange.systems.mapping.obstacle_octree import (
    SENSOR_MISSING,
    SENSOR_OK,
)
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
)
from closerange.systems.perception.laser_scanner import (
    AddLaserScanner,
    LaserScannerConfig,
)
from closerange.systems.recording import ros_messages as rm
from closerange.systems.recording.bag_file import BagReader, BagWriter
from closerange.systems.recording.bag_playback import (
    BagPlayback,
    BagPlaybackConfig,
    PlaybackSensorConfig,
)
from closerange.systems.recording.bag_recorder import (
    DepthImageRecorder,
    JointStateRecorder,
    LaserScanRecorder,
    SignalRecorder,
    TransformRecorder,
)

R_WC = RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float))


def _directives():
    return [
        ModelDirective(
            add_model=AddModel(
                name="lwr",
                file="package://closerange_models/kuka_lwr4/kuka_lwr4.sdf",
            )
        ),
        ModelDirective(
            add_weld=AddWeld(parent="world", child="lwr::lwr_link_0")
        ),
    ]


def _camera_config():
    # Looks along +x of the world at the arm from 2 m, 64x48 (fast).
    return DepthCameraConfig(
        name="cam",
        width=64,
        height=48,
        min_range=0.5,
        X_PS=Transform(RigidTransform(R_WC, [-2.0, 0.0, 0.6])),
    )


def _laser_config():
    return LaserScannerConfig(
        name="las",
        fov_deg=180.0,
        resolution_deg=2.0,
        max_range=5.0,
        X_PS=Transform(RigidTransform([0.0, -1.5, 0.3])),
    )


def build_live(bag):
    """The LWR swinging its joints in front of a world-fixed camera and a
    laser, every stream recorded to ``bag``. Returns (diagram, handles)."""
    builder = DiagramBuilder()
    scene = add_kinematic_scene(builder, _directives())
    plant, scene_graph = scene.plant, scene.scene_graph
    lwr = plant.GetModelInstanceByName("lwr")
    wall = Box(0.1, 6.0, 3.0)
    scene_graph.RegisterAnchoredGeometry(
        plant.get_source_id(),
        _geometry("wall", wall, RigidTransform([1.5, 0, 1.5])),
    )
    times = [0.0, 0.25, 0.5, 1.0]
    q = np.array([np.sin(2.0 * np.array(times) + j) for j in range(7)])
    trajectory = PiecewisePolynomial.CubicShapePreserving(times, q)
    motion = builder.AddSystem(TrajectorySource(trajectory))
    builder.Connect(motion.get_output_port(), scene.position_input("lwr"))
    camera = AddDepthCamera(
        builder, plant, scene_graph, _camera_config(), render_label_image=True
    )
    laser_config = _laser_config()
    laser = AddLaserScanner(builder, plant, scene_graph, laser_config)
    cam_config = camera.config
    rec = builder.AddSystem(
        DepthImageRecorder(
            bag,
            "/cam/depth",
            cam_config.camera_info(),
            1.0 / cam_config.rate_hz,
            frame_id="cam",
        )
    )
    for port in ("depth_image", "capture_time", "label_image"):
        builder.Connect(camera.GetOutputPort(port), rec.GetInputPort(port))
    scan_rec = builder.AddSystem(
        LaserScanRecorder(bag, "/scan", laser_config, frame_id="las")
    )
    builder.Connect(
        laser.GetOutputPort("ranges"), scan_rec.GetInputPort("ranges")
    )
    builder.Connect(
        laser.GetOutputPort("scan_time"), scan_rec.GetInputPort("capture_time")
    )
    names = plant.GetPositionNames(
        lwr, add_model_instance_prefix=False, always_add_suffix=False
    )
    joints = builder.AddSystem(
        JointStateRecorder(bag, names, [1 / 30, 1 / 12.5, 0.05])
    )
    builder.Connect(motion.get_output_port(), joints.get_input_port())
    hand = FramePoseInWorld(plant, plant.GetFrameByName("lwr_link_7", lwr))
    hand = builder.AddSystem(hand)
    builder.Connect(scene.query_output_port(), hand.get_input_port())
    tf = builder.AddSystem(TransformRecorder(bag, [("world", "hand")], 1 / 30))
    builder.Connect(hand.get_output_port(), tf.get_input_port())
    signal = builder.AddSystem(
        SignalRecorder(bag, "/closerange/q0", 1, 0.05, "q0_rad")
    )
    from pydrake.systems.primitives import Demultiplexer

    demux = builder.AddSystem(Demultiplexer(7, 1))
    builder.Connect(motion.get_output_port(), demux.get_input_port())
    builder.Connect(demux.get_output_port(0), signal.get_input_port())
    diagram = builder.Build()
    return diagram, dict(
        camera=camera,
        laser=laser,
        motion=motion,
        trajectory=trajectory,
        hand=hand,
        plant=plant,
        lwr=lwr,
        names=names,
    )


def _geometry(name, shape, X):
    from pydrake.geometry import (
        GeometryInstance,
        MakePhongIllustrationProperties,
        PerceptionProperties,
        RenderLabel,
    )

    instance = GeometryInstance(X, shape, name)
    perception = PerceptionProperties()
    perception.AddProperty("label", "id", RenderLabel(7))
    instance.set_perception_properties(perception)
    instance.set_illustration_properties(
        MakePhongIllustrationProperties([0.5, 0.5, 0.5, 1])
    )
    return instance


def camera_times():
    return [k / 30 for k in range(1, 15)]


def laser_times():
    return [k / 12.5 for k in range(1, 6)]


def record(path, format="mcap"):
    """Simulates the live diagram into a bag at ``path``; returns what the
    live sensors' readers saw at each consumer time (see module doc)."""
    with BagWriter(path, format) as bag:
        diagram, h = build_live(bag)
        simulator = Simulator(diagram)
        root = simulator.get_mutable_context()
        live = {}
        for t in sorted(set(camera_times()) | set(laser_times())):
            simulator.AdvanceTo(t)
            cam, las = h["camera"], h["laser"]
            c_cam = cam.GetMyContextFromRoot(root)
            c_las = las.GetMyContextFromRoot(root)
            depth = cam.GetOutputPort("depth_image").Eval(c_cam).data
            live[t] = dict(
                depth=depth[:, :, 0].copy(),
                capture=cam.GetOutputPort("capture_time").Eval(c_cam)[0],
                ranges=las.GetOutputPort("ranges").Eval(c_las).copy(),
                scan_time=las.GetOutputPort("scan_time").Eval(c_las)[0],
            )
        bag.write_held_frames(root)
    return bag.path, live, h


def playback_config(**kw):
    return BagPlaybackConfig(
        sensors=[
            PlaybackSensorConfig(
                name="cam",
                kind="camera",
                topic="/cam/depth",
                camera_info_topic="/cam/depth/camera_info",
            ),
            PlaybackSensorConfig(name="las", kind="laser", topic="/scan"),
        ],
        **kw,
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "run.mcap"
    return record(path)


def _play(path, config=None, h=None, expected=None, **kw):
    plant = h["plant"] if h else None
    instances = [h["lwr"]] if h else ()
    return BagPlayback(
        path,
        config or playback_config(),
        plant=plant,
        robot_instances=instances,
        expected=expected,
        **kw,
    )


def test_depth_and_scans_replay_as_the_live_readers_saw_them(recording):
    path, live, h = recording
    playback = _play(
        path,
        h=h,
        expected={"cam": h["camera"].config, "las": h["laser"].config},
    )
    simulator = Simulator(playback)
    context = simulator.get_context()
    for t in sorted(live):
        simulator.AdvanceTo(t)
        got = live[t]
        fault = playback.GetOutputPort("sensor_fault").Eval(context)
        # The scan of 0.40 s, whose event (0.48 s) came after the end, was
        # written by write_held_frames: no sensor runs out before the end.
        assert np.all(fault == SENSOR_OK), t
        if t in camera_times():
            z = playback.GetOutputPort("depth_image_cam").Eval(context)
            # 32FC1 keeps the float32 bits of the noisy depth image.
            assert np.array_equal(
                z.data[:, :, 0], got["depth"], equal_nan=True
            )
            port = playback.GetOutputPort("capture_time_cam")
            capture = port.Eval(context)[0]
            # Stamps are integer nanoseconds: 0.5 ns of rounding.
            assert abs(capture - got["capture"]) <= 0.5e-9
            k = round(got["capture"] * 30)
            seq = playback.GetOutputPort("sequence_cam").Eval(context)[0]
            assert seq == k
        if t in laser_times():
            r = playback.GetOutputPort("ranges_las").Eval(context)
            # LaserScan ranges are float32 on the wire: half a float32 ulp.
            valid = np.isfinite(got["ranges"])
            assert np.array_equal(np.isfinite(r), valid)
            assert np.all(
                np.abs(r[valid] - got["ranges"][valid])
                <= 2.0**-24 * got["ranges"][valid]
            )
            scan = playback.GetOutputPort("capture_time_las").Eval(context)
            assert abs(scan[0] - got["scan_time"]) <= 0.5e-9
    depth = live[camera_times()[-1]]["depth"]
    assert np.mean(np.isfinite(depth)) > 0.5  # the scene is seen
    assert np.mean(np.isfinite(got["ranges"])) > 0.5


def test_joint_states_and_tf_at_the_capture_times(recording):
    path, live, h = recording
    config = playback_config()
    config.sensors[0].frame_id = "hand"  # any TF frame: the arm's hand
    playback = _play(path, config, h)
    assert playback.position_names == h["names"]
    simulator = Simulator(playback)
    context = simulator.get_context()
    plant = h["plant"]
    plant_context = plant.CreateDefaultContext()
    hand = plant.GetFrameByName("lwr_link_7", h["lwr"])
    for t in camera_times():
        simulator.AdvanceTo(t)
        capture = playback.GetOutputPort("capture_time_cam").Eval(context)[0]
        q_cam = playback.GetOutputPort("robot_positions_cam").Eval(context)
        # The motion the live diagram sampled at the capture time and now
        # (TrajectorySource outputs trajectory.value(t)); float64 on the
        # wire, recorded at these very instants: bit-exact.
        trajectory = h["trajectory"]
        q_true = trajectory.value(round(capture * 30) / 30).ravel()
        assert np.array_equal(q_cam, q_true)
        q_now = playback.GetOutputPort("robot_positions").Eval(context)
        assert np.array_equal(q_now, trajectory.value(t).ravel())
        # /tf gives the frame now (as a live sensor's X_WS), recorded at
        # these instants.
        plant.SetPositions(plant_context, h["lwr"], q_now)
        X_true = hand.CalcPoseInWorld(plant_context)
        X = playback.GetOutputPort("X_WS_cam").Eval(context)
        # geometry_msgs/Transform: float64, quaternion round trip ~1e-15.
        assert np.allclose(
            X.GetAsMatrix4(), X_true.GetAsMatrix4(), rtol=0, atol=1e-12
        )


def test_joint_states_are_written_once_per_instant(recording):
    path = recording[0]
    with BagReader(path) as reader:
        stamps = [t for _, t, _ in reader.messages(["/joint_states"])]
        values = [m.data[0] for _, _, m in reader.messages(["/closerange/q0"])]
    assert len(stamps) == len(set(stamps))
    # The 1/30, 1/12.5 and 0.05 s grids up to the end of the simulation,
    # each instant once where grids coincide (0, 0.1, 0.2, 0.4, ...).
    t_end = camera_times()[-1]
    grid = {
        round(k * p, 9)
        for p in (1 / 30, 0.08, 0.05)
        for k in range(int(t_end / p + 1e-9) + 1)
    }
    assert sorted(round(s * 1e-9, 9) for s in stamps) == sorted(grid)
    assert len(values) == int(t_end / 0.05) + 1


def test_two_simulators_on_one_playback_do_not_interfere(recording):
    path, live, h = recording
    playback = _play(path, h=h)
    a, b = Simulator(playback), Simulator(playback)
    times = camera_times()
    a.AdvanceTo(times[9])
    b.AdvanceTo(times[3])
    port = playback.GetOutputPort("depth_image_cam")
    assert np.array_equal(
        port.Eval(a.get_context()).data[:, :, 0],
        live[times[9]]["depth"],
        equal_nan=True,
    )
    assert np.array_equal(
        port.Eval(b.get_context()).data[:, :, 0],
        live[times[3]]["depth"],
        equal_nan=True,
    )
    seq = playback.GetOutputPort("sequence_cam")
    assert seq.Eval(a.get_context())[0] == 9
    assert seq.Eval(b.get_context())[0] == 3


def test_before_the_first_message_the_output_is_cautious(recording):
    path, _, h = recording
    config = playback_config()
    playback = _play(path, config, h)
    context = playback.CreateDefaultContext()
    z = playback.GetOutputPort("depth_image_cam").Eval(context).data
    assert np.all(np.isnan(z))  # invalid: never free space
    t = playback.GetOutputPort("capture_time_cam").Eval(context)[0]
    assert t == -math.inf  # stale to the fuser's age check
    fault = playback.GetOutputPort("sensor_fault").Eval(context)
    assert np.all(fault == SENSOR_MISSING)


@pytest.mark.parametrize("format", ["sqlite3", "ros1"])
def test_other_formats_replay_the_same(tmp_path, recording, format):
    path, live, h = record(tmp_path / "run", format)
    assert path.suffix == (".bag" if format == "ros1" else "")
    playback = _play(path, h=h)
    simulator = Simulator(playback)
    for t in camera_times()[:5]:
        simulator.AdvanceTo(t)
        z = playback.GetOutputPort("depth_image_cam").Eval(
            simulator.get_context()
        )
        assert np.array_equal(
            z.data[:, :, 0], live[t]["depth"], equal_nan=True
        )
    # ROS 1 headers carry seq: the frame number k of capture time k/30.
    seq = playback.GetOutputPort("sequence_cam").Eval(simulator.get_context())
    assert seq[0] == 4  # at 5/30 s: the frame of 4/30 s


def test_bad_config_names_the_field(recording):
    path = recording[0]
    with pytest.raises(ConfigError, match=r"kind = 'sonar'"):
        load_config(
            BagPlaybackConfig,
            data="sensors: [{name: cam, kind: sonar, topic: /x}]",
        )
    with pytest.raises(ConfigError, match=r"topic = 'cam/depth'"):
        BagPlayback(
            path,
            BagPlaybackConfig(
                sensors=[PlaybackSensorConfig(name="cam", topic="cam/depth")]
            ),
        )
    with pytest.raises(ConfigError, match=r"gap_tolerance = -1"):
        BagPlayback(path, playback_config(gap_tolerance=-1.0))


def test_the_bag_opens_with_rosbags_and_the_mcap_reader(recording):
    """The usual ROS 2 tools read what we write: rosbags' own reader and
    the mcap library's (which ROS 2's rosbag2_storage_mcap is built on)."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path = recording[0]
    counts = {}
    with Reader(path) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        types = {c.topic: c.msgtype for c in reader.connections}
        assert reader.message_count == sum(counts.values())
    assert types["/cam/depth"] == "sensor_msgs/msg/Image"
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    store = get_typestore(Stores.ROS2_HUMBLE)
    mcap_counts = {}
    with open(path / f"{path.name}.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            mcap_counts[topic] = mcap_counts.get(topic, 0) + 1
            assert channel.message_encoding == "cdr"
            assert schema.encoding == "ros2msg"
            assert schema.name == types[topic]
            if topic == "/cam/depth" and message.log_time == 0:
                msg = store.deserialize_cdr(message.data, schema.name)
                assert (msg.width, msg.height, msg.encoding) == (
                    64,
                    48,
                    "32FC1",
                )
                assert rm.stamp_ns(msg.header) == 0
    assert mcap_counts == counts
    assert counts["/cam/depth"] == counts["/cam/depth/camera_info"] == 14
    assert counts["/cam/depth/labels"] == 14


def test_the_documented_playback_yaml_loads():
    config = load_config(
        BagPlaybackConfig,
        data="""
sensors:
- {name: kinect_left, kind: camera, topic: /kinect_left/depth,
   camera_info_topic: /kinect_left/depth/camera_info}
- {name: laser_front, kind: laser, topic: /laser_front/scan}
joint_state_topic: /joint_states
joint_names: {arm_joint_1: lwr_joint_1}
base_frame: ""
gap_tolerance: 0.5
out_of_order: error
""",
    )
    assert config.joint_names == {"arm_joint_1": "lwr_joint_1"}
    assert [s.kind for s in config.sensors] == ["camera", "laser"]
    with pytest.raises(ConfigError, match=r"out_of_order = 'skip'"):
        load_config(
            BagPlaybackConfig,
            data="sensors: [{name: a, topic: /a}]\nout_of_order: skip",
        )


def test_recorders_reject_bad_arguments(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        info = _camera_config().camera_info()
        with pytest.raises(ValueError, match=r"period = 0.0, must be > 0"):
            DepthImageRecorder(bag, "/d", info, 0.0)
        with pytest.raises(ValueError, match=r"encoding 'rgb8'"):
            DepthImageRecorder(bag, "/d", info, 0.1, encoding="rgb8")
        with pytest.raises(ValueError, match=r"no periods"):
            JointStateRecorder(bag, ["a"], [])
        with pytest.raises(ValueError, match=r"period = -1"):
            SignalRecorder(bag, "/s", 1, -1, "x")
    with pytest.raises(FileExistsError, match="not overwriting"):
        BagWriter(tmp_path / "bag")
