"""One safety supervisor: speed and separation monitoring (SSM) and power
and force limiting (PFL) of ISO/TS 15066 from closerange's sensing.

At every step the supervisor decides how fast the robot may move (a scale
of its nominal velocity, e.g. the time scaling of its trajectory) and when
it must stop:

* **SSM** (clause 5.5.4): S_p = S_h + S_r + S_s + C + Z_d + Z_r
  (:mod:`closerange.systems.supervisor._supervisor_kernel`) at the monitor's
  closest point pair. T_r = the monitor's measured latency (sensor capture
  → fused distance) + one supervisor period + the robot's stop response;
  v_r = n · J(q) v at the closest robot point, n the unit vector to the
  closest obstacle point; S_s and T_s from the braking model
  (:mod:`closerange.systems.supervisor.braking`); Z_d = one
  leaf edge + the self-filter's margin + ``noise_sigmas`` σ(r) of the depth
  noise at the sensor range r of the closest obstacle point. The speed
  scale is the largest one whose S_p fits in the separation.
* **PFL** (Annex A): inside S_p the robot may go on while the full speed
  ‖J v‖ of its closest point (an impact's direction is not the monitored
  pair's) stays at or below v_max = F / sqrt(μ k) of the body
  region it would hit (:mod:`closerange.systems.supervisor.body_regions`),
  μ = (1/m_H + 1/m_R)⁻¹, m_R = 1 / (nᵀ J M⁻¹ Jᵀ n) the robot's effective
  mass along n at the closest point (joints listed in ``locked_joints``
  count as rigid). PFL assumes the contact stays transient, so it needs a
  contact detector: without the ``contact_detected`` input PFL is off and
  the robot stops inside S_p.
* **Reaction**: a detected contact (the momentum observer, or skin level
  7) gives ``contact_reaction``: the nominal motion stops and, with
  ``contact_reaction: admittance``, ``admittance_enable`` hands the robot to
  an admittance controller (seed §6.3) unless the estimated force exceeds
  the region's quasi-static limit. A sensor fault, or unobserved
  close-range space nearer than S_p (with ``blind_spot_rule: stop``),
  gives ``fault_stop``.
* **Skin table policy** (``policy: skin_table``): the seed's Table 1
  (§4.3): the skin's level 0..7 maps to a TCP speed, scale = speed /
  level 0's speed; level 7 is a contact (resume when the level has been at
  most ``skin_resume_level`` for ``restart_delay``).

Every stop (protective, fault, contact) is held until its cause has been
absent for ``restart_delay``. Modes are indices into :data:`MODE_NAMES`.
"""

import dataclasses
import math
from dataclasses import field

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    choice,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.supervisor._supervisor_kernel import (
    RobotConstants,
    SeparationParameters,
    all_finite,
    all_zero,
    compiled_pair_kernel,
    pair_inputs,
    stopped_separation,
)
from closerange.systems.supervisor.body_regions import (
    BodyRegion,
    RegionTable,
    default_body_regions,
)
from closerange.systems.supervisor.braking import (
    deceleration_braking,
    table_braking,
)

MODE_NAMES = (
    "ssm_full",
    "ssm_reduced",
    "pfl",
    "protective_stop",
    "fault_stop",
    "contact_reaction",
)
(
    SSM_FULL,
    SSM_REDUCED,
    PFL,
    PROTECTIVE_STOP,
    FAULT_STOP,
    CONTACT_REACTION,
) = range(len(MODE_NAMES))
# When causes coincide, the latched stop is the most specific reaction.
_STOP_PRIORITY = {PROTECTIVE_STOP: 1, FAULT_STOP: 2, CONTACT_REACTION: 3}

# Bits of the ``fault`` output.
FAULT_SENSOR = 1  # sensor_fault nonzero, NaN or unconnected
FAULT_BLIND_SPOT = 2  # unobserved space nearer than S_p (rule "stop")
FAULT_DISTANCE = 4  # monitor distance / points / body invalid or missing
FAULT_ROBOT_STATE = 8  # robot_state or nominal_velocity invalid / missing
FAULT_LATENCY = 16  # latency NaN, negative or above max_latency
FAULT_SKIN = 32  # skin level invalid (or missing with policy skin_table)

#: Table 1 of the seed (§4.3): TCP speed per safety level [mm/s].
SEED_TABLE1_MM_S = [400.0, 320.0, 260.0, 200.0, 140.0, 80.0, 10.0, 0.0]
SKIN_CONTACT_LEVEL = 7


