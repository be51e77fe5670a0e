"""Extrinsic calibration of the OmniRob's Kinects with the arm as the target
(seed §3.3), and the conventional plate baseline.

Timeline (kinematic scene, platform at rest):
  1. calibration: the arm holds each camera's K chosen poses for ``dwell`` s
     (camera 0's poses, then camera 1's, ...); each camera's
     ArmCameraCalibrator captures its cloud in the middle of each of its own
     poses and, after the K-th, estimates X_BS;
  2. validation: the arm holds ``validation_poses`` (new random poses) while
     four self-filters per camera classify the same frames, given the
     nominal mount (before calibration), the plate baseline's mount, the
     calibrated X_PS and the simulated true mount (the filter's own floor);
     a scorer counts the robot pixels (label ground truth) left as obstacles.

The simulated cameras sit at the nominal mount composed with a mounting error
(``mounting_error_*``): that error is what the calibration must find. The
calibrators start from the nominal mount. The plate baseline renders, per
camera, a plate at a known pose away from the arm with the same camera and
noise, and fits X_BS from it
(closerange.systems.calibration.plate_calibration).
"""

import dataclasses
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScenarioBase
from closerange.diagrams.scene import add_kinematic_scene, load_directives
from closerange.systems.calibration.arm_calibration import (
    ArmCalibrationConfig,
    ArmCalibratorSystemConfig,
    ArmCameraCalibrator,
    pose_errors,
    resolve_base_frame,
    sample_arm_surface,
)
from closerange.systems.calibration.calibration_poses import (
    PoseSelectionConfig,
    select_calibration_poses,
)
from closerange.systems.calibration.plate_calibration import (
    PlateTargetConfig,
    calibrate_with_plate,
    plate_sdf,
)
from closerange.systems.common.config import ConfigError, require
from closerange.systems.common.pose_in_frame import PoseInFixedFrame
from closerange.systems.perception.depth_camera import (
    AddDepthCamera,
    DepthCameraConfig,
    KinectNoise,
    ensure_renderer,
    resolve_frame,
)
from closerange.systems.perception.label_score import LabelScore
from closerange.systems.perception.self_filter import (
    DepthSelfFilter,
    SelfFilterConfig,
)

LWR_JOINTS = [f"lwr_joint_{i}" for i in range(1, 8)]
LWR_BODIES = [f"lwr_link_{i}" for i in range(0, 8)]
# Self-filter variants run on the same frames: the X_PS they are given.
FILTER_VARIANTS = ("nominal", "plate", "calibrated", "true")


@dataclasses.dataclass
class CalibratedCamera:
    """One camera to calibrate.

    Attributes:
      camera: the depth camera; ``parent_frame`` + ``X_PS`` are the
        *nominal* mount (what the calibration starts from).
      mounting_error_xyz: translation [m] of the true camera from the
        nominal one, in the nominal camera frame.
      mounting_error_rpy_deg: roll-pitch-yaw [deg] of the true camera
        relative to the nominal one.
      plate_position_B: where the baseline's plate stands [m, base frame];
        it faces the camera (choose a place clear of the arm and props).
    """

    camera: DepthCameraConfig = dataclasses.field(
        default_factory=DepthCameraConfig
    )
    mounting_error_xyz: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    mounting_error_rpy_deg: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    plate_position_B: list[float] = dataclasses.field(
        default_factory=lambda: [1.9, 0.9, 1.0]
    )

    def validate(self):
        for name in (
            "mounting_error_xyz",
            "mounting_error_rpy_deg",
            "plate_position_B",
        ):
            require(
                len(getattr(self, name)) == 3,
                self,
                name,
                "must have 3 elements",
            )

    def X_error(self):
        """X_SnSt: the true camera in the nominal camera frame."""
        return RigidTransform(
            RollPitchYaw(np.radians(self.mounting_error_rpy_deg)),
            np.array(self.mounting_error_xyz, float),
        )


