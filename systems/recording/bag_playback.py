"""Plays a recorded bag (ROS 1 or ROS 2) into a diagram: each sensor's
messages appear on its output ports at their timestamps.

A :class:`BagPlaybackConfig` (YAML) maps the bag's topics to the sensors of
a scenario (depth cameras: ``sensor_msgs/Image``; laser scanners:
``sensor_msgs/LaserScan``), its ``sensor_msgs/JointState`` names to the
plant's positions, and optionally ``/tf`` frames to the sensor mounts and
the robot base.

Timing. A sensor's frame is held in the context (abstract state) and
replaced by an unrestricted update at or just after the message's time, as
Drake's discrete sensors (``RgbdSensorDiscrete``) hold their images: a
system that updates at the stamp's instant sees the previous frame, exactly
as it would with the live sensor. Replay time is ``stamp - origin``,
``origin`` the earliest header stamp of the mapped topics (0 for our own
recordings). A topic whose stamps lie on a grid ``t0 + k P`` (within 1 us)
is replayed by a periodic event of period P (the period recorded in the
bag, else fitted to the stamps) at ``GRID_DELAY`` (1 us) after each stamp;
other topics are polled every ``tick`` [s] and a message is delivered at
the first tick at or after its stamp (latency < ``tick``). If several
messages fall due in one event the newest is delivered (the skipped ones
show as a jump of the sequence number).

Joint states and /tf are small: they are read into memory and looked up by
time (the latest message stamped at or before the time, to the ns). Depth
images are read from the bag when they are delivered (a recording does not
fit in memory).

Bad recordings fail towards caution: a missing topic or joint, a wrong
encoding or image size, a scan with another beam count, stamps out of
order (``out_of_order: error``) and an unreadable (truncated) bag raise a
RecordingError naming the topic and the time at construction, before the
simulation starts. With ``out_of_order: deliver`` every message is played,
one per event in the bag's order, with its own (earlier) capture time, for
a downstream fault detector to see time going backwards. A sensor that has
delivered nothing yet, or whose last message is more than ``(1 +
gap_tolerance)`` periods old, is flagged on ``sensor_fault`` with the
fuser's codes (``SENSOR_MISSING``, ``SENSOR_STALE``), and until its first
message its depth image is all NaN (invalid: never free space) with
capture time -inf (stale to the fuser).
"""

import dataclasses
import math
from dataclasses import field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from closerange.systems.common.config import (
    choice,
    require,
    require_positive,
    validate_config,
)
from closerange.systems.mapping.obstacle_octree import (
    SENSOR_MISSING,
    SENSOR_OK,
    SENSOR_STALE,
)
from closerange.systems.recording import ros_messages as rm
from closerange.systems.recording.bag_file import BagReader

_TOL_S = 1e-6  # [s] stamps on a grid t0 + k P within this are periodic
# [s] Grid events run this long after the stamps, so that rounding (of
# stamps to 1 ns, of a fitted period) never delivers a message early.
GRID_DELAY = 1e-6


@dataclasses.dataclass
class PlaybackSensorConfig:
    """One sensor stream of the bag.

    name: the scenario's sensor name (camera or laser config, octree
      sensor); port suffix.
    kind: ``camera`` (``topic`` carries sensor_msgs/Image depth) or
      ``laser`` (sensor_msgs/LaserScan).
    topic: the bag topic.
    camera_info_topic: optional sensor_msgs/CameraInfo topic (cameras):
      its intrinsics are checked against the scenario's camera.
    frame_id: TF frame of the sensor (the camera's optical frame S:
      +z forward, +x right); "" = the pose comes from the scenario.
    period: [s] nominal period (gaps longer than (1 + gap_tolerance)
      periods are faults); 0 = the period recorded in the bag, else the
      median spacing of the stamps.
    """

    name: str = "camera"
    kind: str = choice("camera", "laser")
    topic: str = ""
    camera_info_topic: str = ""
    frame_id: str = ""
    period: float = 0.0

    def validate(self):
        require(
            isinstance(self.name, str) and self.name.isidentifier(),
            self,
            "name",
            "must be a non-empty identifier",
        )
        require(
            isinstance(self.topic, str) and self.topic.startswith("/"),
            self,
            "topic",
            "must be a topic name starting with '/'",
        )
        require(
            math.isfinite(self.period) and self.period >= 0,
            self,
            "period",
            "must be a finite number >= 0 [s] (0 = from the bag)",
        )


