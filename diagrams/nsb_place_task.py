"""The youBot place task with distributed proximity sensing (seed §5.3).

The robot opens its gripper, a person hands it an object, it closes the
gripper and carries the object into a box along an end-effector path
planned off-line (straight segments between ``ee_waypoints``, blended by a
shape-preserving cubic). Ten Sharp IR sensors on the base and the arm
(``IrProximitySensors``) feed the protective buffer (``ProtectiveBuffer``)
and the NSB flexible planner (``NsbController``), which commands the joint
velocities of the 8-DoF youBot (base x, y, yaw + 5 arm joints). The robot is
kinematic: its controlled joint positions are the discrete-time integral of
the command at the sensors' rate (300 Hz), q[n+1] = q[n] + h qdot[n].

Scenarios (``diagrams/scenarios/nsb_*.yaml``) share this module:
``nsb_case1`` (only the box), ``nsb_case2`` (an unexpected obstacle, planner
disabled: contact), ``nsb_case3`` (same obstacle, planner enabled),
``nsb_case3_switch`` (case 3 with the switching lambda (5.10)) and
``nsb_case4`` (cluttered scene with a horizontal beam).

The true robot-obstacle distance comes from SceneGraph
(``GroundTruthDistance``) and is only logged: the controller never sees it.
"""

import dataclasses
from dataclasses import field
from pathlib import Path

import numpy as np
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    AffineSystem,
    Demultiplexer,
    DiscreteTimeIntegrator,
    Multiplexer,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from closerange.diagrams.keyframes import (
    Keyframe,
    KeyframeMotion,
    add_keyframe_source,
    add_scripted_motion,
)
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScenarioBase
from closerange.diagrams.scene import (
    add_kinematic_scene,
    add_meshcat_visualizers,
    model_instance,
)
from closerange.systems.common.config import ConfigError, require
from closerange.systems.common.model_paths import MODELS_DIR
from closerange.systems.distance.true_distance import GroundTruthDistance
from closerange.systems.proximity.ir_proximity import (
    SENSOR_TYPES,
    IrProximityConfig,
    IrProximitySensors,
    load_sensor_array,
)
from closerange.systems.proximity.nsb_controller import (
    NsbController,
    NsbControllerConfig,
)
from closerange.systems.proximity.protective_buffer import (
    ProtectiveBuffer,
    ProtectiveBufferConfig,
)


def _youbot_controller():
    return NsbControllerConfig(
        joints=[
            "base_x",
            "base_y",
            "base_yaw",
            "arm_joint_1",
            "arm_joint_2",
            "arm_joint_3",
            "arm_joint_4",
            "arm_joint_5",
        ],
        model_instance="youbot",
        task_frame="arm_link_5",
        # W favours the arm (seed footnote 1): base joints weigh 0.2.
        joint_weights=[0.2, 0.2, 0.2, 1.0, 1.0, 1.0, 1.0, 1.0],
    )


@dataclasses.dataclass
class Waypoint:
    """The task point's desired position [m] in W at ``time`` [s]."""

    time: float = 0.0
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclasses.dataclass
class Scenario(ScenarioBase):
    """The place task.

    Attributes:
      robot_instance: the youBot's model instance.
      human_instance: the person handing over the object ("" = none).
      sensors_file: the sensor list (IrSensorArray YAML), relative to
        models/ (used when ``ir.sensors`` is empty).
      ir: IR sensor configuration (its publish_period is the control period).
      buffer: rest lengths of the protective buffer.
      controller: NSB controller gains and joints.
      initial_positions: joint name -> initial value [m, rad] of the robot.
      ee_waypoints: the off-line planned path; the first waypoint's position
        is replaced by the task point at ``initial_positions`` when
        ``start_at_initial_pose`` (so the path starts where the robot is).
      start_at_initial_pose: see above.
      gripper_motion: keyframes of the gripper (non-controlled) joints.
      human_motion: keyframes of the person.
      obstacle_instances: model instances the true distance is measured to
        (empty: every instance except the robot, the human and
        ``ir.ignore_model_instances``).
      show_collision: also draw collision geometry in Meshcat.
    """

    robot_instance: str = "youbot"
    human_instance: str = ""
    sensors_file: str = "youbot/ir_sensors.yaml"
    ir: IrProximityConfig = field(
        default_factory=lambda: IrProximityConfig(sensors=[])
    )
    buffer: ProtectiveBufferConfig = field(
        default_factory=ProtectiveBufferConfig
    )
    controller: NsbControllerConfig = field(default_factory=_youbot_controller)
    initial_positions: dict[str, float] = field(default_factory=dict)
    ee_waypoints: list[Waypoint] = field(default_factory=list)
    start_at_initial_pose: bool = True
    gripper_motion: KeyframeMotion = field(default_factory=KeyframeMotion)
    human_motion: KeyframeMotion = field(default_factory=KeyframeMotion)
    obstacle_instances: list[str] = field(default_factory=list)
    show_collision: bool = False

    def validate(self):
        super().validate()
        require(
            len(self.ee_waypoints) >= 2,
            self,
            "ee_waypoints",
            "needs at least two waypoints",
        )
        times = [w.time for w in self.ee_waypoints]
        require(
            all(b > a for a, b in zip(times, times[1:])),
            self,
            "ee_waypoints",
            f"times {times} must increase strictly",
        )
        require(
            all(len(w.position) == 3 for w in self.ee_waypoints),
            self,
            "ee_waypoints",
            "positions must have 3 entries [m]",
        )


