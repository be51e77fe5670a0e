"""A scenario's sensor streams to a bag (``closerange run --record``) and a
bag back through the scenario's diagram (``closerange replay``).

A diagram that supports both takes ``build(scenario, meshcat, sources=,
recording=)``: ``sources`` says where the robot's motion and the sensors'
frames come from (:class:`LiveSources`: the scenario's scripted motion and
simulated sensors; :class:`ReplaySources`: a bag), ``recording`` is a
:class:`~closerange.systems.recording.bag_file.BagWriter` the live run's
streams go to (:func:`add_scene_recorders`). Everything between (the
self-filter, the octree, the distance, the drawing) is the same diagram.

Topics, for sensors named as in the scenario (docs/recording.md):
``/<camera>/depth`` (Image 32FC1 [m]) with ``/camera_info`` and, when the
cameras render them, ``/labels`` (16SC1, ground truth); ``/<laser>/scan``
(LaserScan); ``/joint_states`` (the robot); ``/tf`` (world -> robot base,
world -> each sensor); ground truth ``/closerange/true_distance``
(Float64MultiArray [m]) and ``/closerange/<instance>/joint_states`` (the
other scripted instances: the person).
"""

import dataclasses
from pathlib import Path

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from closerange.diagrams.keyframes import (
    add_scripted_motion,
    instance_positions_from_keyframes,
)
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.common.frame_pose import FramePoseInWorld
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    resolve_frame,
)
from closerange.systems.perception.fault_injection import (
    ROBOT_SIGNALS,
    SensorFaultInjector,
)
from closerange.systems.perception.self_filter import (
    AddSelfFilteredSensor,
    DepthSelfFilter,
    ScanSelfFilter,
)
from closerange.systems.recording import ros_messages as rm
from closerange.systems.recording.bag_file import BagReader
from closerange.systems.recording.bag_playback import (
    GRID_DELAY,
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

JOINT_STATES = "/joint_states"
TRUE_DISTANCE = "/closerange/true_distance"
WORLD = "world"


def camera_topic(name):
    return f"/{name}/depth"


def laser_topic(name):
    return f"/{name}/scan"


def instance_topic(instance):
    return f"/closerange/{instance}/joint_states"


def tf_frame(scoped_name):
    """The TF frame id of a scoped plant frame (``a::b`` -> ``b``)."""
    return scoped_name.split("::")[-1]


@dataclasses.dataclass
class SensorPorts:
    """What a source hands the fuser for one sensor, and the sensor
    system itself (live: the DepthCamera / LaserScanner; replay: None)."""

    rays: object  # ClassifiedRays output port (the self-filter's)
    X_WS: object  # RigidTransform output port, S in W now
    sensor: object = None


def _position_names(plant, instance):
    return plant.GetPositionNames(
        instance, add_model_instance_prefix=False, always_add_suffix=False
    )


class LiveSources:
    """The scenario's scripted motion and its simulated sensors (the
    default). ``render_labels``: cameras also render label images (ground
    truth for a recording)."""

    def __init__(self, render_labels=False):
        self.render_labels = render_labels

    def positions(self, builder, scene, instance_name, motion):
        """The output port of an instance's positions (scripted)."""
        source = add_scripted_motion(builder, scene, instance_name, motion)
        return source.get_output_port()

    def robot_positions(self, builder, scene, scenario):
        return self.positions(
            builder, scene, scenario.robot_instance, scenario.robot_motion
        )

    def add_sensor(
        self,
        builder,
        scene,
        sensor_config,
        filter_config,
        q,
        faults=(),
        fault_seed=0,
    ):
        """The sensor, its scheduled ``faults`` (FaultConfig list, see
        ``AddSelfFilteredSensor``) and its self-filter fed ``q``."""
        added = AddSelfFilteredSensor(
            builder,
            scene.plant,
            scene.scene_graph,
            sensor_config,
            filter_config,
            q,
            render_label_image=self.render_labels,
            faults=faults,
            fault_seed=fault_seed,
        )
        return SensorPorts(added.rays, added.X_WS, added.sensor)


def default_playback_config(scenario):
    """The playback config of a bag this module recorded from
    ``scenario``: the topics above, the robot's joint names unchanged."""
    sensors = [
        PlaybackSensorConfig(
            name=c.name,
            kind="camera",
            topic=camera_topic(c.name),
            camera_info_topic=camera_topic(c.name) + "/camera_info",
        )
        for c in scenario.cameras
    ] + [
        PlaybackSensorConfig(
            name=s.name, kind="laser", topic=laser_topic(s.name)
        )
        for s in scenario.lasers
    ]
    return BagPlaybackConfig(sensors=sensors, joint_state_topic=JOINT_STATES)


class ReplaySources:
    """A bag in place of the scripted motion and the simulated sensors:
    the robot's positions from its joint states, each sensor's frames
    through the same self-filter as live, poses from the scenario's mounts
    (or /tf where the playback config names the sensor's frame), the other
    scripted instances (the person) from their recorded positions when the
    bag has them. A bag without joint states (``joint_state_topic: ""``,
    a real camera's frames alone) holds the robot, and one without an
    instance's positions that instance, at the scenario's first keyframe.

    ``playback``: a BagPlaybackConfig, a YAML file of one, or None (the
    topics a recording of this scenario has)."""

    def __init__(self, bag_path, playback=None):
        self.bag_path = Path(bag_path)
        # A playback YAML is read now, so that its errors name its own
        # fields before the scenario is built.
        self.playback_name = (
            f"playback {playback}"
            if playback is not None
            else "the default playback (the topics of a recording)"
        )
        if isinstance(playback, (str, Path)):
            try:
                playback = load_config(
                    BagPlaybackConfig, filename=str(playback)
                )
            except ConfigError as error:
                raise ConfigError(f"{self.playback_name}: {error}") from None
        self.playback_config = playback
        self.playback = None  # the BagPlayback system, once built

    def _config(self, scenario):
        if self.playback_config is None:
            return default_playback_config(scenario)
        return self.playback_config

    def robot_positions(self, builder, scene, scenario):
        plant = scene.plant
        robot = plant.GetModelInstanceByName(scenario.robot_instance)
        for k, fault in enumerate(scenario.faults):
            if fault.target in ROBOT_SIGNALS:
                raise ConfigError(
                    f"faults[{k}].target = {fault.target!r}: robot signal "
                    "faults act on live runs only (a replay's self-filters "
                    "read the positions recorded with each frame)"
                )
        expected = {s.name: s for s in scenario.cameras + scenario.lasers}
        config = self._config(scenario)
        unknown = [s.name for s in config.sensors if s.name not in expected]
        if unknown:
            raise rm.RecordingError(
                f"{self.playback_name}: sensors {unknown} are not sensors "
                f"of the scenario (it has {sorted(expected)})"
            )
        self.playback = builder.AddNamedSystem(
            "bag_playback",
            BagPlayback(
                self.bag_path, config, plant, [robot], expected=expected
            ),
        )
        self._sensor_configs = {s.name: s for s in config.sensors}
        if self.playback.HasOutputPort("robot_positions"):
            port = self.playback.GetOutputPort("robot_positions")
        else:
            # No joint states (joint_state_topic ""; a real camera's
            # frames alone): the robot stands where the scenario starts.
            times, q = instance_positions_from_keyframes(
                plant, robot, scenario.robot_motion
            )
            held = builder.AddNamedSystem(
                f"{scenario.robot_instance}_held",
                ConstantVectorSource(q[:, np.argmin(times)]),
            )
            port = held.get_output_port()
        self._robot_positions = port
        builder.Connect(port, scene.position_input(scenario.robot_instance))
        return port

    def positions(self, builder, scene, instance_name, motion):
        plant = scene.plant
        instance = plant.GetModelInstanceByName(instance_name)
        names = _position_names(plant, instance)
        times, q = read_joint_states(
            self.bag_path, instance_topic(instance_name), names
        )
        if len(times):
            origin = self.playback.origin_ns if self.playback else 0
            t = (times - origin) * 1e-9
            source = builder.AddNamedSystem(
                f"{instance_name}_recorded",
                TrajectorySource(_held(t, q)),
            )
        else:  # not recorded: where the scenario starts it
            times, q = instance_positions_from_keyframes(
                plant, instance, motion
            )
            source = builder.AddNamedSystem(
                f"{instance_name}_held",
                ConstantVectorSource(q[:, np.argmin(times)]),
            )
        builder.Connect(
            source.get_output_port(), scene.position_input(instance_name)
        )
        return source.get_output_port()

    def add_sensor(
        self,
        builder,
        scene,
        sensor_config,
        filter_config,
        q,
        faults=(),
        fault_seed=0,
    ):
        """The recorded sensor's frames through its scheduled ``faults``
        (a SensorFaultInjector on the recorded image or scan, its capture
        time and pose, as live) into its self-filter."""
        del q  # the positions at each frame's capture come with the frame
        plant, scene_graph = scene.plant, scene.scene_graph
        name = sensor_config.name
        playback = self.playback
        if name not in self._sensor_configs:
            raise rm.RecordingError(
                f"{self.playback_name}: the scenario's sensor {name!r} is "
                f"not among its sensors {sorted(self._sensor_configs)}"
            )
        if isinstance(sensor_config, DepthCameraConfig):
            filt = builder.AddSystem(
                DepthSelfFilter(
                    plant, scene_graph, sensor_config, filter_config
                )
            )
            measurement = ("depth_image", f"depth_image_{name}")
        else:
            filt = builder.AddSystem(
                ScanSelfFilter(
                    plant, scene_graph, sensor_config, filter_config
                )
            )
            measurement = ("ranges", f"ranges_{name}")
        sources = {}
        for filter_port, playback_port in (
            measurement,
            ("capture_time", f"capture_time_{name}"),
            ("robot_positions", f"robot_positions_{name}"),
        ):
            if filter_port == "robot_positions" and not (
                playback.HasOutputPort(playback_port)
            ):
                source = self._robot_positions  # no joint states: held
            else:
                source = playback.GetOutputPort(playback_port)
            sources[filter_port] = source
        injector = None
        if faults:
            injector = builder.AddNamedSystem(
                f"faults_{name}",
                SensorFaultInjector(
                    sensor_config,
                    faults,
                    fault_seed,
                    # After the playback delivers the frame (GRID_DELAY).
                    update_delay=2 * GRID_DELAY,
                ),
            )
            builder.Connect(
                sources[measurement[0]], injector.GetInputPort("measurement")
            )
            builder.Connect(
                sources["capture_time"], injector.GetInputPort("capture_time")
            )
            sources[measurement[0]] = injector.GetOutputPort("measurement")
            sources["capture_time"] = injector.GetOutputPort("capture_time")
            builder.Connect(
                injector.GetOutputPort("sequence"),
                filt.GetInputPort("sequence"),
            )
            if any(f.kind in ("nan", "pose_error") for f in faults):
                builder.Connect(
                    injector.GetOutputPort("X_PS"), filt.GetInputPort("X_PS")
                )
        for filter_port, source in sources.items():
            builder.Connect(source, filt.GetInputPort(filter_port))
        if self._sensor_configs[name].frame_id:
            X_WS = playback.GetOutputPort(f"X_WS_{name}")
        else:
            X_PS = sensor_config.X_PS.GetDeterministicValue()
            pose = builder.AddNamedSystem(
                f"X_WS_{name}",
                FramePoseInWorld(
                    plant,
                    resolve_frame(plant, sensor_config.parent_frame),
                    X_PS,
                ),
            )
            builder.Connect(
                scene.query_output_port(), pose.GetInputPort("query_object")
            )
            X_WS = pose.GetOutputPort("X_WS")
        if injector is not None:
            builder.Connect(X_WS, injector.GetInputPort("X_WS"))
            X_WS = injector.GetOutputPort("X_WS")
        return SensorPorts(filt.GetOutputPort("classified_rays"), X_WS)

    def duration(self):
        """[s] the bag's span (its first to its last message)."""
        with BagReader(self.bag_path) as reader:
            return reader.span_ns() * 1e-9


def _held(t, q):
    """A piecewise-constant trajectory through (t_k, q_k), held after. Each
    value starts half a nanosecond before its stamp, so that an instant
    whose stamp rounds to t_k reads q_k, as BagPlayback's lookups do (a
    break at t_k itself would give q_(k-1) to an instant one ulp before)."""
    if len(t) == 1:
        return PiecewisePolynomial(q[0])
    starts = np.asarray(t) - 0.5e-9
    return PiecewisePolynomial.ZeroOrderHold(
        np.append(starts, starts[-1] + 1.0), np.vstack([q, q[-1]]).T
    )


def read_joint_states(bag_path, topic, names):
    """(stamps [ns], (n, len(names)) positions) of a JointState topic of
    the bag, or empty arrays if it has none."""
    with BagReader(bag_path) as reader:
        if topic not in reader.topics:
            return np.zeros(0, np.int64), np.zeros((0, len(names)))
        stamps, rows = [], []
        for _, _, msg in reader.messages([topic]):
            index = {n: k for k, n in enumerate(msg.name)}
            missing = [n for n in names if n not in index]
            if missing:
                raise rm.RecordingError(
                    f"{rm.where(topic, rm.stamp_ns(msg.header))}: no "
                    f"positions {missing}"
                )
            stamps.append(rm.stamp_ns(msg.header))
            rows.append(np.asarray(msg.position)[[index[n] for n in names]])
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps)[order], np.asarray(rows)[order]


