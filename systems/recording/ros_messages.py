"""ROS messages <-> the values on our ports, at the boundary of a recording.

Standard message types only (``rosbags`` ships their definitions; no ROS
installation is needed):

* depth: ``sensor_msgs/Image``, ``32FC1`` [m] (NaN invalid, as our
  cameras) or ``16UC1`` / ``mono16`` [mm] (0 invalid, as a Kinect driver);
  read back as (H, W) float32 [m] with NaN where invalid;
* intrinsics: ``sensor_msgs/CameraInfo``; K in pixels with pixel centres
  at integer coordinates, the convention of
  :meth:`DepthCameraConfig.camera_info` (and of ROS), so K maps to Drake's
  ``CameraInfo`` unchanged;
* planar scans: ``sensor_msgs/LaserScan`` (float32 ranges [m], NaN
  invalid on our side, out of [range_min, range_max] invalid on ROS's);
* joints: ``sensor_msgs/JointState`` [rad, m];
* poses: ``tf2_msgs/TFMessage`` (``geometry_msgs/TransformStamped``:
  X_PC of child frame C in parent frame P);
* ground truth of a simulation: ``std_msgs/Float64MultiArray`` (values
  [m]) and ``sensor_msgs/Image`` ``16SC1`` (Drake's label image).

Times: stamps are integer nanoseconds (``stamp_ns``); errors name the
topic and the time in seconds. ``dialect`` is ``"ros2"`` (CDR, Humble
definitions) or ``"ros1"`` (Noetic definitions, where Header has ``seq``
and CameraInfo's matrices are upper case).
"""

import functools

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

DEPTH_ENCODINGS = ("32FC1", "16UC1", "mono16")
_STORES = {"ros2": Stores.ROS2_HUMBLE, "ros1": Stores.ROS1_NOETIC}

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"


class RecordingError(ValueError):
    """A recording is unusable: names the topic, the time and the field."""


def where(topic, stamp_ns):
    """``"topic /x at t = 1.234567890 s"`` for error messages."""
    return f"topic {topic} at t = {stamp_ns * 1e-9:.9f} s"


@functools.cache
def typestore(dialect):
    """The message definitions of ``"ros2"`` (Humble) or ``"ros1"``
    (Noetic). Immutable once built (cached, shared)."""
    if dialect not in _STORES:
        raise ValueError(f"dialect {dialect!r}: expected 'ros2' or 'ros1'")
    store = get_typestore(_STORES[dialect])
    if TF_MESSAGE not in store.types:  # Noetic's store lacks tf2_msgs
        store.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", TF_MESSAGE
            )
        )
    return store


def serialize(dialect, message):
    """Bytes of ``message`` in the dialect's wire format."""
    store = typestore(dialect)
    if dialect == "ros1":
        return store.serialize_ros1(message, message.__msgtype__)
    return store.serialize_cdr(message, message.__msgtype__)