def _sensor_config(scenario):
    ir = dataclasses.replace(scenario.ir)
    if not ir.sensors:
        ir.sensors = load_sensor_array(str(MODELS_DIR / scenario.sensors_file))
        for sensor in ir.sensors:
            if not sensor.model_instance:
                sensor.model_instance = scenario.robot_instance
    ir.random_seed = scenario.random_seed
    ir.validate()
    return ir


def _robot_position_assembly(plant, robot, controlled_joints, q0_controlled):
    """AffineSystem y = D [dq_ctrl; q_keyframes] + y0 giving the robot
    instance's positions: controlled joints = q0 + dq (from the integrator),
    the others (gripper) from the keyframe source."""
    full = plant.GetPositionsFromArray(
        robot, np.arange(plant.num_positions(), dtype=float)
    ).astype(int)
    slot = {int(i): k for k, i in enumerate(full)}
    n_inst = len(full)
    n_ctrl = len(controlled_joints)
    D = np.zeros((n_inst, n_ctrl + n_inst))
    y0 = np.zeros(n_inst)
    controlled_slots = set()
    for j, joint in enumerate(controlled_joints):
        k = slot[joint.position_start()]
        D[k, j] = 1.0
        y0[k] = q0_controlled[j]
        controlled_slots.add(k)
    for k in range(n_inst):
        if k not in controlled_slots:
            D[k, n_ctrl + k] = 1.0
    return AffineSystem(
        np.zeros((0, 0)),
        np.zeros((0, n_ctrl + n_inst)),
        np.zeros(0),
        np.zeros((n_inst, 0)),
        D,
        y0,
    )


def ee_path(waypoints, start=None):
    """PiecewisePolynomial of the desired task point (3,) over time."""
    times = np.array([w.time for w in waypoints])
    points = np.array([w.position for w in waypoints], dtype=float).T
    if start is not None:
        points[:, 0] = start
    if len(times) < 3:
        return PiecewisePolynomial.FirstOrderHold(times, points)
    return PiecewisePolynomial.CubicShapePreserving(
        times, points, zero_end_point_derivatives=True
    )


