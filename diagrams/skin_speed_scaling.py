"""Skin speed scaling: the IRB 140 slows level by level as a hand approaches
its proximity/contact skin, stops on contact and resumes (seed §4, Table 1,
Figure 11).

Reads top to bottom like the experiment:

1. The IRB 140 (kinematic) follows a closed TCP path at the speed the scaler
   commands (:mod:`closerange.systems.skin.tcp_path`). The path moves the wrist
   joints, so
   the forearm carrying the skin stays where the hand can reach it.
2. The skin on the forearm (:mod:`closerange.systems.skin.proximity_skin`) sees
the human's
   right hand; its modules send their 7 readings in frames over the
   daisy-chained SPI bus to the master
   (:mod:`closerange.systems.skin.skin_bus`).
3. The HostPC classifies the readings into safety levels 0–7
   (:mod:`closerange.systems.skin.safety_levels`); the interfacing module puts
   the level on
   three digital lines in Gray code, each line with its own delay; the
   robot decodes them. For comparison the same levels also go over three
   natural-binary lines with the same skews (logged, not used).
4. The speed scaler (:mod:`closerange.systems.skin.speed_scaler`) turns the
decoded level
   into the jerk-limited path speed.
5. The hand is scripted by its distance to the skin (signed distance of the
   hand's collision geometry to the skin support, solved at build time):
   it approaches in steps through every level, touches, withdraws, and
   later slaps onto the skin quickly from afar.

``speed_policy: supervisor`` replaces step 4 with the safety supervisor of
:mod:`closerange.systems.supervisor.safety_supervisor`: its speed scale is
the rate of the path's time (a time-scaled copy of the same closed path at
level 0's speed). With ``supervisor.policy: skin_table`` it reads the same
decoded level (Table 1 through the supervisor's interface); with
``ssm_pfl`` it runs speed and separation monitoring and power and force
limiting on the true robot–person distance (an ideal separation monitor:
the cell has no 3-D sensing), with the skin's contact as the contact
detector.
"""

import dataclasses
import json

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Gain,
    Saturation,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScenarioBase
from closerange.diagrams.scene import add_kinematic_scene, model_instance
from closerange.systems.common.config import choice, require
from closerange.systems.distance.true_distance import GroundTruthDistance
from closerange.systems.skin.proximity_skin import (
    ProximitySkin,
    ProximitySkinConfig,
)
from closerange.systems.skin.safety_levels import (
    TABLE1_TCP_SPEED,
    SafetyLevelClassifier,
    SafetyLevelConfig,
    SafetyLineDecoder,
    SafetyLineEncoder,
    SafetyLinesConfig,
)
from closerange.systems.skin.skin_bus import (
    SkinBusConfig,
    SkinBusDecoder,
    SkinBusEncoder,
)
from closerange.systems.skin.skin_meshcat import SkinMeshcatVisualizer
from closerange.systems.skin.speed_scaler import (
    SpeedScaler,
    SpeedScalerConfig,
    jerk_limited_stopping_distance,
)
from closerange.systems.skin.tcp_path import (
    TcpPathConfig,
    TcpPathFollower,
    TcpSpeedMeter,
    TcpSpeedMeterConfig,
)
from closerange.systems.supervisor.body_region_label import (
    BodyRegionLabel,
    BodyRegionLabelConfig,
)
from closerange.systems.supervisor.body_regions import HumanRegionMap
from closerange.systems.supervisor.person_truth import (
    PersonTruth,
    PersonTruthConfig,
)
from closerange.systems.supervisor.safety_supervisor import (
    MODE_NAMES,
    SafetySupervisor,
    SafetySupervisorConfig,
)
from closerange.systems.supervisor.time_scaled_path import (
    TimeScaledPath,
    TimeScaledPathConfig,
)


@dataclasses.dataclass
class DistanceKeyframe:
    """Hand–skin signed distance [m] (negative: pressing in) at a time [s]."""

    time: float = 0.0
    distance: float = 0.3


@dataclasses.dataclass
class HandApproach:
    """The human's scripted reach, by hand–skin distance.

    The human stands in ``pose`` (joint name → position, SI). For each
    keyframe, the joint ``approach_joint`` (any 1-DoF joint: a base
    translation, a shoulder) is solved at build time by bisection so that
    the signed distance between the body ``hand_body``'s collision geometry
    and the robot's collision geometry named ``skin_geometry`` is the
    keyframe's distance.
    """

    pose: dict[str, float] = dataclasses.field(default_factory=dict)
    approach_joint: str = "human_y"
    #: The approach joint's search interval [m or rad], far end first; the
    #: hand–skin distance must be monotonic over it.
    approach_range: list[float] = dataclasses.field(
        default_factory=lambda: [-1.5, 0.0]
    )
    hand_body: str = "hand_r"
    skin_geometry: str = "skin_support"
    keyframes: list[DistanceKeyframe] = dataclasses.field(default_factory=list)

    def validate(self):
        require(
            len(self.approach_range) == 2,
            self,
            "approach_range",
            "must be [far, near] [m]",
        )
        times = [k.time for k in self.keyframes]
        require(
            len(times) >= 2 and all(b > a for a, b in zip(times, times[1:])),
            self,
            "keyframes",
            "needs >= 2 keyframes, times increasing",
        )


