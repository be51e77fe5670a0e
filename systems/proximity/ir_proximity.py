"""Distributed infrared proximity sensors on robot links (seed §5, §5.3).

Each sensor k is fixed on a body B_k at ``p_BS`` with optical axis ``axis_B``
(unit, in B). It reports the distance d_k to the nearest obstacle point within
its beam and the unit direction v_dk from the sensor point to that obstacle
point (seed (5.1): d_k = |p_ok - p_sk|, v_dk = (p_ok - p_sk)/d_k), plus the
analog output the real part gives (Sharp GP2Y0A21YK, 10-80 cm, on the base;
GP2D120XJ00F, 4-30 cm, on the arm) read through a 10-bit ADC, and the
normalised output the seed plots (Figures 16, 18, 19).

Beam model
----------
The beam is a cone of half-angle ``cone_half_angle_deg`` about the optical
axis, truncated at the sensor type's maximum range. It is sampled by a fixed
fan of rays: the axis itself plus ``ray_rings`` rings at polar angles
``beta * j / ray_rings`` (j = 1..ray_rings, beta the half-angle) with
``rays_per_ring * j`` rays equally spaced in azimuth on ring j. Every ray is
intersected analytically with every proximity primitive of the scene (Box,
Sphere, Cylinder, Capsule, Ellipsoid, HalfSpace) except those on the sensor's
own body; d_k is the smallest hit distance along any ray, v_dk that ray's
direction. A ray whose origin lies inside a primitive hits at distance 0
(contact). The fan under-approximates the cone: an obstacle inside the cone
but between rays can be missed, and for a plane tilted by more than beta the
reported distance along the nearest outer ray exceeds the exact cone minimum
by at most the factor cos(beta - alpha_max) / cos(beta) where alpha_max is
half the azimuth spacing of the outer ring (tested in tests/test_ir_proximity).
Frames of the world and of bodies welded to it are posed once at
construction; every other frame every update. When the optional
``positions`` input is connected, the frames of the plant's moving bodies
are posed from q by one numba kernel (systems/common/kinematics.py; equal
to Drake's poses to ~1e-15, tested). Drake's QueryObject is the generic
fallback, used for geometry of other SceneGraph sources, for chains with
joints the kernel does not model, and for everything while ``positions``
is unconnected.

Faults
------
A non-finite q on ``positions``, or a non-finite pose in the SceneGraph
(which Drake reports as a RuntimeError when the query is read), is flagged
on the ``fault`` output and the sample reads as an obstacle at every
sensor (distance = min_range, detected = 1): NaN poses would otherwise
make every ray miss, i.e. read as free space. For a NaN q the query is not
read at all (a SceneGraph posed from the same q through
MultibodyPositionToGeometryPose aborts the process in Drake's
SetPositions, which no system downstream can catch).

Analog output
-------------
The Sharp curves are modelled as V(d) = a / (d + b) + c (d in m, V in volts),
fitted to the datasheets' typical points (GP2Y0A21YK: 2.3 V at 10 cm, 0.4 V at
80 cm; GP2D120: 3.0 V at 4 cm, 0.4 V at 30 cm). The real curves fall again
below the minimum range (a too-close object looks far); we fail towards
caution instead: d below the minimum range gives the output at the minimum
range (the maximum), and "nothing within range" gives the output at the
maximum range. The voltage is read by a 10-bit ADC (0..1023 over 0..5 V)
with additive Gaussian noise of ``adc_noise_std_counts`` counts (seeded,
deterministic per sample index), and the reported distance d_k is the
inverse curve applied to the noisy ADC reading (what the real controller
had), clamped to [min_range, max_range]. The noiseless geometric distance
within the beam is on ``beam_distance`` for ground truth. The normalised
output is ADC / ADC(min_range), in [0, 1]: 1 means at or closer than the
minimum range ("contact" in Figure 16), about 0.17 at the maximum range.
"""

import dataclasses
import math
from dataclasses import field

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.geometry import HalfSpace, QueryObject, Role
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    choice,
    load_config,
    require,
    require_positive,
    validate_config,
)
from closerange.systems.common.kinematics import TreeKinematics
from closerange.systems.common.pose_faults import is_non_finite_pose_error
from closerange.systems.common.primitive_raycast import (
    KIND_BOX,
    KIND_CAPSULE,
    KIND_CYLINDER,
    KIND_ELLIPSOID,
    KIND_SPHERE,
    ray_interval,
)
from closerange.systems.common.primitive_raycast import (
    primitive_parameters as convex_primitive_parameters,
)

