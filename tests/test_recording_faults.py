"""Bad recordings fail towards caution: an error naming the topic and the
time before the simulation starts, or a flagged fault (``sensor_fault``,
the fuser's codes) with a cautious output."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import CameraInfo

from closerange.systems.mapping.obstacle_octree import (
    SENSOR_MISSING,
    SENSOR_OK,
    SENSOR_STALE,
)
from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.recording import ros_messages as rm
from closerange.systems.recording.bag_file import BagWriter
from closerange.systems.recording.bag_playback import (
    BagPlayback,
    BagPlaybackConfig,
    PlaybackSensorConfig,
)

PERIOD = 0.05  # [s] 20 Hz
W, H = 16, 12


def depth(k):
    return np.full((H, W), 1.0 + 0.01 * k, np.float32)


def write_bag(path, times, image=None, format="mcap", extra=None):
    """A camera topic with a frame stamped at each time [s] (logged 1 ms
    later, in list order); ``image(k, stamp_ns, dialect)`` may return a
    custom message for frame k."""
    with BagWriter(path, format) as bag:
        d = bag.dialect
        for k, t in enumerate(times):
            ns = rm.seconds_to_ns(t)
            msg = image(k, ns, d) if image else None
            if msg is None:
                msg = rm.depth_image_message(d, depth(k), ns, "cam", seq=k)
            log_ns = rm.seconds_to_ns(max(times[: k + 1]) + 0.001) + k
            bag.write("/cam/depth", msg, log_ns)
        for topic, ns, msg in extra(bag.dialect) if extra else []:
            bag.write(topic, msg, ns)
    return bag.path


def camera(**kw):
    return BagPlaybackConfig(
        sensors=[
            PlaybackSensorConfig(name="cam", kind="camera", topic="/cam/depth")
        ],
        **kw,
    )


TIMES = [k * PERIOD for k in range(10)]


def test_a_missing_topic_is_named(tmp_path):
    path = write_bag(tmp_path / "a", TIMES)
    config = camera()
    config.sensors[0].topic = "/kinect/depth"
    with pytest.raises(rm.RecordingError, match=r"topic /kinect/depth miss"):
        BagPlayback(path, config)
    with pytest.raises(rm.RecordingError, match=r"no such file"):
        BagPlayback(tmp_path / "nothing.bag", camera())


def test_a_wrong_encoding_names_topic_and_time(tmp_path):
    def rgb(k, ns, d):
        if k != 3:
            return None
        msg = rm.depth_image_message(d, depth(k), ns, "cam")
        msg.encoding = "rgb8"
        return msg

    path = write_bag(tmp_path / "a", TIMES, rgb)
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /cam/depth at t = 0\.150000000 s: encoding 'rgb8'",
    ):
        BagPlayback(path, camera())


def test_a_wrong_image_size_names_topic_and_time(tmp_path):
    def small(k, ns, d):
        if k != 4:
            return None
        return rm.depth_image_message(d, np.ones((6, 8)), ns, "cam")

    path = write_bag(tmp_path / "a", TIMES, small)
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /cam/depth at t = 0\.200000000 s: image 8x6, "
        r"expected 16x12",
    ):
        BagPlayback(path, camera())
    # Against the scenario's camera: the first frame already differs.
    path = write_bag(tmp_path / "b", TIMES)
    with pytest.raises(rm.RecordingError, match=r"image 16x12, camera 'cam'"):
        BagPlayback(
            path,
            camera(),
            expected={"cam": DepthCameraConfig(width=32, height=24)},
        )


def test_a_truncated_data_block_names_topic_and_time(tmp_path):
    def short(k, ns, d):
        if k != 2:
            return None
        msg = rm.depth_image_message(d, depth(k), ns, "cam")
        msg.data = msg.data[:-8]  # a row cut short
        return msg

    path = write_bag(tmp_path / "a", TIMES, short)
    with pytest.raises(
        rm.RecordingError,
        match=r"t = 0\.100000000 s: 760 data bytes, expected step 64 x "
        r"height 12 = 768",
    ):
        BagPlayback(path, camera())


@pytest.mark.parametrize("format", ["mcap", "ros1"])
def test_a_truncated_file_is_an_error_naming_the_bag(tmp_path, format):
    path = write_bag(tmp_path / "a", TIMES, format=format)
    storage = path if format == "ros1" else path / "a.mcap"
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) // 2])
    with pytest.raises(rm.RecordingError, match=r"truncated or corrupt"):
        BagPlayback(path, camera())


def test_timestamps_out_of_order(tmp_path):
    times = list(TIMES)
    times[5], times[6] = times[6], times[5]  # 0.30 s logged before 0.25 s
    path = write_bag(tmp_path / "a", times)
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /cam/depth at t = 0\.250000000 s: stamp earlier than "
        r"the previous message's \(0\.300000000 s\): timestamps out of order",
    ):
        BagPlayback(path, camera())
    # Delivered in the bag's order instead: the capture time goes back,
    # for a downstream detector to see (issue #15's "time going backwards").
    playback = BagPlayback(path, camera(out_of_order="deliver"))
    simulator = Simulator(playback)
    port = playback.GetOutputPort("capture_time_cam")
    seen = []
    for t in np.arange(0.0005, 0.5, 0.0005):  # finer than the 1 ms tick
        simulator.AdvanceTo(t)
        seen.append(port.Eval(simulator.get_context())[0])
    seen = np.array(seen)
    assert np.any(np.diff(seen) < 0)
    assert math.isclose(seen[np.argmax(np.diff(seen) < 0) + 1], 0.25)


def test_a_gap_longer_than_a_period_is_a_stale_sensor(tmp_path):
    times = [t for t in TIMES if not 0.2 < t < 0.4]  # 0.25, 0.3, 0.35 lost
    path = write_bag(tmp_path / "a", times)
    playback = BagPlayback(path, camera())
    assert math.isclose(playback.period("cam"), PERIOD)
    simulator = Simulator(playback)
    context = simulator.get_context()
    fault = playback.GetOutputPort("sensor_fault")
    seq = playback.GetOutputPort("sequence_cam")
    image = playback.GetOutputPort("depth_image_cam")
    assert fault.Eval(context)[0] == SENSOR_MISSING
    for t in np.arange(0.005, 0.5, 0.005):
        simulator.AdvanceTo(t)
        held = playback.GetOutputPort("capture_time_cam").Eval(context)[0]
        age = t - held
        # Stale once the newest frame is older than 1.5 periods (gap
        # tolerance 0.5): from 0.275 s until the frame of 0.40 s.
        want = SENSOR_STALE if age > 1.5 * PERIOD + 1e-9 else SENSOR_OK
        assert fault.Eval(context)[0] == want, t
        # The held frame stays the last one received (no invented data).
        k = int(seq.Eval(context)[0])
        assert np.all(image.Eval(context).data[:, :, 0] == depth(k))
    stale = [
        t
        for t in np.arange(0.005, 0.5, 0.005)
        if 0.2 + 1.5 * PERIOD + 1e-9 < t < 0.4
    ]
    assert len(stale) > 20


def test_irregular_stamps_are_polled_and_never_early(tmp_path):
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.03, 0.07, 12))  # jittered real data
    path = write_bag(tmp_path / "a", times)
    playback = BagPlayback(path, camera(tick=0.002))
    simulator = Simulator(playback)
    port = playback.GetOutputPort("capture_time_cam")
    origin = times[0]
    for t in np.arange(0.0, times[-1] - origin, 0.0005):
        simulator.AdvanceTo(t)
        held = port.Eval(simulator.get_context())[0]
        # The newest stamp at or before t, found within one tick.
        due = (times - origin)[(times - origin) <= t + 1e-9]
        assert held <= t + 1e-9
        assert held == pytest.approx(due[-1], abs=1e-9) or (
            t - (due[-1]) < 0.002 + 1e-9
        )


def test_joint_states_without_a_plant_joint_are_named(tmp_path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from closerange.systems.common.model_paths import (
        add_closerange_models,
        model_url,
    )

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    (lwr,) = parser.AddModels(url=model_url("kuka_lwr4/kuka_lwr4.sdf"))
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("lwr_link_0", lwr)
    )
    plant.Finalize()
    names = [f"lwr_joint_{i}" for i in range(1, 7)]  # joint 7 missing

    def joints(d):
        return [
            (
                "/joint_states",
                rm.seconds_to_ns(0.1),
                rm.joint_state_message(
                    d, names, np.zeros(6), rm.seconds_to_ns(0.1)
                ),
            )
        ]

    path = write_bag(tmp_path / "a", TIMES, extra=joints)
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /joint_states at t = 0\.100000000 s: joint state "
        r"without the plant positions \['lwr_joint_7'\]",
    ):
        BagPlayback(path, camera(), plant=plant, robot_instances=[lwr])
    # Renamed by the config, the same bag fills the plant's positions.
    config = camera(joint_names={"lwr_joint_6": "lwr_joint_7"})
    names[5] = "lwr_joint_6"
    with pytest.raises(rm.RecordingError, match=r"\['lwr_joint_6'\]"):
        BagPlayback(path, config, plant=plant, robot_instances=[lwr])


def test_intrinsics_other_than_the_scenario_camera(tmp_path):
    model = DepthCameraConfig(width=W, height=H)
    info = model.camera_info()
    wrong = CameraInfo(
        W, H, info.focal_x() * 1.01, info.focal_y(), info.center_x(), 5.5
    )

    def infos(d):
        return [
            (
                "/cam/depth/camera_info",
                0,
                rm.camera_info_message(d, wrong, 0, "cam"),
            )
        ]

    path = write_bag(tmp_path / "a", TIMES, extra=infos)
    config = camera()
    config.sensors[0].camera_info_topic = "/cam/depth/camera_info"
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /cam/depth/camera_info at t = 0\.000000000 s: "
        r"intrinsics \(fx, fy, cx, cy\)",
    ):
        BagPlayback(path, config, expected={"cam": model})
    BagPlayback(path, config)  # without a scenario camera: nothing to check


def test_a_scan_with_another_beam_count(tmp_path):
    def scans(d):
        return [
            (
                "/scan",
                rm.seconds_to_ns(t),
                rm.laser_scan_message(
                    d,
                    np.ones(5 if k != 2 else 4),
                    -1.0,
                    0.5,
                    0.1,
                    10,
                    0.1,
                    rm.seconds_to_ns(t),
                    "las",
                ),
            )
            for k, t in enumerate([0.0, 0.1, 0.2, 0.3])
        ]

    path = write_bag(tmp_path / "a", TIMES, extra=scans)
    config = BagPlaybackConfig(
        sensors=[PlaybackSensorConfig(name="las", kind="laser", topic="/scan")]
    )
    with pytest.raises(
        rm.RecordingError,
        match=r"topic /scan at t = 0\.200000000 s: 4 beams, expected 5",
    ):
        BagPlayback(path, config)
    config.sensors[0].topic = "/cam/depth"
    with pytest.raises(rm.RecordingError, match=r"needs sensor_msgs/msg/Lase"):
        BagPlayback(path, config)


def test_a_tf_frame_not_linked_to_the_world(tmp_path):
    from pydrake.math import RigidTransform

    def tf(d):
        X = RigidTransform([0.1, 0.2, 0.3])
        return [("/tf", 0, rm.tf_message(d, [("odom", "cam", X)], 0))]

    path = write_bag(tmp_path / "a", TIMES, extra=tf)
    config = camera()
    config.sensors[0].frame_id = "cam"
    with pytest.raises(
        rm.RecordingError, match=r"TF frame 'odom' is not linked to the world"
    ):
        BagPlayback(path, config)
    config.world_frame = "odom"
    playback = BagPlayback(path, config)
    X = playback.GetOutputPort("X_WS_cam").Eval(
        playback.CreateDefaultContext()
    )
    assert np.allclose(X.translation(), [0.1, 0.2, 0.3])
