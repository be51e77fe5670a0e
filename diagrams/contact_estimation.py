"""Contact detection, force estimation, contact point and reaction (seed §6,
Experiments 1 and 2) on an arm pushed by a human hand.

The robot is a discrete MultibodyPlant (``plant``: Drake's
MultibodyPlantConfig, 1 ms by default) under a computed-torque joint
controller at the control period ``time_step`` (5 ms, the seed's cycle; its
torque zero-order held) tracking the admittance controller's reference. A
human hand pushes on a link (:class:`HumanHandPush`: a known force at a
point C on the link's surface, so the ground truth τ_ext = J_cᵀ F is exact;
the hand's sphere is what the Kinect-like camera, 2.8 m behind the robot
and 1.6 m high, sees). The momentum observer runs at the plant's step on
the actuation the plant applied (``applied_torque_output``), so its timing
is right whatever the controller. Per control step:

  plant state, applied τ ─► MomentumObserver ─► residual r, contact flag
  camera ─► DepthSelfFilter ─► ClassifiedRays ─► ContactLocator ─► C, link
  r, C ─► ContactForceEstimator ─► F̂ ─► AdmittanceController ─► (q_ref,
  q̇_ref) ─► JointTorqueController ─► τ (held) ─► plant

Scenarios: ``contact_soft`` (push on link 6 of our LWR IV for 0.74 s, soft
admittance), ``contact_stiff`` (push along z on link 3 for 4.65 s, stiff
admittance), ``contact_free_motion`` (no push; false-detection check) and
``contact_iiwa`` (a push on link 4 of Drake's KUKA iiwa 14 from
``package://drake_models``). Times in the plots are relative to the
contact start ``push.t_start``, as in the seed's figures.
"""

import dataclasses

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration,
    GeometrySet,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, Demultiplexer

from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScenarioBase
from closerange.diagrams.scene import load_directives
from closerange.systems.common.config import ConfigError, require
from closerange.systems.common.joint_measurement_noise import (
    JointMeasurementNoise,
    JointMeasurementNoiseConfig,
)
from closerange.systems.common.sinusoid_reference import SinusoidReference
from closerange.systems.contact.admittance_controller import (
    AdmittanceController,
    AdmittanceControllerConfig,
)
from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimator,
    ContactForceEstimatorConfig,
)
from closerange.systems.contact.contact_locator import (
    ContactLocator,
    ContactLocatorConfig,
)
from closerange.systems.contact.contact_meshcat_markers import (
    ContactMeshcatMarkers,
)
from closerange.systems.contact.human_hand_push import (
    HumanHandPush,
    PushConfig,
)
from closerange.systems.contact.joint_controller import (
    JointControllerConfig,
    JointTorqueController,
)
from closerange.systems.contact.momentum_observer import (
    MomentumObserver,
    MomentumObserverConfig,
    applied_torque_output,
)
from closerange.systems.contact.torque_hold import TorqueHold
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
)
from closerange.systems.perception.self_filter import (
    DepthSelfFilter,
    SelfFilterConfig,
)


@dataclasses.dataclass
class FreeMotionConfig:
    """A joint reference q0 + A sin(2π f t + φ) instead of the admittance
    (free-motion runs for false-detection statistics). ``speed_fraction``
    scales each joint's amplitude so that its peak speed 2π f A is this
    fraction of the joint's velocity limit."""

    enabled: bool = False
    frequencies_hz: list[float] = dataclasses.field(
        default_factory=lambda: [0.23, 0.31, 0.37, 0.29, 0.41, 0.43, 0.47]
    )
    phases_deg: list[float] = dataclasses.field(
        default_factory=lambda: [0, 40, 80, 120, 160, 200, 240]
    )
    speed_fraction: float = 0.9
    max_amplitude: float = 1.0  # [rad] cap on each amplitude
    ramp_time: float = 2.0  # [s] smooth start from rest

    def validate(self):
        require(
            0 < self.speed_fraction <= 1,
            self,
            "speed_fraction",
            "must be in (0, 1]",
        )
        require(
            len(self.frequencies_hz) == len(self.phases_deg),
            self,
            "phases_deg",
            "one phase per frequency",
        )