def stamp_ns(header):
    """A Header's stamp in integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _header(dialect, time_ns, frame_id, seq=0):
    store = typestore(dialect)
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    sec, nanosec = divmod(int(time_ns), 1_000_000_000)
    if dialect == "ros1":
        return Header(
            seq=int(seq),
            stamp=Time(sec=sec, nanosec=nanosec),
            frame_id=frame_id,
        )
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def seconds_to_ns(t):
    """Simulation time [s] -> integer nanoseconds (rounded)."""
    return int(round(float(t) * 1e9))


# Depth images ---------------------------------------------------------------
def depth_image_message(
    dialect, depth_m, time_ns, frame_id, encoding="32FC1", seq=0
):
    """``sensor_msgs/Image`` of an (H, W) depth image [m] (NaN / non-finite
    invalid). ``32FC1`` keeps the float32 bits; ``16UC1`` rounds to mm and
    writes 0 where invalid or outside (0, 65.535] m."""
    z = np.asarray(depth_m, dtype=np.float32)
    if z.ndim != 2:
        raise ValueError(f"depth image of shape {z.shape}: expected (H, W)")
    h, w = z.shape
    if encoding == "32FC1":
        data = np.ascontiguousarray(z, dtype="<f4")
        step = 4 * w
    elif encoding in ("16UC1", "mono16"):
        mm = np.rint(np.nan_to_num(z, nan=0.0, posinf=0.0) * 1000.0)
        mm[(mm < 0) | (mm > 65535)] = 0
        data = np.ascontiguousarray(mm, dtype="<u2")
        step = 2 * w
    else:
        raise ValueError(
            f"depth encoding {encoding!r}: expected one of {DEPTH_ENCODINGS}"
        )
    Image = typestore(dialect).types[IMAGE]
    return Image(
        header=_header(dialect, time_ns, frame_id, seq),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=data.view(np.uint8).reshape(-1),
    )


def _image_array(msg, topic, dtype_le, channels=1):
    """The pixel array of an Image message, checked against its own
    height, width, step and byte order."""
    t = stamp_ns(msg.header)
    itemsize = np.dtype(dtype_le).itemsize
    row = msg.width * itemsize * channels
    if msg.height <= 0 or msg.width <= 0:
        raise RecordingError(
            f"{where(topic, t)}: image {msg.width}x{msg.height} is empty"
        )
    if msg.step < row:
        raise RecordingError(
            f"{where(topic, t)}: step {msg.step} bytes < width {msg.width}"
            f" x {itemsize * channels} bytes"
        )
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size != msg.step * msg.height:
        raise RecordingError(
            f"{where(topic, t)}: {data.size} data bytes, expected step "
            f"{msg.step} x height {msg.height} = {msg.step * msg.height}"
        )
    rows = data.reshape(msg.height, msg.step)[:, :row]
    dtype = np.dtype(dtype_le)
    if msg.is_bigendian:
        dtype = dtype.newbyteorder(">")
    return np.ascontiguousarray(rows).view(dtype).reshape(msg.height, -1)


def depth_from_image_message(msg, topic, expected_size=None):
    """(H, W) float32 depth [m], NaN where invalid, from a depth Image.
    ``expected_size`` = (width, height) checks the size. Raises
    RecordingError naming topic and time for another encoding or size."""
    t = stamp_ns(msg.header)
    if msg.encoding not in DEPTH_ENCODINGS:
        raise RecordingError(
            f"{where(topic, t)}: encoding {msg.encoding!r}, expected a depth"
            f" encoding {DEPTH_ENCODINGS}"
        )
    if expected_size is not None and (msg.width, msg.height) != tuple(
        expected_size
    ):
        raise RecordingError(
            f"{where(topic, t)}: image {msg.width}x{msg.height}, expected "
            f"{expected_size[0]}x{expected_size[1]}"
        )
    if msg.encoding == "32FC1":
        z = _image_array(msg, topic, "<f4").astype(np.float32)
        z[~np.isfinite(z) | (z <= 0)] = np.nan
        return z
    raw = _image_array(msg, topic, "<u2")
    z = raw.astype(np.float32) * np.float32(1e-3)
    z[raw == 0] = np.nan
    return z


def label_image_message(dialect, labels, time_ns, frame_id, seq=0):
    """``sensor_msgs/Image`` ``16SC1`` of an (H, W) int16 label image
    (Drake's ImageLabel16I: the render label of each pixel)."""
    lab = np.ascontiguousarray(labels, dtype="<i2")
    h, w = lab.shape
    Image = typestore(dialect).types[IMAGE]
    return Image(
        header=_header(dialect, time_ns, frame_id, seq),
        height=h,
        width=w,
        encoding="16SC1",
        is_bigendian=0,
        step=2 * w,
        data=lab.view(np.uint8).reshape(-1),
    )


def labels_from_image_message(msg, topic):
    """(H, W) int16 labels of a ``16SC1`` Image."""
    if msg.encoding != "16SC1":
        raise RecordingError(
            f"{where(topic, stamp_ns(msg.header))}: encoding "
            f"{msg.encoding!r}, expected '16SC1' (label image)"
        )
    return _image_array(msg, topic, "<i2")


# Camera intrinsics ----------------------------------------------------------
def camera_info_message(dialect, camera_info, time_ns, frame_id, seq=0):
    """``sensor_msgs/CameraInfo`` of a Drake CameraInfo (no distortion)."""
    fx, fy = camera_info.focal_x(), camera_info.focal_y()
    cx, cy = camera_info.center_x(), camera_info.center_y()
    K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], float)
    P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], float)
    R = np.eye(3).reshape(-1)
    store = typestore(dialect)
    roi = store.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    names = ("D", "K", "R", "P") if dialect == "ros1" else "dkrp"
    matrices = dict(zip(names, (np.zeros(5), K, R, P)))
    return store.types[CAMERA_INFO](
        header=_header(dialect, time_ns, frame_id, seq),
        height=camera_info.height(),
        width=camera_info.width(),
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **matrices,
    )


