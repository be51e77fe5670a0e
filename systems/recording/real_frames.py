"""Real depth frames into bags: organised ``.pcd`` clouds and 16-bit depth
image sequences (TIFF / PNG, with OpenNI intrinsics) become
``sensor_msgs/Image`` + ``CameraInfo`` messages, so recorded frames go
through :class:`BagPlayback` like any recording (``closerange import``).

Conventions: the camera frame S is the optical frame (+z forward, +x
right, +y down; PCL's and OpenNI's); depth is the z coordinate [m];
intrinsics have pixel centres at integer coordinates (pixel (u, v) sees
the ray ((u - cx) / fx, (v - cy) / fy, 1)), as in
:meth:`DepthCameraConfig.camera_info`.
"""

import dataclasses
import re
import sys
import xml.etree.ElementTree as ElementTree
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from pydrake.systems.sensors import CameraInfo

from closerange.systems.perception.classified_rays import (
    OBSTACLE,
    ClassifiedRays,
)
from closerange.systems.perception.depth_camera import pixel_ray_directions
from closerange.systems.recording import ros_messages as rm
from closerange.systems.recording.bag_file import BagWriter
from closerange.systems.recording.pcd import PcdError, read_pcd

# [px] An organised cloud is a pinhole depth image when every valid point
# projects to its own pixel within this (float32 x / z carries ~1e-4 px).
MAX_PROJECTION_RESIDUAL_PX = 0.01
DEPTH_TOPIC = "/camera/depth/image"
FRAME_ID = "camera_depth_optical_frame"
_STAMP = re.compile(r"(\d{8}T\d{6}(?:\.\d+)?)")


@dataclasses.dataclass
class DepthFrame:
    """One real depth frame.

    time_ns: capture time [ns] (UTC epoch when the source names it).
    depth: (H, W) float32 z depth [m], NaN where invalid.
    camera_info: the intrinsics (Drake CameraInfo).
    raw_mm: the sensor's (H, W) uint16 millimetres if it gave them (kept
      bit-exact as 16UC1), else None.
    source: the file it came from.
    """

    time_ns: int
    depth: np.ndarray
    camera_info: CameraInfo
    raw_mm: np.ndarray | None
    source: Path


def fit_intrinsics(xyz_img):
    """Least-squares pinhole (fx, fy, cx, cy) of an organised (H, W, 3)
    cloud in S and the largest projection residual [px] of a valid point:
    u = fx x / z + cx, v = fy y / z + cy."""
    h, w, _ = xyz_img.shape
    v, u = np.mgrid[0:h, 0:w]
    z = xyz_img[..., 2]
    ok = np.isfinite(z) & (z > 0)
    if np.count_nonzero(ok) < 3:
        raise PcdError("fewer than 3 valid points: no intrinsics to fit")
    residual = 0.0
    out = []
    for axis, pixel in ((0, u), (1, v)):
        a = xyz_img[..., axis][ok] / z[ok]
        A = np.stack([a, np.ones_like(a)], axis=1)
        (f, c), *_ = np.linalg.lstsq(A, pixel[ok].astype(float), rcond=None)
        residual = max(residual, float(np.abs(A @ [f, c] - pixel[ok]).max()))
        out.append((f, c))
    (fx, cx), (fy, cy) = out
    return (fx, fy, cx, cy), residual


def frame_from_pcd(path, intrinsics=None):
    """A DepthFrame of an organised .pcd cloud (x y z [m] in S, NaN
    invalid; its VIEWPOINT must be the identity). ``intrinsics`` (fx, fy,
    cx, cy) [px] default to the least-squares fit of the cloud itself; a
    cloud whose points do not project to their pixels is an error."""
    path = Path(path)
    cloud = read_pcd(path)
    if cloud.height <= 1:
        raise PcdError(
            f"{path}: unorganised cloud (HEIGHT {cloud.height}); a depth "
            f"image needs rows and columns"
        )
    if not np.allclose(cloud.viewpoint, [0, 0, 0, 1, 0, 0, 0]):
        raise PcdError(
            f"{path}: VIEWPOINT {cloud.viewpoint.tolist()}: expected the "
            f"points in the sensor frame (identity)"
        )
    xyz = cloud.xyz().reshape(cloud.height, cloud.width, 3)
    fitted, residual = fit_intrinsics(xyz)
    if intrinsics is None:
        if residual > MAX_PROJECTION_RESIDUAL_PX:
            raise PcdError(
                f"{path}: points do not lie on pinhole pixel rays (residual "
                f"{residual:.3g} px > {MAX_PROJECTION_RESIDUAL_PX} px); pass "
                f"the intrinsics"
            )
        intrinsics = fitted
    fx, fy, cx, cy = intrinsics
    z = xyz[..., 2].astype(np.float32)
    z[~np.isfinite(z) | (z <= 0)] = np.nan
    info = CameraInfo(cloud.width, cloud.height, fx, fy, cx, cy)
    return DepthFrame(0, z, info, None, path)


