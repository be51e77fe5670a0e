"""Systems that write a running diagram's sensor streams to a bag.

Each recorder is a LeafSystem with periodic publish events at its stream's
sample times; at each event it reads its inputs and writes one message to a
:class:`~closerange.systems.recording.bag_file.BagWriter` (an external
resource, as Drake's ``LcmPublisherSystem`` writes to an LCM channel: the
systems keep no state, the bag is the record). A publish event runs after
every update of its instant, so a recorder sampling at a sensor's own
times records the frame captured at that time.

Stamps are the capture time (a ``capture_time`` input where the sensor has
one, else the event time), in integer nanoseconds; the log time equals the
stamp. Each recorder also writes its nominal period into the bag's custom
data (ROS 2), which lets a playback reproduce the event times exactly.

Timing: a publish event at time t sees the state before the updates of t
(Drake's Simulator publishes at the end of the step that reaches t). A
discrete sensor that samples at k·P is therefore recorded by events at the
same instants k·P (the same arithmetic, so the very same doubles: an
offset of one period would not be, offset + k·P differs from (k + 1)·P in
the last bit), each writing the held frame k - 1 with its capture time
(k - 1)·P, i.e. a frame is written one period after its capture; after the
simulation, ``BagWriter.write_held_frames(root_context)`` writes the frame
captured in the last period.
Signals that are functions of time (joint positions from a trajectory,
poses, distances) are written at their own instants.
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

from closerange.systems.recording import ros_messages as rm


def _check_period(period, offset, who):
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"{who}: period = {period!r}, must be > 0 s")
    if not (math.isfinite(offset) and offset >= 0):
        raise ValueError(f"{who}: offset = {offset!r}, must be >= 0 s")


def _due(port, context, period):
    """True if the held frame was captured one period before now (the
    event of k·P sees frame k - 1); False for the initial value a sensor
    holds before its first capture (at t = 0; -inf from a DepthCamera: no
    frame yet). Without ``capture_time``: always."""
    if not port.HasValue(context):
        return True
    capture = float(port.Eval(context)[0])
    if not math.isfinite(capture):
        return False
    return capture + period <= context.get_time() + 1e-9


def _held_unwritten(port, context, period):
    """True if the held frame's event (one period after its capture) lies
    after the context's time. Needs the ``capture_time`` input."""
    if not port.HasValue(context):
        return False
    capture = float(port.Eval(context)[0])
    return capture + period > context.get_time() + 1e-9


def _capture(port, context, period):
    """(stamp [ns], frame number round(t / period)) of the held frame:
    the ``capture_time`` input if connected, else the event time. The
    frame number is ROS 1's header ``seq`` (ROS 2 headers have none)."""
    if port.HasValue(context):
        t = float(port.Eval(context)[0])
    else:
        t = context.get_time()
    return rm.seconds_to_ns(t), int(round(t / period))