def add_scene_recorders(
    builder,
    bag,
    scenario,
    scene,
    sensors,
    robot_positions,
    other_positions,
    X_WB,
    true_distance,
    sample_periods,
):
    """Records a monitor-like scene into ``bag``: every camera (depth,
    intrinsics and, when rendered, labels) and laser of ``sensors``
    ([(config, SensorPorts)] with live sensors), the robot's positions at
    the union of ``sample_periods`` (first the sensors' own periods), the
    other instances' positions ({name: port}, ground truth), /tf (world ->
    robot base ``X_WB`` and each sensor) and the true distance, at the
    scenario's log period and the first sample period."""
    plant = scene.plant
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    periods = []
    frames = [(WORLD, tf_frame(scenario.robot_base_frame))]
    tf_ports = [X_WB]
    for config, ports in sensors:
        period = 1.0 / config.rate_hz
        periods.append(period)
        camera = ports.sensor
        if isinstance(config, DepthCameraConfig):
            rec = builder.AddNamedSystem(
                f"record_{config.name}",
                DepthImageRecorder(
                    bag,
                    camera_topic(config.name),
                    config.camera_info(),
                    period,
                    frame_id=config.name,
                ),
            )
            names = ["depth_image", "capture_time"]
            if camera.HasOutputPort("label_image"):
                names.append("label_image")
            for port in names:
                builder.Connect(
                    camera.GetOutputPort(port), rec.GetInputPort(port)
                )
        else:
            rec = builder.AddNamedSystem(
                f"record_{config.name}",
                LaserScanRecorder(
                    bag, laser_topic(config.name), config, config.name
                ),
            )
            builder.Connect(
                camera.GetOutputPort("ranges"), rec.GetInputPort("ranges")
            )
            builder.Connect(
                camera.GetOutputPort("scan_time"),
                rec.GetInputPort("capture_time"),
            )
        frames.append((WORLD, config.name))
        tf_ports.append(ports.X_WS)
    periods += [p for p in sample_periods if p not in periods]
    joints = builder.AddNamedSystem(
        "record_joint_states",
        JointStateRecorder(
            bag, _position_names(plant, robot), periods, JOINT_STATES
        ),
    )
    builder.Connect(robot_positions, joints.GetInputPort("positions"))
    for name, port in other_positions.items():
        instance = plant.GetModelInstanceByName(name)
        rec = builder.AddNamedSystem(
            f"record_{name}_positions",
            JointStateRecorder(
                bag,
                _position_names(plant, instance),
                [scenario.log_period] + periods,
                instance_topic(name),
            ),
        )
        builder.Connect(port, rec.GetInputPort("positions"))
    tf = builder.AddNamedSystem(
        "record_tf", TransformRecorder(bag, frames, sample_periods[0])
    )
    for (_, child), port in zip(frames, tf_ports):
        builder.Connect(port, tf.GetInputPort(f"X_PC_{child}"))
    truth = builder.AddNamedSystem(
        "record_true_distance",
        SignalRecorder(
            bag, TRUE_DISTANCE, 1, scenario.log_period, "true_distance_m"
        ),
    )
    builder.Connect(true_distance, truth.GetInputPort("signal"))


