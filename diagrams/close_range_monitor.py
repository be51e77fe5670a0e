"""The close-range monitor (seed §3.2–3.3, Figures 5–7): depth sensors →
self-filter → obstacle octree in the reachable close range → minimum
robot–obstacle distance.

The OmniRob + LWR moves along a scripted path in a room with static
obstacles (the seed's Figure 5) while a person walks up beside it and
reaches towards the arm (Figure 7). Two Kinect-like cameras on the platform's
masts watch the arm's space and are self-filtered; two laser scanners near
the floor watch the platform's sides. The reachability grid gives the close
range C(t); the fuser builds O(t) from all four sensors; the distance system
measures the robot's collision geometry against its occupied and occluded
leaves. Meshcat shows the reachability grid, occupied (red) and occluded
(orange) leaves and the shortest robot–obstacle segment.
"""

import dataclasses
import math
import shutil
import tempfile
import uuid
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold

from closerange.diagrams.recording import LiveSources, add_scene_recorders
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScriptedScenario
from closerange.diagrams.scene import (
    ModelInstancePositionMux,
    add_kinematic_scene,
    add_meshcat_visualizers,
)
from closerange.systems.common.config import choice, require
from closerange.systems.common.frame_pose import FramePoseInWorld
from closerange.systems.distance.obstacle_distance import ObstacleDistance
from closerange.systems.distance.true_distance import GroundTruthDistance
from closerange.systems.mapping.obstacle_octree import (
    ObstacleOctreeConfig,
    ObstacleOctreeFuser,
    OctreeBtWriter,
)
from closerange.systems.mapping.octree_audit import (
    AUDIT_COLUMNS,
    OctreeAuditConfig,
    OctreeGroundTruthAudit,
)
from closerange.systems.mapping.octree_meshcat import CloseRangeMeshcatDrawer
from closerange.systems.mapping.robot_state_watch import (
    RobotStateWatch,
    RobotStateWatchConfig,
)
from closerange.systems.mapping.robot_volume import RobotVolume
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    resolve_frame,
)
from closerange.systems.perception.fault_injection import (
    ROBOT_SIGNALS,
    SIGNAL_SAMPLE_PERIOD,
    AddSignalFaults,
    faults_of,
)
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.perception.self_filter import SelfFilterConfig
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)


@dataclasses.dataclass
class Scenario(ScriptedScenario):
    """Close-range monitor scenario (robot and person fields:
    ScriptedScenario).

    Attributes:
      robot_base_frame: scoped frame the octree lives in (the robot base B).
      cameras: depth cameras; each name must be a camera sensor of octree.
      lasers: laser scanners; each name must be a laser sensor of octree.
      self_filter: the cameras' robot self-filter.
      reachability: the close range C(t); ``time_horizon`` is the horizon
        every instant must be covered for (see reachability_period).
      octree: the fuser (box in B, leaf size, sensors, policies).
      ground_truth_obstacles: instances the true robot–obstacle distance is
        measured against (the scene's obstacles; not the floor or walls).
      reachability_period: [s] sampling period P of the reachability grid
        (held in between; the fuser sees a sample up to P old). The grid is
        computed with the horizon T + P, so that the held grid still holds
        everything the robot can reach within T of every instant it is
        used at (a grid from t0 used at t0 + P would otherwise cover only
        T − P ahead).
      draw_period: [s] Meshcat redraw period of leaves and grid.
      export_bt: "last" (one .bt at the end), "every_frame" (one per fusion,
        in bt/), or "none".
      audit: the ground-truth leaf audit (missed and false-alarm leaves
        against rendered label images; period 0 = off), logged as
        ``leaf_audit`` for validation.
    """

    robot_base_frame: str = "omnirob_lwr::omnirob_base"
    cameras: list[DepthCameraConfig] = dataclasses.field(default_factory=list)
    lasers: list[LaserScannerConfig] = dataclasses.field(default_factory=list)
    self_filter: SelfFilterConfig = dataclasses.field(
        default_factory=SelfFilterConfig
    )
    reachability: ReachabilityGridConfig = dataclasses.field(
        default_factory=ReachabilityGridConfig
    )
    octree: ObstacleOctreeConfig = dataclasses.field(
        default_factory=ObstacleOctreeConfig
    )
    ground_truth_obstacles: list[str] = dataclasses.field(
        default_factory=lambda: ["human"]
    )
    reachability_period: float = 0.1
    draw_period: float = 0.1
    export_bt: str = choice("last", "every_frame", "none")
    audit: OctreeAuditConfig = dataclasses.field(
        default_factory=OctreeAuditConfig
    )

    def fault_targets(self):
        """Every camera and laser, and the measured robot positions (the
        self-filters' and the reachability grid's)."""
        return [s.name for s in self.cameras + self.lasers] + [
            "robot_positions"
        ]

    def validate(self):
        super().validate()
        kinds = {s.name: s.kind for s in self.octree.sensors}
        for field, kind in (("cameras", "camera"), ("lasers", "laser")):
            for sensor in getattr(self, field):
                require(
                    kinds.get(sensor.name) == kind,
                    self,
                    field,
                    f"{kind} {sensor.name!r} needs an octree sensor of kind "
                    f"{kind} with that name (octree.sensors: {kinds})",
                )
        require(self.draw_period > 0, self, "draw_period", "must be > 0 s")
        require(
            self.reachability_period > 0,
            self,
            "reachability_period",
            "must be > 0 s",
        )


