"""A Kinect-like depth camera: Drake's RgbdSensor + a structured-light noise
model.

Seed §3.3: "Two Kinect sensors monitor the space around the robot arm." The
geometry comes from Drake's ``RgbdSensor`` rendering with ``RenderEngineVtk``
(or ``RenderEngineGl``: :mod:`closerange.systems.perception.render_engine`);
:class:`KinectNoise` turns the ideal depth image into what a structured-light
sensor reports:

* axial noise σ(z) = a + b (z − z0)² [m] (defaults a = 0.0012 m, b = 0.0019
  1/m, z0 = 0.4 m, Khoshelham & Elberink's fit for the Kinect v1);
* depth quantisation in disparity: the sensor measures disparity in steps, so
  the depth step grows as Δz ≈ q z² (default q = 0.00287 1/m: 1/8 px disparity
  steps, focal length 580 px, baseline 7.5 cm → 2.9 mm at 1 m, 4.6 cm at 4 m);
* pixels out of the valid range [min_range, max_range] (after noise), pixels
  the renderer reports as too close / too far, and pixels seen at a grazing
  angle (angle between the viewing ray and the surface normal above
  ``max_incidence_angle_deg``; normals are estimated from the depth image
  itself) are reported **invalid**.

Invalid pixels are **NaN** in every depth image closerange produces (a real
Kinect reports 0; :func:`kinect_raw_to_depth` converts at the boundary).
NaN passes through Drake's ``DepthImageToPointCloud`` as a NaN point.

Randomness is reproducible: the noise of frame k (k = ⌊t·rate⌋) is drawn
from a stream that starts at a state hashed from (seed, k)
(:func:`frame_noise_key`), with ``seed`` a numeric parameter of the context
(``KinectNoise.SetSeed``), so a run repeats exactly and two contexts can
differ. The whole model is one compiled pass over the pixels.

:class:`DepthCamera` (added by :func:`AddDepthCamera`) is the whole sensor
as one Diagram: RgbdSensor held at the frame rate, KinectNoise and
DepthImageToPointCloud, mounted on a frame of the plant (e.g.
``omnirob_lwr::camera_left_mount``) or fixed in the world. The camera frame
S is Drake's camera frame: +z along the optical axis, +x right, +y down.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    DepthRange,
    DepthRenderCamera,
    RenderCameraCore,
)
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.framework import (
    BasicVector,
    Diagram,
    DiagramBuilder,
    LeafSystem,
)
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import (
    CameraInfo,
    ImageDepth32F,
    ImageLabel16I,
    PixelType,
    RgbdSensor,
)

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.frame_pose import FramePoseInWorld
from closerange.systems.perception.render_engine import (
    DEFAULT_RENDERER_NAME,
    ensure_renderer,
)


@dataclasses.dataclass
class KinectNoiseConfig:
    """Structured-light depth errors (SI units; angles in degrees at the
    YAML boundary)."""

    enabled: bool = True  # False: no noise, no quantisation
    sigma_a: float = 0.0012  # [m] σ(z) = a + b (z − z0)²
    sigma_b: float = 0.0019  # [1/m]
    sigma_z0: float = 0.4  # [m]
    quantization_q: float = 0.00287  # [1/m] disparity step: Δz ≈ q z²; 0 = off
    max_incidence_angle_deg: float = 80.0  # grazing beyond this → invalid [°]
    seed: int = 0  # default value of the context parameter

    def validate(self):
        require_non_negative(
            self, "sigma_a", "sigma_b", "sigma_z0", "quantization_q"
        )
        require(
            isinstance(self.max_incidence_angle_deg, (int, float))
            and 0 < self.max_incidence_angle_deg <= 90,
            self,
            "max_incidence_angle_deg",
            "must be in (0, 90] degrees",
        )
        require(
            isinstance(self.seed, int) and 0 <= self.seed < 2**31,
            self,
            "seed",
            "must be an integer in [0, 2^31)",
        )

    def sigma(self, z):
        """Axial standard deviation [m] at depth z [m]."""
        return (
            self.sigma_a + self.sigma_b * (np.asarray(z) - self.sigma_z0) ** 2
        )


@dataclasses.dataclass
class DepthCameraConfig:
    """A Kinect-like depth camera (defaults: the Kinect v1 of seed §3.3)."""

    name: str = "kinect"
    width: int = 640  # [px]
    height: int = 480  # [px]
    fov_x_deg: float = 57.0  # horizontal field of view [°]
    fov_y_deg: float = 43.0  # vertical field of view [°]
    # (cx, cy) [px] in Drake's convention (pixel centres at integer
    # coordinates); None: the image centre ((width − 1)/2, (height − 1)/2).
    # A real camera's calibration (e.g. OpenNI's cx = 320, cy = 240 at
    # 640 × 480) goes here, so a recording of it replays with its own rays.
    principal_point_px: list[float] | None = None
    min_range: float = 0.8  # valid z depth [m]
    max_range: float = 4.0  # [m]
    rate_hz: float = 30.0  # frame rate [Hz]
    # Frame P the camera is mounted on: "world" or a scoped plant frame
    # name, e.g. "omnirob_lwr::camera_left_mount"; X_PS: the camera frame S
    # in P [m].
    parent_frame: str = "world"
    X_PS: Transform = dataclasses.field(default_factory=Transform)
    renderer_name: str = DEFAULT_RENDERER_NAME
    clipping_near: float = 0.05  # render clipping [m]; < min_range
    clipping_far: float = 10.0  # [m]; > max_range
    noise: KinectNoiseConfig = dataclasses.field(
        default_factory=KinectNoiseConfig
    )

    def validate(self):
        require(
            isinstance(self.name, str) and self.name,
            self,
            "name",
            "must be a non-empty string",
        )
        for f in ("width", "height"):
            require(
                isinstance(getattr(self, f), int) and getattr(self, f) >= 3,
                self,
                f,
                "must be an integer >= 3 [px]",
            )
        for f in ("fov_x_deg", "fov_y_deg"):
            v = getattr(self, f)
            require(
                isinstance(v, (int, float)) and 0 < v < 180,
                self,
                f,
                "must be in (0, 180) degrees",
            )
        if self.principal_point_px is not None:
            point = np.asarray(self.principal_point_px, dtype=float)
            require(
                point.shape == (2,)
                and np.all(np.isfinite(point))
                and 0 <= point[0] <= self.width - 1
                and 0 <= point[1] <= self.height - 1,
                self,
                "principal_point_px",
                "must be [cx, cy] inside the image [px]",
            )
        require_positive(
            self,
            "min_range",
            "max_range",
            "rate_hz",
            "clipping_near",
            "clipping_far",
        )
        require(
            self.max_range > self.min_range,
            self,
            "max_range",
            f"must exceed min_range = {self.min_range}",
        )
        require(
            self.clipping_near < self.min_range,
            self,
            "clipping_near",
            f"must be below min_range = {self.min_range}",
        )
        require(
            self.clipping_far > self.max_range,
            self,
            "clipping_far",
            f"must exceed max_range = {self.max_range}",
        )

    def camera_info(self):
        """Pinhole intrinsics for back-projection: fx, fy from the two
        fields of view, the principal point ``principal_point_px`` (default:
        the image centre) in Drake's convention (pixel centres at integer
        coordinates, centre cx = (width − 1)/2): pixel (u, v) sees the ray
        ((u − cx)/fx, (v − cy)/fy, 1). This is what DepthImageToPointCloud
        and :func:`pixel_ray_directions` use."""
        fx = 0.5 * self.width / math.tan(math.radians(self.fov_x_deg) / 2)
        fy = 0.5 * self.height / math.tan(math.radians(self.fov_y_deg) / 2)
        cx, cy = self.principal_point_px or (
            (self.width - 1) / 2.0,
            (self.height - 1) / 2.0,
        )
        return CameraInfo(self.width, self.height, fx, fy, cx, cy)

    def render_camera_info(self):
        """The intrinsics handed to the renderer. Drake 1.58's VTK and GL
        renderers place pixel u's centre at u + 0.5 relative to center_x
        (measured in tests/test_depth_camera.py and
        tests/test_render_engine.py: with cx = (W − 1)/2 the render is off
        by half a pixel), so the renderer gets the principal point shifted
        by +0.5 px, which makes the rendered image agree with
        :meth:`camera_info` to float precision."""
        return render_info_for(self.camera_info())

    def depth_render_camera(self, depth_range=None):
        """The DepthRenderCamera; ``depth_range`` (near, far) defaults to the
        clipping range (the valid range is applied by KinectNoise, after the
        noise)."""
        near, far = depth_range or (
            self.clipping_near * 1.0001,
            self.clipping_far * 0.9999,
        )
        core = RenderCameraCore(
            self.renderer_name,
            self.render_camera_info(),
            ClippingRange(self.clipping_near, self.clipping_far),
            RigidTransform(),
        )
        return DepthRenderCamera(core, DepthRange(near, far))


def render_info_for(camera_info):
    """Back-projection intrinsics → the CameraInfo to give the renderer
    (principal point +0.5 px; see DepthCameraConfig.render_camera_info)."""
    return CameraInfo(
        camera_info.width(),
        camera_info.height(),
        camera_info.focal_x(),
        camera_info.focal_y(),
        camera_info.center_x() + 0.5,
        camera_info.center_y() + 0.5,
    )


def pixel_ray_directions(camera_info):
    """(H, W, 3) rays through pixel centres in the camera frame S, scaled so
    that their z component is 1: a point at z depth z is ``z * d``."""
    u = np.arange(camera_info.width())
    v = np.arange(camera_info.height())
    d = np.empty((camera_info.height(), camera_info.width(), 3))
    d[:, :, 0] = ((u - camera_info.center_x()) / camera_info.focal_x())[
        None, :
    ]
    d[:, :, 1] = ((v - camera_info.center_y()) / camera_info.focal_y())[
        :, None
    ]
    d[:, :, 2] = 1.0
    return d


def kinect_raw_to_depth(raw_mm):
    """A Kinect's raw uint16 depth [mm] (0 = no return) → depth [m], NaN
    where invalid. The boundary converter for real recordings."""
    z = np.asarray(raw_mm, dtype=np.float32) * np.float32(1e-3)
    z[np.asarray(raw_mm) == 0] = np.nan
    return z


def check_depth_image(image, width, height, who):
    """Raises ValueError unless ``image`` is an ImageDepth32F of the given
    size."""
    if not isinstance(image, ImageDepth32F):
        raise ValueError(
            f"{who}: depth image of type {type(image).__name__},"
            f" expected ImageDepth32F"
        )
    if image.width() != width or image.height() != height:
        raise ValueError(
            f"{who}: depth image {image.width()}x"
            f"{image.height()}, expected {width}x{height}"
        )


# The normal draws: a ziggurat (Doornik 2005, "An improved ziggurat method
# to generate normal random samples", 128 layers) over splitmix64, drawn in
# the pixel loop only for the pixels that need one, so a frame allocates
# nothing and costs a few ns per pixel (numpy's standard_normal on a whole
# 640 × 480 array took 3-4.5 ms). The stream of frame k is splitmix64 from
# a state hashed from (seed, k): reproducible, independent of the call
# history and of the thread it runs on.
_ZIG_LAYERS = 128
_ZIG_R = 3.442619855899  # start of the tail
_ZIG_V = 9.91256303526217e-3  # area of each layer


def _ziggurat_tables():
    """Layer edges x[0..128] (x[0] = V / f(R) the base strip's virtual
    width, x[1] = R, x[128] = 0) and ratios x[i + 1] / x[i]."""
    x = np.zeros(_ZIG_LAYERS + 1)
    f = math.exp(-0.5 * _ZIG_R * _ZIG_R)
    x[0] = _ZIG_V / f
    x[1] = _ZIG_R
    for i in range(2, _ZIG_LAYERS):
        x[i] = math.sqrt(-2.0 * math.log(_ZIG_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, x[1:] / x[:-1]


_ZIG_X, _ZIG_RATIO = _ziggurat_tables()
_ZIG_X.setflags(write=False)
_ZIG_RATIO.setflags(write=False)
_MASK64 = (1 << 64) - 1
_GOLDEN64 = 0x9E3779B97F4A7C15


def _splitmix64_mix(z):
    """splitmix64's finaliser on a Python int (a bijection of 64 bits)."""
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9 & _MASK64
    z = (z ^ (z >> 27)) * 0x94D049BB133111EB & _MASK64
    return z ^ (z >> 31)