class DepthImageRecorder(LeafSystem):
    """Records a depth camera: ``sensor_msgs/Image`` and ``CameraInfo``
    each frame, and the label image (ground truth) if connected.

    .. pydrake_system::

        name: DepthImageRecorder
        input_ports:
        - depth_image
        - capture_time (optional)
        - label_image (optional)

    * ``depth_image``: ImageDepth32F [m], z depth in the camera frame S
      (frame_id ``frame_id``), NaN where invalid.
    * ``capture_time``: [1] s, the stamp (unconnected: the event time).
    * ``label_image``: ImageLabel16I, written as ``16SC1`` on
      ``label_topic`` when connected.

    ``topic`` gets the depth image (``encoding`` ``32FC1`` [m], bit-exact,
    or ``16UC1`` [mm]), ``topic`` + ``/camera_info`` the intrinsics
    (``camera_info``: a Drake CameraInfo, pixel centres at integer
    coordinates). Events at k·``period`` [s] (the camera's own period,
    ``1 / rate_hz``) write the frame captured one period before (see the
    module docstring); without ``capture_time`` every event writes the
    held image stamped with the event time.
    """

    def __init__(
        self,
        bag,
        topic,
        camera_info,
        period,
        frame_id="camera",
        encoding="32FC1",
        label_topic="",
    ):
        super().__init__()
        _check_period(period, 0.0, f"DepthImageRecorder({topic})")
        if encoding not in rm.DEPTH_ENCODINGS:
            raise ValueError(
                f"DepthImageRecorder({topic}): encoding {encoding!r}, "
                f"expected one of {rm.DEPTH_ENCODINGS}"
            )
        self._bag = bag
        self._topic = topic
        self._info = camera_info
        self._frame_id = frame_id
        self._encoding = encoding
        self._label_topic = label_topic or f"{topic}/labels"
        self._period = period
        w, h = camera_info.width(), camera_info.height()
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(w, h))
        )
        self._time_port = self.DeclareVectorInputPort("capture_time", 1)
        self._label_port = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(w, h))
        )
        bag.set_period(topic, period)
        bag.add_held_frame_writer(self)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Write)

    def WriteHeldFrame(self, context):
        """Writes the held frame if it was captured within the last period
        before the context's time (no event of this run writes it)."""
        if _held_unwritten(self._time_port, context, self._period):
            self._Write(context, at_end=True)

    def _Write(self, context, at_end=False):
        if not (at_end or _due(self._time_port, context, self._period)):
            return
        t, seq = _capture(self._time_port, context, self._period)
        image = self._depth_port.Eval(context)
        d = self._bag.dialect
        self._bag.write(
            self._topic,
            rm.depth_image_message(
                d, image.data[:, :, 0], t, self._frame_id, self._encoding, seq
            ),
            t,
        )
        self._bag.write(
            f"{self._topic}/camera_info",
            rm.camera_info_message(d, self._info, t, self._frame_id, seq),
            t,
        )
        if self._label_port.HasValue(context):
            labels = self._label_port.Eval(context).data[:, :, 0]
            self._bag.write(
                self._label_topic,
                rm.label_image_message(d, labels, t, self._frame_id, seq),
                t,
            )


class LaserScanRecorder(LeafSystem):
    """Records a planar scanner as ``sensor_msgs/LaserScan``.

    .. pydrake_system::

        name: LaserScanRecorder
        input_ports:
        - ranges
        - capture_time (optional)

    * ``ranges``: [N] m per beam, NaN where invalid (float32 on the wire:
      ROS's LaserScan type).
    * ``capture_time``: [1] s (unconnected: the event time).

    ``config``: the LaserScannerConfig (beam angles [rad] about +z of S
    from +x, valid range, rate). Events at k / rate_hz write the scan of
    one period before (see the module docstring).
    """

    def __init__(self, bag, topic, config, frame_id="laser"):
        super().__init__()
        period = 1.0 / config.rate_hz  # as the scanner's own events
        _check_period(period, 0.0, f"LaserScanRecorder({topic})")
        self._bag = bag
        self._topic = topic
        self._frame_id = frame_id
        angles = config.beam_angles()
        self._angle_min = float(angles[0])
        self._angle_increment = math.radians(config.resolution_deg)
        self._range = (config.min_range, config.max_range)
        self._period = period
        self._ranges_port = self.DeclareVectorInputPort("ranges", len(angles))
        self._time_port = self.DeclareVectorInputPort("capture_time", 1)
        bag.set_period(topic, period)
        bag.add_held_frame_writer(self)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Write)

    def WriteHeldFrame(self, context):
        """As :meth:`DepthImageRecorder.WriteHeldFrame`."""
        if _held_unwritten(self._time_port, context, self._period):
            self._Write(context, at_end=True)

    def _Write(self, context, at_end=False):
        if not (at_end or _due(self._time_port, context, self._period)):
            return
        t, seq = _capture(self._time_port, context, self._period)
        self._bag.write(
            self._topic,
            rm.laser_scan_message(
                self._bag.dialect,
                self._ranges_port.Eval(context),
                self._angle_min,
                self._angle_increment,
                *self._range,
                self._period,
                t,
                self._frame_id,
                seq,
            ),
            t,
        )


def _nearest_instant(t, period):
    """The instant k·period (k >= 0) nearest to t [s]."""
    return max(round(t / period), 0) * period