@dataclasses.dataclass
class JointStoppingTable:
    """Measured stopping of one joint (ISO 10218-1 Annex B).

    joint: joint name (1 DoF).
    speed_fractions: joint speed / its velocity limit, increasing, the last
      >= 1 (Annex B: 0.33, 0.66, 1.0).
    stopping_times: [s] per fraction, non-decreasing.
    stopping_distances: [rad or m] per fraction, non-decreasing.
    """

    joint: str = ""
    speed_fractions: list[float] = field(default_factory=list)
    stopping_times: list[float] = field(default_factory=list)
    stopping_distances: list[float] = field(default_factory=list)

    def validate(self):
        f = np.asarray(self.speed_fractions, float)
        require(
            f.size >= 1
            and np.all(np.isfinite(f))
            and np.all(f >= 0)
            and np.all(np.diff(f) > 0)
            and f[-1] >= 1.0,
            self,
            "speed_fractions",
            "must be increasing fractions >= 0, the last >= 1",
        )
        for name in ("stopping_times", "stopping_distances"):
            x = np.asarray(getattr(self, name), float)
            require(
                x.shape == f.shape
                and np.all(np.isfinite(x))
                and np.all(x >= 0)
                and np.all(np.diff(x) >= 0),
                self,
                name,
                "must be finite, >= 0, non-decreasing, one per fraction",
            )