def read_openni_xml(path):
    """(fx, fy, cx, cy) [px] and the depth unit [m] (z multiplication
    factor) of the ``<depth>`` block of an OpenNI grabber .xml."""
    path = Path(path)
    # OpenNI writes two top-level elements (<rgb>, <depth>): wrap them.
    text = re.sub(r"<\?xml[^>]*\?>", "", path.read_text())
    try:
        depth = ElementTree.fromstring(f"<openni>{text}</openni>").find(
            "depth"
        )
        values = [
            float(depth.find(tag).text)
            for tag in (
                "focal_length_x",
                "focal_length_y",
                "principal_point_x",
                "principal_point_y",
            )
        ]
        unit = depth.find("z_multiplication_factor")
        unit = float(unit.text) if unit is not None else 1e-3
    except (ElementTree.ParseError, AttributeError, ValueError) as err:
        raise ValueError(f"{path}: not an OpenNI intrinsics file: {err}")
    return tuple(values), unit


def _stamp_from_name(path):
    m = _STAMP.search(Path(path).name)
    if not m:
        return None
    text = m.group(1)
    fmt = "%Y%m%dT%H%M%S.%f" if "." in text else "%Y%m%dT%H%M%S"
    t = datetime.strptime(text, fmt).replace(tzinfo=timezone.utc)
    whole = int(t.replace(microsecond=0).timestamp())
    return whole * 1_000_000_000 + t.microsecond * 1000


def _intrinsics_file(path):
    path = Path(path)
    stem = re.sub(r"_depth$", "", path.stem)
    for candidate in (path.with_name(stem + ".xml"), path.with_suffix(".xml")):
        if candidate.is_file():
            return candidate
    return None


def frames_from_depth_images(paths, intrinsics=None, rate_hz=None):
    """DepthFrames of 16-bit depth images (TIFF or PNG, 0 = invalid).

    Intrinsics and unit: the OpenNI .xml beside each image
    (``<name>.xml`` for ``<name>_depth.tiff``), else ``intrinsics`` (fx,
    fy, cx, cy) with millimetres. Times: the stamp in the file name
    (``YYYYmmddTHHMMSS.ffffff``, UTC), else k / ``rate_hz``."""
    from PIL import Image

    frames = []
    for k, path in enumerate(sorted(Path(p) for p in paths)):
        with Image.open(path) as image:
            raw = np.array(image)
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise ValueError(
                f"{path}: {raw.dtype} image of shape {raw.shape}; expected "
                f"a single-channel 16-bit depth image"
            )
        xml = _intrinsics_file(path)
        if xml is not None:
            (fx, fy, cx, cy), unit = read_openni_xml(xml)
        elif intrinsics is not None:
            (fx, fy, cx, cy), unit = intrinsics, 1e-3
        else:
            raise ValueError(
                f"{path}: no OpenNI .xml beside it; pass the intrinsics"
            )
        stamp = _stamp_from_name(path)
        if stamp is None:
            if not rate_hz:
                raise ValueError(
                    f"{path}: no time in the file name; pass the frame rate"
                )
            stamp = rm.seconds_to_ns(k / rate_hz)
        z = raw.astype(np.float32) * np.float32(unit)
        z[raw == 0] = np.nan
        h, w = raw.shape
        info = CameraInfo(w, h, fx, fy, cx, cy)
        frames.append(
            DepthFrame(stamp, z, info, raw if unit == 1e-3 else None, path)
        )
    return frames