# Sensor types: range [m] and the curve V = a/(d + b) + c with d in m.
#   GP2Y0A21YK: a/(0.10+b) = 2.3, a/(0.80+b) = 0.4 -> b = 0.0474, a = 0.339.
#   GP2D120:    a/(0.04+b) = 3.0, a/(0.30+b) = 0.4 -> b = 0, a = 0.12.
SENSOR_TYPES = {
    "GP2Y0A21YK": dict(
        min_range=0.10,
        max_range=0.80,
        a=0.4 * (0.80 + 0.0473684),
        b=0.0473684,
        c=0.0,
    ),
    "GP2D120XJ00F": dict(min_range=0.04, max_range=0.30, a=0.12, b=0.0, c=0.0),
}
ADC_BITS = 10
ADC_REFERENCE_VOLTAGE = 5.0
ADC_MAX_COUNTS = 2**ADC_BITS - 1

# Primitive kinds for the numba kernel: primitive_raycast's convex kinds
# plus Drake's HalfSpace (z <= 0 in its frame), which an IR beam can meet
# (a floor or a wall).
KIND_HALFSPACE = 5


@dataclasses.dataclass
class IrSensorSpec:
    """One IR sensor fixed on a body.

    Attributes:
      name: label used in logs and plots (e.g. "ir_1").
      model_instance: model instance holding ``body`` (by name).
      body: the body B the sensor is fixed on (by name).
      p_BS: sensor point S in B [m] (the seed's (5.13) are in cm: convert).
      axis_B: optical axis in B (unit; normalised if within 1e-3 of unit).
      type: a key of SENSOR_TYPES ("GP2Y0A21YK" or "GP2D120XJ00F").
    """

    name: str = ""
    model_instance: str = ""
    body: str = ""
    p_BS: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    axis_B: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    type: str = choice(*SENSOR_TYPES)

    def validate(self):
        require(bool(self.body), self, "body", "must name a body")
        require(
            len(self.p_BS) == 3 and all(map(math.isfinite, self.p_BS)),
            self,
            "p_BS",
            "must be 3 finite numbers [m]",
        )
        require(
            len(self.axis_B) == 3 and all(map(math.isfinite, self.axis_B)),
            self,
            "axis_B",
            "must be 3 finite numbers",
        )
        require(
            abs(np.linalg.norm(self.axis_B) - 1.0) < 1e-3,
            self,
            "axis_B",
            "must be a unit vector (norm within 1e-3 of 1)",
        )


@dataclasses.dataclass
class SensorRange:
    """Measuring range of a sensor type [m]."""

    min_range: float = 0.0
    max_range: float = 0.0


@dataclasses.dataclass
class IrSensorArray:
    """A list of sensors, the schema of e.g. models/youbot/ir_sensors.yaml.
    ``sensor_types`` (optional) restates the ranges; they must agree with
    SENSOR_TYPES (1 mm), so a model file and this module cannot drift."""

    sensors: list[IrSensorSpec] = field(default_factory=list)
    sensor_types: dict[str, SensorRange] = field(default_factory=dict)

    def validate(self):
        for name, spec in self.sensor_types.items():
            require(
                name in SENSOR_TYPES,
                self,
                "sensor_types",
                f"unknown type {name!r}; known: {sorted(SENSOR_TYPES)}",
            )
            ours = SENSOR_TYPES[name]
            require(
                abs(spec.min_range - ours["min_range"]) < 1e-3
                and abs(spec.max_range - ours["max_range"]) < 1e-3,
                self,
                "sensor_types",
                f"{name}: range [{spec.min_range}, {spec.max_range}] m "
                f"disagrees with [{ours['min_range']}, "
                f"{ours['max_range']}] m",
            )


@dataclasses.dataclass
class IrProximityConfig:
    """Configuration of :class:`IrProximitySensors`.

    Attributes:
      sensors: the sensors (see IrSensorSpec).
      cone_half_angle_deg: beam half-angle [deg] (converted to rad inside).
      ray_rings: rings of rays in the fan (0 = only the axis).
      rays_per_ring: rays on the first ring; ring j has j times as many.
      publish_period: sample period [s] (seed: about 300 Hz).
      adc_noise_std_counts: ADC noise standard deviation [counts]; 0 = none.
      random_seed: seed of the noise sequence.
      noise_table_length: samples before the noise sequence repeats.
      ignore_model_instances: model instances (names) whose geometry is not an
        obstacle for any sensor (e.g. the floor the base drives on).
    """

    sensors: list[IrSensorSpec] = field(default_factory=list)
    cone_half_angle_deg: float = 5.0
    ray_rings: int = 2
    rays_per_ring: int = 8
    publish_period: float = 1.0 / 300.0
    adc_noise_std_counts: float = 1.0
    random_seed: int = 0
    noise_table_length: int = 4096
    ignore_model_instances: list[str] = field(default_factory=list)

    def validate(self):
        require(
            0.0 < self.cone_half_angle_deg < 60.0,
            self,
            "cone_half_angle_deg",
            "must be in (0, 60) degrees",
        )
        require(
            isinstance(self.ray_rings, int) and 0 <= self.ray_rings <= 10,
            self,
            "ray_rings",
            "must be an integer in [0, 10]",
        )
        require(
            isinstance(self.rays_per_ring, int)
            and 3 <= self.rays_per_ring <= 64,
            self,
            "rays_per_ring",
            "must be an integer in [3, 64]",
        )
        require_positive(self, "publish_period")
        require(
            math.isfinite(self.adc_noise_std_counts)
            and self.adc_noise_std_counts >= 0,
            self,
            "adc_noise_std_counts",
            "must be a finite number >= 0",
        )
        require(
            isinstance(self.noise_table_length, int)
            and self.noise_table_length >= 1,
            self,
            "noise_table_length",
            "must be an integer >= 1",
        )