@dataclasses.dataclass
class CloseRangeMonitor:
    """The monitor's systems in a diagram (:func:`add_close_range_monitor`).

    Attributes:
      reachability: the ReachabilityGridSystem computing C(t).
      close_range: the ZeroOrderHold holding C(t) between samples.
      fuser: the ObstacleOctreeFuser (O(t) in the robot base frame B).
      distance: the ObstacleDistance (robot ↔ O(t)).
      X_WB: output port of the robot base's pose in W.
      measured_positions: output port of the robot positions the monitor
        reads (``robot_positions`` through the scenario's faults).
      sensors: [(sensor config, recording.SensorPorts)] of every camera and
        laser, in the scenario's order.
    """

    reachability: ReachabilityGridSystem
    close_range: ZeroOrderHold
    fuser: ObstacleOctreeFuser
    distance: ObstacleDistance
    X_WB: object
    measured_positions: object
    sensors: list


def add_close_range_monitor(
    builder, scene, scenario, robot_positions, human_positions, sources=None
):
    """Adds the monitor chain of seed §3.2 to ``builder``: the reachability
    grid C(t), every camera and laser of ``scenario`` self-filtered, the
    octree fuser and the robot–O(t) distance, with the scenario's faults.

    Args:
      scene: the KinematicScene (plant, SceneGraph, position mux).
      scenario: a :class:`Scenario` (its monitor fields are read).
      robot_positions: output port of the robot instance's true positions;
        the self-filters and C(t) read them through the scenario's
        ``robot_positions`` faults.
      human_positions: output port of the person's positions (C(t)'s full
        position vector when the measured robot positions differ).
      sources: where the sensor frames come from
        (``closerange.diagrams.recording``; default LiveSources()).

    Returns: CloseRangeMonitor.
    """
    sources = sources or LiveSources()
    plant, scene_graph = scene.plant, scene.scene_graph
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    query_port = scene.query_output_port()

    # The measured robot positions the monitor reads (faults: a scenario's
    # robot_positions faults); the scene itself moves with the truth.
    measured = AddSignalFaults(
        builder, robot_positions, scenario.faults, "robot_positions"
    )
    positions = scene.position_mux.get_output_port()
    if measured is not robot_positions:
        mux = builder.AddNamedSystem(
            "measured_position_mux",
            ModelInstancePositionMux(
                plant,
                [robot, plant.GetModelInstanceByName(scenario.human_instance)],
            ),
        )
        builder.Connect(
            measured, mux.GetInputPort(f"{scenario.robot_instance}_positions")
        )
        builder.Connect(
            human_positions,
            mux.GetInputPort(f"{scenario.human_instance}_positions"),
        )
        positions = mux.get_output_port()

    # The close range C(t) from the full position vector, sampled every
    # reachability_period (the seed's grid ran at 12 Hz) so that the fuser
    # and the drawing share one grid per cycle.
    # Held for up to one period: extend the horizon by it (see Scenario).
    reach_config = dataclasses.replace(
        scenario.reachability,
        time_horizon=(
            scenario.reachability.time_horizon + scenario.reachability_period
        ),
    )
    reach = builder.AddNamedSystem(
        "reachability",
        ReachabilityGridSystem(plant, scene_graph, [robot], reach_config),
    )
    builder.Connect(positions, reach.GetInputPort("positions"))
    grid_hold = builder.AddNamedSystem(
        "reachability_hold",
        ZeroOrderHold(
            scenario.reachability_period,
            reach.GetOutputPort("reachability_grid").Allocate(),
        ),
    )
    builder.Connect(
        reach.GetOutputPort("reachability_grid"), grid_hold.get_input_port()
    )

    # The octree fuser, in the robot base frame B.
    fuser = builder.AddNamedSystem(
        "octree_fuser", ObstacleOctreeFuser(scenario.octree)
    )
    base = builder.AddNamedSystem(
        "X_WB",
        FramePoseInWorld(
            plant, resolve_frame(plant, scenario.robot_base_frame)
        ),
    )
    builder.Connect(query_port, base.GetInputPort("query_object"))
    builder.Connect(base.GetOutputPort("X_WS"), fuser.GetInputPort("X_WB"))
    # The leaves the robot itself fills, grown by the self-filter's padding
    # (no return there is told from the robot) above the floor.
    volume = builder.AddNamedSystem(
        "robot_volume",
        RobotVolume(
            plant,
            scene_graph.model_inspector(),
            [robot],
            fuser.grid,
            padding=scenario.self_filter.padding,
            floor_z=scenario.octree.floor_z,
        ),
    )
    builder.Connect(query_port, volume.GetInputPort("query_object"))
    builder.Connect(base.GetOutputPort("X_WS"), volume.GetInputPort("X_WB"))
    builder.Connect(
        volume.GetOutputPort("robot_volume"),
        fuser.GetInputPort("robot_volume"),
    )
    builder.Connect(
        grid_hold.get_output_port(), fuser.GetInputPort("close_range")
    )
    # Frozen measured positions carry no stamp: while they repeat bit for
    # bit and the commanded path moves, every frame is robot_state.
    watch = builder.AddNamedSystem(
        "robot_state_watch",
        RobotStateWatch(
            plant.num_positions(robot),
            # Checked at the measured stream's own rate (a faulted stream
            # is a held sample of SIGNAL_SAMPLE_PERIOD): a freeze shows at
            # the second check after it, before the next fusion.
            RobotStateWatchConfig(
                period=SIGNAL_SAMPLE_PERIOD,
                clear_samples=scenario.octree.fault_clear_frames,
            ),
        ),
    )
    builder.Connect(measured, watch.GetInputPort("measured_positions"))
    builder.Connect(robot_positions, watch.GetInputPort("commanded_positions"))
    builder.Connect(
        watch.GetOutputPort("robot_state_fault"),
        fuser.GetInputPort("robot_state_fault"),
    )

    # Every camera and laser scanner (through its scheduled faults),
    # self-filtered against the robot as it was measured when the sensor
    # captured, feeds the fuser its rays and its pose.
    sensors = []
    for sensor_config in scenario.cameras + scenario.lasers:
        name = sensor_config.name
        ports = sources.add_sensor(
            builder,
            scene,
            sensor_config,
            scenario.self_filter,
            measured,
            faults=faults_of(scenario.faults, name),
            fault_seed=scenario.random_seed,
        )
        builder.Connect(ports.rays, fuser.GetInputPort(f"rays_{name}"))
        builder.Connect(ports.X_WS, fuser.GetInputPort(f"X_WS_{name}"))
        sensors.append((sensor_config, ports))

    # Minimum distance robot ↔ O(t).
    distance = builder.AddNamedSystem(
        "obstacle_distance",
        ObstacleDistance(plant, scene_graph.model_inspector(), [robot]),
    )
    builder.Connect(query_port, distance.GetInputPort("query_object"))
    builder.Connect(
        fuser.GetOutputPort("octree"), distance.GetInputPort("octree")
    )
    return CloseRangeMonitor(
        reachability=reach,
        close_range=grid_hold,
        fuser=fuser,
        distance=distance,
        X_WB=base.GetOutputPort("X_WS"),
        measured_positions=measured,
        sensors=sensors,
    )