@dataclasses.dataclass
class Scenario(ScenarioBase):
    """Contact estimation scenario (see the module docstring).

    Attributes:
      robot_instance: the robot's model instance name (from
        ``directives``; the dynamic scene holds only its joints).
      plant: Drake's MultibodyPlantConfig of the simulated robot (discrete;
        time_step [s] is also the observer's period).
      time_step: the controllers' period [s] (seed: 5 ms), a multiple of
        the plant's step.
      q0: initial joint positions [rad].
      push: the human's push.
      observer_mass_scale: per-link factors on the masses in the observer's
        model (robustness to model error); empty: exact model.
      depth_camera_eye, depth_camera_target: the depth camera's position
        and the point it looks at [m] in W (sets ``camera.X_PS``; the
        camera's x axis is kept horizontal).
      camera_position, camera_target: the Meshcat viewpoint (front-left of
        the arm; the depth camera is behind it).
      use_camera: False skips the camera, self-filter and locator; the
        force estimator then gets the true contact point (an oracle
        locator), e.g. for free-motion runs and fast tests.
      free_motion: a sinusoidal joint reference replaces the admittance.
      noise: joint measurement noise on what the observer reads.
    """

    robot_instance: str = "lwr"
    plant: MultibodyPlantConfig = dataclasses.field(
        default_factory=lambda: MultibodyPlantConfig(time_step=0.001)
    )
    time_step: float = 0.005
    q0: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.6, 0.0, -1.3, 0.0, 0.8, 0.0]
    )
    push: PushConfig = dataclasses.field(default_factory=PushConfig)
    observer: MomentumObserverConfig = dataclasses.field(
        default_factory=MomentumObserverConfig
    )
    estimator: ContactForceEstimatorConfig = dataclasses.field(
        default_factory=ContactForceEstimatorConfig
    )
    locator: ContactLocatorConfig = dataclasses.field(
        default_factory=ContactLocatorConfig
    )
    admittance: AdmittanceControllerConfig = dataclasses.field(
        default_factory=AdmittanceControllerConfig.soft
    )
    joint_controller: JointControllerConfig = dataclasses.field(
        default_factory=JointControllerConfig
    )
    camera: DepthCameraConfig = dataclasses.field(
        default_factory=DepthCameraConfig
    )
    depth_camera_eye: list[float] = dataclasses.field(
        default_factory=lambda: [-2.8, 0.0, 1.6]
    )
    depth_camera_target: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.6]
    )
    camera_position: list[float] = dataclasses.field(
        default_factory=lambda: [1.9, -1.4, 1.3]
    )
    camera_target: list[float] = dataclasses.field(
        default_factory=lambda: [0.2, 0.2, 0.45]
    )
    self_filter: SelfFilterConfig = dataclasses.field(
        default_factory=lambda: SelfFilterConfig(robot_model_instances=["lwr"])
    )
    noise: JointMeasurementNoiseConfig = dataclasses.field(
        default_factory=JointMeasurementNoiseConfig
    )
    observer_mass_scale: list[float] = dataclasses.field(default_factory=list)
    use_camera: bool = True
    free_motion: FreeMotionConfig = dataclasses.field(
        default_factory=FreeMotionConfig
    )

    def validate(self):
        super().validate()
        require(self.time_step > 0, self, "time_step", "must be > 0 s")
        step = self.plant.time_step
        ratio = self.time_step / step if step > 0 else 0.0
        require(
            step > 0 and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9,
            self,
            "time_step",
            f"must be a multiple of plant.time_step = {step} s (> 0: a "
            "discrete plant)",
        )
        require(
            abs(self.observer.period - step) < 1e-12,
            self,
            "observer",
            f"observer.period = {self.observer.period} must equal "
            f"plant.time_step = {step} s",
        )
        require(
            abs(self.admittance.period - self.time_step) < 1e-12,
            self,
            "time_step",
            f"must equal admittance.period = {self.admittance.period}",
        )
        for name in ("depth_camera_eye", "depth_camera_target"):
            require(
                len(getattr(self, name)) == 3,
                self,
                name,
                "must be [x, y, z] in metres",
            )