@dataclasses.dataclass
class Scenario(ScenarioBase):
    """Arm-as-target calibration scenario (see the module doc)."""

    robot_instance: str = "omnirob_lwr"
    arm_joints: list[str] = dataclasses.field(
        default_factory=lambda: list(LWR_JOINTS)
    )
    cameras: list[CalibratedCamera] = dataclasses.field(default_factory=list)
    registration: ArmCalibrationConfig = dataclasses.field(
        default_factory=lambda: ArmCalibrationConfig(
            arm_model_instances=["omnirob_lwr"],
            arm_body_names=list(LWR_BODIES),
            base_frame="omnirob_base",
        )
    )
    pose_selection: PoseSelectionConfig = dataclasses.field(
        default_factory=PoseSelectionConfig
    )
    # Explicit calibration poses [rad] (arm_joints order), used for every
    # camera instead of the automatic selection when not empty.
    arm_poses: list[list[float]] = dataclasses.field(default_factory=list)
    validation_poses: int = 4
    dwell: float = 0.5
    self_filter: SelfFilterConfig = dataclasses.field(
        default_factory=lambda: SelfFilterConfig(
            robot_model_instances=["omnirob_lwr"]
        )
    )
    plate: PlateTargetConfig = dataclasses.field(
        default_factory=PlateTargetConfig
    )

    def validate(self):
        super().validate()
        require(
            len(self.cameras) >= 1,
            self,
            "cameras",
            "list at least one camera to calibrate",
        )
        require(self.dwell > 0, self, "dwell", "must be > 0 s")
        require(
            abs(self.log_period - self.dwell) < 1e-9,
            self,
            "log_period",
            f"must equal dwell = {self.dwell} s (one log sample in the "
            f"middle of each pose)",
        )
        require(
            isinstance(self.validation_poses, int)
            and self.validation_poses >= 0,
            self,
            "validation_poses",
            "must be an integer >= 0",
        )
        for pose in self.arm_poses:
            require(
                len(pose) == len(self.arm_joints),
                self,
                "arm_poses",
                f"each pose needs {len(self.arm_joints)} joint angles",
            )


def _arm_positions(plant, robot, arm_joints, q_arm, q_instance_default):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot, q_instance_default)
    for name, value in zip(arm_joints, q_arm):
        plant.GetJointByName(name, robot).set_angle(context, value)
    return plant.GetPositions(context, robot).copy(), plant.GetPositions(
        context
    ).copy()


def nominal_and_true_X_BC(plant, frame_B, cam):
    """(X_BS nominal, X_BS true, X_BP) of a CalibratedCamera."""
    frame = resolve_frame(plant, cam.camera.parent_frame)
    context = plant.CreateDefaultContext()
    X_BP = plant.CalcRelativeTransform(context, frame_B, frame)
    X_PS = cam.camera.X_PS.GetDeterministicValue()
    return X_BP @ X_PS, X_BP @ X_PS @ cam.X_error(), X_BP