def frame_noise_key(seed, k):
    """The 64-bit start state of frame k's normal stream for ``seed``."""
    key = _splitmix64_mix((int(seed) ^ _GOLDEN64) & _MASK64)
    return np.uint64(_splitmix64_mix((key + int(k)) & _MASK64))


@njit(cache=True, inline="always")
def _next64(state):
    """splitmix64: (new state, 64 random bits)."""
    state = state + np.uint64(0x9E3779B97F4A7C15)
    z = state
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return state, z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _unit_open(bits):
    """The top 53 bits as a float in (0, 1]."""
    return (np.float64(np.int64(bits >> np.uint64(11))) + 1.0) * 2.0**-53


@njit(cache=True)
def _ziggurat_rejected(state, bits):
    """(new state, one N(0, 1) draw) after ``bits`` missed the rectangle
    of its layer: the wedge and tail tests, retried with fresh bits until
    one is accepted."""
    while True:
        i = np.int64(bits & np.uint64(_ZIG_LAYERS - 1))
        u = 2.0 * _unit_open(bits) - 1.0
        if abs(u) < _ZIG_RATIO[i]:
            return state, u * _ZIG_X[i]
        if i == 0:
            # The tail beyond R (Marsaglia 1964).
            while True:
                state, b1 = _next64(state)
                state, b2 = _next64(state)
                x = math.log(_unit_open(b1)) / _ZIG_R
                y = math.log(_unit_open(b2))
                if -2.0 * y >= x * x:
                    break
            return state, (x - _ZIG_R) if u < 0.0 else (_ZIG_R - x)
        x = u * _ZIG_X[i]
        f0 = math.exp(-0.5 * (_ZIG_X[i] * _ZIG_X[i] - x * x))
        f1 = math.exp(-0.5 * (_ZIG_X[i + 1] * _ZIG_X[i + 1] - x * x))
        state, b = _next64(state)
        if f1 + _unit_open(b) * (f0 - f1) < 1.0:
            return state, x
        state, bits = _next64(state)