def look_at(eye, target):
    """X_WC of a Drake camera (z forward, x right, y down) at ``eye``
    looking at ``target``, with x horizontal."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


def make_observer_model(scenario, directives=None):
    """The observer's own plant: the robot alone (continuous, no
    SceneGraph), and a context with the link masses scaled by
    ``observer_mass_scale``."""
    plant = MultibodyPlant(0.0)
    _load_robot_scene(plant, _robot_directives(scenario, directives))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    bodies = [plant.get_body(b) for b in plant.GetBodyIndices(robot)]
    moving = [
        b for b in bodies if b.default_mass() > 0 and not plant.IsAnchored(b)
    ]
    scales = scenario.observer_mass_scale
    if scales:
        require(
            len(scales) == len(moving),
            scenario,
            "observer_mass_scale",
            f"needs one factor per moving link ({len(moving)})",
        )
        for body, s in zip(moving, scales):
            body.SetMass(context, body.default_mass() * s)
    return plant, context


def _robot_directives(scenario, directives=None):
    """The directives that add (and weld) the robot instance only."""
    directives = scenario.directives if directives is None else directives
    keep = []
    for d in directives:
        if (
            d.add_model is not None
            and d.add_model.name == scenario.robot_instance
        ):
            keep.append(d)
        elif d.add_weld is not None and d.add_weld.child.startswith(
            scenario.robot_instance + "::"
        ):
            keep.append(d)
    if not keep:
        raise ValueError(
            f"robot_instance = {scenario.robot_instance!r}: "
            f"not added by the scenario's directives"
        )
    return keep


def _load_robot_scene(plant, directives):
    """load_directives with a hint when Drake cannot fetch drake_models."""
    try:
        load_directives(plant, directives)
    except RuntimeError as e:
        if "drake_models" not in str(e):
            raise
        raise ConfigError(
            "directives: package://drake_models could not be fetched; "
            "offline, set CLOSERANGE_DRAKE_MODELS to a local copy of Drake's "
            "model repository (e.g. ../shared/data/drake_models). Drake "
            f"said: {str(e).splitlines()[0]}"
        ) from e


def _add_robot_plant(builder, scenario):
    """The simulated robot (and its SceneGraph), filtered so that scene
    geometries never collide (the push is an applied force)."""
    plant, scene_graph = AddMultibodyPlant(scenario.plant, builder)
    plant.set_name("plant")
    _load_robot_scene(plant, scenario.directives)
    plant.Finalize()
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    nq = plant.num_positions(robot)
    require(
        plant.num_positions() == nq,
        scenario,
        "robot_instance",
        "the dynamic scene must hold only the robot's joints",
    )
    require(
        len(scenario.q0) == nq, scenario, "q0", f"needs {nq} joint positions"
    )
    geometries = GeometrySet(
        [
            g
            for b in range(plant.num_bodies())
            for g in plant.GetCollisionGeometriesForBody(
                plant.get_body(BodyIndex(b))
            )
        ]
    )
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(geometries)
    )
    plant.SetDefaultPositions(robot, np.asarray(scenario.q0, dtype=float))
    return plant, scene_graph, robot


def _add_contact_locator(builder, scenario, plant, scene_graph, robot, q):
    """Camera ─► self-filter ─► contact locator (seed Figure 21)."""
    X_WS = look_at(scenario.depth_camera_eye, scenario.depth_camera_target)
    camera_config = dataclasses.replace(
        scenario.camera, parent_frame="world", X_PS=Transform(X_WS)
    )
    filter_config = dataclasses.replace(
        scenario.self_filter,
        robot_model_instances=[scenario.robot_instance],
    )
    locator = builder.AddSystem(
        ContactLocator(
            plant, scene_graph.model_inspector(), [robot], scenario.locator
        )
    )
    locator.set_name("contact_locator")
    camera = AddDepthCamera(builder, plant, scene_graph, camera_config)
    self_filter = builder.AddSystem(
        DepthSelfFilter(plant, scene_graph, camera_config, filter_config)
    )
    builder.Connect(
        camera.GetOutputPort("depth_image"),
        self_filter.GetInputPort("depth_image"),
    )
    builder.Connect(q, self_filter.GetInputPort("robot_positions"))
    builder.Connect(
        self_filter.GetOutputPort("classified_rays"),
        locator.GetInputPort("rays"),
    )
    pose_source = builder.AddSystem(
        ConstantValueSource(AbstractValue.Make(X_WS))
    )
    builder.Connect(
        pose_source.get_output_port(), locator.GetInputPort("X_WS")
    )
    builder.Connect(q, locator.GetInputPort("position"))
    return locator


def _add_free_motion_reference(builder, scenario, model_plant):
    motion = scenario.free_motion
    nq = model_plant.num_positions()
    require(
        len(motion.frequencies_hz) == nq,
        motion,
        "frequencies_hz",
        f"needs {nq} frequencies",
    )
    limits = model_plant.GetVelocityUpperLimits()
    amplitudes = np.minimum(
        motion.speed_fraction
        * limits
        / (2 * np.pi * np.asarray(motion.frequencies_hz)),
        motion.max_amplitude,
    )
    sinusoid = builder.AddSystem(
        SinusoidReference(
            scenario.q0,
            amplitudes,
            motion.frequencies_hz,
            motion.phases_deg,
            motion.ramp_time,
        )
    )
    sinusoid.set_name("free_motion_reference")
    return sinusoid.GetOutputPort("desired_state")


def build(scenario, meshcat):
    builder = DiagramBuilder()
    plant, scene_graph, robot = _add_robot_plant(builder, scenario)
    nq, nv = plant.num_positions(robot), plant.num_velocities(robot)

    # The human's hand and the ground truth.
    hand = builder.AddSystem(HumanHandPush(plant, scene_graph, scenario.push))
    hand.set_name("human_hand")
    builder.Connect(
        plant.get_state_output_port(robot), hand.GetInputPort("robot_state")
    )
    builder.Connect(
        plant.get_body_poses_output_port(), hand.GetInputPort("body_poses")
    )
    builder.Connect(
        hand.GetOutputPort("applied_spatial_force"),
        plant.get_applied_spatial_force_input_port(),
    )
    builder.Connect(
        hand.GetOutputPort("hand_pose"),
        scene_graph.get_source_pose_port(hand.source_id),
    )

    # Proprioception: the momentum observer on its own model, reading the
    # (noisy) joint state and the actuation the plant applied.
    model_plant, model_context = make_observer_model(scenario)
    for b in plant.GetBodyIndices(robot):
        name = plant.get_body(b).name()
        require(
            model_plant.GetBodyByName(name).index() == b,
            scenario,
            "directives",
            f"add the robot first: body {name!r} must have "
            f"the same index in the scene and in the observer's model",
        )
    noise = builder.AddSystem(
        JointMeasurementNoise(
            nq,
            nv,
            scenario.noise,
            scenario.observer.period,
            scenario.random_seed,
        )
    )
    noise.set_name("joint_measurement_noise")
    builder.Connect(
        plant.get_state_output_port(robot), noise.GetInputPort("state")
    )
    builder.Connect(
        applied_torque_output(builder, plant, robot, scenario.observer.period),
        noise.GetInputPort("torque"),
    )
    observer = builder.AddSystem(
        MomentumObserver(model_plant, scenario.observer, model_context)
    )
    observer.set_name("momentum_observer")
    for name in ("position", "velocity", "torque"):
        builder.Connect(noise.GetOutputPort(name), observer.GetInputPort(name))
    robot_state = builder.AddSystem(Demultiplexer([nq, nv]))
    builder.Connect(
        plant.get_state_output_port(robot), robot_state.get_input_port()
    )
    q_true = robot_state.get_output_port(0)

    # Exteroception: camera, self-filter, contact locator.
    locator = None
    if scenario.use_camera:
        locator = _add_contact_locator(
            builder, scenario, plant, scene_graph, robot, q_true
        )
        contact_locations = locator.GetOutputPort("contact_locations")
    else:
        # Oracle locator: the true contact point while the hand touches.
        contact_locations = hand.GetOutputPort("contact_locations_true")

    # Force estimate and reaction.
    estimator = builder.AddSystem(
        ContactForceEstimator(model_plant, scenario.estimator)
    )
    estimator.set_name("contact_force_estimator")
    builder.Connect(
        noise.GetOutputPort("position"), estimator.GetInputPort("position")
    )
    builder.Connect(
        observer.GetOutputPort("residual"), estimator.GetInputPort("residual")
    )
    builder.Connect(
        contact_locations, estimator.GetInputPort("contact_locations")
    )
    admittance = builder.AddSystem(
        AdmittanceController(model_plant, scenario.admittance)
    )
    admittance.set_name("admittance_controller")
    builder.Connect(
        noise.GetOutputPort("position"), admittance.GetInputPort("position")
    )
    builder.Connect(
        estimator.GetOutputPort("force_estimate_W"),
        admittance.GetInputPort("force_estimate_W"),
    )
    builder.Connect(
        observer.GetOutputPort("contact_detected"),
        admittance.GetInputPort("contact_detected"),
    )
    builder.Connect(
        contact_locations, admittance.GetInputPort("contact_locations")
    )
    reference = admittance.GetOutputPort("desired_state")
    if scenario.free_motion.enabled:
        reference = _add_free_motion_reference(builder, scenario, model_plant)
    controller = builder.AddSystem(
        JointTorqueController(model_plant, scenario.joint_controller)
    )
    controller.set_name("joint_controller")
    builder.Connect(
        plant.get_state_output_port(robot), controller.GetInputPort("state")
    )
    builder.Connect(reference, controller.GetInputPort("desired_state"))
    # The hold starts with the torque that keeps q0 at rest (not zero).
    static = model_plant.CreateDefaultContext()
    model_plant.SetPositions(static, np.asarray(scenario.q0, dtype=float))
    torque_hold = builder.AddSystem(
        TorqueHold(
            scenario.time_step,
            -model_plant.CalcGravityGeneralizedForces(static),
        )
    )
    torque_hold.set_name("torque_hold")
    builder.Connect(
        controller.GetOutputPort("torque"),
        torque_hold.GetInputPort("commanded_torque"),
    )
    builder.Connect(
        torque_hold.GetOutputPort("held_torque"),
        plant.get_actuation_input_port(robot),
    )

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"),
        )
        meshcat.SetCameraPose(
            camera_in_world=np.asarray(scenario.camera_position, float),
            target_in_world=np.asarray(scenario.camera_target, float),
        )
        if locator is not None:
            markers = builder.AddSystem(ContactMeshcatMarkers(meshcat))
            markers.set_name("contact_markers")
            builder.Connect(
                locator.GetOutputPort("contact_point_W"),
                markers.GetInputPort("contact_point_W"),
            )
            builder.Connect(
                hand.GetOutputPort("contact_point_true_W"),
                markers.GetInputPort("contact_point_true_W"),
            )
            builder.Connect(
                estimator.GetOutputPort("force_estimate_W"),
                markers.GetInputPort("force_estimate_W"),
            )

    signals = {
        "residual": observer.GetOutputPort("residual"),
        "tau_ext_true": hand.GetOutputPort("tau_ext_true"),
        "contact_detected": observer.GetOutputPort("contact_detected"),
        "force_estimate": estimator.GetOutputPort("force_estimate_W"),
        "force_true": hand.GetOutputPort("force_true_W"),
        "force_observable_true": hand.GetOutputPort("force_observable_true_W"),
        "observable_rank": estimator.GetOutputPort("observable_rank"),
        "contact_point_true": hand.GetOutputPort("contact_point_true_W"),
        "initial_contact_point_true": hand.GetOutputPort(
            "initial_contact_point_W"
        ),
        "hand_position_true": hand.GetOutputPort("hand_position_W"),
        "hand_in_contact": hand.GetOutputPort("in_contact"),
        "admittance_displacement": admittance.GetOutputPort(
            "contact_displacement_W"
        ),
        "q": q_true,
        "v": noise.GetOutputPort("velocity"),
        "desired_state": reference,
        "torque_commanded": torque_hold.GetOutputPort("held_torque"),
    }
    if locator is not None:
        signals.update(
            {
                "contact_point_estimate": locator.GetOutputPort(
                    "contact_point_W"
                ),
                "contact_body": locator.GetOutputPort("contact_body"),
                "contact_valid": locator.GetOutputPort("contact_valid"),
                "hand_distance": locator.GetOutputPort("hand_distance"),
                "hand_position_estimate": locator.GetOutputPort(
                    "hand_position_W"
                ),
            }
        )
    return BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=lambda log, out_dir: plot_contact(log, out_dir, scenario),
        keep_alive=[model_plant, model_context],
    )


def contact_point_displacement(log, t_start):
    """p_WC0(t) − p_WC0(t_start) [m]: the displacement of the robot's
    material point where the push started (the seed's "Cartesian position
    error of the contact point with respect to its initial position")."""
    t = log["t"]
    p = log["initial_contact_point_true"]
    k0 = int(np.searchsorted(t, t_start - 1e-9))
    return p - p[min(k0, len(t) - 1)]


def plot_contact(log, out_dir, scenario):
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    t = log["t"] - scenario.push.t_start
    files = []
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax = axes[0, 0]
    for i in range(log["residual"].shape[1]):
        (line,) = ax.plot(t, log["residual"][:, i], label=f"r{i + 1}")
        ax.plot(
            t,
            log["tau_ext_true"][:, i],
            "--",
            color=line.get_color(),
            linewidth=0.8,
        )
    ax.set(
        title="Residual r (solid) and true τ_ext (dashed)",
        xlabel="t − t_contact [s]",
        ylabel="[N m]",
    )
    ax.legend(ncol=4, fontsize=7)
    ax = axes[0, 1]
    for i, name in enumerate("xyz"):
        (line,) = ax.plot(t, log["force_estimate"][:, i], label=f"F̂{name}")
        ax.plot(
            t,
            log["force_observable_true"][:, i],
            "--",
            color=line.get_color(),
            linewidth=0.8,
        )
    ax.set(
        title="Estimated force (solid), observable true force (dashed)",
        xlabel="t − t_contact [s]",
        ylabel="[N]",
    )
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    e = contact_point_displacement(log, scenario.push.t_start)
    e_adm = log["admittance_displacement"]
    for i, name in enumerate("xyz"):
        (line,) = ax.plot(t, e[:, i] * 100, label=f"e{name} (robot)")
        ax.plot(t, e_adm[:, i] * 100, ":", color=line.get_color())
    ax.set(
        title="Contact point position error w.r.t. contact start "
        "(dotted: admittance reference)",
        xlabel="t − t_contact [s]",
        ylabel="[cm]",
    )
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    if "contact_point_estimate" in log:
        err = np.linalg.norm(
            log["contact_point_estimate"] - log["contact_point_true"], axis=1
        )
        ax.plot(t, err * 100, label="‖ĉ − c‖ [cm]")
        ax.axhline(2.0, color="k", linestyle="--", linewidth=0.8, label="2 cm")
        ax.set(title="Contact point estimate error")
    else:
        ax.plot(t, np.linalg.norm(log["residual"], axis=1), label="‖r‖ [N m]")
        ax.axhline(
            scenario.observer.residual_threshold,
            color="k",
            linestyle="--",
            linewidth=0.8,
            label="r_th",
        )
        ax.set(title="Residual norm")
    ax.plot(t, log["contact_detected"][:, 0], label="contact detected")
    ax.set(xlabel="t − t_contact [s]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out_dir / "contact_estimation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    files.append(path)
    return files