def build(scenario, meshcat, sources=None, recording=None):
    """The monitor's diagram. ``sources``: where the motion and the sensor
    frames come from (``closerange.diagrams.recording``: LiveSources, the
    default, or ReplaySources for a bag); ``recording``: a BagWriter that
    receives the live run's streams (``closerange run --record``)."""
    sources = sources or LiveSources(render_labels=recording is not None)
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance, scenario.human_instance],
    )
    plant, scene_graph = scene.plant, scene.scene_graph
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    query_port = scene.query_output_port()

    # Scripted motion: the robot's path and the person walking up.
    robot_positions = sources.robot_positions(builder, scene, scenario)
    human_positions = sources.positions(
        builder, scene, scenario.human_instance, scenario.human_motion
    )

    monitor = add_close_range_monitor(
        builder, scene, scenario, robot_positions, human_positions, sources
    )
    fuser, distance = monitor.fuser, monitor.distance
    grid_hold, sensors = monitor.close_range, monitor.sensors
    measured = monitor.measured_positions

    # The true robot–obstacle distance, for comparison.
    truth = builder.AddNamedSystem(
        "true_distance",
        GroundTruthDistance(
            plant,
            [robot],
            [
                plant.GetModelInstanceByName(n)
                for n in scenario.ground_truth_obstacles
            ],
        ),
    )
    builder.Connect(query_port, truth.GetInputPort("query_object"))

    # meshcat None: headless (validation, the real-time benchmark).
    if meshcat is not None:
        add_meshcat_visualizers(builder, scene_graph, meshcat)
        drawer = builder.AddSystem(
            CloseRangeMeshcatDrawer(meshcat, scenario.draw_period)
        )
        builder.Connect(
            fuser.GetOutputPort("octree"), drawer.GetInputPort("octree")
        )
        builder.Connect(
            grid_hold.get_output_port(),
            drawer.GetInputPort("reachability_grid"),
        )
        builder.Connect(
            distance.GetOutputPort("closest_points_W"),
            drawer.GetInputPort("closest_points_W"),
        )

    # Per-fusion .bt files: written during the run by a publish event into
    # a fresh folder (the run's out_dir is known only at finish, which
    # moves them into out_dir/bt).
    bt_tmp = None
    if scenario.export_bt == "every_frame":
        bt_tmp = Path(tempfile.gettempdir()) / f"closerange_bt_{uuid.uuid4()}"
        writer = builder.AddNamedSystem(
            "octree_bt_writer",
            OctreeBtWriter(bt_tmp, scenario.octree.update_period),
        )
        builder.Connect(
            fuser.GetOutputPort("octree"), writer.GetInputPort("octree")
        )

    signals = {
        "min_distance": distance.GetOutputPort("min_distance"),
        "closest_body": distance.GetOutputPort("closest_body"),
        "closest_points_W": distance.GetOutputPort("closest_points_W"),
        "per_body_distance": distance.GetOutputPort("per_body_distance"),
        "true_distance": truth.GetOutputPort("min_distance"),
        "unobserved_distance": distance.GetOutputPort("unobserved_distance"),
        "unobserved_closest_points_W": distance.GetOutputPort(
            "unobserved_closest_points_W"
        ),
        "blind_spot": distance.GetOutputPort("blind_spot"),
        "n_occupied": fuser.GetOutputPort("n_occupied"),
        "n_occluded": fuser.GetOutputPort("n_occluded"),
        "n_unobserved": fuser.GetOutputPort("n_unobserved"),
        "coverage": fuser.GetOutputPort("coverage"),
        "unobserved_share": fuser.GetOutputPort("unobserved_share"),
        "sensor_fault": fuser.GetOutputPort("sensor_fault"),
        "monitor_latency": fuser.GetOutputPort("monitor_latency"),
        "q_robot": robot_positions,
        "q_robot_measured": measured,
        "q_human": human_positions,
        "true_closest_points_W": truth.GetOutputPort("closest_points_W"),
    }
    if scenario.audit.period > 0:
        audit = builder.AddNamedSystem(
            "octree_audit",
            OctreeGroundTruthAudit(
                plant,
                scenario.cameras,
                [robot],
                scenario.octree,
                scenario.audit,
            ),
        )
        builder.Connect(query_port, audit.GetInputPort("query_object"))
        builder.Connect(
            fuser.GetOutputPort("octree"), audit.GetInputPort("octree")
        )
        builder.Connect(
            truth.GetOutputPort("closest_points_W"),
            audit.GetInputPort("true_closest_points_W"),
        )
        signals["leaf_audit"] = audit.GetOutputPort("leaf_audit")
        signals["true_closest_in_close_range"] = audit.GetOutputPort(
            "true_closest_in_close_range"
        )
    if recording is not None:
        add_scene_recorders(
            builder,
            recording,
            scenario,
            scene,
            sensors,
            robot_positions,
            {scenario.human_instance: human_positions},
            monitor.X_WB,
            truth.GetOutputPort("min_distance"),
            [
                scenario.octree.update_period,
                scenario.reachability_period,
                scenario.log_period,
            ],
        )

    def finish(simulator, root_context, out_dir):
        tree = fuser.GetOutputPort("octree").Eval(
            fuser.GetMyContextFromRoot(root_context)
        )
        if scenario.export_bt != "none":
            tree.write_bt(Path(out_dir) / "octree_last.bt")
        if bt_tmp is not None and bt_tmp.exists():
            bt_dir = Path(out_dir) / "bt"
            shutil.rmtree(bt_dir, ignore_errors=True)
            shutil.move(bt_tmp, bt_dir)
        return {
            "final_tree_time": np.array([tree.time]),
            "final_n_obstacle_leaves": np.array(
                [len(tree.obstacle_indices())]
            ),
            "per_body_names": np.array(distance.body_names),
            "sensor_names": np.array(
                [s.name for s in scenario.octree.sensors]
            ),
            "body_indices": np.array(distance.body_indices),
        }

    return BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=plot,
        finish=finish,
        keep_alive=[plant],
    )


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    d = np.where(
        np.isfinite(log["min_distance"][:, 0]),
        log["min_distance"][:, 0],
        np.nan,
    )
    axes[0].plot(t, d, color="tab:red", label="robot – O(t) (octree)")
    if "unobserved_distance" in log:
        u = log["unobserved_distance"][:, 0]
        axes[0].plot(
            t,
            np.where(np.isfinite(u), u, np.nan),
            color="tab:purple",
            ls=":",
            label="robot – U(t) (unobserved)",
        )
    axes[0].plot(
        t,
        log["true_distance"][:, 0],
        color="k",
        lw=1,
        label="robot – obstacles (ground truth)",
    )
    axes[0].set_ylabel("min distance [m]")
    axes[0].legend(loc="upper right")
    axes[0].set_title("Close-range monitor")
    axes[1].plot(t, log["n_occupied"][:, 0], color="tab:red", label="occupied")
    axes[1].plot(
        t, log["n_occluded"][:, 0], color="tab:orange", label="occluded"
    )
    axes[1].set_ylabel("leaves in O(t)")
    axes[1].legend(loc="upper right")
    axes[2].plot(
        t, log["coverage"][:, 0], color="tab:green", label="coverage of C(t)"
    )
    if "unobserved_share" in log:
        axes[2].plot(
            t,
            log["unobserved_share"][:, 0],
            color="tab:purple",
            ls=":",
            label="unobserved share of C(t)",
        )
    faults = np.any(log["sensor_fault"] > 0, axis=1).astype(float)
    axes[2].plot(t, faults, color="tab:gray", ls="--", label="sensor fault")
    axes[2].set_ylim(-0.05, 1.05)
    axes[2].set_ylabel("share / flag")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out_dir) / "close_range_distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