@njit(cache=True, inline="always")
def _standard_normal(state):
    """(new state, one N(0, 1) draw): the 7 low bits pick the layer, the
    53 high bits the position in it (independent bits). The rectangle
    test (98.8 % of draws) inline, the rest out of line."""
    state, bits = _next64(state)
    i = np.int64(bits & np.uint64(_ZIG_LAYERS - 1))
    u = 2.0 * _unit_open(bits) - 1.0
    if abs(u) < _ZIG_RATIO[i]:
        return state, u * _ZIG_X[i]
    return _ziggurat_rejected(state, bits)


@njit(cache=True, error_model="numpy", inline="always")
def _forward_differences(za, zb, xa, xb, ya, yb, d):
    """d[0:3] = zb (xb, yb, 1) − za (xa, ya, 1) per column (the difference
    of two back-projected points), d[3] its squared length, inf where a
    depth is invalid. Branch-free, so it vectorises."""
    for j in range(za.shape[0]):
        a = np.float64(za[j])
        b = np.float64(zb[j])
        e0 = b * xb[j] - a * xa[j]
        e1 = b * yb - a * ya
        e2 = b - a
        d[0, j] = e0
        d[1, j] = e1
        d[2, j] = e2
        ok = (a > 0.0) & (a < np.inf) & (b > 0.0) & (b < np.inf)
        d[3, j] = e0 * e0 + e1 * e1 + e2 * e2 if ok else np.inf