@dataclasses.dataclass
class Scenario(ScenarioBase):
    """Skin speed-scaling scenario (seed §4.3)."""

    robot_instance: str = "abb_irb140"
    human_instance: str = "human"
    #: The closed joint-space path of the robot and its TCP.
    path: TcpPathConfig = dataclasses.field(default_factory=TcpPathConfig)
    skin: ProximitySkinConfig = dataclasses.field(
        default_factory=ProximitySkinConfig
    )
    bus: SkinBusConfig = dataclasses.field(default_factory=SkinBusConfig)
    levels: SafetyLevelConfig = dataclasses.field(
        default_factory=SafetyLevelConfig
    )
    lines: SafetyLinesConfig = dataclasses.field(
        default_factory=SafetyLinesConfig
    )
    scaler: SpeedScalerConfig = dataclasses.field(
        default_factory=SpeedScalerConfig
    )
    hand: HandApproach = dataclasses.field(default_factory=HandApproach)
    #: Sampling period of the measured TCP speed [s].
    meter_period: float = 0.001
    #: Steady state: the target speed held (and reached) for at least this
    #: long [s] before a level's speed is compared with Table 1.
    steady_state_min_duration: float = 0.2
    #: What sets the path speed: ``seed_table`` (the level through the
    #: jerk-limited speed scaler, the seed's experiment) or ``supervisor``
    #: (the SafetySupervisor's speed scale; see the module docstring).
    speed_policy: str = choice("seed_table", "supervisor")
    #: The supervisor (``speed_policy: supervisor``).
    supervisor: SafetySupervisorConfig = dataclasses.field(
        default_factory=SafetySupervisorConfig
    )
    #: The time-scaled path the supervisor drives (period, rise rate).
    supervised_path: TimeScaledPathConfig = dataclasses.field(
        default_factory=lambda: TimeScaledPathConfig(loop=True)
    )

    def validate(self):
        super().validate()
        require(self.meter_period > 0, self, "meter_period", "must be > 0 s")


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance, scenario.human_instance],
    )
    plant = scene.plant
    robot = model_instance(plant, scenario.robot_instance)
    human = model_instance(plant, scenario.human_instance)
    query = scene.query_output_port()

    # 1. The robot on its path at the commanded speed.
    follower = builder.AddSystem(TcpPathFollower(plant, robot, scenario.path))
    follower.set_name("tcp_path")
    supervised = scenario.speed_policy == "supervisor"
    if not supervised:
        builder.Connect(
            follower.GetOutputPort("positions"),
            scene.position_input(scenario.robot_instance),
        )
    meter = builder.AddSystem(
        TcpSpeedMeter(
            plant,
            robot,
            TcpSpeedMeterConfig(
                tcp_frame=scenario.path.tcp_frame,
                p_FoTcp_F=scenario.path.p_FoTcp_F,
                period=scenario.meter_period,
            ),
        )
    )
    meter.set_name("tcp_speed_meter")
    builder.Connect(query, meter.GetInputPort("query_object"))

    # 2. The skin and its bus.
    skin_config = dataclasses.replace(
        scenario.skin, random_seed=scenario.random_seed
    )
    skin = builder.AddSystem(ProximitySkin(plant, skin_config, robot))
    skin.set_name("proximity_skin")
    builder.Connect(query, skin.GetInputPort("query_object"))
    bus_config = dataclasses.replace(
        scenario.bus, random_seed=scenario.random_seed + 1
    )
    bus_out = builder.AddSystem(SkinBusEncoder(bus_config))
    bus_out.set_name("skin_modules")
    bus_in = builder.AddSystem(SkinBusDecoder(bus_config))
    bus_in.set_name("skin_master")
    builder.Connect(
        skin.GetOutputPort("adc_counts"), bus_out.GetInputPort("adc_counts")
    )
    builder.Connect(
        bus_out.GetOutputPort("bus_bytes"), bus_in.GetInputPort("bus_bytes")
    )

    # 3. Safety levels, Gray-coded lines with skew, robot-side decoder.
    classifier = builder.AddSystem(
        SafetyLevelClassifier(
            scenario.levels,
            skin.detector_indices,
            skin.force_indices,
            force_rest_voltages=skin_config.force_rest_voltage,
            num_elements=skin.GetOutputPort("adc_counts").size(),
        )
    )
    classifier.set_name("host_pc_levels")
    builder.Connect(
        bus_in.GetOutputPort("skin_voltages"),
        classifier.GetInputPort("skin_voltages"),
    )
    builder.Connect(
        bus_in.GetOutputPort("skin_fault"),
        classifier.GetInputPort("skin_fault"),
    )
    lines = builder.AddSystem(SafetyLineEncoder(scenario.lines))
    lines.set_name("interface_lines")
    decoder = builder.AddSystem(SafetyLineDecoder(scenario.lines))
    decoder.set_name("robot_digital_inputs")
    builder.Connect(
        classifier.GetOutputPort("safety_level"),
        lines.GetInputPort("safety_level"),
    )
    builder.Connect(
        lines.GetOutputPort("lines"), decoder.GetInputPort("lines")
    )
    other_code = "binary" if scenario.lines.code == "gray" else "gray"
    other_lines = dataclasses.replace(scenario.lines, code=other_code)
    compare_lines = builder.AddSystem(SafetyLineEncoder(other_lines))
    compare_lines.set_name(f"{other_code}_lines_for_comparison")
    compare_decoder = builder.AddSystem(SafetyLineDecoder(other_lines))
    builder.Connect(
        classifier.GetOutputPort("safety_level"),
        compare_lines.GetInputPort("safety_level"),
    )
    builder.Connect(
        compare_lines.GetOutputPort("lines"),
        compare_decoder.GetInputPort("lines"),
    )

    # 4. The speed scaler drives the path (or the supervisor: below).
    if not supervised:
        scaler = builder.AddSystem(
            SpeedScaler(scenario.scaler, start_stopped=True)
        )
        scaler.set_name("speed_scaler")
        builder.Connect(
            decoder.GetOutputPort("safety_level"),
            scaler.GetInputPort("safety_level"),
        )
        builder.Connect(
            scaler.GetOutputPort("path_position"),
            follower.GetInputPort("path_position"),
        )

    # 5. The hand, scripted by its distance to the skin.
    hand_trajectory, hand_solution = hand_approach_trajectory(
        scene, robot, human, follower.positions_at(0.0), scenario.hand
    )
    hand_source = builder.AddSystem(
        TrajectorySource(
            hand_trajectory,
            output_derivative_order=0,
            zero_derivatives_beyond_limits=True,
        )
    )
    hand_source.set_name("human_motion")
    builder.Connect(
        hand_source.get_output_port(),
        scene.position_input(scenario.human_instance),
    )
    hand_distance = builder.AddSystem(
        GroundTruthDistance(plant, [robot], [human])
    )
    hand_distance.set_name("hand_skin_distance")
    builder.Connect(query, hand_distance.get_input_port())

    MeshcatVisualizer.AddToBuilder(
        builder,
        scene.scene_graph,
        meshcat,
        MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"),
    )
    taxels = builder.AddSystem(
        SkinMeshcatVisualizer(meshcat, skin, skin_config.force_rest_voltage)
    )
    taxels.set_name("skin_taxels_meshcat")
    builder.Connect(query, taxels.GetInputPort("query_object"))
    builder.Connect(
        bus_in.GetOutputPort("skin_voltages"),
        taxels.GetInputPort("element_voltages"),
    )

    if supervised:
        return _build_supervised(
            builder,
            scene,
            scenario,
            follower,
            decoder,
            classifier,
            {
                "safety_level": decoder.GetOutputPort("safety_level"),
                "proximity_signal": classifier.GetOutputPort(
                    "proximity_signal"
                ),
                "contact": classifier.GetOutputPort("contact"),
                "tcp_speed_measured": meter.GetOutputPort("tcp_speed"),
                "p_WTcp": meter.GetOutputPort("p_WTcp"),
                "hand_skin_distance": hand_distance.GetOutputPort(
                    "min_distance"
                ),
                "contact_force": skin.GetOutputPort("contact_force"),
            },
        )
    signals = {
        "safety_level": decoder.GetOutputPort("safety_level"),
        "safety_level_sent": classifier.GetOutputPort("safety_level"),
        f"safety_level_{other_code}": compare_decoder.GetOutputPort(
            "safety_level"
        ),
        "lines": lines.GetOutputPort("lines"),
        "proximity_signal": classifier.GetOutputPort("proximity_signal"),
        "contact": classifier.GetOutputPort("contact"),
        "skin_fault": classifier.GetOutputPort("fault"),
        "tcp_speed_commanded": scaler.GetOutputPort("path_speed"),
        "tcp_acceleration_commanded": scaler.GetOutputPort(
            "path_acceleration"
        ),
        "target_speed": scaler.GetOutputPort("target_speed"),
        "stopped": scaler.GetOutputPort("stopped"),
        "path_position": scaler.GetOutputPort("path_position"),
        "tcp_speed_measured": meter.GetOutputPort("tcp_speed"),
        "tcp_acceleration_measured": meter.GetOutputPort("tcp_acceleration"),
        "tcp_jerk_measured": meter.GetOutputPort("tcp_jerk"),
        "p_WTcp": meter.GetOutputPort("p_WTcp"),
        "hand_skin_distance": hand_distance.GetOutputPort("min_distance"),
        "contact_force": skin.GetOutputPort("contact_force"),
    }

    def finish(simulator, root_context, out_dir):
        from closerange.diagrams.runner import collect_log

        log = collect_log(built, root_context)
        extra = {"contact_force_max": contact_force_max(log)}
        log.update(extra)
        evidence = compute_evidence(log, scenario)
        evidence["hand_approach_joint_values"] = hand_solution
        (out_dir / "evidence.json").write_text(json.dumps(evidence, indent=2))
        extra.update(
            (key, np.asarray(value))
            for key, value in evidence_arrays(evidence).items()
        )
        return extra

    built = BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=lambda log, out: plot(log, out, scenario),
        finish=finish,
        keep_alive=[plant],
    )
    return built