# Validation (closerange.diagrams.validate) ---------------------------------

#: build(scenario, None) draws nothing (validation runs headless).
HEADLESS_BUILD = True
#: The metric a validation ranks its worst samples by.
METRICS_WORST = "distance_excess_m"
#: What each metric of :func:`metrics` is (the validation report's legend).
METRIC_NOTES = {
    "event_distance_miss": "some logged instant without a sensor fault "
    "whose true closest obstacle point is in C(t) has a monitored "
    "distance above the true one by more than a leaf diagonal",
    "distance_excess_m": "largest monitored minus true distance [m] over "
    "those instants (inf: no obstacle leaf while one was in C(t))",
    "distance_excess_flagged_m": "the same over instants with a sensor "
    "fault raised [m]",
    "min_true_distance_m": "smallest true robot-obstacle distance [m]",
    "event_leaf_miss": "a leaf of C(t) holding a visible obstacle point "
    "(label images) was not in O(t) at some audit",
    "event_leaf_miss_isolated": "such a leaf had no O(t) leaf in its "
    "26-neighbourhood either",
    "missed_leaf_share": "missed truth leaves / truth leaves, all audits",
    "false_alarm_share": "O(t) leaves that a camera sees to be empty / "
    "O(t) leaves, all audits",
    "event_fault_flag": "a sensor fault was raised after every sensor had "
    "delivered, in a row logged before any injected fault began (a false "
    "fault alarm)",
    "cycle_wall_ms": "wall time of the whole headless diagram per fusion "
    "cycle [ms] (loaded machine: noisy)",
    "cycle_cpu_ms": "CPU time of the same [ms]",
    "unobserved_covered": "over the instants of a distance miss, "
    "min(min_distance, unobserved_distance) came within a leaf diagonal of "
    "the true distance at every one (1), not at some (0); NaN: no miss",
    "covered_excess_m": "largest min(min_distance, unobserved_distance) "
    "minus true distance [m] over the instants of distance_excess_m",
    "event_uncovered_miss": "some such instant has min(min_distance, "
    "unobserved_distance) above the true distance by more than a leaf "
    "diagonal: neither O(t) nor the unobserved space U(t) warned",
    "fault_detection_delay_s": "[s] from the first frame an injected "
    "sensor fault touches to the capture time of the frames in the first "
    "tree logged after the start that flags that sensor (0: flagged in a "
    "tree of older frames; NaN: no fault injected, or never flagged)",
    "event_fault_late": "an injected fault of a kind the health checks "
    "claim to catch (FAULT_KINDS_DETECTED) was not flagged within one frame "
    "period of the first frame it touches (NaN: none injected)",
}