@dataclasses.dataclass
class BagPlaybackConfig:
    """Which topics of a bag feed which inputs (SI units).

    sensors: the depth cameras and laser scanners to play.
    joint_state_topic: sensor_msgs/JointState topic ("" = no robot
      positions).
    joint_names: bag joint name -> plant position name, for the names that
      differ (a 1-DoF joint's position is named as the joint; a multi-DoF
      joint's as ``<joint>_<suffix>``, Drake's ``GetPositionNames``).
    tf_topics: topics with tf2_msgs/TFMessage (missing ones are skipped).
    world_frame: the TF frame that is Drake's world W.
    base_frame: TF frame of the robot base B ("" = from the scenario).
    gap_tolerance: [periods] a sensor whose newest message is older than
      (1 + gap_tolerance) periods is stale (> 0).
    tick: [s] polling period for topics whose stamps are not periodic.
    out_of_order: ``error`` (a stamp earlier than its predecessor's on the
      same topic is a RecordingError) or ``deliver`` (played in bag order).
    """

    sensors: list[PlaybackSensorConfig] = field(default_factory=list)
    joint_state_topic: str = "/joint_states"
    joint_names: dict[str, str] = field(default_factory=dict)
    tf_topics: list[str] = field(default_factory=lambda: ["/tf", "/tf_static"])
    world_frame: str = "world"
    base_frame: str = ""
    gap_tolerance: float = 0.5
    tick: float = 0.001
    out_of_order: str = choice("error", "deliver")

    def validate(self):
        require(len(self.sensors) >= 1, self, "sensors", "needs at least one")
        names = [s.name for s in self.sensors]
        require(
            len(set(names)) == len(names),
            self,
            "sensors",
            f"sensor names must be unique, got {names}",
        )
        require_positive(self, "gap_tolerance", "tick")


@dataclasses.dataclass(frozen=True)
class HeldFrame:
    """The message a sensor output holds (immutable, shared by clones).

    index: position in the topic's delivery order (-1: none yet).
    capture_time: [s] replay time of the header stamp (-inf: none yet).
    sequence: the ROS 1 header ``seq``, else ``index``.
    data: (H, W) float32 depth [m] (NaN invalid) or (N,) ranges [m].
    """

    index: int
    capture_time: float
    sequence: int
    data: np.ndarray

    def __deepcopy__(self, memo):
        return self


def _frozen(array):
    array.setflags(write=False)
    return array


@dataclasses.dataclass
class _Stream:
    """One sensor topic, indexed: stamps in delivery order and where to
    read each message."""

    config: PlaybackSensorConfig
    stamps_ns: np.ndarray  # header stamps, delivery order
    due_ns: np.ndarray  # running max of the stamps (delivery key)
    log_ns: np.ndarray  # log times (to read images back)
    log_rank: np.ndarray  # rank among messages with the same log time
    sequence: np.ndarray
    period: float
    grid_offset: float  # [s] event offset; nan = polled every tick
    shape: tuple  # (H, W) or (N,)
    ranges: np.ndarray | None = None  # lasers: (n_msgs, N)


def _fit_period(stamps_ns, recorded):
    """(period [s], True if the stamps lie on t0 + k P within 1 us)."""
    if len(stamps_ns) < 2:
        return (recorded or math.inf), recorded is not None
    d = np.diff(stamps_ns)
    positive = d[d > 0]
    median = float(np.median(positive)) if len(positive) else 0.0
    P = recorded or median * 1e-9
    if not P > 0:
        return math.inf, False
    rel = (stamps_ns - stamps_ns[0]) * 1e-9
    k = np.rint(rel / P)
    if recorded is None and k[-1] > 0:
        P = float(rel[-1] / k[-1])  # least drift over the whole recording
        k = np.rint(rel / P)
    on_grid = bool(np.all(np.abs(rel - k * P) <= _TOL_S)) and np.all(
        np.diff(k) >= 1
    )
    return P, on_grid


