"""A planar 2D laser scanner built on Drake rendering.

Seed §3.3: "Two laser scanners observe the area on a horizontal plane around
the platform near the ground floor." The scanner measures, per beam, the
Euclidean distance from its origin to the first surface along the beam (not a
planar depth). Beams lie in the x-y plane of the sensor frame S, at angles
θ_k = −fov/2 + k·resolution from +x_S about +z_S, k = 0 … N−1.

How: the fan is split into sectors of at most ``max_sector_deg``; each sector
is rendered as a one-row depth image by a pinhole camera whose optical axis is
the sector's centre direction and whose centre row lies in the scan plane.
Columns are ``oversampling`` times finer than the beams. A beam at angle α from
the sector axis hits the image at u* = cx + fx·tan(α); its depth is
interpolated between the two neighbouring columns in *inverse* depth (exact for
planar surfaces, whose 1/z is affine in u) when both lie on one surface
(a small depth step, or 1/z locally affine: a plane at a grazing angle),
else the nearer column (a depth edge); range = z / cos α.

Invalid beams (no return, out of [min_range, max_range]) are NaN. Gaussian
range noise σ (``noise_sigma``), reproducible: ``default_rng([seed, k])`` for
scan k = ⌊t·rate⌋.

:class:`ScanToClassifiedRays` hands a scan to the octree fuser without a
self-filter (every valid beam an obstacle), for a scanner whose plane cannot
see the robot.
"""

import dataclasses
import math

import numpy as np
from numba import njit
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    QueryObject,
    RenderCameraCore,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraInfo

from closerange.systems.common.config import (
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ClassifiedRays,
)
from closerange.systems.perception.depth_camera import (
    DEFAULT_RENDERER_NAME,
    ensure_renderer,
    render_info_for,
    resolve_frame,
)


@dataclasses.dataclass
class LaserScannerConfig:
    """A planar scanner (defaults: a safety laser like the SICK S300)."""

    name: str = "laser"
    fov_deg: float = 270.0  # opening angle [°]
    resolution_deg: float = 0.5  # angle between beams [°]
    min_range: float = 0.05  # [m]
    max_range: float = 30.0  # [m]
    rate_hz: float = 12.5  # scans per second [Hz]
    # "world" or a scoped plant frame, e.g. "omnirob_lwr::laser_front_mount"
    parent_frame: str = "world"
    X_PS: Transform = dataclasses.field(default_factory=Transform)
    noise_enabled: bool = True
    noise_sigma: float = 0.01  # range noise std [m]
    seed: int = 0
    oversampling: int = 4  # rendered columns per beam
    max_sector_deg: float = 100.0  # widest sub-camera [°], < 180
    depth_jump: float = 0.02  # [m] no interpolation across a jump
    renderer_name: str = DEFAULT_RENDERER_NAME

    def validate(self):
        require(
            isinstance(self.name, str) and self.name,
            self,
            "name",
            "must be a non-empty string",
        )
        require(
            isinstance(self.fov_deg, (int, float)) and 0 < self.fov_deg <= 360,
            self,
            "fov_deg",
            "must be in (0, 360] degrees",
        )
        require_positive(
            self,
            "resolution_deg",
            "min_range",
            "max_range",
            "rate_hz",
            "depth_jump",
        )
        require(
            self.resolution_deg <= self.fov_deg,
            self,
            "resolution_deg",
            f"must not exceed fov_deg = {self.fov_deg}",
        )
        require(
            self.max_range > self.min_range,
            self,
            "max_range",
            f"must exceed min_range = {self.min_range}",
        )
        require_non_negative(self, "noise_sigma")
        require(
            isinstance(self.oversampling, int) and self.oversampling >= 1,
            self,
            "oversampling",
            "must be an integer >= 1",
        )
        require(
            isinstance(self.max_sector_deg, (int, float))
            and 10 <= self.max_sector_deg <= 150,
            self,
            "max_sector_deg",
            "must be in [10, 150] degrees",
        )
        require(
            isinstance(self.seed, int) and 0 <= self.seed < 2**31,
            self,
            "seed",
            "must be an integer in [0, 2^31)",
        )

    def num_beams(self):
        return int(math.floor(self.fov_deg / self.resolution_deg + 1e-9)) + 1

    def beam_angles(self):
        """(N,) beam angles θ_k [rad] about +z_S from +x_S."""
        return np.radians(
            -self.fov_deg / 2
            + self.resolution_deg * np.arange(self.num_beams())
        )

    def beam_directions_S(self):
        """(N, 3) unit beam directions in S."""
        a = self.beam_angles()
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)