class JointStateRecorder(LeafSystem):
    """Records joint positions as ``sensor_msgs/JointState`` at the union
    of several sample grids (one message per distinct stamp).

    .. pydrake_system::

        name: JointStateRecorder
        input_ports:
        - positions

    * ``positions``: [n] rad or m, named by ``names`` (e.g. the plant's
      ``GetPositionNames(instance, add_model_instance_prefix=False,
      always_add_suffix=False)``).

    ``periods``: [s] the grids k·period, in priority order: every instant
    at which some system of the diagram samples the robot (its sensors'
    capture times first, then fusion, logging), so that a playback hands
    each of them the exact positions. Two instants whose stamps round to
    the same nanosecond are one message, the positions of the grid listed
    first (a 30 Hz camera and a 0.0333333333 s fusion period meet within
    1 ns for the first 15 frames).
    """

    def __init__(self, bag, names, periods, topic="/joint_states"):
        super().__init__()
        self._bag = bag
        self._topic = topic
        self._names = list(names)
        self._periods = list(dict.fromkeys(float(p) for p in periods))
        if not self._periods:
            raise ValueError(f"JointStateRecorder({topic}): no periods")
        for p in self._periods:
            _check_period(p, 0.0, f"JointStateRecorder({topic})")
        self._positions_port = self.DeclareVectorInputPort(
            "positions", len(self._names)
        )
        bag.set_period(topic, min(self._periods))
        for i, period in enumerate(self._periods):
            self.DeclarePeriodicPublishEvent(
                period, 0.0, lambda c, i=i: self._Write(c, i)
            )

    def _Write(self, context, i):
        t = context.get_time()
        t_ns = rm.seconds_to_ns(t)
        # An earlier-listed grid with an instant of the same stamp writes
        # it (its event runs at that instant, this one's or another).
        for p in self._periods[:i]:
            if rm.seconds_to_ns(_nearest_instant(t, p)) == t_ns:
                return
        q = self._positions_port.Eval(context)
        self._bag.write(
            self._topic,
            rm.joint_state_message(self._bag.dialect, self._names, q, t_ns),
            t_ns,
        )


class TransformRecorder(LeafSystem):
    """Records frame poses as ``tf2_msgs/TFMessage`` on ``/tf``.

    .. pydrake_system::

        name: TransformRecorder
        input_ports:
        - X_PC_<child> (one per child frame)

    ``frames``: [(parent, child)] TF frame names; input ``X_PC_<child>``
    is the abstract RigidTransform of the child frame C in the parent P
    (e.g. the sensor frame S in the world W). Events at k·period [s].
    """

    def __init__(self, bag, frames, period, topic="/tf"):
        super().__init__()
        _check_period(period, 0.0, f"TransformRecorder({topic})")
        self._bag = bag
        self._topic = topic
        self._frames = list(frames)
        self._ports = [
            self.DeclareAbstractInputPort(
                f"X_PC_{child}", AbstractValue.Make(RigidTransform())
            )
            for _, child in self._frames
        ]
        bag.set_period(topic, period)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Write)

    def _Write(self, context):
        t = rm.seconds_to_ns(context.get_time())
        items = [
            (parent, child, port.Eval(context))
            for (parent, child), port in zip(self._frames, self._ports)
        ]
        self._bag.write(
            self._topic, rm.tf_message(self._bag.dialect, items, t), t
        )


class SignalRecorder(LeafSystem):
    """Records a vector signal (simulation ground truth, e.g. the true
    robot–obstacle distance [m]) as ``std_msgs/Float64MultiArray``.

    .. pydrake_system::

        name: SignalRecorder
        input_ports:
        - signal

    ``signal``: [n] in the unit ``label`` names (e.g. ``true_distance_m``).
    Events at k·period [s]; the log time is the simulation time.
    """

    def __init__(self, bag, topic, size, period, label):
        super().__init__()
        _check_period(period, 0.0, f"SignalRecorder({topic})")
        self._bag = bag
        self._topic = topic
        self._label = label
        self._port = self.DeclareVectorInputPort("signal", size)
        bag.set_period(topic, period)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Write)

    def _Write(self, context):
        t = rm.seconds_to_ns(context.get_time())
        values = np.asarray(self._port.Eval(context), float)
        self._bag.write(
            self._topic,
            rm.float64_array_message(self._bag.dialect, values, self._label),
            t,
        )