class KinectParams(NamedTuple):
    """The noise model's numbers, as the kernel takes them (SI units)."""

    sigma_a: float  # [m]
    sigma_b: float  # [1/m]
    sigma_z0: float  # [m]
    quantization_q: float  # [1/m]; 0 = off
    cos_min: float  # cos of the largest valid incidence angle
    min_range: float  # [m]
    max_range: float  # [m]
    enabled: bool  # False: no noise, no quantisation


@njit(cache=True, error_model="numpy")
def _kinect_frame(z, dx, dy, key, p, out):
    """The whole noise model, row by row, written into ``out`` (H, W)
    float32 (NaN invalid) from the ideal depth ``z`` (H, W) [m]; pixel
    (i, j) sees the ray (dx[j], dy[i], 1). Incidence: |cos| of the angle
    between viewing ray and surface normal, the normal from one-sided
    differences of the back-projected points (the shorter of the two on
    each axis, the backward one on a tie, so depth edges don't corrupt
    it); pixels with no normal (no valid neighbour on an axis) or beyond
    the grazing angle are invalid. Then axial noise (normal draws from the
    stream that starts at ``key``, in raster order over the pixels that
    passed), disparity quantisation and the valid range. Only row buffers
    are allocated."""
    # Scalars out of the tuple once, before the pixel loop.
    sigma_a, sigma_b, sigma_z0 = p.sigma_a, p.sigma_b, p.sigma_z0
    q, enabled = p.quantization_q, p.enabled
    min_range, max_range = p.min_range, p.max_range
    cos_min2 = p.cos_min * p.cos_min
    quantise = enabled and q > 0.0
    state = key
    h, w = z.shape
    # hz[:, j] (j = 1 .. w − 1): P(i, j) − P(i, j − 1) along row i, so
    # pixel j's backward difference is hz[:, j] and its forward one
    # hz[:, j + 1]; columns 0 and w: none. vt[i % 2]: P(i) − P(i − 1) per
    # column, vt[(i + 1) % 2]: P(i + 1) − P(i). Entry [3]: the squared
    # length, inf where there is no difference.
    hz = np.zeros((4, w + 1))
    hz[3, 0] = np.inf
    hz[3, w] = np.inf
    vt = np.zeros((2, 4, w))
    vt[:, 3, :] = np.inf
    keep = np.empty(w, dtype=np.bool_)
    row = np.empty(w)
    dd_x = dx * dx + 1.0
    for i in range(h):
        back = vt[i % 2]
        fwd = vt[(i + 1) % 2]
        y = dy[i]
        _forward_differences(
            z[i, : w - 1], z[i, 1:], dx[:-1], dx[1:], y, y, hz[:, 1:w]
        )
        if i + 1 < h:
            _forward_differences(z[i], z[i + 1], dx, dx, y, dy[i + 1], fwd)
        else:
            fwd[3, :] = np.inf
        for j in range(w):
            hf = hz[3, j + 1] < hz[3, j]
            u0 = hz[0, j + 1] if hf else hz[0, j]
            u1 = hz[1, j + 1] if hf else hz[1, j]
            u2 = hz[2, j + 1] if hf else hz[2, j]
            vf = fwd[3, j] < back[3, j]
            v0 = fwd[0, j] if vf else back[0, j]
            v1 = fwd[1, j] if vf else back[1, j]
            v2 = fwd[2, j] if vf else back[2, j]
            n0 = u1 * v2 - u2 * v1
            n1 = u2 * v0 - u0 * v2
            n2 = u0 * v1 - u1 * v0
            nn = n0 * n0 + n1 * n1 + n2 * n2
            dot = n0 * dx[j] + n1 * y + n2
            # |cos| >= cos_min, squared (no root, no division). No
            # difference on an axis (which covers an invalid pixel) or a
            # degenerate normal: invalid.
            keep[j] = (
                (min(hz[3, j], hz[3, j + 1]) < np.inf)
                & (min(fwd[3, j], back[3, j]) < np.inf)
                & (nn > 0.0)
                & (dot * dot >= cos_min2 * nn * (dd_x[j] + y * y))
            )
        # The normal draws in raster order over the kept pixels (the
        # stream is sequential); then quantisation and the valid range
        # branch-free, so that loop vectorises.
        for j in range(w):
            zn = np.float64(z[i, j])
            if enabled and keep[j]:
                state, normal01 = _standard_normal(state)
                zn += (sigma_a + sigma_b * (zn - sigma_z0) ** 2) * normal01
            row[j] = zn
        for j in range(w):
            zn = row[j]
            zq = 1.0 / (np.round(1.0 / (zn * q)) * q)
            zn = zq if quantise & (zn > 0.0) else zn
            ok = keep[j] & (zn >= min_range) & (zn <= max_range)
            out[i, j] = zn if ok else np.nan