def contact_force_max(log):
    """(T, 1) largest silicone pad force [N] over the skin per sample."""
    return log["contact_force"].max(axis=1, keepdims=True)


def _build_supervised(
    builder, scene, scenario, follower, decoder, classifier, signals
):
    """Step 4 with the safety supervisor: the path at level 0's speed,
    time-scaled by the supervisor's speed scale."""
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    config = scenario.supervisor
    v0 = scenario.scaler.level_speeds_mm_s[0] * 1e-3  # [m/s]
    duration = follower.path_length / v0
    times = np.linspace(0.0, duration, 401)
    task = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, follower.positions_at(times * v0).T, True
    )
    path = builder.AddNamedSystem(
        "supervised_path", TimeScaledPath(task, scenario.supervised_path)
    )
    builder.Connect(
        path.GetOutputPort("position"),
        scene.position_input(scenario.robot_instance),
    )
    supervisor = builder.AddNamedSystem(
        "safety_supervisor", SafetySupervisor(plant, [robot], config)
    )
    sources = {
        "robot_state": path.GetOutputPort("state"),
        "nominal_velocity": path.GetOutputPort("nominal_velocity"),
        "skin_level": decoder.GetOutputPort("safety_level"),
        "contact_detected": classifier.GetOutputPort("contact"),
    }
    if config.policy == "ssm_pfl":
        # The ideal separation monitor: the true robot–person distance
        # (0 while they touch), its pair and body, no sensor fault.
        region_map = HumanRegionMap(human_instance=scenario.human_instance)
        truth = builder.AddNamedSystem(
            "ideal_separation_monitor",
            PersonTruth(
                plant,
                inspector,
                [robot],
                PersonTruthConfig(region_map=region_map),
                config.body_regions,
            ),
        )
        builder.Connect(
            scene.query_output_port(), truth.GetInputPort("query_object")
        )
        clamp = builder.AddSystem(Saturation([0.0], [np.inf]))
        builder.Connect(
            truth.GetOutputPort("separation"), clamp.get_input_port()
        )
        label = builder.AddNamedSystem(
            "body_region_label",
            BodyRegionLabel(
                plant,
                inspector,
                BodyRegionLabelConfig(region_map=region_map),
                config.body_regions,
            ),
        )
        builder.Connect(
            scene.query_output_port(), label.GetInputPort("query_object")
        )
        builder.Connect(
            truth.GetOutputPort("closest_points_W"),
            label.GetInputPort("closest_points_W"),
        )
        no_fault = builder.AddSystem(ConstantVectorSource([0.0]))
        # The true distance observes all of the scene: no unobserved space.
        all_observed = builder.AddSystem(ConstantVectorSource([np.inf]))
        sources |= {
            "min_distance": clamp.get_output_port(),
            "closest_points_W": truth.GetOutputPort("closest_points_W"),
            "closest_body": truth.GetOutputPort("robot_body"),
            "sensor_fault": no_fault.get_output_port(),
            "unobserved_distance": all_observed.get_output_port(),
            "body_region": label.GetOutputPort("body_region"),
        }
    for name, port in sources.items():
        builder.Connect(port, supervisor.GetInputPort(name))
    builder.Connect(
        supervisor.GetOutputPort("speed_scale"),
        path.GetInputPort("speed_scale"),
    )
    commanded = builder.AddSystem(Gain(v0, 1))
    builder.Connect(
        path.GetOutputPort("applied_scale"), commanded.get_input_port()
    )
    signals = dict(signals)
    signals |= {
        "tcp_speed_commanded": commanded.get_output_port(),
        "path_time": path.GetOutputPort("path_time"),
        "cycles": path.GetOutputPort("cycles"),
    }
    for name in (
        "speed_scale",
        "mode",
        "s_p",
        "separation",
        "v_toward_human",
        "v_pfl_limit",
        "fault",
    ):
        signals[name] = supervisor.GetOutputPort(name)

    def finish(simulator, root_context, out_dir):
        from closerange.diagrams.supervised_cell import unsupervised_progress

        unsupervised = unsupervised_progress(
            task, scenario.supervised_path, root_context.get_time()
        )
        return {
            "mode_names": np.array(MODE_NAMES),
            "task_duration": np.array([duration]),
            "unsupervised_progress": np.array([unsupervised]),
        }

    return BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=lambda log, out: plot_supervised(log, out, scenario),
        finish=finish,
        keep_alive=[plant],
    )