@njit(cache=True)
def _valid_depth(z):
    return z > 0.0 and z < np.inf


@njit(cache=True)
def _sample_beams(z_row, u_star, depth_jump):
    """Samples a one-row depth image at fractional columns u*. Interpolates
    inverse depth w = 1/z between the two neighbouring columns when they lie
    on one surface: their depths differ by at most ``depth_jump``, or w is
    locally affine (the second differences with the outer neighbours are
    below a quarter of the step: a plane seen at a grazing angle, whose
    depth changes fast from column to column). Otherwise (a depth edge, an
    invalid neighbour) the nearer column. Returns z (inf where no return)."""
    n = u_star.size
    w = z_row.size
    out = np.empty(n)
    for k in range(n):
        u = u_star[k]
        u0 = int(math.floor(u))
        if u0 < 1:
            u0 = 1
        if u0 > w - 3:
            u0 = w - 3
        t = u - u0
        z0 = z_row[u0]
        z1 = z_row[u0 + 1]
        same = False
        if _valid_depth(z0) and _valid_depth(z1):
            if abs(z0 - z1) <= depth_jump:
                same = True
            else:
                zm = z_row[u0 - 1]
                zp = z_row[u0 + 2]
                if _valid_depth(zm) and _valid_depth(zp):
                    step = 1.0 / z1 - 1.0 / z0
                    lim = 0.25 * abs(step) + 1e-7
                    same = (
                        abs((1.0 / z0 - 1.0 / zm) - step) <= lim
                        and abs((1.0 / zp - 1.0 / z1) - step) <= lim
                    )
        if same:
            out[k] = 1.0 / ((1.0 - t) / z0 + t / z1)
        else:
            out[k] = z0 if t < 0.5 else z1
    return out


class PlanarScanRenderer:
    """Renders true per-beam ranges of a :class:`LaserScannerConfig` fan from
    any QueryObject whose SceneGraph has the renderer ``renderer_name``."""

    def __init__(
        self,
        config: LaserScannerConfig,
        renderer_name=None,
        clipping_near=None,
    ):
        validate_config(config)
        self.config = config
        renderer_name = renderer_name or config.renderer_name
        angles = config.beam_angles()
        res = math.radians(config.resolution_deg)
        n_sectors = max(1, math.ceil(config.fov_deg / config.max_sector_deg))
        edges = np.linspace(angles[0], angles[-1], n_sectors + 1)
        near = clipping_near or min(0.01, 0.5 * config.min_range)
        far = 1.05 * config.max_range
        # Angular column spacing is finest at the axis: 1/fx ≤ res/oversample.
        fx = config.oversampling / res
        self._sectors = []
        for m in range(n_sectors):
            lo, hi = edges[m], edges[m + 1]
            if m == n_sectors - 1:
                mask = angles >= lo - 1e-12
            else:
                mask = (angles >= lo - 1e-12) & (angles < hi - 1e-12)
            beam_index = np.nonzero(mask)[0]
            phi = 0.5 * (lo + hi)
            half = 0.5 * (hi - lo) + 2 * res  # margin for interpolation
            width = int(2 * math.ceil(fx * math.tan(half))) + 3
            cx = (width - 1) / 2.0
            info = CameraInfo(width, 3, fx, fx, cx, 1.0)
            core = RenderCameraCore(
                renderer_name,
                render_info_for(info),
                ClippingRange(near, far),
                RigidTransform(),
            )
            camera = DepthRenderCamera(
                core, DepthRange(near * 1.0001, far * 0.9999)
            )
            # Camera C_m in S: z along the sector axis, y down (−z_S).
            z_C = np.array([math.cos(phi), math.sin(phi), 0.0])
            y_C = np.array([0.0, 0.0, -1.0])
            x_C = np.cross(y_C, z_C)
            X_SC = RigidTransform(
                RotationMatrix(np.stack([x_C, y_C, z_C], axis=1)), np.zeros(3)
            )
            alpha = angles[beam_index] - phi
            # A beam at θ has x_C = sin(φ − θ) = −sin α, z_C = cos α.
            u_star = cx - fx * np.tan(alpha)
            self._sectors.append(
                dict(
                    camera=camera,
                    X_SC=X_SC,
                    beam_index=beam_index,
                    u_star=u_star,
                    cos_alpha=np.cos(alpha),
                )
            )
        self.num_beams = len(angles)

    def render_ranges(self, query_object, parent_frame_id, X_PS):
        """(N,) true ranges [m] along each beam, +inf where no return (any
        range; the valid range is applied by the caller)."""
        ranges = np.full(self.num_beams, np.inf)
        for s in self._sectors:
            image = query_object.RenderDepthImage(
                s["camera"], parent_frame_id, X_PS @ s["X_SC"]
            )
            z = _sample_beams(
                image.data[1, :, 0].astype(np.float64),
                s["u_star"],
                self.config.depth_jump,
            )
            ranges[s["beam_index"]] = z / s["cos_alpha"]
        return ranges

    def render_labels(self, query_object, parent_frame_id, X_PS):
        """(N,) int render label of the surface each beam meets (the nearest
        rendered column; RenderLabel.kDontCare etc. where no return), for a
        ground-truth classification of the beams."""
        labels = np.empty(self.num_beams, np.int64)
        for s in self._sectors:
            image = query_object.RenderLabelImage(
                ColorRenderCamera(s["camera"].core(), False),
                parent_frame_id,
                X_PS @ s["X_SC"],
            )
            row = image.data[1, :, 0]
            u = np.clip(np.rint(s["u_star"]).astype(np.int64), 0, len(row) - 1)
            labels[s["beam_index"]] = row[u]
        return labels