class BagPlayback(LeafSystem):
    """Puts the messages of a recorded bag on output ports at their times.

    .. pydrake_system::

        name: BagPlayback
        output_ports:
        - depth_image_<camera> (one per camera)
        - ranges_<laser> (one per laser)
        - capture_time_<sensor> (one per sensor)
        - sequence_<sensor> (one per sensor)
        - robot_positions_<sensor> (one per sensor, with a plant)
        - X_WS_<sensor> (one per sensor with a frame_id)
        - robot_positions (with a plant)
        - X_WB (with a base_frame)
        - sensor_fault

    Outputs:
      depth_image_<camera>: ImageDepth32F [m], z depth in the camera frame
        S, NaN where invalid (16UC1 recordings: 0 mm).
      ranges_<laser>: [N] m per beam, NaN where invalid.
      capture_time_<sensor>: [1] s, replay time of the held message's
        stamp (-inf before the first message).
      sequence_<sensor>: [1] the held message's sequence number (-1
        before the first): ROS 1 header seq, else its index on the topic.
      robot_positions_<sensor>: [n_q] the robot's positions (plant order
        of ``robot_instances``, concatenated) at the held message's
        capture time: the latest joint state stamped at or before it (to
        the nanosecond); NaN before the first joint state.
      X_WS_<sensor>: abstract RigidTransform, the sensor frame in W from
        /tf now (as a live sensor's X_WS: the fuser pairs it with X_WB of
        the same instant).
      robot_positions: [n_q] the latest joint state at or before now.
      X_WB: abstract RigidTransform, the base frame in W from /tf now.
      sensor_fault: [n_sensors] SENSOR_OK, SENSOR_STALE (newest message
        older than (1 + gap_tolerance) periods), SENSOR_MISSING (none yet).

    Args:
      bag_path: the bag (see ``bag_file.bag_location``).
      config: BagPlaybackConfig.
      plant: optional finalized MultibodyPlant whose positions the joint
        states fill; ``robot_instances``: its model instances that are the
        robot.
      expected: optional {sensor name: DepthCameraConfig or
        LaserScannerConfig}: the bag must match their image size,
        intrinsics (within 1e-6 relative) and beam count.
    """

    def __init__(
        self,
        bag_path,
        config: BagPlaybackConfig,
        plant=None,
        robot_instances=(),
        expected=None,
    ):
        super().__init__()
        validate_config(config)
        self._config = config
        self._bag_path = bag_path
        expected = expected or {}
        self._position_names = self._plant_position_names(
            plant, robot_instances
        )
        with BagReader(bag_path) as reader:
            self._dialect = reader.dialect
            self._check_topics(reader, plant is not None)
            periods = reader.periods()
            raw = self._read_topics(reader)
        self.origin_ns = self._origin(raw)
        self._streams = [
            self._index_stream(s, raw[s.topic], periods.get(s.topic))
            for s in config.sensors
        ]
        for stream in self._streams:
            self._check_expected(stream, expected.get(stream.config.name))
            if stream.config.camera_info_topic:
                self._check_camera_info(
                    stream, raw, expected.get(stream.config.name)
                )
        self._joints = self._index_joint_states(raw)
        self._tf = self._index_tf(raw)
        self._declare_ports()

    # Reading and checking the bag -----------------------------------------
    @staticmethod
    def _plant_position_names(plant, robot_instances):
        if plant is None:
            return []
        names = []
        for instance in robot_instances:
            names += plant.GetPositionNames(
                instance,
                add_model_instance_prefix=False,
                always_add_suffix=False,
            )
        return names

    def _check_topics(self, reader, need_joints):
        topics = reader.topics
        wanted = {s.topic: s for s in self._config.sensors}
        for s in self._config.sensors:
            if s.camera_info_topic:
                wanted[s.camera_info_topic] = s
        if need_joints and self._config.joint_state_topic:
            wanted[self._config.joint_state_topic] = None
        if self._needs_tf():
            present = [t for t in self._config.tf_topics if t in topics]
            if not present:
                raise rm.RecordingError(
                    f"bag {reader.location}: none of the TF topics "
                    f"{self._config.tf_topics} (needed for the frames "
                    f"{self._tf_frames()}); topics: {sorted(topics)}"
                )
        for topic in wanted:
            if topic not in topics:
                raise rm.RecordingError(
                    f"bag {reader.location}: topic {topic} missing "
                    f"(the bag has {sorted(topics)})"
                )
        kinds = {"camera": rm.IMAGE, "laser": rm.LASER_SCAN}
        for s in self._config.sensors:
            if topics[s.topic] != kinds[s.kind]:
                raise rm.RecordingError(
                    f"bag {reader.location}: topic {s.topic} carries "
                    f"{topics[s.topic]}, sensor {s.name!r} ({s.kind}) "
                    f"needs {kinds[s.kind]}"
                )

    def _needs_tf(self):
        return bool(self._tf_frames())

    def _tf_frames(self):
        frames = [s.frame_id for s in self._config.sensors if s.frame_id]
        if self._config.base_frame:
            frames.append(self._config.base_frame)
        return frames

    def _read_topics(self, reader):
        """{topic: [(log_ns, message)]} of every mapped topic; images are
        checked (encoding, size) and kept as (stamp, seq, size) only: their
        pixels are read again on delivery."""
        c = self._config
        topics = {s.topic for s in c.sensors}
        topics |= {s.camera_info_topic for s in c.sensors}
        if self._position_names and c.joint_state_topic:
            topics.add(c.joint_state_topic)
        if self._needs_tf():
            topics |= set(c.tf_topics)
        topics.discard("")
        cameras = {s.topic for s in c.sensors if s.kind == "camera"}
        raw = {t: [] for t in topics}
        sizes = {}
        for topic, log_ns, msg in reader.messages(sorted(topics)):
            if topic in cameras:
                size = sizes.setdefault(topic, (msg.width, msg.height))
                rm.depth_from_image_message(msg, topic, size)
                msg = (rm.stamp_ns(msg.header), _ros1_seq(msg), size)
            raw[topic].append((log_ns, msg))
        return raw

    def _origin(self, raw):
        stamps = []
        for s in self._config.sensors:
            if raw[s.topic]:
                stamps.append(min(_stamp_of(m) for _, m in raw[s.topic]))
        return min(stamps) if stamps else 0

    def _index_stream(self, s, messages, recorded_period):
        if not messages:
            raise rm.RecordingError(
                f"bag {self._bag_path}: topic {s.topic} has no messages"
            )
        stamps = np.array([_stamp_of(m) for _, m in messages], np.int64)
        back = np.flatnonzero(np.diff(stamps) < 0)
        if len(back) and self._config.out_of_order == "error":
            i = int(back[0]) + 1
            raise rm.RecordingError(
                f"{rm.where(s.topic, int(stamps[i]))}: stamp earlier than "
                f"the previous message's ({stamps[i - 1] * 1e-9:.9f} s): "
                f"timestamps out of order (message {i})"
            )
        log_ns = np.array([t for t, _ in messages], np.int64)
        log_rank = np.zeros(len(log_ns), np.int64)
        for i in range(1, len(log_ns)):
            if log_ns[i] == log_ns[i - 1]:
                log_rank[i] = log_rank[i - 1] + 1
        seq = np.array(
            [_seq_of(m, i) for i, (_, m) in enumerate(messages)], np.int64
        )
        due = np.maximum.accumulate(stamps)
        period, on_grid = _fit_period(due, recorded_period)
        if s.period > 0:
            period = s.period
        offset = (
            (int(due[0]) - self.origin_ns) * 1e-9 + GRID_DELAY
            if on_grid
            else np.nan
        )
        ranges = None
        if s.kind == "camera":
            w, h = messages[0][1][2]
            shape = (h, w)
        else:
            n = len(messages[0][1].ranges)
            ranges = np.empty((len(messages), n))
            for i, (_, msg) in enumerate(messages):
                ranges[i] = rm.ranges_from_scan_message(msg, s.topic, n)
            shape = (n,)
            _frozen(ranges)
        return _Stream(
            s,
            _frozen(stamps),
            _frozen(due),
            _frozen(log_ns),
            _frozen(log_rank),
            _frozen(seq),
            period,
            offset,
            shape,
            ranges,
        )

    def _check_expected(self, stream, model):
        if model is None:
            return
        s = stream.config
        if s.kind == "camera":
            size = (model.width, model.height)
            if stream.shape != (model.height, model.width):
                h, w = stream.shape
                raise rm.RecordingError(
                    f"{rm.where(s.topic, int(stream.stamps_ns[0]))}: image "
                    f"{w}x{h}, camera {s.name!r} is {size[0]}x{size[1]}"
                )
        else:
            n = model.num_beams()
            if stream.shape != (n,):
                raise rm.RecordingError(
                    f"{rm.where(s.topic, int(stream.stamps_ns[0]))}: "
                    f"{stream.shape[0]} beams, laser {s.name!r} has {n}"
                )

    def _check_camera_info(self, stream, raw, model):
        s = stream.config
        h, w = stream.shape
        for _, msg in raw[s.camera_info_topic]:
            info = rm.camera_info_from_message(msg, s.camera_info_topic)
            t = rm.stamp_ns(msg.header)
            if (info.width(), info.height()) != (w, h):
                raise rm.RecordingError(
                    f"{rm.where(s.camera_info_topic, t)}: CameraInfo "
                    f"{info.width()}x{info.height()}, images on {s.topic} "
                    f"are {w}x{h}"
                )
            if model is None:
                continue
            want = model.camera_info()
            got = np.array(
                [
                    info.focal_x(),
                    info.focal_y(),
                    info.center_x(),
                    info.center_y(),
                ]
            )
            ref = np.array(
                [
                    want.focal_x(),
                    want.focal_y(),
                    want.center_x(),
                    want.center_y(),
                ]
            )
            if np.any(np.abs(got - ref) > 1e-6 * np.abs(ref).max()):
                raise rm.RecordingError(
                    f"{rm.where(s.camera_info_topic, t)}: intrinsics "
                    f"(fx, fy, cx, cy) = {got.tolist()}, camera "
                    f"{s.name!r} has {ref.tolist()}"
                )

    def _index_joint_states(self, raw):
        names = self._position_names
        topic = self._config.joint_state_topic
        if not names or not topic:
            return None
        rename = self._config.joint_names
        messages = raw[topic]
        stamps = np.empty(len(messages), np.int64)
        q = np.empty((len(messages), len(names)))
        for i, (_, msg) in enumerate(messages):
            t = rm.stamp_ns(msg.header)
            stamps[i] = t
            index = {rename.get(n, n): k for k, n in enumerate(msg.name)}
            missing = [n for n in names if n not in index]
            if missing or len(msg.position) != len(msg.name):
                raise rm.RecordingError(
                    f"{rm.where(topic, t)}: joint state without the "
                    f"plant positions {missing} (joint_names maps bag "
                    f"names to plant names; the message has "
                    f"{list(msg.name)} with {len(msg.position)} positions)"
                )
            q[i] = np.asarray(msg.position, float)[[index[n] for n in names]]
        order = np.argsort(stamps, kind="stable")
        return (
            _frozen(stamps[order] - self.origin_ns),
            _frozen(q[order]),
        )

    def _index_tf(self, raw):
        """{child: (parent, stamps (replay ns), [X_PC])} of every edge."""
        if not self._needs_tf():
            return {}
        edges = {}
        for topic in self._config.tf_topics:
            static = "static" in topic
            for _, msg in raw.get(topic, []):
                for parent, child, X, t in rm.transforms_from_tf_message(
                    msg, topic
                ):
                    stamp = -(2**62) if static else t - self.origin_ns
                    edges.setdefault(child, (parent, [], []))
                    if edges[child][0] != parent:
                        raise rm.RecordingError(
                            f"{rm.where(topic, t)}: frame {child!r} has "
                            f"parents {edges[child][0]!r} and {parent!r}"
                        )
                    edges[child][1].append(stamp)
                    edges[child][2].append(X)
        self._tf = {}
        for child, (parent, stamps, poses) in edges.items():
            order = np.argsort(stamps, kind="stable")
            self._tf[child] = (
                parent,
                _frozen(np.asarray(stamps, np.int64)[order]),
                [poses[i] for i in order],
            )
        for frame in self._tf_frames():
            self._chain(frame)  # raises for a frame not linked to W
        return self._tf

    def _chain(self, frame):
        """The TF edges from ``frame`` up to the world frame."""
        chain = []
        while frame != self._config.world_frame:
            if frame not in self._tf:
                raise rm.RecordingError(
                    f"bag {self._bag_path}: TF frame {frame!r} is not "
                    f"linked to the world frame "
                    f"{self._config.world_frame!r} (TF children: "
                    f"{sorted(self._tf)})"
                )
            chain.append(frame)
            frame = self._tf[frame][0]
            if len(chain) > 64:
                raise rm.RecordingError(f"TF: a cycle through {chain}")
        return chain

    # Ports -------------------------------------------------------------------
    def _declare_ports(self):
        self._frame_states = []
        n_q = len(self._position_names)
        for stream in self._streams:
            s = stream.config
            empty = HeldFrame(
                -1, -math.inf, -1, _frozen(np.full(stream.shape, np.nan))
            )
            state = self.DeclareAbstractState(AbstractValue.Make(empty))
            self._frame_states.append(state)
            tick = {self.abstract_state_ticket(state)}
            if s.kind == "camera":
                h, w = stream.shape
                self.DeclareAbstractOutputPort(
                    f"depth_image_{s.name}",
                    lambda w=w, h=h: AbstractValue.Make(ImageDepth32F(w, h)),
                    lambda c, o, st=state: self._CalcDepth(c, o, st),
                    prerequisites_of_calc=tick,
                )
            else:
                self.DeclareVectorOutputPort(
                    f"ranges_{s.name}",
                    stream.shape[0],
                    lambda c, o, st=state: o.SetFromVector(
                        self._held(c, st).data
                    ),
                    prerequisites_of_calc=tick,
                )
            self.DeclareVectorOutputPort(
                f"capture_time_{s.name}",
                1,
                lambda c, o, st=state: o.SetAtIndex(
                    0, self._held(c, st).capture_time
                ),
                prerequisites_of_calc=tick,
            )
            self.DeclareVectorOutputPort(
                f"sequence_{s.name}",
                1,
                lambda c, o, st=state: o.SetAtIndex(
                    0, self._held(c, st).sequence
                ),
                prerequisites_of_calc=tick,
            )
            if n_q and self._joints is not None:
                self.DeclareVectorOutputPort(
                    f"robot_positions_{s.name}",
                    n_q,
                    lambda c, o, st=state: o.SetFromVector(
                        self.positions_at(self._held(c, st).capture_time)
                    ),
                    prerequisites_of_calc=tick,
                )
            if s.frame_id:
                self.DeclareAbstractOutputPort(
                    f"X_WS_{s.name}",
                    lambda: AbstractValue.Make(RigidTransform()),
                    lambda c, o, f=s.frame_id: o.set_value(
                        self.pose_at(f, c.get_time())
                    ),
                    prerequisites_of_calc={self.time_ticket()},
                )
            if math.isnan(stream.grid_offset):
                period, offset = self._config.tick, 0.0
            else:
                period, offset = stream.period, stream.grid_offset
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period,
                offset,
                lambda c, st_, k=len(self._frame_states) - 1: self._Deliver(
                    c, st_, k
                ),
            )
        if n_q and self._joints is not None:
            self.DeclareVectorOutputPort(
                "robot_positions",
                n_q,
                lambda c, o: o.SetFromVector(self.positions_at(c.get_time())),
                prerequisites_of_calc={self.time_ticket()},
            )
        if self._config.base_frame:
            self.DeclareAbstractOutputPort(
                "X_WB",
                lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o: o.set_value(
                    self.pose_at(self._config.base_frame, c.get_time())
                ),
                prerequisites_of_calc={self.time_ticket()},
            )
        self.DeclareVectorOutputPort(
            "sensor_fault",
            len(self._streams),
            self.CalcSensorFault,
            prerequisites_of_calc={
                self.time_ticket(),
                self.all_state_ticket(),
            },
        )

    @property
    def sensor_names(self):
        return [s.config.name for s in self._streams]

    @property
    def position_names(self):
        return list(self._position_names)

    def period(self, name):
        """[s] the nominal period of sensor ``name``."""
        return self._streams[self.sensor_names.index(name)].period

    def _held(self, context, state):
        return context.get_abstract_state(int(state)).get_value()

    def _CalcDepth(self, context, output, state):
        image = output.get_mutable_value()
        image.mutable_data[:, :, 0] = self._held(context, state).data

    def _Deliver(self, context, state, k):
        stream = self._streams[k]
        held = self._held(context, self._frame_states[k])
        now_ns = int(round(context.get_time() * 1e9)) + self.origin_ns
        due = int(np.searchsorted(stream.due_ns, now_ns, side="right") - 1)
        if self._config.out_of_order == "deliver":
            due = min(due, held.index + 1)  # every message, in bag order
        if due <= held.index:
            return
        state.get_mutable_abstract_state(int(self._frame_states[k])).set_value(
            self.frame(k, due)
        )

    def frame(self, k, i):
        """The HeldFrame of message ``i`` of sensor ``k`` (read from the
        bag for an image)."""
        stream = self._streams[k]
        if stream.ranges is not None:
            data = stream.ranges[i]
        else:
            data = _frozen(self._read_depth(stream, i))
        return HeldFrame(
            int(i),
            (int(stream.stamps_ns[i]) - self.origin_ns) * 1e-9,
            int(stream.sequence[i]),
            data,
        )

    def _read_depth(self, stream, i):
        s = stream.config
        t = int(stream.log_ns[i])
        with BagReader(self._bag_path) as reader:
            found = [msg for _, _, msg in reader.messages([s.topic], t, t + 1)]
        rank = int(stream.log_rank[i])
        if len(found) <= rank:
            raise rm.RecordingError(
                f"{rm.where(s.topic, int(stream.stamps_ns[i]))}: message "
                f"{i} can no longer be read from {self._bag_path}"
            )
        h, w = stream.shape
        return rm.depth_from_image_message(found[rank], s.topic, (w, h))

    def positions_at(self, t):
        """[n_q] the latest joint state at or before replay time t [s]
        (NaN before the first)."""
        stamps, q = self._joints
        if not math.isfinite(t):
            return np.full(q.shape[1], np.nan)
        i = int(np.searchsorted(stamps, round(t * 1e9), side="right"))
        if i == 0:
            return np.full(q.shape[1], np.nan)
        return q[i - 1]

    def pose_at(self, frame, t):
        """X_WF from /tf at replay time t [s]: every edge of the chain at
        its latest stamp at or before t (the first one before that)."""
        t_ns = round(t * 1e9) if math.isfinite(t) else -(2**62)
        X = RigidTransform()
        for child in self._chain(frame):
            parent, stamps, poses = self._tf[child]
            i = int(np.searchsorted(stamps, t_ns, side="right"))
            X = poses[max(i - 1, 0)] @ X
        return X

    def CalcSensorFault(self, context, output):
        t = context.get_time()
        for k, stream in enumerate(self._streams):
            held = self._held(context, self._frame_states[k])
            if held.index < 0:
                code = SENSOR_MISSING
            elif t - held.capture_time > stream.period * (
                1 + self._config.gap_tolerance
            ):
                code = SENSOR_STALE
            else:
                code = SENSOR_OK
            output.SetAtIndex(k, code)


def _stamp_of(message):
    if isinstance(message, tuple):  # an image, indexed
        return message[0]
    return rm.stamp_ns(message.header)


def _ros1_seq(message):
    return getattr(message.header, "seq", None)


def _seq_of(message, index):
    seq = message[1] if isinstance(message, tuple) else _ros1_seq(message)
    return index if seq is None else int(seq)