def load_sensor_array(filename):
    """Loads a sensor list YAML (schema IrSensorArray) and validates it."""
    return load_config(IrSensorArray, filename=filename).sensors


# ---------------------------------------------------------------------------
# Sharp analog curve.


def sensor_voltage(type, distance):
    """Output voltage [V] at ``distance`` [m] (array ok), clamped to the
    type's range (fail-safe: too close reads as the minimum range)."""
    p = SENSOR_TYPES[type]
    d = np.clip(distance, p["min_range"], p["max_range"])
    return p["a"] / (d + p["b"]) + p["c"]


def sensor_distance_from_voltage(type, voltage):
    """Inverse of :func:`sensor_voltage`, clamped to the type's range."""
    p = SENSOR_TYPES[type]
    v = np.maximum(np.asarray(voltage, dtype=float) - p["c"], 1e-9)
    return np.clip(p["a"] / v - p["b"], p["min_range"], p["max_range"])


def beam_ray_directions_S(cone_half_angle, ray_rings, rays_per_ring):
    """Unit ray directions of the beam fan in the sensor frame S whose +z is
    the optical axis: (M, 3), the axis first."""
    dirs = [np.array([0.0, 0.0, 1.0])]
    for j in range(1, ray_rings + 1):
        polar = cone_half_angle * j / ray_rings
        count = rays_per_ring * j
        az = 2 * np.pi * np.arange(count) / count
        dirs.append(
            np.column_stack(
                [
                    np.sin(polar) * np.cos(az),
                    np.sin(polar) * np.sin(az),
                    np.full(count, np.cos(polar)),
                ]
            )
        )
    return np.vstack([np.atleast_2d(d) for d in dirs])


def rotation_axis_to_z(axis):
    """A rotation R_BS whose third column is ``axis`` (unit)."""
    z = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    helper = (
        np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    )
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


@njit(cache=True)
def _first_hit(kind, params, o, u, t_max):
    """Smallest t >= 0 at which o + t u (in the primitive's frame G) is in
    the primitive (0 if o is inside), or inf when the ray misses it within
    [0, t_max]. Convex kinds: primitive_raycast.ray_interval."""
    if kind == KIND_HALFSPACE:
        if o[2] <= 0.0:
            return 0.0
        if u[2] >= 0.0:
            return np.inf
        t = -o[2] / u[2]
        return t if t <= t_max else np.inf
    t0, t1 = ray_interval(
        kind,
        params[0],
        params[1],
        params[2],
        o[0],
        o[1],
        o[2],
        u[0],
        u[1],
        u[2],
    )
    if t0 > t1 or t1 < 0.0:
        return np.inf
    t = max(t0, 0.0)
    return t if t <= t_max else np.inf


@njit(cache=True)
def _nearest_hits_of_fans(
    p_WS,
    R_WS,
    ray_dirs_S,
    max_range,
    kinds,
    params,
    R_WG,
    p_WG,
    bounding_radius,
    k,
    candidates,
    n_candidates,
    distance,
    direction,
):
    """Sensor k's nearest hit over its ray fan among the ``candidates``
    (their first ``n_candidates``), written into distance[k] and
    direction[k]. Per ray, a primitive whose bounding sphere the ray misses
    (or meets only beyond the best hit so far) is skipped: exact culling."""
    o_G = np.empty(3)
    u_G = np.empty(3)
    u_W = np.empty(3)
    d_G = np.empty(3)
    reach = max_range[k]
    for m in range(ray_dirs_S.shape[0]):
        for i in range(3):
            u_W[i] = (
                R_WS[k, i, 0] * ray_dirs_S[m, 0]
                + R_WS[k, i, 1] * ray_dirs_S[m, 1]
                + R_WS[k, i, 2] * ray_dirs_S[m, 2]
            )
        best = min(distance[k], reach)
        for j in range(n_candidates):
            g = candidates[j]
            for i in range(3):
                d_G[i] = p_WS[k, i] - p_WG[g, i]
            kind = kinds[g]
            if kind != KIND_HALFSPACE:
                # Ray vs the bounding sphere (d_G = origin - centre).
                tc = -(d_G[0] * u_W[0] + d_G[1] * u_W[1] + d_G[2] * u_W[2])
                r = bounding_radius[g]
                miss2 = (
                    d_G[0] * d_G[0]
                    + d_G[1] * d_G[1]
                    + d_G[2] * d_G[2]
                    - tc * tc
                )
                if miss2 > r * r or tc + r < 0.0 or tc - r > best:
                    continue
            # Express origin and direction in G: R_GW = R_WG^T.
            for i in range(3):
                o_G[i] = (
                    R_WG[g, 0, i] * d_G[0]
                    + R_WG[g, 1, i] * d_G[1]
                    + R_WG[g, 2, i] * d_G[2]
                )
                u_G[i] = (
                    R_WG[g, 0, i] * u_W[0]
                    + R_WG[g, 1, i] * u_W[1]
                    + R_WG[g, 2, i] * u_W[2]
                )
            t = _first_hit(kind, params[g], o_G, u_G, best)
            if t < distance[k] and t <= reach:
                distance[k] = t
                best = t
                for i in range(3):
                    direction[k, i] = u_W[i]