def apply_valid_range(ranges, config):
    """NaN outside [min_range, max_range] or where there is no return."""
    out = np.array(ranges, dtype=float)
    out[~((out >= config.min_range) & (out <= config.max_range))] = np.nan
    return out


class LaserScanner(LeafSystem):
    """A planar laser scanner posed on a frame of the scene.

    .. pydrake_system::

        name: LaserScanner
        input_ports:
        - query_object
        output_ports:
        - ranges
        - scan_time
        - point_cloud_S
        - X_WS

    * ``query_object``: the SceneGraph query port of the scene.
    * ``scan_time``: BasicVector(1) [s], when the held scan was taken.
    * ``ranges``: BasicVector(N) [m], per beam (angles
      ``config.beam_angles()``), Euclidean distance from the origin of S;
      NaN where invalid (no return, out of range). Sampled at ``rate_hz``
      (discrete state, first scan at initialisation).
    * ``point_cloud_S``: PointCloud of N points [m] in S (NaN where invalid).
    * ``X_WS``: RigidTransform, the sensor frame's pose in the world now.
    """

    def __init__(self, plant, config: LaserScannerConfig):
        super().__init__()
        validate_config(config)
        self.config = config
        frame = resolve_frame(plant, config.parent_frame)
        self._parent_frame_id = plant.GetBodyFrameIdOrThrow(
            frame.body().index()
        )
        self._X_PS = (
            frame.GetFixedPoseInBodyFrame()
            @ config.X_PS.GetDeterministicValue()
        )
        self.renderer = PlanarScanRenderer(config)
        self._directions = config.beam_directions_S()
        n = self.renderer.num_beams
        self._query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._state = self.DeclareDiscreteState(np.full(n, np.nan))
        # Time [s] the held scan was taken (-inf before the first one).
        self._scan_time = self.DeclareDiscreteState([-np.inf])
        self.DeclarePeriodicDiscreteUpdateEvent(
            1.0 / config.rate_hz, 0.0, self.UpdateScan
        )
        self.DeclareInitializationDiscreteUpdateEvent(self.UpdateScan)
        self.DeclareStateOutputPort("ranges", self._state)
        self.DeclareStateOutputPort("scan_time", self._scan_time)
        self.DeclareAbstractOutputPort(
            "point_cloud_S",
            lambda: AbstractValue.Make(PointCloud(n, Fields(BaseField.kXYZs))),
            self.CalcPointCloud,
            prerequisites_of_calc={self.xd_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "X_WS",
            lambda: AbstractValue.Make(RigidTransform()),
            self.CalcSensorPose,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def measure(self, query_object, time):
        """One scan: noisy ranges [m], NaN invalid (pure function)."""
        cfg = self.config
        ranges = self.renderer.render_ranges(
            query_object, self._parent_frame_id, self._X_PS
        )
        if cfg.noise_enabled and cfg.noise_sigma > 0:
            k = int(math.floor(time * cfg.rate_hz + 1e-6))
            rng = np.random.default_rng([cfg.seed, k])
            ranges = ranges + cfg.noise_sigma * rng.standard_normal(
                len(ranges)
            )
        return apply_valid_range(ranges, cfg)

    def UpdateScan(self, context, discrete_state):
        query = self._query_port.Eval(context)
        discrete_state.set_value(
            self._state, self.measure(query, context.get_time())
        )
        discrete_state.set_value(self._scan_time, [context.get_time()])

    def CalcPointCloud(self, context, output):
        r = context.get_discrete_state(self._state).get_value()
        cloud = output.get_mutable_value()
        cloud.mutable_xyzs()[:] = (self._directions * r[:, None]).T

    def CalcSensorPose(self, context, output):
        query = self._query_port.Eval(context)
        X_WP = query.GetPoseInWorld(self._parent_frame_id)
        output.set_value(X_WP @ self._X_PS)


def AddLaserScanner(builder, plant, scene_graph, config: LaserScannerConfig):
    """Adds a :class:`LaserScanner` reading ``scene_graph`` (a VTK renderer
    is added if missing)."""
    ensure_renderer(scene_graph, config.renderer_name)
    scanner = builder.AddSystem(LaserScanner(plant, config))
    scanner.set_name(f"laser_{config.name}")
    builder.Connect(
        scene_graph.get_query_output_port(),
        scanner.GetInputPort("query_object"),
    )
    return scanner


class ScanToClassifiedRays(LeafSystem):
    """A planar scan as ClassifiedRays: valid beams OBSTACLE, the others
    INVALID (for a scanner whose plane cannot see the robot; use a
    ScanSelfFilter otherwise).

    .. pydrake_system::

        name: ScanToClassifiedRays
        input_ports:
        - ranges
        - scan_time (optional)
        output_ports:
        - classified_rays

    * ``ranges``: BasicVector(N) [m] per beam of ``config`` (NaN invalid),
      e.g. a LaserScanner's ``ranges``.
    * ``scan_time``: BasicVector(1) [s], when the scan was taken (a
      LaserScanner's ``scan_time``); unconnected: the start of the held
      scan's period, floor(t · rate) / rate.
    * ``classified_rays``: ClassifiedRays in the scanner frame S, stamped
      with the scan time, the scan's index round(time · rate_hz) as its
      sequence and the period 1 / rate_hz (so a scanner that stops updating
      becomes stale in the fuser).
    """

    def __init__(self, config: LaserScannerConfig):
        super().__init__()
        validate_config(config)
        self._config = config
        self._directions = config.beam_directions_S()
        self._directions.setflags(write=False)
        n = len(self._directions)
        self._ranges = self.DeclareVectorInputPort("ranges", n)
        self._scan_time = self.DeclareVectorInputPort("scan_time", 1)
        self.DeclareAbstractOutputPort(
            "classified_rays",
            lambda: AbstractValue.Make(self._rays(np.full(n, np.nan), 0.0)),
            self.CalcClassifiedRays,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.time_ticket(),
            },
        )

    def _rays(self, ranges, time):
        cfg = self._config
        valid = (
            np.isfinite(ranges)
            & (ranges >= cfg.min_range)
            & (ranges <= cfg.max_range)
        )
        return ClassifiedRays(
            self._directions,
            np.where(valid, ranges, np.nan),
            np.where(valid, OBSTACLE, INVALID).astype(np.uint8),
            cfg.min_range,
            cfg.max_range,
            time,
            cfg.name,
            (1, len(ranges)),
            # The index of the scan instant (the scanner is periodic).
            sequence=(
                int(round(time * cfg.rate_hz)) if np.isfinite(time) else -1
            ),
            period=1.0 / cfg.rate_hz,
        )

    def CalcClassifiedRays(self, context, output):
        if self._scan_time.HasValue(context):
            time = float(self._scan_time.Eval(context)[0])
        else:
            rate = self._config.rate_hz
            time = math.floor(context.get_time() * rate + 1e-6) / rate
        output.set_value(
            self._rays(np.array(self._ranges.Eval(context), float), time)
        )