def write_frames_bag(
    frames, out, topic=DEPTH_TOPIC, frame_id=FRAME_ID, format="mcap"
):
    """Writes the frames as Image (16UC1 where the sensor gave mm, else
    32FC1) + ``<topic>/camera_info``; returns the bag's path."""
    with BagWriter(out, format) as bag:
        for seq, frame in enumerate(frames):
            t = frame.time_ns
            if frame.raw_mm is not None:
                # mm / 1000 in float32 rounds back to the same mm.
                image = rm.depth_image_message(
                    bag.dialect,
                    frame.raw_mm.astype(np.float32) / np.float32(1000),
                    t,
                    frame_id,
                    "16UC1",
                    seq,
                )
            else:
                image = rm.depth_image_message(
                    bag.dialect, frame.depth, t, frame_id, "32FC1", seq
                )
            bag.write(topic, image, t)
            bag.write(
                f"{topic}/camera_info",
                rm.camera_info_message(
                    bag.dialect, frame.camera_info, t, frame_id, seq
                ),
                t,
            )
    return bag.path


def unit_pixel_rays(camera_info):
    """((H W, 3) unit ray directions in S, row-major; (H W,) the length
    of each ray's z = 1 direction, the range per metre of depth)."""
    d = pixel_ray_directions(camera_info).reshape(-1, 3)
    norm = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + 1.0)
    unit = d / norm[:, None]
    unit.setflags(write=False)
    norm.setflags(write=False)
    return unit, norm


def depth_rays(
    depth, camera_info, min_range, max_range, time, name="", unit_rays=None
):
    """ClassifiedRays of a depth image with no robot in view: every pixel
    with a range in [min_range, max_range] [m] is OBSTACLE, the others
    INVALID (ranges along the ray, directions in S, row-major).
    ``unit_rays``: :func:`unit_pixel_rays` of the camera, if at hand."""
    unit, norm = unit_rays or unit_pixel_rays(camera_info)
    r = np.asarray(depth, np.float64).reshape(-1) * norm
    valid = (r >= min_range) & (r <= max_range)  # False for NaN
    r[~valid] = np.nan
    return ClassifiedRays(
        unit,
        r,
        valid.astype(np.uint8) * OBSTACLE,
        float(min_range),
        float(max_range),
        float(time),
        name,
        (camera_info.height(), camera_info.width()),
    )


def import_frames(sources, out, intrinsics=None, rate_hz=None, **kw):
    """``closerange import``: .pcd files and/or depth images -> one bag.
    Returns (bag path, frames)."""
    sources = [Path(s) for s in sources]
    frames = []
    images = [s for s in sources if s.suffix.lower() != ".pcd"]
    for s in sources:
        if s.suffix.lower() == ".pcd":
            frames.append(frame_from_pcd(s, intrinsics))
    if images:
        frames += frames_from_depth_images(images, intrinsics, rate_hz)
    if not frames:
        raise ValueError("closerange import: no frames given")
    sizes = {(f.camera_info.width(), f.camera_info.height()) for f in frames}
    if len(sizes) > 1:
        raise ValueError(f"frames of different sizes {sorted(sizes)}")
    frames.sort(key=lambda f: f.time_ns)
    return write_frames_bag(frames, out, **kw), frames


def import_command(args):
    """``closerange import SOURCES... --out BAG``: see diagrams/cli.py.
    Returns the exit code (2 with a one-line message for bad input)."""
    try:
        bag, frames = import_frames(
            args.sources,
            args.out,
            intrinsics=args.intrinsics,
            rate_hz=args.rate,
            topic=args.topic,
            format=args.format,
        )
    except (ValueError, OSError) as err:
        print(f"closerange import: {err}", file=sys.stderr)
        return 2
    info = frames[0].camera_info
    print(
        f"wrote {len(frames)} frame(s) {info.width()}x{info.height()} "
        f"(fx {info.focal_x():.6g}, fy {info.focal_y():.6g}, cx "
        f"{info.center_x():.6g}, cy {info.center_y():.6g} px) to {bag}: "
        f"{args.topic} and {args.topic}/camera_info"
    )
    return 0