class KinectNoise(LeafSystem):
    """Ideal depth image → the depth image a structured-light sensor reports.

    .. pydrake_system::

        name: KinectNoise
        input_ports:
        - depth_image_ideal
        output_ports:
        - depth_image
        - valid_fraction

    * ``depth_image_ideal``: ImageDepth32F [m], z depth in the camera frame
      S (Drake's renderer output: 0 too close, +inf too far).
    * ``depth_image``: ImageDepth32F [m], noisy and quantised z depth; **NaN**
      where invalid (out of [min_range, max_range], no return, grazing).
    * ``valid_fraction``: BasicVector(1), fraction of valid pixels in [0, 1].

    The noise of the frame sampled at time t is the normal stream of
    ``frame_noise_key(seed, k)``, k = ⌊t·rate_hz + 1e-6⌋: identical
    contexts give identical images.
    Wrong image size or type raises ValueError naming both sizes.
    """

    def __init__(self, config: DepthCameraConfig):
        super().__init__()
        validate_config(config)
        self._config = config
        info = config.camera_info()
        # Pixel (i, j)'s ray is (dx[j], dy[i], 1) (pixel_ray_directions).
        self._dx = (np.arange(info.width()) - info.center_x()) / info.focal_x()
        self._dy = (
            np.arange(info.height()) - info.center_y()
        ) / info.focal_y()
        self._dx.setflags(write=False)
        self._dy.setflags(write=False)
        noise = config.noise
        self._params = KinectParams(
            sigma_a=float(noise.sigma_a),
            sigma_b=float(noise.sigma_b),
            sigma_z0=float(noise.sigma_z0),
            quantization_q=float(noise.quantization_q),
            cos_min=math.cos(math.radians(noise.max_incidence_angle_deg)),
            min_range=float(config.min_range),
            max_range=float(config.max_range),
            enabled=bool(noise.enabled),
        )
        self._seed_index = self.DeclareNumericParameter(
            BasicVector([float(config.noise.seed)])
        )
        self._ideal_port = self.DeclareAbstractInputPort(
            "depth_image_ideal",
            AbstractValue.Make(ImageDepth32F(config.width, config.height)),
        )
        self._depth_port = self.DeclareAbstractOutputPort(
            "depth_image",
            lambda: AbstractValue.Make(
                ImageDepth32F(config.width, config.height)
            ),
            self.CalcDepthImage,
            prerequisites_of_calc={self.all_sources_ticket()},
        )
        self.DeclareVectorOutputPort(
            "valid_fraction",
            1,
            self.CalcValidFraction,
            prerequisites_of_calc={self.all_sources_ticket()},
        )

    def SetSeed(self, context, seed):
        """Sets the noise seed (an integer) in this system's context."""
        context.get_mutable_numeric_parameter(self._seed_index).SetAtIndex(
            0, float(int(seed))
        )

    def _key(self, time, seed):
        k = int(math.floor(time * self._config.rate_hz + 1e-6))
        return frame_noise_key(seed, k)

    def noisy_depth(self, z_ideal, time, seed):
        """(H, W) float32 depth [m] with NaN invalid, from an (H, W) ideal
        depth image [m]. The pure function behind the output port."""
        z = np.asarray(z_ideal)
        if z.dtype != np.float64:
            z = z.astype(np.float32, copy=False)
        out = np.empty(z.shape, dtype=np.float32)
        _kinect_frame(
            z,
            self._dx,
            self._dy,
            self._key(time, seed),
            self._params,
            out,
        )
        return out

    def CalcDepthImage(self, context, output):
        image = self._ideal_port.Eval(context)
        check_depth_image(
            image,
            self._config.width,
            self._config.height,
            f"KinectNoise({self._config.name!r}).depth_image_ideal",
        )
        seed = context.get_numeric_parameter(self._seed_index).GetAtIndex(0)
        # Straight from the held image into the output's buffer.
        _kinect_frame(
            image.data[:, :, 0],
            self._dx,
            self._dy,
            self._key(context.get_time(), seed),
            self._params,
            output.get_mutable_value().mutable_data[:, :, 0],
        )

    def CalcValidFraction(self, context, output):
        z = self._depth_port.Eval(context).data
        output.SetAtIndex(0, float(np.count_nonzero(np.isfinite(z))) / z.size)