def build(scenario, meshcat):
    builder = DiagramBuilder()
    moving = [scenario.robot_instance]
    if scenario.human_instance:
        moving.append(scenario.human_instance)
    scene = add_kinematic_scene(
        builder, scenario.directives, moving_instances=moving
    )
    plant = scene.plant
    robot = model_instance(plant, scenario.robot_instance)

    ir_config = _sensor_config(scenario)
    period = ir_config.publish_period
    controller_config = scenario.controller
    if not controller_config.sensor_max_ranges:
        controller_config = dataclasses.replace(
            controller_config,
            sensor_max_ranges=[
                SENSOR_TYPES[s.type]["max_range"] for s in ir_config.sensors
            ],
        )

    # -- Robot: q = q0 + discrete integral of the commanded joint velocity.
    joints = [
        plant.GetJointByName(name, robot) for name in controller_config.joints
    ]
    q0 = []
    for joint in joints:
        q0.append(
            scenario.initial_positions.get(
                joint.name(), joint.default_positions()[0]
            )
        )
    for name in scenario.initial_positions:
        if not plant.HasJointNamed(name, robot):
            raise ConfigError(
                f"Scenario.initial_positions: no joint {name!r} "
                f"in {scenario.robot_instance!r}"
            )
    other_defaults = {
        n: v
        for n, v in scenario.initial_positions.items()
        if n not in controller_config.joints
    }
    q0 = np.array(q0)
    integrator = builder.AddSystem(DiscreteTimeIntegrator(len(joints), period))
    integrator.set_name("joint_integrator")
    gripper_motion = scenario.gripper_motion
    if not gripper_motion.keyframes and other_defaults:
        gripper_motion = KeyframeMotion(
            keyframes=[Keyframe(time=0.0, positions=dict(other_defaults))]
        )
    gripper = add_keyframe_source(builder, plant, robot, gripper_motion)
    mux = builder.AddSystem(
        Multiplexer([len(joints), plant.num_positions(robot)])
    )
    assembly = builder.AddSystem(
        _robot_position_assembly(plant, robot, joints, q0)
    )
    assembly.set_name("robot_positions")
    builder.Connect(integrator.get_output_port(), mux.get_input_port(0))
    builder.Connect(gripper.get_output_port(), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), assembly.get_input_port())
    builder.Connect(
        assembly.get_output_port(),
        scene.position_input(scenario.robot_instance),
    )
    q_controlled = builder.AddSystem(
        AffineSystem(
            np.zeros((0, 0)),
            np.zeros((0, len(joints))),
            np.zeros(0),
            np.zeros((len(joints), 0)),
            np.eye(len(joints)),
            q0,
        )
    )
    q_controlled.set_name("q_controlled")
    builder.Connect(
        integrator.get_output_port(), q_controlled.get_input_port()
    )

    if scenario.human_instance:
        add_scripted_motion(
            builder, scene, scenario.human_instance, scenario.human_motion
        )

    positions = scene.position_mux.GetOutputPort("positions")

    # -- Sensors, buffer, controller.
    sensors = builder.AddSystem(
        IrProximitySensors(plant, scene.scene_graph, ir_config)
    )
    sensors.set_name("ir_sensors")
    builder.Connect(
        scene.query_output_port(), sensors.GetInputPort("geometry_query")
    )
    # The q that poses the SceneGraph: plant-body frames posed in numba.
    builder.Connect(positions, sensors.GetInputPort("positions"))
    buffer = builder.AddSystem(
        ProtectiveBuffer(plant, ir_config.sensors, scenario.buffer)
    )
    buffer.set_name("protective_buffer")
    builder.Connect(
        sensors.GetOutputPort("distance"), buffer.GetInputPort("distance")
    )
    builder.Connect(
        sensors.GetOutputPort("direction_W"),
        buffer.GetInputPort("direction_W"),
    )
    builder.Connect(positions, buffer.GetInputPort("positions"))
    # A sensor fault makes the buffer's outputs the most restrictive, and a
    # buffer fault stops the controller.
    builder.Connect(
        sensors.GetOutputPort("fault"), buffer.GetInputPort("sensor_fault")
    )

    controller = builder.AddSystem(
        NsbController(plant, controller_config, len(ir_config.sensors))
    )
    controller.set_name("nsb_controller")
    context = plant.CreateDefaultContext()
    q_full = plant.GetPositions(context)
    for joint, value in zip(joints, q0):
        q_full[joint.position_start()] = value
    for name, value in other_defaults.items():
        q_full[plant.GetJointByName(name, robot).position_start()] = value
    plant.SetPositions(context, q_full)
    task_frame = plant.GetFrameByName(controller_config.task_frame, robot)
    x_start = plant.CalcPointsPositions(
        context,
        task_frame,
        np.array(controller_config.p_EQ),
        plant.world_frame(),
    ).ravel()
    path = ee_path(
        scenario.ee_waypoints,
        x_start if scenario.start_at_initial_pose else None,
    )
    path_source = builder.AddSystem(
        TrajectorySource(
            path,
            output_derivative_order=1,
            zero_derivatives_beyond_limits=True,
        )
    )
    path_source.set_name("ee_path")
    split = builder.AddSystem(Demultiplexer([3, 3]))
    builder.Connect(path_source.get_output_port(), split.get_input_port())
    builder.Connect(split.get_output_port(0), controller.GetInputPort("x_d"))
    builder.Connect(
        split.get_output_port(1), controller.GetInputPort("xdot_d")
    )
    builder.Connect(positions, controller.GetInputPort("positions"))
    builder.Connect(
        buffer.GetOutputPort("sigma"), controller.GetInputPort("sigma")
    )
    builder.Connect(
        buffer.GetOutputPort("J_o"), controller.GetInputPort("J_o")
    )
    builder.Connect(
        sensors.GetOutputPort("distance"), controller.GetInputPort("distance")
    )
    builder.Connect(
        buffer.GetOutputPort("fault"),
        controller.GetInputPort("upstream_fault"),
    )
    builder.Connect(
        controller.GetOutputPort("qdot"), integrator.get_input_port()
    )

    # -- Ground truth: robot vs obstacles (SceneGraph signed distance).
    ignored = {
        scenario.robot_instance,
        scenario.human_instance,
        *ir_config.ignore_model_instances,
    }
    if scenario.obstacle_instances:
        obstacle_names = list(scenario.obstacle_instances)
    else:
        obstacle_names = [
            plant.GetModelInstanceName(i)
            for i in _instances(plant)
            if plant.GetModelInstanceName(i) not in ignored
            and _has_collision(plant, i)
        ]
    truth = builder.AddSystem(
        GroundTruthDistance(
            plant,
            [robot],
            [model_instance(plant, n) for n in obstacle_names],
        )
    )
    truth.set_name("true_distance")
    builder.Connect(scene.query_output_port(), truth.get_input_port())

    add_meshcat_visualizers(
        builder, scene.scene_graph, meshcat, scenario.show_collision
    )

    signals = {
        "sigma": buffer.GetOutputPort("sigma"),
        "lambda": controller.GetOutputPort("lambda"),
        "d_min": controller.GetOutputPort("d_min"),
        "min_distance": truth.GetOutputPort("min_distance"),
        "ee_error": controller.GetOutputPort("ee_error"),
        "x_ee": controller.GetOutputPort("x"),
        "x_d": split.get_output_port(0),
        "qdot": controller.GetOutputPort("qdot"),
        "q": q_controlled.get_output_port(),
        "saturated": controller.GetOutputPort("saturated"),
        "joints_at_limit": controller.GetOutputPort("joints_at_limit"),
        "fault": controller.GetOutputPort("fault"),
        "closest_points_W": truth.GetOutputPort("closest_points_W"),
        "energies": buffer.GetOutputPort("energies"),
        "distance": sensors.GetOutputPort("distance"),
        "beam_distance": sensors.GetOutputPort("beam_distance"),
        "detected": sensors.GetOutputPort("detected"),
        "voltage": sensors.GetOutputPort("voltage"),
        "adc_counts": sensors.GetOutputPort("adc_counts"),
        "normalized_output": sensors.GetOutputPort("normalized_output"),
    }
    sensor_names = [
        s.name or f"ir_{k + 1}" for k, s in enumerate(ir_config.sensors)
    ]

    def finish(simulator, root_context, out_dir):
        return {
            "sensor_names": np.array(sensor_names),
            "obstacle_instances": np.array(obstacle_names),
            "ee_target": np.asarray(path.value(path.end_time())).ravel(),
        }

    def plot_fn(log, out_dir):
        return plot(log, out_dir, scenario, sensor_names)

    return BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=plot_fn,
        finish=finish,
        keep_alive=[plant],
    )