#: Injected sensor faults the fuser's health checks claim to flag within a
#: frame (systems/mapping/sensor_health.py): lasers get no blind check.
FAULT_KINDS_DETECTED = {
    "camera": ("freeze", "blind", "nan", "drop", "delay"),
    "laser": ("freeze", "nan", "drop", "delay"),
}


def metrics(log, scenario, timing):
    """Per-sample validation metrics (keys and meaning: METRIC_NOTES)."""
    t = log["t"]
    d_monitor = log["min_distance"][:, 0]
    d_true = log["true_distance"][:, 0]
    fault = np.any(log["sensor_fault"] > 0, axis=1)
    if "true_closest_in_close_range" in log:
        claimed = log["true_closest_in_close_range"][:, 0] > 0.5
    else:  # no audit: every instant (cautious: may count far obstacles)
        claimed = np.ones(len(t), bool)
    with np.errstate(invalid="ignore"):
        excess = d_monitor - d_true
    leaf_diagonal = math.sqrt(3.0) * scenario.octree.leaf_size
    clear = claimed & ~fault
    out = {
        "event_distance_miss": float(
            np.any(clear & ~(excess <= leaf_diagonal))
        ),
        "distance_excess_m": _max_or_nan(excess[clear]),
        "distance_excess_flagged_m": _max_or_nan(excess[claimed & fault]),
        "min_true_distance_m": _min_or_nan(d_true),
    }
    if "leaf_audit" in log and len(t):
        totals = dict(zip(AUDIT_COLUMNS, log["leaf_audit"][-1]))
        audited = totals["audits"] > 0
        out["event_leaf_miss"] = (
            float(totals["missed_leaves"] > 0) if audited else math.nan
        )
        out["event_leaf_miss_isolated"] = (
            float(totals["missed_isolated"] > 0) if audited else math.nan
        )
        out["missed_leaves"] = totals["missed_leaves"]
        out["missed_leaf_share"] = _share(
            totals["missed_leaves"], totals["truth_leaves"]
        )
        out["false_alarm_share"] = _share(
            totals["false_alarm_leaves"], totals["obstacle_leaves"]
        )
        out["audits"] = totals["audits"]
    # A false fault alarm: a fault raised after every sensor had delivered
    # and before any injected fault began.
    injected = [
        f
        for f in scenario.faults
        if f.start < timing["sim_time_s"] and f.target not in ROBOT_SIGNALS
    ]
    # Causal: a row logged before the injected fault began cannot show it
    # (a pose fault can show in a tree fused from frames that predate it:
    # the pose is read at the fusion).
    before = t < min((f.start for f in injected), default=math.inf)
    all_delivered = np.flatnonzero(~fault)
    out["event_fault_flag"] = (
        float(np.any((fault & before)[all_delivered[0] :]))
        if len(all_delivered)
        else 1.0
    )
    cycles = timing["sim_time_s"] / scenario.octree.update_period
    out["cycle_wall_ms"] = 1e3 * timing["wall_time_s"] / cycles
    out["cycle_cpu_ms"] = 1e3 * timing["cpu_time_s"] / cycles
    if "unobserved_distance" in log:
        # What the monitor claims: the robot is at least
        # min(min_distance, unobserved_distance) from any obstacle.
        d_claim = np.fmin(d_monitor, log["unobserved_distance"][:, 0])
        with np.errstate(invalid="ignore"):
            claim_excess = d_claim - d_true
        missed = clear & ~(excess <= leaf_diagonal)
        out["unobserved_covered"] = (
            float(np.all(claim_excess[missed] <= leaf_diagonal))
            if missed.any()
            else math.nan
        )
        out["covered_excess_m"] = _max_or_nan(claim_excess[clear])
        out["event_uncovered_miss"] = float(
            np.any(clear & ~(claim_excess <= leaf_diagonal))
        )
    else:
        out["unobserved_covered"] = math.nan
    out.update(_fault_detection(log, scenario, injected))
    return out