@njit(cache=True)
def cast_beams(
    p_WS,
    R_WS,
    ray_dirs_S,
    max_range,
    kinds,
    params,
    R_WG,
    p_WG,
    geometry_body,
    sensor_body,
    bounding_radius,
    cone_half_angle,
):
    """Nearest hit of each sensor's ray fan.

    Args:
      p_WS: (N, 3) sensor points in W [m]; R_WS: (N, 3, 3) sensor frames
        (z = optical axis); ray_dirs_S: (M, 3) unit rays in S;
      max_range: (N,) [m]; kinds: (G,) primitive kinds; params: (G, 3);
      R_WG, p_WG: (G, 3, 3), (G, 3) primitive poses;
      geometry_body: (G,) an integer body id per primitive;
      sensor_body: (N,) the sensor's body id (its geometry is skipped);
      bounding_radius: (G,) radius of a sphere about G's origin enclosing
        the primitive (inf for half spaces) [m], for culling;
      cone_half_angle: [rad].
    Returns:
      distance (N,) (inf if nothing within range), direction_W (N, 3).

    Culling (exact, it only skips primitives that cannot be hit): a
    primitive whose bounding sphere lies wholly outside the beam's cone
    (lateral distance bound d_perp cos(beta) - t sin(beta) > r, which never
    exceeds the true distance to the cone) or beyond its range (t > range +
    r) or behind the sensor (t < -r) is skipped for the whole sensor; per
    ray, one whose bounding sphere the ray misses (or only meets beyond the
    best hit so far) is skipped. ``tests/reference/ir_beams.py`` casts
    every ray against every primitive without culling; the hits are the
    same (tested).
    """
    n_sensors = p_WS.shape[0]
    n_geom = kinds.shape[0]
    distance = np.full(n_sensors, np.inf)
    direction = np.zeros((n_sensors, 3))
    candidates = np.empty(n_geom, dtype=np.int64)
    cos_beta = math.cos(cone_half_angle)
    sin_beta = math.sin(cone_half_angle)
    for k in range(n_sensors):
        reach = max_range[k]
        n_candidates = 0
        for g in range(n_geom):
            if geometry_body[g] == sensor_body[k]:
                continue
            if kinds[g] != KIND_HALFSPACE:
                # Bounding sphere (centre c = p_WG, radius r) vs the cone.
                r = bounding_radius[g]
                t = 0.0
                norm2 = 0.0
                for i in range(3):
                    c = p_WG[g, i] - p_WS[k, i]
                    t += c * R_WS[k, i, 2]
                    norm2 += c * c
                if t > reach + r or t < -r:
                    continue
                d_perp = math.sqrt(max(norm2 - t * t, 0.0))
                if d_perp * cos_beta - t * sin_beta > r:
                    continue
            candidates[n_candidates] = g
            n_candidates += 1
        _nearest_hits_of_fans(
            p_WS,
            R_WS,
            ray_dirs_S,
            max_range,
            kinds,
            params,
            R_WG,
            p_WG,
            bounding_radius,
            k,
            candidates,
            n_candidates,
            distance,
            direction,
        )
    return distance, direction


@njit(cache=True)
def compose_poses(R_WF, p_WF, frame_slot, R_FG, p_FG, sensor_slot, R_BS, p_BS):
    """Poses of primitives (R_WG, p_WG) and sensors (R_WS, p_WS) in W from
    the poses of their frames."""
    n_geom = frame_slot.shape[0]
    n_sensors = sensor_slot.shape[0]
    R_WG = np.empty((n_geom, 3, 3))
    p_WG = np.empty((n_geom, 3))
    for g in range(n_geom):
        f = frame_slot[g]
        for i in range(3):
            p_WG[g, i] = p_WF[f, i]
            for j in range(3):
                p_WG[g, i] += R_WF[f, i, j] * p_FG[g, j]
                acc = 0.0
                for l in range(3):
                    acc += R_WF[f, i, l] * R_FG[g, l, j]
                R_WG[g, i, j] = acc
    R_WS = np.empty((n_sensors, 3, 3))
    p_WS = np.empty((n_sensors, 3))
    for k in range(n_sensors):
        f = sensor_slot[k]
        for i in range(3):
            p_WS[k, i] = p_WF[f, i]
            for j in range(3):
                p_WS[k, i] += R_WF[f, i, j] * p_BS[k, j]
                acc = 0.0
                for l in range(3):
                    acc += R_WF[f, i, l] * R_BS[k, l, j]
                R_WS[k, i, j] = acc
    return R_WG, p_WG, R_WS, p_WS