# --------------------------------------------------------------------------
# The hand's approach, solved at build time.


def _static_query(scene, q_full):
    """A QueryObject of the scene posed at ``q_full`` (build time)."""
    to_pose_context = scene.to_pose.CreateDefaultContext()
    scene.to_pose.get_input_port().FixValue(to_pose_context, q_full)
    scene_graph_context = scene.scene_graph.CreateDefaultContext()
    scene.scene_graph.get_source_pose_port(
        scene.plant.get_source_id()
    ).FixValue(
        scene_graph_context,
        scene.to_pose.get_output_port().Eval(to_pose_context),
    )
    return scene.scene_graph.get_query_output_port().Eval(scene_graph_context)


def hand_approach_trajectory(scene, robot, human, q_robot, approach):
    """(PiecewisePolynomial of the human's positions, {time: joint value})
    realising the distance keyframes by bisection on the approach joint."""
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    hand_ids = plant.GetCollisionGeometriesForBody(
        plant.GetBodyByName(approach.hand_body, human)
    )
    skin_ids = [
        g
        for i in plant.GetBodyIndices(robot)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(i))
        if inspector.GetName(g).split("::")[-1] == approach.skin_geometry
    ]
    if not hand_ids or len(skin_ids) != 1:
        raise ValueError(
            f"HandApproach: need collision geometry on body "
            f"{approach.hand_body!r} and one robot geometry named "
            f"{approach.skin_geometry!r} (found {len(skin_ids)})"
        )
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot, q_robot)
    for name, value in approach.pose.items():
        _set_joint(plant, context, human, name, value)
    plant.GetJointByName(approach.approach_joint, human)  # raises if absent

    def distance_at(x):
        _set_joint(plant, context, human, approach.approach_joint, x)
        query = _static_query(scene, plant.GetPositions(context))
        return min(
            query.ComputeSignedDistancePairClosestPoints(
                h, skin_ids[0]
            ).distance
            for h in hand_ids
        )

    far, near = approach.approach_range
    d_far, d_near = distance_at(far), distance_at(near)
    solution = {}
    columns = []
    for keyframe in approach.keyframes:
        target = keyframe.distance
        if not (min(d_far, d_near) <= target <= max(d_far, d_near)):
            raise ValueError(
                f"HandApproach keyframe t = {keyframe.time}: distance "
                f"{target} m is outside [{d_near:.3f}, {d_far:.3f}] m reached "
                f"over approach_range {approach.approach_range}"
            )
        lo, hi = far, near
        for _ in range(60):  # bisection to ~1e-15 of the range
            mid = 0.5 * (lo + hi)
            if (distance_at(mid) - target) * (d_far - target) > 0:
                lo = mid
            else:
                hi = mid
        x = 0.5 * (lo + hi)
        solution[f"{keyframe.time:g}"] = x
        _set_joint(plant, context, human, approach.approach_joint, x)
        columns.append(plant.GetPositions(context, human).copy())
    times = np.array([k.time for k in approach.keyframes])
    trajectory = (
        PiecewisePolynomial.FirstOrderHold(times, np.column_stack(columns))
        if len(times) < 3
        else PiecewisePolynomial.CubicShapePreserving(
            times, np.column_stack(columns), zero_end_point_derivatives=True
        )
    )
    return trajectory, solution


