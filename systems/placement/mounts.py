"""Candidate sensor mounts for the placement search, as YAML.

A :class:`PlacementConfig` lists mount regions (a frame on the robot, or
``world`` for a fixed sensor on a wall or the ceiling, with ranges of the
sensor's position and orientation in that frame) and the sensors to place
(a camera or laser model with a count). :func:`sample_candidates` draws the
candidate sensor poses the search chooses from.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw

from closerange.systems.common.config import (
    choice,
    require,
    validate_config,
)
from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.perception.laser_scanner import LaserScannerConfig


def _three_finite(value):
    return len(value) == 3 and all(math.isfinite(v) for v in value)


@dataclasses.dataclass
class MountRegion:
    """Where sensors may go: the sensor frame S in the parent frame P.

    name: an identifier (sensor names are ``<name>_<k>``).
    parent_frame: ``world`` (a fixed sensor) or a scoped plant frame, e.g.
      ``omnirob_lwr::omnirob_base`` (moves with the robot).
    position_min, position_max: [m] box of p_PS in P.
    rpy_min_deg, rpy_max_deg: [°] box of the roll-pitch-yaw of R_PS (Drake's
      RollPitchYaw; a camera looks along +z_S, a laser scans the x-y plane
      of S).
    kinds: the sensor kinds this region takes (``camera``, ``laser``).
    """

    name: str = "mount"
    parent_frame: str = "world"
    position_min: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    position_max: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    rpy_min_deg: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    rpy_max_deg: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    kinds: list[str] = dataclasses.field(
        default_factory=lambda: ["camera", "laser"]
    )

    def validate(self):
        require(
            isinstance(self.name, str) and self.name.isidentifier(),
            self,
            "name",
            "must be an identifier",
        )
        for lo, hi in (
            ("position_min", "position_max"),
            ("rpy_min_deg", "rpy_max_deg"),
        ):
            for f in (lo, hi):
                require(
                    _three_finite(getattr(self, f)),
                    self,
                    f,
                    "must be 3 finite numbers",
                )
            require(
                all(
                    a <= b
                    for a, b in zip(getattr(self, lo), getattr(self, hi))
                ),
                self,
                hi,
                f"must be >= {lo} on every axis",
            )
        require(
            len(self.kinds) > 0
            and all(k in ("camera", "laser") for k in self.kinds),
            self,
            "kinds",
            "must be a non-empty list of 'camera' / 'laser'",
        )


@dataclasses.dataclass
class SensorSlot:
    """Sensors to place: ``count`` of one model.

    kind: ``camera`` (``camera`` is its model) or ``laser`` (``laser``).
    count: how many (>= 1).
    camera, laser: the sensor model; its name, parent_frame and X_PS are
      set by the search.
    """

    kind: str = choice("camera", "laser")
    count: int = 1
    camera: DepthCameraConfig = dataclasses.field(
        default_factory=DepthCameraConfig
    )
    laser: LaserScannerConfig = dataclasses.field(
        default_factory=LaserScannerConfig
    )

    def validate(self):
        require(
            isinstance(self.count, int) and 1 <= self.count <= 32,
            self,
            "count",
            "must be an integer in [1, 32]",
        )

    @property
    def model(self):
        return self.camera if self.kind == "camera" else self.laser


@dataclasses.dataclass
class PlacementConfig:
    """The placement search (``closerange place --mounts``).

    mounts: the mount regions.
    sensors: what to place (in greedy order the search may mix them).
    samples_per_mount: candidate poses drawn per region and kind (>= 1).
    instants: instants of the task motion the coverage is averaged over
      (evenly spaced over the scenario's duration, ends included; >= 1).
    random_scenes: 0 (default: the scenario as given) or the number of
      samples of the scenario's ``randomize:`` section (seeds 0 .. n - 1,
      as ``closerange run --seed``) the coverage is averaged over, each at
      ``instants`` instants.
    objective: ``mean`` (mean over the frames, i.e. instants of every
      scene, of the share of C(t) observed) or ``worst`` (its minimum).
    weighting: ``uniform`` (every leaf of C(t) counts alike) or
      ``reach_time`` (a leaf counts 1 - t/T: t the reachability grid's
      minimum time to it, T its horizon; leaves the robot reaches soonest
      count most, the last time level 1/time_levels).
    redundancy: 1 (observed by at least one sensor) or 2 (by at least two,
      so one faulty sensor does not blind it).
    obstacle_shadow: see CoverageConfig (``observed``: the monitor's
      ``coverage`` definition).
    camera_model: see CoverageConfig (``kinect``: the grazing-angle rule of
      the cameras' Kinect model).
    seed: random seed of the candidate poses.
    refine_evals: evaluations of each chosen pose's local refinement
      (Nelder–Mead within its region; 0 = no refinement).
    """

    mounts: list[MountRegion] = dataclasses.field(default_factory=list)
    sensors: list[SensorSlot] = dataclasses.field(default_factory=list)
    samples_per_mount: int = 24
    instants: int = 5
    random_scenes: int = 0
    objective: str = choice("mean", "worst")
    weighting: str = choice("uniform", "reach_time")
    redundancy: int = 1
    obstacle_shadow: str = choice("observed", "unobserved")
    camera_model: str = choice("kinect", "ideal")
    seed: int = 0
    refine_evals: int = 0

    def validate(self):
        require(
            isinstance(self.refine_evals, int)
            and 0 <= self.refine_evals <= 10000,
            self,
            "refine_evals",
            "must be an integer in [0, 10000]",
        )
        require(len(self.mounts) > 0, self, "mounts", "must not be empty")
        require(len(self.sensors) > 0, self, "sensors", "must not be empty")
        require(
            self.redundancy in (1, 2)
            and not isinstance(self.redundancy, bool),
            self,
            "redundancy",
            "must be 1 or 2",
        )
        require(
            isinstance(self.random_scenes, int)
            and not isinstance(self.random_scenes, bool)
            and 0 <= self.random_scenes <= 10000,
            self,
            "random_scenes",
            "must be an integer in [0, 10000]",
        )
        for f, hi in (("samples_per_mount", 4096), ("instants", 1000)):
            v = getattr(self, f)
            require(
                isinstance(v, int) and 1 <= v <= hi,
                self,
                f,
                f"must be an integer in [1, {hi}]",
            )
        names = [m.name for m in self.mounts]
        require(
            len(set(names)) == len(names),
            self,
            "mounts",
            f"names must be unique: {names}",
        )
        for slot in self.sensors:
            validate_config(slot)
            require(
                any(slot.kind in m.kinds for m in self.mounts),
                self,
                "sensors",
                f"no mount region takes a {slot.kind}",
            )


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One candidate sensor pose: ``sensor`` is a complete camera or laser
    config (name, parent_frame, X_PS set); ``params`` its pose as drawn,
    (x, y, z [m], roll, pitch, yaw [°]) in the region's box."""

    kind: str
    mount: str
    sensor: object
    params: tuple = ()


def pose_transform(p_PS, rpy_deg):
    return Transform(
        RigidTransform(RollPitchYaw(np.radians(rpy_deg)), np.asarray(p_PS))
    )


def sample_candidates(config: PlacementConfig):
    """The candidates: per region and sensor kind it takes (of the slots),
    ``samples_per_mount`` poses drawn uniformly in its boxes (the box
    centre first, so a point region gives one pose)."""
    validate_config(config)
    rng = np.random.default_rng(config.seed)
    models = {}
    for slot in config.sensors:
        models.setdefault(slot.kind, slot.model)
    out = []
    for region in config.mounts:
        lo_p, hi_p = (
            np.array(region.position_min),
            np.array(region.position_max),
        )
        lo_r, hi_r = np.array(region.rpy_min_deg), np.array(region.rpy_max_deg)
        fixed = np.array_equal(lo_p, hi_p) and np.array_equal(lo_r, hi_r)
        n = 1 if fixed else config.samples_per_mount
        for kind in region.kinds:
            if kind not in models:
                continue
            u_p = rng.random((n, 3))
            u_r = rng.random((n, 3))
            u_p[0] = u_r[0] = 0.5
            for k in range(n):
                p = lo_p + u_p[k] * (hi_p - lo_p)
                rpy = lo_r + u_r[k] * (hi_r - lo_r)
                sensor = dataclasses.replace(
                    models[kind],
                    name=f"{region.name}_{kind}_{k}",
                    parent_frame=region.parent_frame,
                    X_PS=pose_transform(p, rpy),
                )
                params = tuple(float(v) for v in np.concatenate([p, rpy]))
                out.append(Candidate(kind, region.name, sensor, params))
    return out
