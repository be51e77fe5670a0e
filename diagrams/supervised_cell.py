"""The supervised cell: the close-range monitor feeds the ISO/TS 15066 safety
supervisor, whose speed scale drives the robot's task (seed §3 + §6).

Reads top to bottom like the experiment:

1. The OmniRob + LWR repeats a keyframed pick-and-place cycle, played by a
   :class:`~closerange.systems.supervisor.time_scaled_path.TimeScaledPath`:
   the supervisor's speed scale is the rate of the path's time.
2. A person walks in, reaches across the arm's path with a hand, holds,
   withdraws and steps back (``person``: the keyframes are scripted at
   build time, the reach by inverse kinematics to a target point).
3. The close-range monitor of seed §3.2 (``close_range_monitor``'s chain:
   two self-filtered Kinects and two lasers → octree in C(t) → distance)
   gives the supervisor its distance, closest pair and sensor faults; the
   monitor's latency is measured from the fused frames' capture times.
4. The contact is simulated: the robot's rigid surface presses on the body
   region it meets (its ISO/TS 15066 spring and mass,
   :class:`~closerange.systems.contact.body_region_contact.
   BodyRegionContact`). A kinematic scene has no joint torques, so the
   momentum observer of seed §6.1 is its exact-model response to the true
   τ_ext (its threshold and delay, :class:`~closerange.systems.contact.
   ideal_residual.IdealResidual`); its flag and force estimate go to the
   supervisor, and the region the monitor's obstacle point lies on comes
   from the scene (:class:`~closerange.systems.supervisor.
   body_region_label.BodyRegionLabel`).
5. Ground truth for the logs and tests: the person's true separation, its
   closest pair and whether it is in C(t)
   (:class:`~closerange.systems.supervisor.person_truth.PersonTruth`).

Meshcat shows the octree, C(t) and the robot inflated by S_p.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    TrajectorySource,
)

from closerange.diagrams import close_range_monitor
from closerange.diagrams.keyframes import (
    Keyframe,
    keyframe_trajectory,
)
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scene import (
    add_kinematic_scene,
    add_meshcat_visualizers,
)
from closerange.systems.common.config import (
    choice,
    require,
    require_non_negative,
    require_positive,
)
from closerange.systems.contact.body_region_contact import (
    BodyRegionContact,
    BodyRegionContactConfig,
)
from closerange.systems.contact.ideal_residual import IdealResidual
from closerange.systems.contact.momentum_observer import (
    MomentumObserverConfig,
)
from closerange.systems.mapping.octree_meshcat import CloseRangeMeshcatDrawer
from closerange.systems.supervisor.body_region_label import (
    BodyRegionLabel,
    BodyRegionLabelConfig,
)
from closerange.systems.supervisor.person_truth import (
    PersonTruth,
    PersonTruthConfig,
)
from closerange.systems.supervisor.safety_supervisor import (
    MODE_NAMES,
    SafetySupervisor,
    SafetySupervisorConfig,
)
from closerange.systems.supervisor.separation_meshcat import (
    ProtectiveSeparationMeshcat,
)
from closerange.systems.supervisor.time_scaled_path import (
    TimeScaledPath,
    TimeScaledPathConfig,
)


@dataclasses.dataclass
class PersonVisit:
    """The person's visit (SI units, world frame W).

    The person waits at ``start_xy`` until ``enter_time``, walks to
    ``stand_xy`` at ``walk_speed``, reaches with the ``arm``'s palm to
    ``reach_target_W`` (inverse kinematics of the shoulder and elbow; the
    palm's mean speed is ``reach_speed``), holds for ``hold_time``, lowers
    the arm at the same speed and walks to ``leave_xy``. ``yaw`` [rad] is
    the direction the person faces throughout. Joint motion is linear
    between these keyframes, so ``walk_speed`` is the walking speed.
    """

    start_xy: list[float] = dataclasses.field(
        default_factory=lambda: [0.9, 2.6]
    )
    stand_xy: list[float] = dataclasses.field(
        default_factory=lambda: [0.9, 0.85]
    )
    leave_xy: list[float] = dataclasses.field(
        default_factory=lambda: [0.9, 2.6]
    )
    yaw: float = -math.pi / 2
    enter_time: float = 1.0
    walk_speed: float = 1.2
    arm: str = choice("right", "left")
    reach_target_W: list[float] = dataclasses.field(
        default_factory=lambda: [0.72, 0.3, 1.0]
    )
    reach_speed: float = 0.6
    hold_time: float = 1.5

    def validate(self):
        for name in ("start_xy", "stand_xy", "leave_xy"):
            require(
                len(getattr(self, name)) == 2,
                self,
                name,
                "must be [x, y] in metres",
            )
        require(
            len(self.reach_target_W) == 3,
            self,
            "reach_target_W",
            "must be [x, y, z] in metres",
        )
        require_positive(self, "walk_speed", "reach_speed")
        require_non_negative(self, "enter_time", "hold_time")


@dataclasses.dataclass
class Scenario(close_range_monitor.Scenario):
    """The supervised cell (the monitor's fields: close_range_monitor).

    Attributes:
      robot_motion: the task: keyframes of one cycle, the last equal to
        the first (the path loops).
      path: the time-scaled path (its period, rise rate of the scale).
      person: the visit the person's keyframes are scripted from (used
        when ``human_motion`` has no keyframes).
      supervisor: the SafetySupervisor's config.
      contact: the true contact's config (its region map is shared by
        the region label and the ground truth).
      observer: the momentum observer whose threshold and delay the
        contact flag has (MomentumObserverConfig).
      region_label: how far from the person a monitored point is labelled
        with its region.
      draw_period: [s] Meshcat redraw period (octree, C(t), S_p shell).
      supervise: false runs the task at speed scale 1 while the supervisor
        only watches (its outputs are logged as usual): the unsupervised
        baseline, whose violations :func:`metrics` counts as it does the
        supervised run's.
    """

    path: TimeScaledPathConfig = dataclasses.field(
        default_factory=lambda: TimeScaledPathConfig(loop=True)
    )
    person: PersonVisit = dataclasses.field(default_factory=PersonVisit)
    supervisor: SafetySupervisorConfig = dataclasses.field(
        default_factory=SafetySupervisorConfig
    )
    contact: BodyRegionContactConfig = dataclasses.field(
        default_factory=BodyRegionContactConfig
    )
    observer: MomentumObserverConfig = dataclasses.field(
        default_factory=lambda: MomentumObserverConfig(period=0.005)
    )
    region_label: BodyRegionLabelConfig = dataclasses.field(
        default_factory=BodyRegionLabelConfig
    )
    supervise: bool = True

    def validate(self):
        super().validate()
        require(
            self.path.loop,
            self,
            "path",
            "must loop (loop: true): the task is a repeated cycle",
        )
        require(
            self.supervisor.policy == "ssm_pfl",
            self,
            "supervisor",
            "policy must be ssm_pfl here (the cell has no skin)",
        )


# --------------------------------------------------------------------------
# The diagram.


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance, scenario.human_instance],
    )
    plant, scene_graph = scene.plant, scene.scene_graph
    inspector = scene_graph.model_inspector()
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    human = plant.GetModelInstanceByName(scenario.human_instance)
    query_port = scene.query_output_port()
    regions = scenario.supervisor.body_regions

    # 1. The task, at the supervisor's rate.
    task = keyframe_trajectory(plant, robot, scenario.robot_motion)
    path = builder.AddNamedSystem(
        "task_path", TimeScaledPath(task, scenario.path)
    )
    builder.Connect(
        path.GetOutputPort("position"),
        scene.position_input(scenario.robot_instance),
    )

    # 2. The person.
    human_trajectory = person_trajectory(scene, robot, human, scenario)
    human_source = builder.AddNamedSystem(
        "person_motion",
        TrajectorySource(
            human_trajectory,
            output_derivative_order=0,
            zero_derivatives_beyond_limits=True,
        ),
    )
    builder.Connect(
        human_source.get_output_port(),
        scene.position_input(scenario.human_instance),
    )

    # 3. The close-range monitor, self-filtered against the path's state.
    monitor = close_range_monitor.add_close_range_monitor(
        builder,
        scene,
        scenario,
        path.GetOutputPort("position"),
        human_source.get_output_port(),
    )

    # 4. The true contact, the observer's flag, the region label.
    contact = builder.AddNamedSystem(
        "true_contact",
        BodyRegionContact(
            plant,
            inspector,
            [robot],
            dataclasses.replace(
                scenario.contact, peak_window=scenario.log_period
            ),
            regions,
        ),
    )
    builder.Connect(query_port, contact.GetInputPort("query_object"))
    builder.Connect(
        scene.position_mux.get_output_port(),
        contact.GetInputPort("positions"),
    )
    observer = builder.AddNamedSystem(
        "contact_observer",
        IdealResidual(plant.num_velocities(robot), scenario.observer),
    )
    for name in ("tau_ext", "force_W"):
        builder.Connect(
            contact.GetOutputPort(name), observer.GetInputPort(name)
        )
    label = builder.AddNamedSystem(
        "body_region_label",
        BodyRegionLabel(
            plant,
            inspector,
            dataclasses.replace(
                scenario.region_label,
                region_map=scenario.contact.region_map,
            ),
            regions,
        ),
    )
    builder.Connect(query_port, label.GetInputPort("query_object"))
    builder.Connect(
        monitor.distance.GetOutputPort("closest_points_W"),
        label.GetInputPort("closest_points_W"),
    )

    # The supervisor and its inputs, in one place.
    supervisor = builder.AddNamedSystem(
        "safety_supervisor",
        SafetySupervisor(
            plant,
            [robot],
            scenario.supervisor,
            num_sensors=len(scenario.octree.sensors),
        ),
    )
    sources = supervisor_sources(builder, scenario, monitor)
    unconnected = connect_supervisor(
        builder,
        supervisor,
        sources
        | {
            "robot_state": path.GetOutputPort("state"),
            "nominal_velocity": path.GetOutputPort("nominal_velocity"),
            "contact_detected": observer.GetOutputPort("contact_detected"),
            "contact_force_W": observer.GetOutputPort("force_estimate_W"),
            "body_region": label.GetOutputPort("body_region"),
        },
    )
    if scenario.supervise:
        builder.Connect(
            supervisor.GetOutputPort("speed_scale"),
            path.GetInputPort("speed_scale"),
        )
    else:
        full_speed = builder.AddNamedSystem(
            "unsupervised_speed_scale", ConstantVectorSource([1.0])
        )
        builder.Connect(
            full_speed.get_output_port(), path.GetInputPort("speed_scale")
        )

    # 5. Ground truth.
    truth = builder.AddNamedSystem(
        "person_truth",
        PersonTruth(
            plant,
            inspector,
            [robot],
            PersonTruthConfig(
                region_map=scenario.contact.region_map,
                close_range_margin=scenario.octree.leaf_size,
            ),
            regions,
        ),
    )
    builder.Connect(query_port, truth.GetInputPort("query_object"))
    builder.Connect(
        monitor.close_range.get_output_port(),
        truth.GetInputPort("close_range"),
    )

    # Meshcat (none: headless, as a validation runs it).
    if meshcat is not None:
        add_meshcat_visualizers(builder, scene_graph, meshcat)
        drawer = builder.AddNamedSystem(
            "close_range_drawer",
            CloseRangeMeshcatDrawer(meshcat, scenario.draw_period),
        )
        builder.Connect(
            monitor.fuser.GetOutputPort("octree"),
            drawer.GetInputPort("octree"),
        )
        builder.Connect(
            monitor.close_range.get_output_port(),
            drawer.GetInputPort("reachability_grid"),
        )
        builder.Connect(
            monitor.distance.GetOutputPort("closest_points_W"),
            drawer.GetInputPort("closest_points_W"),
        )
        shell = builder.AddNamedSystem(
            "s_p_shell",
            ProtectiveSeparationMeshcat(
                meshcat, plant, inspector, [robot], scenario.draw_period
            ),
        )
        builder.Connect(query_port, shell.GetInputPort("query_object"))
        for name in ("s_p", "mode"):
            builder.Connect(
                supervisor.GetOutputPort(name), shell.GetInputPort(name)
            )

    signals = {
        "separation": monitor.distance.GetOutputPort("min_distance"),
        "closest_points_W": monitor.distance.GetOutputPort("closest_points_W"),
        "closest_body": monitor.distance.GetOutputPort("closest_body"),
        "true_separation": truth.GetOutputPort("separation"),
        "true_closest_points_W": truth.GetOutputPort("closest_points_W"),
        "true_robot_body": truth.GetOutputPort("robot_body"),
        "true_region": truth.GetOutputPort("region"),
        "person_in_close_range": truth.GetOutputPort("in_close_range"),
        "contact_force_true": contact.GetOutputPort("peak_force"),
        "contact_force_limit": contact.GetOutputPort("peak_force_limit"),
        "contact_region": contact.GetOutputPort("peak_region"),
        "contact_detected": observer.GetOutputPort("contact_detected"),
        "contact_force_estimate_W": observer.GetOutputPort("force_estimate_W"),
        "robot_state": path.GetOutputPort("state"),
        "path_time": path.GetOutputPort("path_time"),
        "cycles": path.GetOutputPort("cycles"),
        "applied_scale": path.GetOutputPort("applied_scale"),
        "q_human": human_source.get_output_port(),
        "sensor_fault": monitor.fuser.GetOutputPort("sensor_fault"),
        "coverage": monitor.fuser.GetOutputPort("coverage"),
        "monitor_latency": sources["monitor_latency"],
    }
    for name in (
        "s_p",
        "s_p_terms",
        "mode",
        "speed_scale",
        "v_toward_human",
        "v_pfl_limit",
        "reaction_time",
        "stopping_time",
        "effective_mass",
        "body_region",
        "fault",
    ):
        signals[name] = supervisor.GetOutputPort(name)

    def finish(simulator, root_context, out_dir):
        max_force = contact.GetOutputPort("max_region_force").Eval(
            contact.GetMyContextFromRoot(root_context)
        )
        unsupervised = unsupervised_progress(
            task, scenario.path, root_context.get_time()
        )
        return {
            "mode_names": np.array(MODE_NAMES),
            "region_names": np.array([r.name for r in regions]),
            "region_transient_limit": np.array(
                [r.transient_force for r in regions]
            ),
            "max_region_force": max_force,
            "task_duration": np.array([path.duration]),
            "unsupervised_progress": np.array([unsupervised]),
            "unconnected_supervisor_inputs": np.array(sorted(unconnected)),
            "restart_delay": np.array([scenario.supervisor.restart_delay]),
        }

    return BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=plot,
        finish=finish,
        keep_alive=[plant],
    )


# --------------------------------------------------------------------------
# The supervisor's inputs from the monitor, wired in one place.

#: Supervisor input ← (monitor system, its output port), in the order the
#: monitor computes them. An input whose port the monitor does not have
#: stays unconnected (the supervisor's cautious reading: see
#: docs/supervisor.md) and is listed in ``unconnected_supervisor_inputs``.
MONITOR_OUTPUTS = {
    "min_distance": ("distance", "min_distance"),
    "closest_points_W": ("distance", "closest_points_W"),
    "closest_body": ("distance", "closest_body"),
    "sensor_fault": ("fuser", "sensor_fault"),
    "unobserved_distance": ("distance", "unobserved_distance"),
    "monitor_latency": ("fuser", "monitor_latency"),
}


def supervisor_sources(builder, scenario, monitor):
    """{supervisor input: output port} of what ``monitor`` offers
    (:data:`MONITOR_OUTPUTS`)."""
    sources = {}
    for name, (system_name, port_name) in MONITOR_OUTPUTS.items():
        system = getattr(monitor, system_name)
        if system.HasOutputPort(port_name):
            sources[name] = system.GetOutputPort(port_name)
    return sources


def connect_supervisor(builder, supervisor, sources):
    """Connects each ``sources[name]`` to the supervisor's input ``name``;
    returns the names of the ssm_pfl inputs left unconnected."""
    for name, port in sources.items():
        builder.Connect(port, supervisor.GetInputPort(name))
    return (
        {
            supervisor.get_input_port(i).get_name()
            for i in range(supervisor.num_input_ports())
        }
        - set(sources)
        - {"skin_level"}
    )


def unsupervised_progress(task, path_config, duration):
    """Path time [s] the task reaches in ``duration`` at speed scale 1 (the
    unsupervised run: the same path and its start-up ramp)."""
    follower = TimeScaledPath(task, path_config)
    context = follower.CreateDefaultContext()
    follower.GetInputPort("speed_scale").FixValue(context, [1.0])
    Simulator(follower, context).AdvanceTo(duration)
    s = follower.GetOutputPort("path_time").Eval(context)[0]
    cycles = follower.GetOutputPort("cycles").Eval(context)[0]
    return float(cycles * follower.duration + s)


# --------------------------------------------------------------------------
# The person's keyframes.


def person_trajectory(scene, robot, human, scenario):
    """The person's positions over time: ``scenario.human_motion`` if it
    has keyframes, else the keyframes of ``scenario.person``."""
    plant = scene.plant
    if scenario.human_motion.keyframes:
        return keyframe_trajectory(plant, human, scenario.human_motion)
    motion = dataclasses.replace(
        scenario.human_motion,
        interpolation="linear",
        keyframes=visit_keyframes(plant, human, scenario.person),
    )
    return keyframe_trajectory(plant, human, motion)


def visit_keyframes(plant, human, visit):
    """Keyframes (closerange.diagrams.keyframes.Keyframe) of the visit."""
    side = "r" if visit.arm == "right" else "l"
    arm_joints = [f"shoulder_{side}_pitch", f"shoulder_{side}_roll"]
    arm_joints.append(f"elbow_{side}")
    x0, y0 = visit.start_xy
    x1, y1 = visit.stand_xy
    x2, y2 = visit.leave_xy
    base = {"human_yaw": visit.yaw}
    reach, p_start, p_reached = reach_positions(
        plant, human, visit, arm_joints, f"hand_{side}_palm"
    )
    rest = {name: 0.0 for name in reach}
    walk_in = math.hypot(x1 - x0, y1 - y0) / visit.walk_speed
    walk_out = math.hypot(x2 - x1, y2 - y1) / visit.walk_speed
    reach_time = max(
        0.2, np.linalg.norm(p_reached - p_start) / visit.reach_speed
    )
    frames = []
    t = 0.0
    for duration, xy, arm in (
        (0.0, (x0, y0), rest),
        (visit.enter_time, (x0, y0), rest),
        (walk_in, (x1, y1), rest),
        (reach_time, (x1, y1), reach),
        (visit.hold_time, (x1, y1), reach),
        (reach_time, (x1, y1), rest),
        (walk_out, (x2, y2), rest),
    ):
        if frames and duration <= 0:
            continue
        t += duration
        frames.append(
            Keyframe(
                time=t,
                positions={
                    "human_x": xy[0],
                    "human_y": xy[1],
                    **base,
                    **arm,
                },
            )
        )
    return frames


def reach_positions(plant, human, visit, joint_names, palm_frame_name):
    """Arm joint values that bring the palm frame's origin to the visit's
    target with the person at ``stand_xy``, by damped least squares within
    the joint limits (the nearest reachable point when the target is out
    of reach). Returns (joint values, palm at rest, palm reached) [m]."""
    context = plant.CreateDefaultContext()
    plant.GetJointByName("human_x", human).set_translation(
        context, visit.stand_xy[0]
    )
    plant.GetJointByName("human_y", human).set_translation(
        context, visit.stand_xy[1]
    )
    plant.GetJointByName("human_yaw", human).set_angle(context, visit.yaw)
    palm = plant.GetFrameByName(palm_frame_name, human)
    world = plant.world_frame()
    joints = [plant.GetJointByName(n, human) for n in joint_names]
    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    columns = [j.velocity_start() for j in joints]
    target = np.asarray(visit.reach_target_W, float)

    def palm_position():
        return plant.CalcPointsPositions(
            context, palm, np.zeros(3), world
        ).ravel()

    p_start = palm_position()
    q = np.clip(np.zeros(len(joints)), lower, upper)
    for _ in range(200):  # build time only
        for joint, value in zip(joints, q):
            joint.set_angle(context, value)
        error = target - palm_position()
        if np.linalg.norm(error) < 1e-4:
            break
        J = plant.CalcJacobianTranslationalVelocity(
            context,
            JacobianWrtVariable.kV,
            palm,
            np.zeros(3),
            world,
            world,
        )[:, columns]
        step = J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(3), error)
        q = np.clip(q + step, lower, upper)
    for joint, value in zip(joints, q):
        joint.set_angle(context, value)
    return dict(zip(joint_names, q.tolist())), p_start, palm_position()


# --------------------------------------------------------------------------
# Plots.


def cycle_time_lost(log):
    """(t, lost [s]): path time the supervised task is behind the
    unsupervised one (scale 1 from the start), at each sample; the
    unsupervised run's start-up ramp lag (its end lag) is subtracted, so
    the curve is exact once that ramp is over."""
    t = log["t"]
    progress = log["cycles"][:, 0] * float(log["task_duration"][0])
    progress = progress + log["path_time"][:, 0]
    ramp_lag = t[-1] - float(log["unsupervised_progress"][0])
    return t, np.maximum(t - progress - ramp_lag, 0.0)


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    names = [str(n) for n in log["mode_names"]]
    fig, axes = plt.subplots(5, 1, figsize=(9, 12), sharex=True)

    ax = axes[0]
    terms = log["s_p_terms"]
    labels = ["S_h", "S_r", "S_s", "C", "Z_d", "Z_r"]
    ax.stackplot(t, terms.T, labels=labels, alpha=0.35)
    ax.plot(t, log["s_p"][:, 0], color="k", lw=1.2, label="S_p")
    separation = np.where(
        np.isfinite(log["separation"][:, 0]), log["separation"][:, 0], np.nan
    )
    ax.plot(t, separation, color="tab:red", lw=1.5, label="monitored")
    ax.plot(
        t,
        log["true_separation"][:, 0],
        color="tab:blue",
        lw=1,
        ls="--",
        label="true (person)",
    )
    ax.set_ylim(0, 2.0)
    ax.set_ylabel("distance [m]")
    ax.legend(loc="upper right", ncol=3, fontsize=7)
    ax.set_title("Supervised cell: SSM and PFL (ISO/TS 15066)")

    ax = axes[1]
    ax.step(t, log["mode"][:, 0], where="post", color="tab:purple")
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=7)
    ax.set_ylabel("mode")
    twin = ax.twinx()
    twin.plot(t, log["speed_scale"][:, 0], color="tab:green", lw=1)
    twin.set_ylim(-0.05, 1.05)
    twin.set_ylabel("speed scale", color="tab:green")

    ax = axes[2]
    ax.plot(t, log["v_toward_human"][:, 0], color="tab:orange", label="v_r")
    ax.plot(
        t,
        log["v_pfl_limit"][:, 0],
        color="k",
        ls=":",
        label="PFL limit v_max",
    )
    ax.set_ylabel("speed towards person [m/s]")
    ax.legend(loc="upper right", fontsize=7)

    ax = axes[3]
    ax.plot(
        t,
        log["contact_force_true"][:, 0],
        color="tab:red",
        label="true contact force",
    )
    ax.plot(
        t,
        log["contact_force_limit"][:, 0],
        color="k",
        ls="--",
        label="region's transient limit",
    )
    estimate = np.linalg.norm(log["contact_force_estimate_W"], axis=1)
    ax.plot(t, estimate, color="tab:gray", lw=1, label="observer estimate")
    detected = log["contact_detected"][:, 0] > 0.5
    if np.any(detected):
        ax.fill_between(
            t,
            0,
            1,
            where=detected,
            color="tab:red",
            alpha=0.1,
            transform=ax.get_xaxis_transform(),
            label="contact detected",
        )
    ax.set_ylabel("force [N]")
    ax.legend(loc="upper right", fontsize=7)

    ax = axes[4]
    _, lost = cycle_time_lost(log)
    ax.plot(t, lost, color="tab:brown")
    ax.set_ylabel("cycle time lost [s]")
    ax.set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out_dir) / "supervised_cell.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


# --------------------------------------------------------------------------
# Validation (closerange.diagrams.validate).

#: build(scenario, None) draws nothing (validation runs headless).
HEADLESS_BUILD = True
#: The metric a validation ranks its worst samples by: defined in every
#: sample (0 without contact), the force violation when above 1 (the
#: separation shortfall is NaN wherever the robot never outran PFL).
METRICS_WORST = "max_force_ratio"
#: What each metric of :func:`metrics` is (the validation report's legend).
METRIC_NOTES = {
    "event_ssm_violation": "at some logged instant the robot's true speed "
    "towards the person (at the true closest pair) exceeds the PFL limit "
    "v_max of the person's true nearest region while the true separation "
    "is below S_p by more than a leaf diagonal (issue #18's tolerance; "
    "closerange.analysis.supervision_judge)",
    "separation_shortfall_m": "largest S_p - true separation [m] over the "
    "instants faster than the PFL limit (NaN: none); an SSM violation is "
    "a shortfall above a leaf diagonal",
    "min_separation_margin_m": "smallest true separation - S_p [m] over "
    "the same instants (NaN: none)",
    "fast_share": "share of logged instants faster than the PFL limit",
    "event_force_violation": "a true contact force exceeded its body "
    "region's transient limit (ISO/TS 15066 Table A.2)",
    "max_force_ratio": "largest true contact force / its region's "
    "transient limit (0: no contact)",
    "peak_force_n": "largest true contact force [N]",
    "event_stuck_stop": "the robot stayed stopped longer than the restart "
    "delay (plus the monitor's latency) after the person left C(t)",
    "visited_close_range": "the person entered the close range C(t) (1) "
    "or not (0): a sample without a visit tests little",
    "reaction_delay_s": "time from the first logged instant the person is "
    "in C(t) (ground truth) while the supervisor allows full speed "
    "(ssm_full) to its next mode other than ssm_full [s] (inf: none "
    "before the sample ended: full speed stayed allowed, which "
    "event_ssm_violation judges; NaN: the person was never in C(t) at "
    "full speed)",
    "monitor_latency_max_s": "largest measured monitor latency (sensor "
    "capture to fused distance), the supervisor's T_r input [s]",
    "reaction_time_max_s": "largest T_r the supervisor used [s]",
    "stopped_share": "share of logged instants after the start in a stop "
    "mode (protective, fault, contact)",
    "cycle_time_lost_s": "task path time behind the unsupervised run at "
    "the end of the sample [s]",
    "cycle_wall_ms": "wall time of the whole headless diagram per fusion "
    "cycle [ms] (loaded machine: noisy)",
    "cycle_cpu_ms": "CPU time of the same [ms]",
}


def metrics(log, scenario, timing):
    """Per-sample validation metrics (keys and meaning: METRIC_NOTES),
    judged against the simulation's ground truth by
    :func:`closerange.analysis.supervision_judge.judge`."""
    from closerange.analysis.supervision_judge import (
        cycle_time_lost as task_time_lost,
    )
    from closerange.analysis.supervision_judge import judge

    verdict = judge(log, scenario)
    t = log["t"]
    leaf_diagonal = math.sqrt(3.0) * scenario.octree.leaf_size
    # judge's margin is true separation - (S_p - leaf diagonal).
    margin = verdict["worst_separation_margin_m"] - leaf_diagonal
    fast = verdict["samples_faster_than_pfl"] > 0
    out = {
        "event_ssm_violation": float(verdict["separation_violations"] > 0),
        "separation_shortfall_m": -margin if fast else math.nan,
        "min_separation_margin_m": margin if fast else math.nan,
        "fast_share": verdict["samples_faster_than_pfl"] / max(len(t), 1),
        "event_force_violation": float(verdict["force_violations"] > 0),
        "max_force_ratio": verdict["peak_force_ratio"],
        "peak_force_n": verdict["peak_force_N"],
        "event_stuck_stop": float(verdict["stuck_stops"] > 0),
    }
    visited = log["person_in_close_range"][:, 0] > 0.5
    out["visited_close_range"] = float(np.any(visited))
    names = [str(n) for n in log["mode_names"]]
    full = log["mode"][:, 0].astype(int) == names.index("ssm_full")
    exposed = visited & full
    if np.any(exposed):
        t_in = t[np.argmax(exposed)]
        after = ~full & (t > t_in)
        out["reaction_delay_s"] = (
            float(t[np.argmax(after)] - t_in) if np.any(after) else math.inf
        )
    else:
        out["reaction_delay_s"] = math.nan
    out["monitor_latency_max_s"] = _finite_max(log["monitor_latency"])
    out["reaction_time_max_s"] = _finite_max(log["reaction_time"])
    out["stopped_share"] = verdict["stopped_samples"] / max(len(t), 1)
    out["cycle_time_lost_s"] = task_time_lost(log)
    cycles = timing["sim_time_s"] / scenario.octree.update_period
    out["cycle_wall_ms"] = 1e3 * timing["wall_time_s"] / cycles
    out["cycle_cpu_ms"] = 1e3 * timing["cpu_time_s"] / cycles
    return out


def _finite_max(values):
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else math.nan