def choose_poses(scenario, plant, robot, frame_B, surface, cam):
    """The camera's calibration poses: explicit or selected (see
    closerange.systems.calibration.calibration_poses). Returns (K, arm joints)
    angles."""
    if scenario.arm_poses:
        return np.array(scenario.arm_poses, float)
    X_BS_nominal, _, _ = nominal_and_true_X_BC(plant, frame_B, cam)
    context = plant.CreateDefaultContext()
    joints = [plant.GetJointByName(n, robot) for n in scenario.arm_joints]
    selection = select_calibration_poses(
        plant,
        surface,
        frame_B,
        [j.name() for j in joints],
        plant.GetPositions(context),
        X_BS_nominal,
        cam.camera.camera_info(),
        cam.camera.min_range,
        cam.camera.max_range,
        scenario.pose_selection,
    )
    starts = [j.position_start() for j in joints]
    return selection.positions[:, starts]


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance],
    )
    plant = scene.plant
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    ensure_renderer(scene.scene_graph)
    inspector = scene.scene_graph.model_inspector()
    frame_B = resolve_base_frame(plant, scenario.registration)
    surface = sample_arm_surface(plant, inspector, scenario.registration)
    q_robot_default = plant.GetPositions(plant.CreateDefaultContext(), robot)

    # The pose sequence: each camera's K poses, then validation poses.
    per_camera_poses = [
        choose_poses(scenario, plant, robot, frame_B, surface, cam)
        for cam in scenario.cameras
    ]
    rng = np.random.default_rng(scenario.random_seed + 1000)
    joints = [plant.GetJointByName(n, robot) for n in scenario.arm_joints]
    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    validation = [
        rng.uniform(0.5 * lower, 0.5 * upper)
        for _ in range(scenario.validation_poses)
    ]
    sequence = [q for poses in per_camera_poses for q in poses] + validation
    q_instance = np.array(
        [
            _arm_positions(
                plant, robot, scenario.arm_joints, q, q_robot_default
            )[0]
            for q in sequence
        ]
    )
    # Pose k is held on [(k + 0.5) dwell, (k + 1.5) dwell) (pose 0 from t = 0),
    # so its middle is (k + 1) dwell: the log samples (period dwell) and the
    # captures see a frame rendered well inside the pose, never one rendered
    # at a pose switch.
    times = np.concatenate(
        [[0.0], (np.arange(len(sequence)) + 0.5) * scenario.dwell]
    )
    trajectory = PiecewisePolynomial.ZeroOrderHold(
        times, np.vstack([q_instance[:1], q_instance]).T
    )
    source = builder.AddSystem(TrajectorySource(trajectory))
    source.set_name("arm_pose_sequence")
    builder.Connect(
        source.get_output_port(), scene.position_input(scenario.robot_instance)
    )
    validation_start = (
        sum(len(p) for p in per_camera_poses) + 0.75
    ) * scenario.dwell
    needed = (len(sequence) + 0.75) * scenario.dwell
    if scenario.duration < needed:
        raise ConfigError(
            f"Scenario.duration = {scenario.duration}: the {len(sequence)} "
            f"poses held dwell = {scenario.dwell} s each need at least "
            f"{needed} s"
        )

    robot_labels = [
        int(b)
        for i in scenario.self_filter.robot_model_instances
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(i))
    ]
    signals = {"q_robot": source.get_output_port()}
    calibrators = []
    plate_results = []
    offset = 0
    for k, cam in enumerate(scenario.cameras):
        X_BS_nominal, X_BS_true, X_BP = nominal_and_true_X_BC(
            plant, frame_B, cam
        )
        true_config = dataclasses.replace(
            cam.camera,
            X_PS=Transform(
                cam.camera.X_PS.GetDeterministicValue() @ cam.X_error()
            ),
            rate_hz=4.0 / scenario.dwell,
        )
        true_config.noise = dataclasses.replace(
            cam.camera.noise, seed=scenario.random_seed + k
        )
        camera = AddDepthCamera(builder, plant, scene.scene_graph, true_config)
        K = len(per_camera_poses[k])
        calibrator = builder.AddSystem(
            ArmCameraCalibrator(
                plant,
                inspector,
                ArmCalibratorSystemConfig(
                    registration=scenario.registration,
                    # Just after the frame rendered in the middle of the pose.
                    first_capture_time=(offset + 1.1) * scenario.dwell,
                    capture_period=scenario.dwell,
                    num_poses=K,
                ),
                X_BS_nominal,
                camera_name=cam.camera.name,
            )
        )
        calibrator.set_name(f"calibrator_{cam.camera.name}")
        offset += K
        builder.Connect(
            camera.GetOutputPort("point_cloud_S"),
            calibrator.GetInputPort("point_cloud_S"),
        )
        builder.Connect(
            scene.position_mux.GetOutputPort("positions"),
            calibrator.GetInputPort("plant_positions"),
        )
        # The calibrated camera (sensor S) pose in the mount's parent P.
        to_parent = builder.AddSystem(
            PoseInFixedFrame(X_BP.inverse(), "X_BS", "X_PS")
        )
        builder.Connect(
            calibrator.GetOutputPort("X_BS"), to_parent.GetInputPort("X_BS")
        )
        calibrators.append((cam, calibrator, X_BS_nominal, X_BS_true, K))
        signals[f"calibration_status_{cam.camera.name}"] = (
            calibrator.GetOutputPort("calibration_status")
        )
        # Self-filters on the same frames: nominal mount, calibrated mount,
        # and the true mount (the filter's own floor, for reference).
        X_PS_true = X_BP.inverse() @ X_BS_true
        true_source = builder.AddSystem(
            ConstantValueSource(AbstractValue.Make(X_PS_true))
        )
        # The conventional baseline's mount, fitted before the run (its own
        # render of the plate), so its filter sees the same frames too.
        X_BS_plate, _ = plate_baseline(
            scenario,
            cam,
            X_BS_nominal,
            X_BS_true,
            scenario.random_seed + 100 + k,
        )
        plate_results.append(X_BS_plate)
        plate_source = builder.AddSystem(
            ConstantValueSource(
                AbstractValue.Make(X_BP.inverse() @ X_BS_plate)
            )
        )
        for variant in FILTER_VARIANTS:
            filt = builder.AddSystem(
                DepthSelfFilter(
                    plant,
                    scene.scene_graph,
                    dataclasses.replace(
                        cam.camera, name=f"{cam.camera.name}_{variant}"
                    ),
                    scenario.self_filter,
                )
            )
            builder.Connect(
                camera.GetOutputPort("depth_image"),
                filt.GetInputPort("depth_image"),
            )
            builder.Connect(
                source.get_output_port(), filt.GetInputPort("robot_positions")
            )
            if variant == "calibrated":
                builder.Connect(
                    to_parent.GetOutputPort("X_PS"), filt.GetInputPort("X_PS")
                )
            elif variant == "true":
                builder.Connect(
                    true_source.get_output_port(), filt.GetInputPort("X_PS")
                )
            elif variant == "plate":
                builder.Connect(
                    plate_source.get_output_port(), filt.GetInputPort("X_PS")
                )
            score = builder.AddSystem(
                LabelScore(robot_labels, cam.camera.width, cam.camera.height)
            )
            builder.Connect(
                filt.GetOutputPort("class_image"),
                score.GetInputPort("class_image"),
            )
            builder.Connect(
                camera.GetOutputPort("label_image"),
                score.GetInputPort("label_image"),
            )
            signals[f"selffilter_{variant}_{cam.camera.name}"] = (
                score.GetOutputPort("counts")
            )

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene.scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"),
        )

    def finish(simulator, root_context, out_dir):
        return finish_calibration(
            scenario,
            plant,
            frame_B,
            surface,
            calibrators,
            per_camera_poses,
            robot,
            q_robot_default,
            root_context,
            out_dir,
            validation_start,
            plate_results,
        )

    built = BuiltScenario.from_builder(
        builder,
        scenario,
        signals,
        plot=plot,
        finish=finish,
        keep_alive=[plant],
    )
    built.validation_start = validation_start
    return built