@njit(cache=True)
def beams_from_frame_poses(
    R_WF,
    p_WF,
    frame_slot,
    R_FG,
    p_FG,
    sensor_slot,
    R_BS,
    p_BS,
    ray_dirs_S,
    max_range,
    kinds,
    params,
    geometry_body,
    sensor_body,
    bounding_radius,
    cone_half_angle,
):
    """:func:`compose_poses` then :func:`cast_beams` in one call; sensors
    that see nothing get their optical axis as direction. Returns
    (distance (N,), direction_W (N, 3), p_WS (N, 3))."""
    R_WG, p_WG, R_WS, p_WS = compose_poses(
        R_WF, p_WF, frame_slot, R_FG, p_FG, sensor_slot, R_BS, p_BS
    )
    distance, direction = cast_beams(
        p_WS,
        R_WS,
        ray_dirs_S,
        max_range,
        kinds,
        params,
        R_WG,
        p_WG,
        geometry_body,
        sensor_body,
        bounding_radius,
        cone_half_angle,
    )
    for k in range(distance.shape[0]):
        if not math.isfinite(distance[k]):
            for i in range(3):
                direction[k, i] = R_WS[k, i, 2]
    return distance, direction, p_WS


@njit(cache=True)
def analog_readings(
    beam, max_range, min_range, a, b, c, noise_counts, adc_at_min
):
    """The Sharp curve, the 10-bit ADC with noise and the inverse curve.

    Returns (distance, beam_clamped, detected, voltage, adc, normalized)."""
    n = beam.shape[0]
    out = np.empty((6, n))
    for k in range(n):
        detected = beam[k] <= max_range[k]
        d = beam[k] if detected else max_range[k]
        dc = min(max(d, min_range[k]), max_range[k])
        volts = a[k] / (dc + b[k]) + c[k]
        counts = round(volts / 5.0 * 1023.0)
        counts = min(max(counts, 0.0), 1023.0)
        adc = round(counts + noise_counts[k])
        adc = min(max(adc, 0.0), 1023.0)
        volts_read = adc / 1023.0 * 5.0
        distance = a[k] / max(volts_read - c[k], 1e-9) - b[k]
        out[0, k] = min(max(distance, min_range[k]), max_range[k])
        out[1, k] = d
        out[2, k] = 1.0 if detected else 0.0
        out[3, k] = volts
        out[4, k] = adc
        out[5, k] = min(adc / adc_at_min[k], 1.0)
    return out


def bounding_radius(kind, params):
    """Radius [m] of a sphere about the primitive's origin enclosing it."""
    a, b, c = params
    if kind == KIND_SPHERE:
        return a
    if kind == KIND_BOX:
        return math.sqrt(a * a + b * b + c * c)
    if kind == KIND_CYLINDER:
        return math.sqrt(a * a + b * b)
    if kind == KIND_CAPSULE:
        return a + b
    if kind == KIND_ELLIPSOID:
        return max(a, b, c)
    return math.inf


def primitive_parameters(shape):
    """(kind, params[3]) of a Drake shape for :func:`cast_beams`. Raises
    ConfigError for shapes the analytic beam model does not support."""
    if isinstance(shape, HalfSpace):
        return KIND_HALFSPACE, [0.0, 0.0, 0.0]
    try:
        kind, params = convex_primitive_parameters(shape)
    except ConfigError:
        raise ConfigError(
            f"IrProximitySensors: shape {type(shape).__name__} is not "
            "supported by the analytic beam model; give the obstacle "
            "primitive proximity geometry (Box, Sphere, Cylinder, Capsule, "
            "Ellipsoid, HalfSpace)"
        ) from None
    return kind, list(params)