def camera_info_from_message(msg, topic):
    """Drake CameraInfo of a CameraInfo message. Raises RecordingError for
    a K that is not a pinhole matrix or for distortion (not modelled)."""
    t = stamp_ns(msg.header)
    K = np.asarray(msg.k if hasattr(msg, "k") else msg.K, float)
    D = np.asarray(msg.d if hasattr(msg, "d") else msg.D, float)
    if K.shape != (9,) or not np.all(np.isfinite(K)):
        raise RecordingError(f"{where(topic, t)}: K = {K.tolist()} invalid")
    fx, skew, cx, _, fy, cy = K[:6]
    if not (fx > 0 and fy > 0) or skew != 0 or K[8] != 1:
        raise RecordingError(
            f"{where(topic, t)}: K = {K.tolist()} is not a pinhole matrix "
            f"with fx, fy > 0 and no skew"
        )
    if np.any(D != 0):
        raise RecordingError(
            f"{where(topic, t)}: distortion D = {D.tolist()}; closerange "
            f"models undistorted depth images (rectify them first)"
        )
    return CameraInfo(int(msg.width), int(msg.height), fx, fy, cx, cy)


# Laser scans ----------------------------------------------------------------
def laser_scan_message(
    dialect,
    ranges,
    angle_min,
    angle_increment,
    range_min,
    range_max,
    scan_period,
    time_ns,
    frame_id,
    seq=0,
):
    """``sensor_msgs/LaserScan`` of per-beam ranges [m] (NaN invalid, kept
    as NaN: ROS reads any value outside [range_min, range_max] as no
    return). Angles [rad] about +z of the scanner frame from +x."""
    r = np.asarray(ranges, dtype=np.float32)
    n = len(r)
    return typestore(dialect).types[LASER_SCAN](
        header=_header(dialect, time_ns, frame_id, seq),
        angle_min=float(angle_min),
        angle_max=float(angle_min + angle_increment * (n - 1)),
        angle_increment=float(angle_increment),
        time_increment=0.0,
        scan_time=float(scan_period),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=r,
        intensities=np.zeros(0, np.float32),
    )


def ranges_from_scan_message(msg, topic, expected_beams=None):
    """(N,) float64 ranges [m], NaN outside [range_min, range_max]."""
    r = np.asarray(msg.ranges, dtype=np.float64).copy()
    if expected_beams is not None and len(r) != expected_beams:
        raise RecordingError(
            f"{where(topic, stamp_ns(msg.header))}: {len(r)} beams, "
            f"expected {expected_beams}"
        )
    r[~np.isfinite(r) | (r < msg.range_min) | (r > msg.range_max)] = np.nan
    return r


# Joint states ---------------------------------------------------------------
def joint_state_message(dialect, names, positions, time_ns, seq=0):
    """``sensor_msgs/JointState`` with positions only [rad or m]."""
    return typestore(dialect).types[JOINT_STATE](
        header=_header(dialect, time_ns, "", seq),
        name=list(names),
        position=np.asarray(positions, dtype=np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )


# Transforms -----------------------------------------------------------------
def tf_message(dialect, transforms, time_ns):
    """``tf2_msgs/TFMessage`` of ``[(parent, child, X_PC), ...]``."""
    store = typestore(dialect)
    T = store.types
    items = []
    for parent, child, X_PC in transforms:
        p = X_PC.translation()
        q = X_PC.rotation().ToQuaternion()
        items.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=_header(dialect, time_ns, parent),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](
                        x=float(p[0]), y=float(p[1]), z=float(p[2])
                    ),
                    rotation=T["geometry_msgs/msg/Quaternion"](
                        x=q.x(), y=q.y(), z=q.z(), w=q.w()
                    ),
                ),
            )
        )
    return T[TF_MESSAGE](transforms=items)


def transforms_from_tf_message(msg, topic):
    """``[(parent, child, X_PC, stamp_ns), ...]`` of a TFMessage."""
    out = []
    for item in msg.transforms:
        t = stamp_ns(item.header)
        tr, rot = item.transform.translation, item.transform.rotation
        wxyz = np.array([rot.w, rot.x, rot.y, rot.z], float)
        p = np.array([tr.x, tr.y, tr.z], float)
        norm = np.linalg.norm(wxyz)
        if not (np.all(np.isfinite(wxyz)) and np.all(np.isfinite(p))) or (
            abs(norm - 1) > 1e-3
        ):
            raise RecordingError(
                f"{where(topic, t)}: transform {item.header.frame_id} -> "
                f"{item.child_frame_id} has translation {p.tolist()}, "
                f"quaternion (w, x, y, z) {wxyz.tolist()}: not a rigid "
                f"transform"
            )
        X = RigidTransform(RotationMatrix(Quaternion(wxyz / norm)), p)
        out.append((item.header.frame_id, item.child_frame_id, X, t))
    return out


# Ground truth ---------------------------------------------------------------
def float64_array_message(dialect, values, label):
    """``std_msgs/Float64MultiArray`` with one dimension named ``label``
    (no header: the bag's log time is the simulation time)."""
    T = typestore(dialect).types
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    dim = T["std_msgs/msg/MultiArrayDimension"](
        label=label, size=len(v), stride=len(v)
    )
    return T[FLOAT64_ARRAY](
        layout=T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
        data=v,
    )