class CaptureClock(LeafSystem):
    """The time [s] of the latest capture instant k · period (port
    ``capture_time``, discrete state): -inf before the first one, so that
    the blank image a discrete camera holds before its first sample reads
    as "no frame yet" downstream."""

    def __init__(self, period):
        super().__init__()
        state = self.DeclareDiscreteState([-np.inf])
        self.DeclarePeriodicDiscreteUpdateEvent(
            period,
            0.0,
            lambda context, discrete_state: discrete_state.set_value(
                state, [context.get_time()]
            ),
        )
        self.DeclareStateOutputPort("capture_time", state)


def resolve_frame(plant, scoped_name):
    """A plant Frame from ``"world"`` or a scoped name ``"instance::frame"``
    (a body frame or any other frame). Raises ConfigError naming it."""
    if scoped_name == "world":
        return plant.world_frame()
    if "::" not in scoped_name:
        raise ConfigError(
            f"frame {scoped_name!r}: expected 'world' or "
            f"'model_instance::frame_name'"
        )
    instance_name, frame_name = scoped_name.rsplit("::", 1)
    if not plant.HasModelInstanceNamed(instance_name):
        raise ConfigError(
            f"frame {scoped_name!r}: no model instance "
            f"{instance_name!r} in the plant"
        )
    instance = plant.GetModelInstanceByName(instance_name)
    if not plant.HasFrameNamed(frame_name, instance):
        raise ConfigError(
            f"frame {scoped_name!r}: no frame {frame_name!r} "
            f"in model instance {instance_name!r}"
        )
    return plant.GetFrameByName(frame_name, instance)