class IrProximitySensors(LeafSystem):
    """N Sharp IR distance sensors on the links of a robot (seed §5.3).

    Samples every ``publish_period`` (discrete state, sample-and-hold); see
    the module docstring for the beam model and the analog output.

    .. pydrake_system::

        name: IrProximitySensors
        input_ports:
        - geometry_query
        - positions (optional)
        output_ports:
        - distance
        - direction_W
        - beam_distance
        - detected
        - voltage
        - adc_counts
        - normalized_output
        - fault

    Ports (N sensors, in the config's order):
      geometry_query: the SceneGraph QueryObject (poses of all geometry).
      positions: optional, (plant.num_positions(),) the plant's full q
        [m, rad] that poses the SceneGraph (e.g. the kinematic scene's
        position mux). When connected, the frames of the plant's moving
        bodies are posed from q by one numba kernel
        (:class:`closerange.systems.common.kinematics.TreeKinematics`)
        instead of one QueryObject call per frame; unconnected, or for
        chains with joints the kernel does not model, every frame comes
        from the query (the generic fallback; same poses to ~1e-15).
      distance: (N,) d_k [m] from the noisy ADC through the inverse curve,
        clamped to [min_range, max_range]; max_range when nothing is seen.
      direction_W: (3N,) v_dk, unit, in W, sensor k at [3k:3k+3]; the optical
        axis when nothing is seen.
      beam_distance: (N,) noiseless geometric distance within the beam [m]
        (ground truth; max_range when nothing is within range).
      detected: (N,) 1.0 if an obstacle is within the beam and range, else 0.
      voltage: (N,) sensor output [V] (noiseless curve value).
      adc_counts: (N,) 10-bit ADC reading with noise [counts].
      normalized_output: (N,) adc_counts / ADC(min_range), in [0, 1].
      fault: (1,) 1.0 when the last sample's q or a SceneGraph pose was
        not finite; that sample then reads as an obstacle right at every sensor
        (distance = min_range, beam_distance = 0, detected = 1, the
        voltage and ADC counts at min_range, normalized_output = 1) and
        direction_W keeps the last good sample's directions (zeros before
        the first). It clears at the next sample with finite input.

    Obstacles: every proximity geometry registered in ``scene_graph`` when
    the system is built, except that of the sensor's own body and of the
    model instances in ``ignore_model_instances``. Unsupported shapes
    (meshes) raise at construction.
    """

    def __init__(self, plant, scene_graph, config):
        super().__init__()
        self._config = validate_config(config)
        require(
            len(config.sensors) > 0,
            config,
            "sensors",
            "must list at least one sensor",
        )
        inspector = scene_graph.model_inspector()
        sensors = config.sensors
        n = len(sensors)
        self._n = n
        self._types = [s.type for s in sensors]
        self._max_range = np.array(
            [SENSOR_TYPES[t]["max_range"] for t in self._types]
        )
        self._min_range = np.array(
            [SENSOR_TYPES[t]["min_range"] for t in self._types]
        )
        self._curve_a, self._curve_b, self._curve_c = (
            np.array([SENSOR_TYPES[t][key] for t in self._types])
            for key in ("a", "b", "c")
        )
        # Sensor frames on their bodies.
        self._sensor_frame_ids = []
        self._sensor_body_ids = np.empty(n, dtype=np.int64)
        self._p_BS = np.empty((n, 3))
        self._R_BS = np.empty((n, 3, 3))
        for k, s in enumerate(sensors):
            body = self._find_body(plant, s)
            self._sensor_frame_ids.append(
                plant.GetBodyFrameIdOrThrow(body.index())
            )
            self._sensor_body_ids[k] = int(body.index())
            self._p_BS[k] = s.p_BS
            axis = np.asarray(s.axis_B, float)
            self._R_BS[k] = rotation_axis_to_z(axis / np.linalg.norm(axis))
        self._cone_half_angle = math.radians(config.cone_half_angle_deg)
        self._ray_dirs_S = beam_ray_directions_S(
            math.radians(config.cone_half_angle_deg),
            config.ray_rings,
            config.rays_per_ring,
        )
        # Obstacle primitives, grouped by frame.
        ignored = set()
        for name in config.ignore_model_instances:
            require(
                plant.HasModelInstanceNamed(name),
                config,
                "ignore_model_instances",
                f"model instance {name!r} is not in the plant",
            )
            ignored.add(plant.GetModelInstanceByName(name))
        frame_of_body = {}
        for b in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(b))
            fid = plant.GetBodyFrameIdIfExists(body.index())
            if fid is not None:
                frame_of_body[fid] = body
        kinds, params, X_FG, frame_slot, body_ids = [], [], [], [], []
        self._frame_ids = []
        slot_of_frame = {}
        for gid in inspector.GetAllGeometryIds(Role.kProximity):
            fid = inspector.GetFrameId(gid)
            body = frame_of_body.get(fid)
            if body is not None and body.model_instance() in ignored:
                continue
            kind, par = primitive_parameters(inspector.GetShape(gid))
            if fid not in slot_of_frame:
                slot_of_frame[fid] = len(self._frame_ids)
                self._frame_ids.append(fid)
            kinds.append(kind)
            params.append(par)
            X_FG.append(inspector.GetPoseInFrame(gid))
            frame_slot.append(slot_of_frame[fid])
            body_ids.append(int(body.index()) if body is not None else -1)
        self._kinds = np.array(kinds, dtype=np.int64)
        self._params = np.array(params, dtype=float).reshape(-1, 3)
        self._R_FG = np.array([X.rotation().matrix() for X in X_FG]).reshape(
            -1, 3, 3
        )
        self._p_FG = np.array([X.translation() for X in X_FG]).reshape(-1, 3)
        self._frame_slot = np.array(frame_slot, dtype=np.int64)
        self._geometry_body = np.array(body_ids, dtype=np.int64)
        self._bounding_radius = np.array(
            [bounding_radius(k, p) for k, p in zip(kinds, params)]
        )
        # Sensor frames also need poses: add them to the frame list.
        self._sensor_slot = np.empty(n, dtype=np.int64)
        for k, fid in enumerate(self._sensor_frame_ids):
            if fid not in slot_of_frame:
                slot_of_frame[fid] = len(self._frame_ids)
                self._frame_ids.append(fid)
            self._sensor_slot[k] = slot_of_frame[fid]
        # Frames that cannot move: the world frame and the frames of bodies
        # anchored (welded) to the world; posed once here, the others every
        # update. (A plant's anchored bodies are posed by the plant alone.)
        default_context = plant.CreateDefaultContext()
        count = len(self._frame_ids)
        self._static_X_WF = np.zeros((count, 3, 4))
        dynamic = []
        for slot, fid in enumerate(self._frame_ids):
            body = frame_of_body.get(fid)
            if fid == inspector.world_frame_id():
                self._static_X_WF[slot, :, :3] = np.eye(3)
            elif body is not None and plant.IsAnchored(body):
                self._static_X_WF[slot] = plant.EvalBodyPoseInWorld(
                    default_context, body
                ).GetAsMatrix34()
            else:
                dynamic.append(slot)
        self._dynamic_slots = np.array(dynamic, dtype=np.int64)
        self._dynamic_frame_ids = [self._frame_ids[i] for i in dynamic]
        self._dynamic_frames = list(zip(dynamic, self._dynamic_frame_ids))
        # Positions connected: plant-body frames from q by the kernel.
        fk_slots, fk_frames = [], []
        self._query_only_frames = []
        for slot, fid in self._dynamic_frames:
            body = frame_of_body.get(fid)
            if body is not None:
                fk_slots.append(slot)
                fk_frames.append(body.body_frame())
            else:
                self._query_only_frames.append((slot, fid))
        self._kinematics = None
        if fk_frames:
            self._kinematics = TreeKinematics.create(
                plant, fk_frames, [np.zeros(3)] * len(fk_frames)
            )
        if self._kinematics is None:
            self._query_only_frames = list(self._dynamic_frames)
        self._fk_slots = np.array(fk_slots, dtype=np.int64)
        self._static_R_WF = np.ascontiguousarray(self._static_X_WF[:, :, :3])
        self._static_p_WF = np.ascontiguousarray(self._static_X_WF[:, :, 3])
        # Seeded ADC noise, indexed by the sample number.
        rng = np.random.default_rng(config.random_seed)
        self._noise = config.adc_noise_std_counts * rng.standard_normal(
            (config.noise_table_length, n)
        )
        p0 = [SENSOR_TYPES[t] for t in self._types]
        self._adc_at_min = np.array(
            [
                self._volts_to_counts(sensor_voltage(t, q["min_range"]))
                for t, q in zip(self._types, p0)
            ]
        )

        self._query_port = self.DeclareAbstractInputPort(
            "geometry_query", AbstractValue.Make(QueryObject())
        )
        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        # State layout: distance, direction(3N), beam_distance, detected,
        # voltage, adc, normalized.
        self._slices = {}
        offset = 0
        for key, width in [
            ("distance", n),
            ("direction_W", 3 * n),
            ("beam_distance", n),
            ("detected", n),
            ("voltage", n),
            ("adc_counts", n),
            ("normalized_output", n),
            ("fault", 1),
        ]:
            self._slices[key] = slice(offset, offset + width)
            offset += width
        initial = np.zeros(offset)
        initial[self._slices["distance"]] = self._max_range
        initial[self._slices["beam_distance"]] = self._max_range
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.publish_period, 0.0, self._update_readings
        )
        # Valid readings from the start (not the placeholder state).
        self.DeclareInitializationDiscreteUpdateEvent(self._update_readings)
        self._publish_period = config.publish_period
        for key, sl in self._slices.items():
            self.DeclareVectorOutputPort(
                key,
                sl.stop - sl.start,
                self._make_output(sl),
                prerequisites_of_calc={
                    self.discrete_state_ticket(self._state_index)
                },
            )

    @staticmethod
    def _find_body(plant, spec):
        try:
            if spec.model_instance:
                instance = plant.GetModelInstanceByName(spec.model_instance)
                return plant.GetBodyByName(spec.body, instance)
            return plant.GetBodyByName(spec.body)
        except RuntimeError as e:
            raise ConfigError(
                f"IrSensorSpec {spec.name!r}: body {spec.body!r} in model "
                f"instance {spec.model_instance!r} not found: {e}"
            ) from e

    @staticmethod
    def _volts_to_counts(volts):
        return np.clip(
            np.round(
                np.asarray(volts) / ADC_REFERENCE_VOLTAGE * ADC_MAX_COUNTS
            ),
            0,
            ADC_MAX_COUNTS,
        )

    def _make_output(self, sl):
        def calc(context, output):
            output.SetFromVector(
                context.get_discrete_state(self._state_index).value()[sl]
            )

        return calc

    def uses_kinematics_kernel(self, context=None):
        """True when plant-body frames are posed from ``positions`` by the
        kernel (given a context: and that port is connected in it); False
        when every frame comes from the query (the generic fallback)."""
        if self._kinematics is None:
            return False
        return context is None or self._positions_port.HasValue(context)

    def frame_poses(self, query_object, positions=None):
        """(R_WF, p_WF) of every frame this system needs, in slot order:
        plant-body frames from the plant's full q ``positions`` by the
        kernel when given (and the chains are supported), every other
        moving frame from the query."""
        if positions is not None and self._kinematics is not None:
            R_WF, p_WF = self._kinematics.frame_poses(
                positions,
                self._fk_slots,
                self._static_R_WF,
                self._static_p_WF,
            )
            frames = self._query_only_frames
        else:
            R_WF = self._static_R_WF.copy()
            p_WF = self._static_p_WF.copy()
            frames = self._dynamic_frames
        for slot, fid in frames:
            X = query_object.GetPoseInWorld(fid).GetAsMatrix34()
            R_WF[slot] = X[:, :3]
            p_WF[slot] = X[:, 3]
        return R_WF, p_WF

    def compute_beams(self, query_object, positions=None):
        """Noiseless beam distances (N,) [m] (inf if nothing within range),
        directions (N, 3) in W and the sensor points p_WS (N, 3), with the
        frames posed by :meth:`frame_poses`."""
        R_WF, p_WF = self.frame_poses(query_object, positions)
        return self._beams(R_WF, p_WF)

    def _beams(self, R_WF, p_WF):
        return beams_from_frame_poses(
            R_WF,
            p_WF,
            self._frame_slot,
            self._R_FG,
            self._p_FG,
            self._sensor_slot,
            self._R_BS,
            self._p_BS,
            self._ray_dirs_S,
            self._max_range,
            self._kinds,
            self._params,
            self._geometry_body,
            self._sensor_body_ids,
            self._bounding_radius,
            self._cone_half_angle,
        )

    def _needs_query(self, positions):
        return (
            positions is None
            or self._kinematics is None
            or bool(self._query_only_frames)
        )

    def _update_readings(self, context, discrete_state):
        n = self._n
        state = discrete_state.get_mutable_vector(self._state_index)
        positions = None
        if self._positions_port.HasValue(context):
            positions = self._positions_port.Eval(context)
        finite = positions is None or bool(np.isfinite(positions).all())
        if finite:
            query = (
                self._query_port.Eval(context)
                if self._needs_query(positions)
                else None
            )
            try:
                R_WF, p_WF = self.frame_poses(query, positions)
            except RuntimeError as error:
                if not is_non_finite_pose_error(error):
                    raise
                finite = False  # SceneGraph holds a NaN/inf pose
            else:
                finite = bool(
                    np.isfinite(R_WF).all() and np.isfinite(p_WF).all()
                )
        if not finite:
            # NaN poses would make every ray miss ("nothing seen"): read an
            # obstacle at every sensor, keep the last directions.
            state.SetFromVector(self._fault_state(state.value()))
            return
        beam, direction, _ = self._beams(R_WF, p_WF)
        sample = int(round(context.get_time() / self._publish_period))
        r = analog_readings(
            beam,
            self._max_range,
            self._min_range,
            self._curve_a,
            self._curve_b,
            self._curve_c,
            self._noise[sample % self._noise.shape[0]],
            self._adc_at_min,
        )
        values = np.empty(9 * n + 1)
        values[:n] = r[0]
        values[n : 4 * n] = direction.ravel()
        values[4 * n : 9 * n] = r[1:].ravel()
        values[9 * n] = 0.0
        state.SetFromVector(values)

    def _fault_state(self, previous):
        """The conservative sample: an obstacle right at every sensor."""
        n = self._n
        r = analog_readings(
            np.zeros(n),
            self._max_range,
            self._min_range,
            self._curve_a,
            self._curve_b,
            self._curve_c,
            np.zeros(n),
            self._adc_at_min,
        )
        values = previous.copy()
        values[:n] = self._min_range
        values[4 * n : 9 * n] = r[1:].ravel()
        values[9 * n] = 1.0
        return values