def workspace_points(
    plant, robot, arm_joints, surface, frame_B, poses, q_robot_default
):
    """The arm surface [m, B] over the given poses: where the filter needs
    the calibration to be right."""
    context = plant.CreateDefaultContext()
    points = []
    for q in poses:
        _, q_full = _arm_positions(
            plant, robot, arm_joints, q, q_robot_default
        )
        plant.SetPositions(context, q_full)
        points.append(surface.posed_in(plant, context, frame_B)[0])
    return np.vstack(points)


def plate_baseline(scenario, cam, X_BS_nominal, X_BS_true, seed):
    """Renders the plate (facing the camera at plate_position_B, the arm at
    its default pose) with the true camera and its noise; fits X_BS."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    load_directives(plant, scenario.directives)
    parser = Parser(plant)
    plate = parser.AddModelsFromString(plate_sdf(scenario.plate), "sdf")[0]
    frame_B = resolve_base_frame(plant, scenario.registration)
    # The plate's z (front normal) points at the camera; x horizontal.
    p_BT = np.array(cam.plate_position_B, float)
    z = X_BS_nominal.translation() - p_BT
    z /= np.linalg.norm(z)
    x = np.cross([0, 0, 1.0], z)
    x /= np.linalg.norm(x)
    X_BT = RigidTransform(
        RotationMatrix(np.column_stack([x, np.cross(z, x), z])), p_BT
    )
    plant.WeldFrames(frame_B, plant.GetFrameByName("plate", plate), X_BT)
    plant.Finalize()
    ensure_renderer(scene_graph, cam.camera.renderer_name)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    X_WB = plant.CalcRelativeTransform(
        plant_context, plant.world_frame(), frame_B
    )
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    world_id = plant.GetBodyFrameIdOrThrow(plant.world_body().index())
    ideal = query.RenderDepthImage(
        cam.camera.depth_render_camera(), world_id, X_WB @ X_BS_true
    )
    config = dataclasses.replace(cam.camera)
    config.noise = dataclasses.replace(cam.camera.noise, seed=seed)
    depth = KinectNoise(config).noisy_depth(ideal.data[:, :, 0], 0.0, seed)
    return calibrate_with_plate(
        depth, cam.camera.camera_info(), X_BT, X_BS_nominal, scenario.plate
    ), X_BT


def _errors_row(X_est, X_true, workspace):
    e = pose_errors(X_est, X_true, workspace)
    return [
        e["translation_m"],
        np.degrees(e["rotation_rad"]),
        e["workspace_rms_m"],
        e["workspace_max_m"],
    ]


def finish_calibration(
    scenario,
    plant,
    frame_B,
    surface,
    calibrators,
    per_camera_poses,
    robot,
    q_robot_default,
    root_context,
    out_dir,
    validation_start,
    plate_results,
):
    """Collects the estimates, the plate baseline and writes
    ``calibration.yaml`` (the calibrated X_PS of every camera)."""
    results = {}
    lines = []
    for k, (cam, calibrator, X_BS_nominal, X_BS_true, K) in enumerate(
        calibrators
    ):
        name = cam.camera.name
        context = calibrator.GetMyContextFromRoot(root_context)
        X_BS = calibrator.GetOutputPort("X_BS").Eval(context)
        status = calibrator.GetOutputPort("calibration_status").Eval(context)
        workspace = workspace_points(
            plant,
            robot,
            scenario.arm_joints,
            surface,
            frame_B,
            per_camera_poses[k],
            q_robot_default,
        )
        X_BS_plate = plate_results[k]
        rows = np.array(
            [
                _errors_row(X, X_BS_true, workspace)
                for X in (X_BS_nominal, X_BS, X_BS_plate)
            ]
        )
        results[f"errors_{name}"] = rows
        results[f"X_BS_estimate_{name}"] = X_BS.GetAsMatrix4()
        results[f"X_BS_true_{name}"] = X_BS_true.GetAsMatrix4()
        results[f"X_BS_plate_{name}"] = X_BS_plate.GetAsMatrix4()
        results[f"calibration_poses_{name}"] = per_camera_poses[k]
        frame = resolve_frame(plant, cam.camera.parent_frame)
        X_BP = plant.CalcRelativeTransform(
            plant.CreateDefaultContext(), frame_B, frame
        )
        X_PS = X_BP.inverse() @ X_BS
        rpy = RollPitchYaw(X_PS.rotation()).vector()
        lines.append(
            f"{name}:\n  parent_frame: {cam.camera.parent_frame}\n"
            f"  X_PS:\n    translation: "
            f"{np.round(X_PS.translation(), 6).tolist()}\n"
            f"    rotation: !Rpy {{ deg: "
            f"{np.round(np.degrees(rpy), 5).tolist()} }}\n"
            f"  # rms residual {status[2] * 1e3:.2f} mm, "
            f"{int(status[3])} inliers over {K} poses\n"
        )
    Path(out_dir, "calibration.yaml").write_text(
        "# closerange calibrate: calibrated camera mounts (X_PS in the "
        "parent frame)\n" + "".join(lines)
    )
    results["validation_start"] = np.array([validation_start])
    return results


def print_summary(log, scenario):
    """A table of the errors (before, arm-based, plate) and the self-filter
    counts."""
    print(
        f"{'camera':<14}{'method':<12}{'|dt| mm':>9}{'angle deg':>10}"
        f"{'ws rms mm':>11}{'ws max mm':>11}"
    )
    for cam in scenario.cameras:
        name = cam.camera.name
        for method, row in zip(
            ("nominal", "arm ICP", "plate"), log[f"errors_{name}"]
        ):
            print(
                f"{name:<14}{method:<12}{row[0] * 1e3:9.2f}{row[1]:10.3f}"
                f"{row[2] * 1e3:11.2f}{row[3] * 1e3:11.2f}"
            )
    t = log["t"]
    after = t > float(log["validation_start"][0])
    for cam in scenario.cameras:
        name = cam.camera.name
        for variant in FILTER_VARIANTS:
            s = log[f"selffilter_{variant}_{name}"][after]
            print(
                f"{name}: self-filter with {variant} X_PS: robot pixels "
                f"left as obstacle {int(s[:, 1].sum())} of "
                f"{int(s[:, 0].sum())} over {len(s)} frames"
            )


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    names = sorted(
        k[len("selffilter_nominal_") :]
        for k in log
        if k.startswith("selffilter_nominal_")
    )
    fig, axes = plt.subplots(
        len(names),
        1,
        figsize=(8, 2.8 * len(names)),
        squeeze=False,
        sharex=True,
    )
    for ax, name in zip(axes[:, 0], names):
        for variant, color in (
            ("nominal", "tab:red"),
            ("plate", "tab:orange"),
            ("calibrated", "tab:green"),
            ("true", "tab:gray"),
        ):
            s = log[f"selffilter_{variant}_{name}"]
            ax.plot(
                t,
                s[:, 1],
                color=color,
                label=f"robot pixels left as obstacle ({variant} X_PS)",
            )
        ax.axvline(float(log["validation_start"][0]), color="k", lw=0.5)
        ax.set_ylabel(name)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s] (validation after the vertical line)")
    fig.tight_layout()
    path = Path(out_dir) / "calibration_selffilter.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