class DepthCamera(Diagram):
    """A Kinect-like depth camera: Drake's RgbdSensor held at ``rate_hz``
    (only the 32-bit depth, and the labels with ``render_label_image``),
    :class:`KinectNoise` and Drake's DepthImageToPointCloud, fixed to the
    plant frame ``config.parent_frame`` at ``config.X_PS``.

    .. pydrake_system::

        name: DepthCamera
        input_ports:
        - query_object
        output_ports:
        - depth_image
        - ideal_depth_image
        - label_image (with render_label_image)
        - point_cloud_S
        - X_WS
        - capture_time
        - valid_fraction

    * ``query_object``: the SceneGraph query port of the scene.
    * ``depth_image``: ImageDepth32F [m], the noisy z depth in S, NaN where
      invalid (KinectNoise); held for a frame.
    * ``ideal_depth_image``: ImageDepth32F [m], the render (0 too close,
      +inf too far).
    * ``label_image``: ImageLabel16I, the body index each pixel sees
      (ground truth; only rendered with ``render_label_image``).
    * ``point_cloud_S``: PointCloud [m] in S of ``depth_image`` (NaN where
      invalid).
    * ``X_WS``: RigidTransform, the camera frame S in the world now.
    * ``capture_time``: BasicVector(1) [s], when the held image was
      captured (-inf before the first capture).
    * ``valid_fraction``: BasicVector(1), share of valid pixels.

    Attributes: ``config``, ``parent_frame`` (the plant Frame P), ``X_PS``.
    """

    def __init__(self, plant, config: DepthCameraConfig, render_label_image):
        super().__init__()
        validate_config(config)
        self.config = config
        frame = resolve_frame(plant, config.parent_frame)
        self.parent_frame = frame
        self.X_PS = config.X_PS.GetDeterministicValue()
        X_BS = frame.GetFixedPoseInBodyFrame() @ self.X_PS
        body_frame_id = plant.GetBodyFrameIdOrThrow(frame.body().index())
        rgbd = RgbdSensor(body_frame_id, X_BS, config.depth_render_camera())
        rgbd.set_name(f"rgbd_{config.name}")
        period = 1.0 / config.rate_hz
        builder = DiagramBuilder()
        # RgbdSensorDiscrete holds colour, 16-bit and 32-bit depth (and
        # labels) every frame, rendering all of them; the continuous
        # RgbdSensor renders an image only when its port is evaluated, so
        # holding just the images that are read renders only those. The
        # holds are RgbdSensorDiscrete's (period, zero offset, model value
        # of the image's size): the images are the same, sample for sample.
        sensor = builder.AddNamedSystem(f"rgbd_sensor_{config.name}", rgbd)
        depth_hold = builder.AddNamedSystem(
            f"depth_hold_{config.name}",
            ZeroOrderHold(
                period,
                AbstractValue.Make(ImageDepth32F(config.width, config.height)),
            ),
        )
        builder.Connect(
            sensor.depth_image_32F_output_port(), depth_hold.get_input_port()
        )
        builder.ExportInput(sensor.query_object_input_port(), "query_object")
        noise = builder.AddNamedSystem(
            f"kinect_noise_{config.name}", KinectNoise(config)
        )
        builder.Connect(
            depth_hold.get_output_port(),
            noise.GetInputPort("depth_image_ideal"),
        )
        to_cloud = builder.AddNamedSystem(
            f"depth_to_cloud_{config.name}",
            DepthImageToPointCloud(
                config.camera_info(),
                PixelType.kDepth32F,
                1.0,
                BaseField.kXYZs,
            ),
        )
        builder.Connect(
            noise.GetOutputPort("depth_image"),
            to_cloud.depth_image_input_port(),
        )
        # X_WS: the camera frame (RgbdSensor's body_pose_in_world is its
        # parent body's pose, not the camera's).
        pose = builder.AddNamedSystem(
            f"X_WS_{config.name}", FramePoseInWorld(plant, frame, self.X_PS)
        )
        builder.ConnectInput("query_object", pose.get_input_port())
        # Capture time of the held image, sampled with the sensor's own
        # period (Drake 1.58's RgbdSensorDiscrete.image_time port carries a
        # RigidTransform from Python, so it cannot be used).
        hold = builder.AddNamedSystem(
            f"capture_time_{config.name}", CaptureClock(period)
        )
        for port, name in (
            (noise.GetOutputPort("depth_image"), "depth_image"),
            (depth_hold.get_output_port(), "ideal_depth_image"),
            (to_cloud.point_cloud_output_port(), "point_cloud_S"),
            (pose.get_output_port(), "X_WS"),
            (hold.GetOutputPort("capture_time"), "capture_time"),
            (noise.GetOutputPort("valid_fraction"), "valid_fraction"),
        ):
            builder.ExportOutput(port, name)
        if render_label_image:
            label_hold = builder.AddNamedSystem(
                f"label_hold_{config.name}",
                ZeroOrderHold(
                    period,
                    AbstractValue.Make(
                        ImageLabel16I(config.width, config.height)
                    ),
                ),
            )
            builder.Connect(
                sensor.label_image_output_port(), label_hold.get_input_port()
            )
            builder.ExportOutput(label_hold.get_output_port(), "label_image")
        builder.BuildInto(self)
        self.set_name(f"depth_camera_{config.name}")

    def camera_info(self):
        return self.config.camera_info()


def AddDepthCamera(
    builder,
    plant,
    scene_graph,
    config: DepthCameraConfig,
    render_label_image=True,
):
    """Adds a :class:`DepthCamera` to ``builder`` (and the process's render
    engine, VTK or GL (``render_engine.ensure_renderer``), named
    ``config.renderer_name`` to ``scene_graph`` if it has none) and connects
    it to the SceneGraph's query port. Returns the DepthCamera."""
    validate_config(config)
    ensure_renderer(scene_graph, config.renderer_name)
    camera = builder.AddSystem(DepthCamera(plant, config, render_label_image))
    builder.Connect(
        scene_graph.get_query_output_port(),
        camera.GetInputPort("query_object"),
    )
    return camera