def replay_scenario(
    bag, scenario, out_dir, playback=None, duration=None, **run_options
):
    """Plays ``bag`` through ``scenario``'s diagram (a name or a YAML) and
    writes what a simulated run writes (replay.html, log.npz, plots) into
    ``out_dir``. ``duration`` [s] defaults to the bag's span (the
    scenario's duration for a bag of one instant: a single frame)."""
    from closerange.diagrams.runner import run_scenario

    sources = ReplaySources(bag, playback)
    if duration is None:
        duration = sources.duration() or None
    return run_scenario(
        scenario, out_dir, duration=duration, sources=sources, **run_options
    )


def replay_command(args):
    """``closerange replay BAG --scenario NAME_OR_YAML``: see cli.py."""
    import sys

    out_dir = Path(args.out or Path("out") / f"replay_{Path(args.bag).stem}")
    try:
        result = replay_scenario(
            args.bag,
            args.scenario,
            out_dir,
            playback=args.playback,
            duration=args.duration,
            progress=not args.quiet,
        )
    except rm.RecordingError as error:
        print(f"closerange replay: {error}", file=sys.stderr)
        return 2
    print(
        f"replayed {result.scenario.duration:g} s of {args.bag} in "
        f"{result.wall_time:.1f} s wall time; wrote:"
    )
    for path in result.files:
        print(f"  {path}")
    return 0