def _fault_detection(log, scenario, injected):
    """Detection delay of the first injected sensor fault (validation).

    The row logged at t shows the tree fused at the last fusion instant
    t_f <= t, from the frames captured one fusion period before it (the
    fuser at t_k reads the images captured at t_(k-1)); the delay runs
    from the first frame the fault touches to that capture time, at the
    first row logged after the start that flags the sensor (0 when a pose
    fault shows in a tree of older frames). Exact when the log period is
    the fusion period (close_range_monitor_random); coarser rows give an
    upper bound."""
    if not injected:
        return {
            "fault_detection_delay_s": math.nan,
            "event_fault_late": math.nan,
        }
    fault = min(injected, key=lambda f: f.start)
    names = [s.name for s in scenario.octree.sensors]
    kinds = {s.name: s.kind for s in scenario.octree.sensors}
    rates = {c.name: c.rate_hz for c in scenario.cameras + scenario.lasers}
    period = 1.0 / rates[fault.target]
    fusion = scenario.octree.update_period
    t = log["t"]
    column = log["sensor_fault"][:, names.index(fault.target)]
    # The first frame the fault touches (one that starts between two
    # frames shows in the next one).
    first = math.ceil(fault.start / period - 1e-6) * period
    captured = (np.floor(t / fusion + 1e-6) - 1.0) * fusion
    raised = (column > 0) & (t >= fault.start - 1e-9)
    delay = (
        max(float(captured[np.argmax(raised)] - first), 0.0)
        if raised.any()
        else math.nan
    )
    claimed = fault.kind in FAULT_KINDS_DETECTED[kinds[fault.target]]
    late = not delay <= period + 1e-6
    return {
        "fault_detection_delay_s": delay,
        "event_fault_late": float(late) if claimed else math.nan,
    }


def _max_or_nan(values):
    return float(np.max(values)) if len(values) else math.nan


def _min_or_nan(values):
    return float(np.min(values)) if len(values) else math.nan


def _share(part, whole):
    return float(part / whole) if whole > 0 else math.nan