def _instances(plant):
    return [ModelInstanceIndex(i) for i in range(plant.num_model_instances())]


def _has_collision(plant, instance):
    return any(
        plant.GetCollisionGeometriesForBody(plant.get_body(b))
        for b in plant.GetBodyIndices(instance)
    )


def relevant_sensors(log, threshold=0.3):
    """Indices of sensors whose normalised output ever exceeds
    ``threshold`` (the 'relevant sensors' of Figures 16, 18, 19)."""
    peak = log["normalized_output"].max(axis=0)
    return [k for k in np.argsort(-peak) if peak[k] > threshold]


def plot(log, out_dir, scenario, sensor_names):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    t = log["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    relevant = relevant_sensors(log) or list(
        range(log["normalized_output"].shape[1])
    )
    for k in relevant:
        axes[0].plot(t, log["normalized_output"][:, k], label=sensor_names[k])
    axes[0].set_ylabel("normalised IR output")
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_title(scenario.description, fontsize=10)
    axes[1].plot(t, log["sigma"][:, 0], color="tab:red", label="sigma")
    axes[1].set_ylabel("pseudo-energy sigma [m$^2$]")
    ax_l = axes[1].twinx()
    ax_l.plot(t, log["lambda"][:, 0], color="tab:gray", lw=0.8, label="lambda")
    ax_l.set_ylabel("lambda", color="tab:gray")
    ax_l.set_ylim(-0.05, 1.05)
    axes[2].plot(t, log["min_distance"][:, 0], label="true min distance")
    axes[2].plot(
        t, np.linalg.norm(log["ee_error"], axis=1), label="|x_d - k(q)|"
    )
    axes[2].axhline(0.0, color="k", lw=0.5)
    axes[2].set_ylabel("[m]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "nsb_sensors_sigma.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(t, log["qdot"][:, :3])
    axes[0].set_ylabel("base command [m/s, rad/s]")
    axes[0].legend(["x", "y", "yaw"], fontsize=8)
    axes[1].plot(t, log["qdot"][:, 3:])
    axes[1].set_ylabel("arm command [rad/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path2 = out_dir / "nsb_qdot.png"
    fig.savefig(path2, dpi=110)
    plt.close(fig)
    return [path, path2]


def task_metrics(log):
    """Evidence numbers of one run: min true distance [m], final
    end-effector error [m], the largest sigma [m^2], and the total variation
    of q-dot per second (a chattering measure) [rad/s per s]."""
    qdot = log["qdot"]
    t = log["t"]
    total_variation = np.abs(np.diff(qdot, axis=0)).sum() / (t[-1] - t[0])
    return dict(
        min_true_distance=float(log["min_distance"].min()),
        final_ee_error=float(np.linalg.norm(log["ee_error"][-1])),
        max_sigma=float(log["sigma"].max()),
        qdot_total_variation_per_s=float(total_variation),
    )