@dataclasses.dataclass
class SafetySupervisorConfig:
    """Configuration of :class:`SafetySupervisor` (SI units)."""

    #: ``ssm_pfl`` (ISO/TS 15066) or ``skin_table`` (the seed's Table 1).
    policy: str = choice("ssm_pfl", "skin_table")
    #: Update period [s] (the LWR's control cycle of seed §6.3: 5 ms).
    period: float = 0.005
    #: v_h [m/s], the person's approach speed (ISO 13855: 1.6 m/s).
    human_speed: float = 1.6
    #: T_r's monitor part [s] when ``monitor_latency`` is unconnected: the
    #: seed's §3.3 pipeline, one frame (33 ms) + URDF filter 40 + one
    #: Kinect's nodes 35 + robot occlusion 25 + fusion 7 + the reachability
    #: grid 120 ms it waits for, rounded up.
    fallback_latency: float = 0.3
    #: A measured latency above this [s] is a fault (a frozen monitor).
    max_latency: float = 1.0
    #: Time [s] from a lower speed scale to the start of braking (the
    #: robot controller's cycle and drive response), part of T_r.
    stop_response_time: float = 0.01
    #: ``deceleration`` (joint limits) or ``stopping_table`` (measured).
    braking: str = choice("deceleration", "stopping_table")
    #: Deceleration limit [rad/s² or m/s²] of joints not in
    #: joint_decelerations (low values are the cautious side).
    default_deceleration: float = 1.0
    #: Joint name → deceleration limit [rad/s² or m/s²].
    joint_decelerations: dict[str, float] = field(default_factory=dict)
    #: One table per robot joint with ``braking: stopping_table``.
    stopping_tables: list[JointStoppingTable] = field(default_factory=list)
    #: Joints rigid during an impact (brakes, non-backdrivable drives):
    #: removed from J M⁻¹ Jᵀ, which can only raise m_R (cautious).
    locked_joints: list[str] = field(default_factory=list)
    #: C [m], the intrusion distance of ISO 13855: 8 (d − 14 mm) for a
    #: detection capability d ≤ 40 mm; the default is d = 40 mm.
    intrusion_distance: float = 0.208
    #: Z_d's quantisation part [m]: the octree's leaf edge (seed: 0.09).
    leaf_size: float = 0.09
    #: Z_d's self-filter part [m]: obstacle points this close to the robot
    #: are classified as robot (3 × the filter's 0.02 m padding).
    detection_margin: float = 0.06
    #: Depth noise σ(r) = a + b (r − z0)² [m] (the Kinect model of
    #: closerange.systems.perception.depth_camera).
    depth_noise_a: float = 0.0012
    depth_noise_b: float = 0.0019
    depth_noise_z0: float = 0.4
    #: Z_d's noise part is this many σ.
    noise_sigmas: float = 3.0
    #: Frames of the sensors on the plant ("instance::frame" or a unique
    #: frame name); r = the farthest one's distance to the obstacle point.
    sensor_frames: list[str] = field(default_factory=list)
    #: r [m] without sensor_frames: the largest range in the cell.
    max_sensor_range: float = 4.0
    #: Z_r [m], the robot's position uncertainty (encoders, kinematics).
    robot_position_uncertainty: float = 0.01
    #: PFL regions (default: ISO/TS 15066 Tables A.2 / A.3).
    body_regions: list[BodyRegion] = field(
        default_factory=default_body_regions
    )
    #: Region when the ``body_region`` input is unknown: a region name, or
    #: ``most_restrictive`` (the lowest v_max at this m_R).
    unknown_body_region: str = "most_restrictive"
    #: Reaction to a detected contact: ``stop`` or ``admittance``.
    contact_reaction: str = choice("stop", "admittance")
    #: A stop is held until its cause has been gone this long [s].
    restart_delay: float = 0.5
    #: Unobserved space nearer than S_p: ``stop`` (fault_stop), or
    #: ``accept`` with the reason it is safe in blind_spot_reason.
    blind_spot_rule: str = choice("stop", "accept")
    blind_spot_reason: str = ""
    #: Skin policy: TCP speed per level 0..7 [mm/s] (the seed's Table 1).
    skin_level_speeds_mm_s: list[float] = field(
        default_factory=lambda: list(SEED_TABLE1_MM_S)
    )
    #: Skin policy: after a contact, resume when the level is <= this ...
    skin_resume_level: int = 5

    def validate(self):
        require_positive(
            self,
            "period",
            "human_speed",
            "fallback_latency",
            "max_latency",
            "default_deceleration",
            "max_sensor_range",
        )
        require_non_negative(
            self,
            "stop_response_time",
            "intrusion_distance",
            "leaf_size",
            "detection_margin",
            "depth_noise_a",
            "depth_noise_b",
            "noise_sigmas",
            "robot_position_uncertainty",
            "restart_delay",
        )
        require(
            math.isfinite(self.depth_noise_z0),
            self,
            "depth_noise_z0",
            "must be finite",
        )
        require(
            self.fallback_latency <= self.max_latency,
            self,
            "fallback_latency",
            f"must be <= max_latency ({self.max_latency})",
        )
        for name, value in self.joint_decelerations.items():
            require(
                isinstance(value, (int, float))
                and math.isfinite(value)
                and value > 0,
                self,
                "joint_decelerations",
                f"{name}: must be a finite number > 0",
            )
        require(
            self.braking != "stopping_table" or self.stopping_tables,
            self,
            "stopping_tables",
            "must hold a table per joint with braking: stopping_table",
        )
        names = [r.name for r in self.body_regions]
        require(
            len(names) >= 1 and len(set(names)) == len(names),
            self,
            "body_regions",
            "must hold at least one region, names unique",
        )
        require(
            self.unknown_body_region == "most_restrictive"
            or self.unknown_body_region in names,
            self,
            "unknown_body_region",
            "must be 'most_restrictive' or a body_regions name",
        )
        require(
            self.blind_spot_rule != "accept" or self.blind_spot_reason.strip(),
            self,
            "blind_spot_reason",
            "must say why blind spots are safe with blind_spot_rule: accept",
        )
        speeds = np.asarray(self.skin_level_speeds_mm_s, float)
        require(
            speeds.shape == (8,)
            and np.all(np.isfinite(speeds))
            and np.all(np.diff(speeds) <= 0)
            and speeds[0] > 0
            and speeds[SKIN_CONTACT_LEVEL] == 0,
            self,
            "skin_level_speeds_mm_s",
            "must be 8 finite speeds [mm/s], level 0 > 0, non-increasing, "
            "level 7 = 0",
        )
        require(
            self.skin_resume_level in range(SKIN_CONTACT_LEVEL),
            self,
            "skin_resume_level",
            "must be a level 0..6",
        )


# Discrete state layout.
_SCALE, _MODE, _S_P = 0, 1, 2
_TERMS = slice(3, 9)  # S_h, S_r, S_s, C, Z_d, Z_r
_T_R, _T_S, _SEPARATION, _V_TOWARD, _V_PFL, _M_R, _REGION = range(9, 16)
_FAULT, _ADMITTANCE, _LATCHED, _CLEAR_TIME, _FORCE = range(16, 21)
_STATE_SIZE = 21