def _set_joint(plant, context, instance, name, value):
    joint = plant.GetJointByName(name, instance)
    if joint.num_positions() != 1:
        raise ValueError(
            f"joint {name!r} has {joint.num_positions()} "
            "positions; HandApproach takes 1-DoF joints"
        )
    q = plant.GetPositions(context)
    q[joint.position_start()] = value
    plant.SetPositions(context, q)


# --------------------------------------------------------------------------
# Evidence: steady-state speeds, limits, stopping distances.


def _segments(mask):
    """(start, stop) index pairs of the True runs of ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]))


def compute_evidence(log, scenario):
    t = log["t"]
    dt = float(np.median(np.diff(t)))
    level = log["safety_level"][:, 0]
    v_cmd = log["tcp_speed_commanded"][:, 0]
    a_cmd = log["tcp_acceleration_commanded"][:, 0]
    v_meas = log["tcp_speed_measured"][:, 0]
    target = log["target_speed"][:, 0]
    stopped = log["stopped"][:, 0]
    config = scenario.scaler
    table = np.asarray(config.level_speeds_mm_s) * 1e-3

    # Steady state per level: the commanded speed equals the target and the
    # level is unchanged for at least `steady_state_min_duration`.
    steady = []
    at_target = (np.abs(v_cmd - target) < 1e-9) & (np.abs(a_cmd) < 1e-9)
    for lv in range(8):
        mask = at_target & (level == lv) & np.isfinite(v_meas)
        if lv < 7:
            mask &= stopped == 0
        best = None
        for start, stop in _segments(mask):
            # Skip the meter's lag (a few samples) at the segment start.
            start = start + int(np.ceil(3 * scenario.meter_period / dt))
            if (stop - start) * dt >= scenario.steady_state_min_duration:
                if best is None or stop - start > best[1] - best[0]:
                    best = (start, stop)
        if best is None:
            continue
        start, stop = best
        measured = float(np.mean(v_meas[start:stop]))
        worst = float(np.max(np.abs(v_meas[start:stop] - table[lv])))
        steady.append(
            {
                "level": lv,
                "t_start": float(t[start]),
                "t_stop": float(t[stop - 1]),
                "table_speed_mm_s": float(table[lv] * 1e3),
                "measured_mean_mm_s": measured * 1e3,
                "measured_worst_deviation_mm_s": worst * 1e3,
                "relative_error": (
                    abs(measured - table[lv]) / table[lv]
                    if table[lv] > 0
                    else None
                ),
                "within_2_percent": bool(
                    abs(measured - table[lv]) <= 0.02 * table[lv] + 1e-9
                ),
                "abs_error_mm_s": abs(measured - table[lv]) * 1e3,
            }
        )

    # Limits: commanded acceleration and jerk (finite differences of the
    # logged s̈), and the measured ones (differences of the measured speed
    # over 5 ms windows), separately while running and while the contact
    # stop is latched (which has its own limits).
    jerk_cmd = np.concatenate([[0.0], np.diff(a_cmd) / dt])
    window = max(1, int(round(0.005 / dt)))
    v_filled = np.where(np.isfinite(v_meas), v_meas, 0.0)
    a_meas = np.full_like(v_filled, np.nan)
    a_meas[window:] = (v_filled[window:] - v_filled[:-window]) / (window * dt)
    j_meas = np.full_like(v_filled, np.nan)
    j_meas[window:] = (a_meas[window:] - a_meas[:-window]) / (window * dt)
    valid = np.arange(len(t)) >= 3 * window + 4  # meter and windows filled
    # A step belongs to the stop phase if the latch was set at its start or
    # end (the release step may still brake with the stop limits).
    in_stop = (stopped > 0) | (np.concatenate([[0.0], stopped[:-1]]) > 0)
    # Measured windows spanning a phase change are attributed to the stop.
    in_stop_window = (
        np.convolve(in_stop.astype(float), np.ones(2 * window + 1), "same") > 0
    )
    limits = {}
    for phase, mask, mask_meas, a_lim, j_lim in (
        (
            "running",
            ~in_stop,
            ~in_stop_window & valid,
            config.max_acceleration,
            config.max_jerk,
        ),
        (
            "contact_stop",
            in_stop,
            in_stop_window & valid,
            config.stop_max_acceleration,
            config.stop_max_jerk,
        ),
    ):
        entry = {"acceleration_limit": a_lim, "jerk_limit": j_lim}
        if np.any(mask):
            entry["max_abs_acceleration_commanded"] = float(
                np.max(np.abs(a_cmd[mask]))
            )
            entry["max_abs_jerk_commanded"] = float(
                np.max(np.abs(jerk_cmd[mask]))
            )
        if np.any(mask_meas):
            entry["max_abs_acceleration_measured_5ms"] = float(
                np.nanmax(np.abs(a_meas[mask_meas]))
            )
            entry["max_abs_jerk_measured_5ms"] = float(
                np.nanmax(np.abs(j_meas[mask_meas]))
            )
        # Commanded: exact samples of ruckig's profile, 1e-9 relative slack.
        entry["commanded_within_limits"] = bool(
            entry.get("max_abs_acceleration_commanded", 0)
            <= a_lim * (1 + 1e-9)
            and entry.get("max_abs_jerk_commanded", 0) <= j_lim * (1 + 1e-6)
        )
        limits[phase] = entry

    # Stops: from the first sample with force on the skin (ground truth)
    # to rest. Allowed: the distance travelled during the detection latency
    # at the running limits, plus a jerk-limited stop from the state reached
    # (first the acceleration is ramped to 0, then the zero-acceleration
    # stop of jerk_limited_stopping_distance): a feasible profile, so an
    # upper bound of ruckig's time-optimal one.
    force = log["contact_force_max"][:, 0]
    latency = (
        scenario.skin.period
        + scenario.bus.period
        + scenario.levels.period
        + max(scenario.lines.line_delays)
        + scenario.lines.period
        + config.period
    )
    s = log["path_position"][:, 0]
    p = log["p_WTcp"]

    def allowed_stop(v0, a0):
        a_max, j_max = config.max_acceleration, config.max_jerk
        v_latency = v0 + max(a0, 0) * latency + 0.5 * j_max * latency**2
        a_latency = min(max(a0, 0) + j_max * latency, a_max)
        d = latency * v_latency
        ramp = a_latency / config.stop_max_jerk
        v_ramp = v_latency + a_latency**2 / (2 * config.stop_max_jerk)
        d += v_ramp * ramp
        return d + jerk_limited_stopping_distance(
            v_ramp, config.stop_max_acceleration, config.stop_max_jerk
        )

    stops = []
    for start, stop in _segments(force > 0):
        at_rest = np.nonzero(v_cmd[start:] <= 1e-12)[0]
        rest = start + int(at_rest[0]) if at_rest.size else len(t) - 1
        v0, a0 = float(v_cmd[start]), float(a_cmd[start])
        allowed = allowed_stop(v0, a0)
        finite = np.all(np.isfinite(p[start : rest + 1]), axis=1)
        p_segment = p[start : rest + 1][finite]
        measured_path = float(
            np.sum(np.linalg.norm(np.diff(p_segment, axis=0), axis=1))
        )
        stops.append(
            {
                "t_contact": float(t[start]),
                "t_rest": float(t[rest]),
                "speed_at_contact_mm_s": v0 * 1e3,
                "acceleration_at_contact": a0,
                "stop_distance_commanded_mm": float(s[rest] - s[start]) * 1e3,
                "stop_distance_measured_mm": measured_path * 1e3,
                "stop_distance_allowed_mm": allowed * 1e3,
                "within_allowed": bool(
                    max(measured_path, s[rest] - s[start]) <= allowed
                ),
                "latency_bound_s": latency,
            }
        )
    # Worst case the limits allow from full speed (no slowing before).
    worst = allowed_stop(float(table[0]), 0.0)

    binary_key = [
        k for k in log if k in ("safety_level_binary", "safety_level_gray")
    ]
    sent = log["safety_level_sent"][:, 0]
    transients = {}
    for key in ["safety_level"] + binary_key:
        decoded = log[key][:, 0]
        # A decoded sample is "wrong" when it is neither the level sent now
        # nor the one sent max-delay earlier.
        lag = int(
            np.ceil(
                (max(scenario.lines.line_delays) + 2 * scenario.lines.period)
                / dt
            )
        )
        # Levels sent within the last `lag` samples, as (T, lag + 1).
        padded = np.concatenate([np.full(lag, sent[0]), sent])
        recent = np.lib.stride_tricks.sliding_window_view(padded, lag + 1)
        wrong = int(np.sum(~np.any(recent == decoded[:, None], axis=1)))
        transients[key] = {"samples_not_old_or_new_level": wrong}
    return {
        "steady_state": steady,
        "limits": limits,
        "stops": stops,
        "worst_case_stop_from_400mm_s_mm": worst * 1e3,
        "decoded_level_transients": transients,
        "table1_tcp_speed_mm_s": [v * 1e3 for v in TABLE1_TCP_SPEED],
    }


def evidence_arrays(evidence):
    steady = evidence["steady_state"]
    stops = evidence["stops"]
    return {
        "steady_levels": [e["level"] for e in steady],
        "steady_speed_measured": [
            e["measured_mean_mm_s"] * 1e-3 for e in steady
        ],
        "steady_speed_table": [e["table_speed_mm_s"] * 1e-3 for e in steady],
        "stop_distance_measured": [
            e["stop_distance_measured_mm"] * 1e-3 for e in stops
        ],
        "stop_distance_allowed": [
            e["stop_distance_allowed_mm"] * 1e-3 for e in stops
        ],
    }


# --------------------------------------------------------------------------
# Figure 11.


def plot(log, out_dir, scenario):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    ax = axes[0]
    ax.plot(
        t,
        log["proximity_signal"][:, 0],
        color="tab:blue",
        label="proximity signal",
    )
    for k, threshold in enumerate(scenario.levels.level_thresholds):
        ax.axhline(threshold, color="grey", lw=0.6, ls="--")
        ax.text(
            t[0],
            threshold * 1.04,
            f"level {k + 1}",
            va="bottom",
            fontsize=7,
            color="grey",
        )
    contact = log["contact"][:, 0] > 0
    ax.fill_between(
        t,
        0,
        1,
        where=contact,
        color="tab:red",
        alpha=0.15,
        transform=ax.get_xaxis_transform(),
        label="contact (7)",
    )
    ax.set_yscale("log")
    ax.set_ylim(2e-3, 6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("proximity signal [V]")
    ax.set_title("Proximity signal and safety-level thresholds")
    ax.legend(loc="upper left", fontsize=8)
    ax2 = ax.twinx()
    ax2.step(
        t,
        log["safety_level"][:, 0],
        where="post",
        color="k",
        lw=0.8,
        alpha=0.6,
    )
    ax2.set_ylabel("decoded safety level")
    ax2.set_ylim(-0.5, 7.5)

    ax = axes[1]
    ax.plot(
        t,
        log["tcp_speed_commanded"][:, 0] * 1e3,
        color="tab:orange",
        lw=2,
        label="commanded",
    )
    ax.plot(
        t,
        log["tcp_speed_measured"][:, 0] * 1e3,
        color="k",
        lw=0.8,
        ls="--",
        label="measured (SceneGraph)",
    )
    for v in np.asarray(scenario.scaler.level_speeds_mm_s):
        ax.axhline(v, color="grey", lw=0.4, ls=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("TCP linear speed [mm/s]")
    ax.set_title("Commanded and measured TCP speed (Table 1)")
    ax.legend(loc="upper right", fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "skin_speed_scaling.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.2))
    keys = [
        k
        for k in (
            "safety_level_sent",
            "safety_level",
            "safety_level_binary",
            "safety_level_gray",
        )
        if k in log
    ]
    labels = {
        "safety_level_sent": "sent (HostPC)",
        "safety_level": f"decoded ({scenario.lines.code})",
        "safety_level_binary": "decoded (natural binary, same skew)",
        "safety_level_gray": "decoded (Gray, same skew)",
    }
    for k, key in enumerate(keys):
        ax.step(
            t,
            log[key][:, 0] + 0.06 * k,
            where="post",
            lw=1.0,
            label=labels[key],
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("safety level")
    ax.set_title(f"Line skew {scenario.lines.line_delays} s: decoded levels")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path2 = out_dir / "skin_levels_gray_vs_binary.png"
    fig.savefig(path2, dpi=110)
    plt.close(fig)
    return [path, path2]


def plot_supervised(log, out_dir, scenario):
    """The supervisor's run: the skin's level and the TCP speed with the
    supervisor's mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax = axes[0]
    ax.step(t, log["safety_level"][:, 0], where="post", color="k", lw=0.8)
    ax.set_ylabel("decoded skin level")
    twin = ax.twinx()
    twin.step(t, log["mode"][:, 0], where="post", color="tab:purple")
    twin.set_yticks(range(len(MODE_NAMES)))
    twin.set_yticklabels(MODE_NAMES, fontsize=7)
    ax.set_title(
        f"IRB 140 under the safety supervisor "
        f"(policy {scenario.supervisor.policy})"
    )
    ax = axes[1]
    ax.plot(
        t,
        log["tcp_speed_commanded"][:, 0] * 1e3,
        color="tab:orange",
        lw=2,
        label="commanded (speed scale x level 0)",
    )
    ax.plot(
        t,
        log["tcp_speed_measured"][:, 0] * 1e3,
        color="k",
        lw=0.8,
        ls="--",
        label="measured (SceneGraph)",
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("TCP linear speed [mm/s]")
    ax.legend(loc="upper right", fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / f"skin_speed_scaling_{scenario.supervisor.policy}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