class SafetySupervisor(LeafSystem):
    """Speed scale and mode from the close-range monitor, the robot state
    and the contact detector (ISO/TS 15066 SSM + PFL), or from the skin's
    safety level (the seed's Table 1).

    .. pydrake_system::

        name: SafetySupervisor
        input_ports:
        - min_distance
        - closest_points_W
        - closest_body
        - monitor_latency (optional)
        - sensor_fault
        - unobserved_distance (optional)
        - robot_state
        - nominal_velocity (optional)
        - contact_detected (optional)
        - contact_force_W (optional)
        - body_region (optional)
        - skin_level (optional)
        output_ports:
        - speed_scale
        - mode
        - s_p
        - s_p_terms
        - reaction_time
        - stopping_time
        - separation
        - v_toward_human
        - v_pfl_limit
        - effective_mass
        - body_region
        - fault
        - admittance_enable

    Inputs (ssm_pfl; the skin_table policy reads only skin_level and
    contact_detected):
      min_distance: [1] m, the monitor's robot–obstacle distance (+inf: no
        obstacle). NaN or unconnected: fault.
      closest_points_W: [6] m, p_W of the closest robot point, then of the
        obstacle point.
      closest_body: [1] BodyIndex (as float) of the robot body holding the
        closest robot point; not a robot body: fault.
      monitor_latency: [1] s, sensor capture → fused distance. Unconnected:
        ``fallback_latency``; NaN, < 0 or > ``max_latency``: fault.
      sensor_fault: [num_sensors] the monitor's fault codes (0 = ok); any
        nonzero or NaN entry, or unconnected: fault.
      unobserved_distance: [1] m, the distance from the robot to
        close-range space no healthy sensor observes. Unconnected: 0 (any
        space may be unobserved), so ``blind_spot_rule: stop`` stops.
      robot_state: [nq + nv] [q; v] of the robot instances (positions of
        every instance in order, then velocities) [rad, m, rad/s, m/s].
        NaN or unconnected: fault.
      nominal_velocity: [nv] the robot's velocity at speed scale 1 (dq/ds
        of a time-scaled path). Unconnected: every joint at its velocity
        limit in the worst direction (cautious).
      contact_detected: [1] the observer's flag (NaN: contact).
        Unconnected: no contact detection, so PFL is off.
      contact_force_W: [3] N, estimated contact force in W (unconnected: no
        quasi-static check of the admittance reaction).
      body_region: [1] index into ``config.body_regions`` of the region
        nearest the robot (-1, NaN, out of range or unconnected:
        ``unknown_body_region``).
      skin_level: [1] the decoded skin level 0..7 (level 7 = contact;
        invalid: fault; unconnected: ignored with ssm_pfl, fault with
        skin_table).

    Outputs (from the state of the last update; NaN where not computed,
    e.g. without an obstacle):
      speed_scale: [1] in [0, 1].
      mode: [1] index into ``mode_names``.
      s_p: [1] m, S_p at the current robot velocity.
      s_p_terms: [6] m, S_h, S_r, S_s, C, Z_d, Z_r.
      reaction_time, stopping_time: [1] s, T_r and T_s.
      separation: [1] m, the monitored distance used.
      v_toward_human: [1] m/s, n · J v at the closest robot point (‖J v‖
        when the points coincide).
      v_pfl_limit: [1] m/s, v_max of the assumed region.
      effective_mass: [1] kg, m_R along n (inf: rigid along n).
      body_region: [1] index of the region assumed.
      fault: [1] bitmask of FAULT_* causes.
      admittance_enable: [1] 1 while the contact reaction is admittance.

    Args:
      plant: a finalized MultibodyPlant holding the robot (the same body
        indices as the monitor's ``closest_body``).
      robot_instances: the ModelInstanceIndex list that is the robot.
      config: SafetySupervisorConfig.
      num_sensors: size of the ``sensor_fault`` input.
    """

    mode_names = MODE_NAMES

    def __init__(self, plant, robot_instances, config=None, num_sensors=1):
        super().__init__()
        config = validate_config(config or SafetySupervisorConfig())
        self._config = config
        self._plant = plant
        self._init_robot(plant, list(robot_instances))
        self._init_braking(plant, config)
        self._regions = RegionTable(config.body_regions)
        # Sensor origins as points on their bodies, one call per body.
        by_body = {}
        for name in config.sensor_frames:
            frame = _frame_by_name(plant, name)
            by_body.setdefault(frame.body().index(), []).append(
                frame.GetFixedPoseInBodyFrame().translation()
            )
        self._sensor_points = [
            (plant.get_body(b).body_frame(), np.array(p).T)
            for b, p in by_body.items()
        ]
        self._origin = np.zeros(3)
        self._no_velocity = np.zeros(0)
        self._no_sensors = np.zeros((3, 0))
        self._robot_constants = RobotConstants(
            self._v_index.astype(np.int64),
            self._free,
            self._velocity_limits,
            self._regions.transient_force,
            self._regions.quasi_static_force,
            self._regions.inverse_mass,
            self._regions.spring_constant,
            -1
            if config.unknown_body_region == "most_restrictive"
            else self._regions.index(config.unknown_body_region),
        )
        self._parameters = SeparationParameters(
            float(config.human_speed),
            float(config.intrusion_distance),
            float(config.leaf_size),
            float(config.detection_margin),
            float(config.depth_noise_a),
            float(config.depth_noise_b),
            float(config.depth_noise_z0),
            float(config.noise_sigmas),
            float(config.robot_position_uncertainty),
            float(config.max_sensor_range),
        )
        self._pair_kernel = compiled_pair_kernel(
            self._robot_constants, self._braking, self._parameters
        )
        self._skin_scales = np.asarray(
            config.skin_level_speeds_mm_s, float
        ) / float(config.skin_level_speeds_mm_s[0])
        self._scratch = declare_plant_scratch(self, plant)

        vector_inputs = (
            ("min_distance", 1),
            ("closest_points_W", 6),
            ("closest_body", 1),
            ("monitor_latency", 1),
            ("sensor_fault", num_sensors),
            ("unobserved_distance", 1),
            ("robot_state", self._nq + self._nv),
            ("nominal_velocity", self._nv),
            ("contact_detected", 1),
            ("contact_force_W", 3),
            ("body_region", 1),
            ("skin_level", 1),
        )
        self._in = {
            name: self.DeclareVectorInputPort(name, size)
            for name, size in vector_inputs
        }
        initial = np.full(_STATE_SIZE, np.nan)
        initial[[_SCALE, _MODE, _FAULT, _ADMITTANCE]] = (
            0,
            PROTECTIVE_STOP,
            0,
            0,
        )
        initial[[_LATCHED, _CLEAR_TIME]] = -1, 0
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Update
        )
        ticket = {self.discrete_state_ticket(self._state)}
        for name, index in (
            ("speed_scale", slice(_SCALE, _SCALE + 1)),
            ("mode", slice(_MODE, _MODE + 1)),
            ("s_p", slice(_S_P, _S_P + 1)),
            ("s_p_terms", _TERMS),
            ("reaction_time", slice(_T_R, _T_R + 1)),
            ("stopping_time", slice(_T_S, _T_S + 1)),
            ("separation", slice(_SEPARATION, _SEPARATION + 1)),
            ("v_toward_human", slice(_V_TOWARD, _V_TOWARD + 1)),
            ("v_pfl_limit", slice(_V_PFL, _V_PFL + 1)),
            ("effective_mass", slice(_M_R, _M_R + 1)),
            ("body_region", slice(_REGION, _REGION + 1)),
            ("fault", slice(_FAULT, _FAULT + 1)),
            ("admittance_enable", slice(_ADMITTANCE, _ADMITTANCE + 1)),
        ):
            size = index.stop - index.start
            self.DeclareVectorOutputPort(
                name,
                size,
                self._make_output(index),
                prerequisites_of_calc=ticket,
            )

    # -- construction helpers ---------------------------------------------

    def _init_robot(self, plant, instances):
        if not instances:
            raise ValueError("SafetySupervisor: robot_instances is empty")
        nq_all, nv_all = plant.num_positions(), plant.num_velocities()
        q_slot = np.full(nq_all, -1.0)
        v_slot = np.full(nv_all, -1.0)
        q_offset = v_offset = 0
        self._robot_bodies = {}  # BodyIndex (as float) → body
        for instance in instances:
            nq_i = plant.num_positions(instance)
            nv_i = plant.num_velocities(instance)
            plant.SetPositionsInArray(
                instance,
                np.arange(q_offset, q_offset + nq_i, dtype=float),
                q_slot,
            )
            plant.SetVelocitiesInArray(
                instance,
                np.arange(v_offset, v_offset + nv_i, dtype=float),
                v_slot,
            )
            q_offset += nq_i
            v_offset += nv_i
            for b in plant.GetBodyIndices(instance):
                self._robot_bodies[float(int(b))] = plant.get_body(b)
        self._nq, self._nv = q_offset, v_offset
        if self._nv == 0:
            raise ValueError("SafetySupervisor: the robot has no velocities")
        # Plant index of each robot-local position / velocity.
        self._q_index = np.argsort(np.where(q_slot >= 0, q_slot, np.inf))[
            : self._nq
        ]
        self._v_index = np.argsort(np.where(v_slot >= 0, v_slot, np.inf))[
            : self._nv
        ]
        self._q_default = plant.GetPositions(plant.CreateDefaultContext())
        # Robot-local velocity index of each 1-DoF joint, by name.
        local_of_plant = {int(p): k for k, p in enumerate(self._v_index)}
        self._joint_velocity = {}
        for instance in instances:
            for joint_index in plant.GetJointIndices(instance):
                joint = plant.get_joint(joint_index)
                if joint.num_velocities() == 1:
                    self._joint_velocity[joint.name()] = local_of_plant[
                        joint.velocity_start()
                    ]
        limits = plant.GetVelocityUpperLimits()[self._v_index]
        self._velocity_limits = limits
        self._world = plant.world_frame()

    def _joint_slot(self, name, field_name):
        if name not in self._joint_velocity:
            raise ConfigError(
                f"SafetySupervisorConfig.{field_name}: {name!r} is not a "
                f"1-DoF joint of the robot (joints: "
                f"{', '.join(sorted(self._joint_velocity))})"
            )
        return self._joint_velocity[name]

    def _init_braking(self, plant, config):
        locked = {
            self._joint_slot(n, "locked_joints") for n in config.locked_joints
        }
        self._free = np.array(
            [k for k in range(self._nv) if k not in locked], dtype=np.int64
        )
        if config.braking == "deceleration":
            a = np.full(self._nv, config.default_deceleration)
            for name, value in config.joint_decelerations.items():
                a[self._joint_slot(name, "joint_decelerations")] = value
            self._braking = deceleration_braking(a)
        else:
            tables = [None] * self._nv
            for table in config.stopping_tables:
                k = self._joint_slot(table.joint, "stopping_tables")
                tables[k] = table
            missing = [
                name
                for name, k in self._joint_velocity.items()
                if tables[k] is None
            ]
            if missing or any(t is None for t in tables):
                raise ConfigError(
                    "SafetySupervisorConfig.stopping_tables: no table for "
                    f"{', '.join(missing) or 'a multi-DoF joint'}"
                )
            if not np.all(np.isfinite(self._velocity_limits)) or np.any(
                self._velocity_limits <= 0
            ):
                raise ConfigError(
                    "SafetySupervisorConfig.stopping_tables: the plant's "
                    "velocity limits must be finite and > 0 (the tables' "
                    "speed fractions refer to them)"
                )
            self._braking = table_braking(
                [t.speed_fractions for t in tables],
                [t.stopping_times for t in tables],
                [t.stopping_distances for t in tables],
                self._velocity_limits,
            )

    def _make_output(self, index):
        def calc(context, output):
            output.SetFromVector(
                context.get_discrete_state(self._state).value()[index]
            )

        return calc

    @property
    def config(self):
        return self._config

    # -- the step -----------------------------------------------------------

    def _read(self, context, name):
        """The input's value (read-only), or None when it is unconnected."""
        port = self._in[name]
        if not port.HasValue(context):
            return None
        return port.EvalBasicVector(context).value()

    def _Update(self, context, discrete_state):
        old = context.get_discrete_state(self._state).value()
        new = np.full(_STATE_SIZE, np.nan)
        force = self._read(context, "contact_force_W")
        if force is not None:
            new[_FORCE] = math.sqrt(
                force[0] ** 2 + force[1] ** 2 + force[2] ** 2
            )
        if self._config.policy == "skin_table":
            raw_mode, scale, clear = self._skin_policy(context, new)
        else:
            raw_mode, scale, clear = self._ssm_pfl_policy(context, new)
        mode, scale = self._latch(old, new, raw_mode, scale, clear)
        new[_SCALE] = scale
        new[_MODE] = mode
        new[_ADMITTANCE] = float(
            mode == CONTACT_REACTION
            and self._config.contact_reaction == "admittance"
            and not self._force_above_clamping_limit(new)
        )
        discrete_state.set_value(self._state, new)

    def _force_above_clamping_limit(self, new):
        """The estimated force exceeds the quasi-static (clamping) limit of
        the assumed region (the lowest one without a region): admittance
        would keep pressing, so the reaction is a stop."""
        force = float(new[_FORCE])
        if not math.isfinite(force):
            return False
        limits = self._regions.quasi_static_force
        k = float(new[_REGION])
        limit = limits[int(k)] if math.isfinite(k) else limits.min()
        return force > limit

    def _latch(self, old, new, raw_mode, scale, clear):
        """Holds a stop until its cause has been gone for restart_delay.
        ``clear``: the skin policy's extra condition for ending a latch."""
        latched = int(old[_LATCHED])
        clear_time = old[_CLEAR_TIME]
        if raw_mode in _STOP_PRIORITY:
            if latched < 0 or (
                _STOP_PRIORITY[raw_mode] >= _STOP_PRIORITY[latched]
            ):
                latched = raw_mode
            new[_LATCHED], new[_CLEAR_TIME] = latched, 0.0
            return latched, 0.0
        if latched >= 0:
            clear_time = clear_time + self._config.period if clear else 0.0
            if clear_time < self._config.restart_delay - 1e-12:
                new[_LATCHED], new[_CLEAR_TIME] = latched, clear_time
                return latched, 0.0
        new[_LATCHED], new[_CLEAR_TIME] = -1, 0.0
        return raw_mode, scale

    def _contact(self, context):
        """(contact, detector connected): the observer's flag (NaN counts
        as a contact)."""
        detected = self._read(context, "contact_detected")
        if detected is None:
            return False, False
        return not (detected[0] == 0), True

    def _skin_policy(self, context, new):
        level = self._read(context, "skin_level")
        contact, _ = self._contact(context)
        new[_FAULT] = 0
        if level is None or not (np.isfinite(level[0])):
            new[_FAULT] = FAULT_SKIN
            return FAULT_STOP, 0.0, False
        k = int(round(level[0]))
        if not 0 <= k <= SKIN_CONTACT_LEVEL or abs(level[0] - k) > 1e-9:
            new[_FAULT] = FAULT_SKIN
            return FAULT_STOP, 0.0, False
        if k == SKIN_CONTACT_LEVEL or contact:
            return CONTACT_REACTION, 0.0, False
        clear = k <= self._config.skin_resume_level
        scale = float(self._skin_scales[k])
        return (SSM_FULL if k == 0 else SSM_REDUCED), scale, clear

    def _ssm_pfl_policy(self, context, new):
        config = self._config
        fault = 0
        # Monitor health.
        sensor_fault = self._read(context, "sensor_fault")
        if sensor_fault is None or not all_zero(sensor_fault):
            fault |= FAULT_SENSOR
        latency = self._read(context, "monitor_latency")
        if latency is None:
            latency = config.fallback_latency
        else:
            latency = float(latency[0])
            if not (0.0 <= latency <= config.max_latency):
                fault |= FAULT_LATENCY
                latency = config.max_latency
        t_r = latency + config.period + config.stop_response_time
        new[_T_R] = t_r
        skin = self._read(context, "skin_level")
        skin_contact = False
        if skin is not None:
            if not 0 <= skin[0] <= 7:  # NaN fails too
                fault |= FAULT_SKIN
            else:
                skin_contact = round(skin[0]) == SKIN_CONTACT_LEVEL
        contact, have_detector = self._contact(context)
        contact = contact or skin_contact

        # Robot state.
        x = self._read(context, "robot_state")
        v_nom = self._read(context, "nominal_velocity")
        if (
            x is None
            or not all_finite(x)
            or (v_nom is not None and not all_finite(v_nom))
        ):
            fault |= FAULT_ROBOT_STATE
        # Monitor distance.
        d = self._read(context, "min_distance")
        points = self._read(context, "closest_points_W")
        body = self._read(context, "closest_body")
        d = math.nan if d is None else float(d[0])
        have_pair = (
            points is not None
            and body is not None
            and math.isfinite(d)
            and all_finite(points)
            and body[0] in self._robot_bodies
        )
        if not (d >= 0.0) or (math.isfinite(d) and not have_pair):
            fault |= FAULT_DISTANCE
        if fault & (FAULT_ROBOT_STATE | FAULT_DISTANCE):
            new[_FAULT] = fault
            return (CONTACT_REACTION if contact else FAULT_STOP), 0.0, False

        q, v = x[: self._nq], x[self._nq :]
        new[_SEPARATION] = d
        if have_pair:
            scale_ssm, scale_pfl, s_p = self._closest_pair_limits(
                context,
                q,
                v,
                v_nom,
                points,
                self._robot_bodies[body[0]],
                d,
                t_r,
                have_detector,
                new,
            )
        else:
            # No obstacle in the close range: nothing to keep away from.
            scale_ssm, scale_pfl = 1.0, 0.0
            s_p = self._stopped_separation(v, t_r, new)
        d_unobserved = self._read(context, "unobserved_distance")
        d_unobserved = 0.0 if d_unobserved is None else d_unobserved[0]
        if config.blind_spot_rule == "stop" and not (d_unobserved >= s_p):
            fault |= FAULT_BLIND_SPOT
        new[_FAULT] = fault
        if contact:
            return CONTACT_REACTION, 0.0, False
        if fault:
            return FAULT_STOP, 0.0, False
        if scale_ssm >= 1.0:
            return SSM_FULL, 1.0, True
        if scale_ssm >= scale_pfl and scale_ssm > 0.0:
            return SSM_REDUCED, scale_ssm, True
        if scale_pfl > 0.0:
            return PFL, scale_pfl, True
        return PROTECTIVE_STOP, 0.0, True

    def _stopped_separation(self, v, t_r, new):
        """Without a closest pair: S_p without the robot's motion towards
        the person, for the blind-spot test."""
        s_p, t_s = stopped_separation(self._braking, self._parameters, v, t_r)
        new[_T_S] = t_s
        return s_p

    def _closest_pair_limits(
        self, context, q, v, v_nom, points, body, d, t_r, have_detector, new
    ):
        """(SSM scale, PFL scale, S_p) at the closest pair; records the
        numbers behind them in ``new``."""
        scratch = self._scratch.Eval(context)
        plant, plant_context = scratch.plant, scratch.context
        q_full = self._q_default.copy()
        q_full[self._q_index] = q
        plant.SetPositions(plant_context, q_full)
        p_WS = [
            plant.CalcPointsPositions(plant_context, frame, p_FS, self._world)
            for frame, p_FS in self._sensor_points
        ]
        region = self._read(context, "body_region")
        region = (
            int(region[0])
            if region is not None and math.isfinite(region[0])
            else -1
        )
        limits = self._pair_kernel(
            self._robot_constants,
            self._braking,
            self._parameters,
            pair_inputs(
                plant.CalcJacobianSpatialVelocity(
                    plant_context,
                    JacobianWrtVariable.kV,
                    body.body_frame(),
                    self._origin,
                    self._world,
                    self._world,
                ),
                plant.EvalBodyPoseInWorld(plant_context, body).translation(),
                plant.CalcMassMatrix(plant_context),
                v,
                self._no_velocity if v_nom is None else v_nom,
                points[:3],
                points[3:],
                self._no_sensors
                if not p_WS
                else p_WS[0]
                if len(p_WS) == 1
                else np.hstack(p_WS),
                d,
                t_r,
                region,
                have_detector,
            ),
        )
        terms = limits[:6]  # S_h, S_r, S_s, C, Z_d, Z_r
        s_p = sum(terms)
        new[_S_P] = s_p
        new[_TERMS] = terms
        new[_T_S] = limits.stopping_time
        new[_V_TOWARD] = limits.v_toward
        new[_M_R] = (
            1.0 / limits.inverse_mass if limits.inverse_mass > 0 else np.inf
        )
        new[_REGION] = limits.region
        new[_V_PFL] = limits.v_pfl
        return limits.scale_ssm, limits.scale_pfl, s_p


def _frame_by_name(plant, name):
    if "::" in name:
        instance_name, frame_name = name.split("::", 1)
        if not plant.HasModelInstanceNamed(instance_name):
            raise ConfigError(
                f"SafetySupervisorConfig.sensor_frames: no model instance "
                f"{instance_name!r} (in {name!r})"
            )
        instance = plant.GetModelInstanceByName(instance_name)
        if not plant.HasFrameNamed(frame_name, instance):
            raise ConfigError(
                f"SafetySupervisorConfig.sensor_frames: no frame "
                f"{frame_name!r} in {instance_name!r}"
            )
        return plant.GetFrameByName(frame_name, instance)
    if not plant.HasFrameNamed(name):
        raise ConfigError(
            f"SafetySupervisorConfig.sensor_frames: no frame {name!r}"
        )
    return plant.GetFrameByName(name)
