"""Self-filter demo (seed §3.2–3.3): the OmniRob + LWR's two mast Kinects
and two laser scanners, each followed by the robot self-filter, while a
person walks up and reaches for the arm.

Reads top to bottom like the seed: a kinematic scene; the robot follows a
joint path, the human a scripted reach; two Kinect-like depth cameras on the
platform's masts and two 270° laser scanners at its corners; the *measured*
robot positions (optionally delayed) drive one self-filter per sensor, which
splits every frame into robot and obstacle points. Meshcat shows the
obstacle points red and the robot points blue, in the world frame; the log
holds the per-sensor counts and the share of valid pixels the filter gets
right against the camera's label image.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import DiscreteTimeDelay

from closerange.diagrams.keyframes import add_scripted_motion
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScriptedScenario
from closerange.diagrams.scene import (
    add_kinematic_scene,
    add_meshcat_visualizers,
)
from closerange.systems.common.config import require, require_non_negative
from closerange.systems.perception.classified_rays import OBSTACLE, ROBOT
from closerange.systems.perception.cloud_meshcat import CloudDrawer
from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.perception.fault_injection import (
    AddSignalFaults,
    faults_of,
)
from closerange.systems.perception.label_score import LabelScore
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.perception.self_filter import (
    AddSelfFilteredSensor,
    SelfFilterConfig,
)


@dataclasses.dataclass
class Scenario(ScriptedScenario):
    """Self-filter demo (robot and person fields: ScriptedScenario).

    Attributes:
      cameras: depth cameras (``parent_frame`` on the robot's mounts).
      lasers: planar laser scanners.
      self_filter: the filter config (robot instances, padding, tolerance).
      measurement_latency: delay [s] of the measured robot positions fed to
        the filters (0: the true positions); rounded to ``latency_step``.
      latency_step: update period [s] of that delay line.
      draw_period: how often [s] the clouds are drawn into Meshcat.
      draw_stride: draw every n-th point (keeps replay.html small).
    """

    cameras: list[DepthCameraConfig] = dataclasses.field(default_factory=list)
    lasers: list[LaserScannerConfig] = dataclasses.field(default_factory=list)
    self_filter: SelfFilterConfig = dataclasses.field(
        default_factory=SelfFilterConfig
    )
    measurement_latency: float = 0.0
    latency_step: float = 0.01
    draw_period: float = 0.2
    draw_stride: int = 3

    def fault_targets(self):
        """Every camera and laser, and the measured robot positions."""
        return [s.name for s in self.cameras + self.lasers] + [
            "robot_positions"
        ]

    def validate(self):
        super().validate()
        require_non_negative(self, "measurement_latency")
        require(self.latency_step > 0, self, "latency_step", "must be > 0 s")
        require(self.draw_period > 0, self, "draw_period", "must be > 0 s")
        require(
            isinstance(self.draw_stride, int) and self.draw_stride >= 1,
            self,
            "draw_stride",
            "must be an integer >= 1",
        )
        names = [c.name for c in self.cameras] + [l.name for l in self.lasers]
        require(
            len(set(names)) == len(names),
            self,
            "cameras",
            f"sensor names {names} must be unique",
        )


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance, scenario.human_instance],
    )
    plant, scene_graph = scene.plant, scene.scene_graph
    robot = plant.GetModelInstanceByName(scenario.robot_instance)

    # Scripted motion of the robot and the person.
    robot_source = add_scripted_motion(
        builder, scene, scenario.robot_instance, scenario.robot_motion
    )
    add_scripted_motion(
        builder, scene, scenario.human_instance, scenario.human_motion
    )

    # The measured robot positions: the true ones, optionally delayed.
    measured = robot_source.get_output_port()
    steps = int(round(scenario.measurement_latency / scenario.latency_step))
    if steps > 0:
        delay = builder.AddNamedSystem(
            "measured_positions_delay",
            DiscreteTimeDelay(
                scenario.latency_step, steps, plant.num_positions(robot)
            ),
        )
        builder.Connect(measured, delay.get_input_port())
        measured = delay.get_output_port()
    measured = AddSignalFaults(
        builder, measured, scenario.faults, "robot_positions"
    )
    filter_config = scenario.self_filter
    if not filter_config.robot_model_instances:
        filter_config = dataclasses.replace(
            filter_config, robot_model_instances=[scenario.robot_instance]
        )
    robot_labels = plant.GetBodyIndices(robot)

    # Every sensor (its noise seeded from the scenario's), self-filtered
    # against the measured positions sampled when it captures; its clouds
    # drawn in Meshcat; the cameras scored against their label images.
    signals = {}
    for sensor_config in scenario.cameras + scenario.lasers:
        camera = isinstance(sensor_config, DepthCameraConfig)
        name = sensor_config.name
        sensor, filt, _, X_WS, _ = AddSelfFilteredSensor(
            builder,
            plant,
            scene_graph,
            _seeded(sensor_config, scenario.random_seed),
            filter_config,
            measured,
            render_label_image=camera,
            faults=faults_of(scenario.faults, name),
            fault_seed=scenario.random_seed,
        )
        drawer = builder.AddNamedSystem(
            f"cloud_drawer_{name}",
            CloudDrawer(
                meshcat,
                name,
                scenario.draw_period,
                scenario.draw_stride if camera else 1,
                point_size=0.012 if camera else 0.03,
            ),
        )
        for port in ("obstacle_cloud_S", "robot_cloud_S"):
            builder.Connect(
                filt.GetOutputPort(port), drawer.GetInputPort(port)
            )
        builder.Connect(X_WS, drawer.GetInputPort("X_WS"))
        signals[f"{name}_counts"] = filt.GetOutputPort("counts")
        if camera:
            score = builder.AddNamedSystem(
                f"label_score_{name}",
                LabelScore(
                    robot_labels, sensor_config.width, sensor_config.height
                ),
            )
            for port in ("class_image", "label_image"):
                source = filt if port == "class_image" else sensor
                builder.Connect(
                    source.GetOutputPort(port), score.GetInputPort(port)
                )
            signals[f"{name}_correct_fraction"] = score.GetOutputPort(
                "correct_fraction"
            )

    add_meshcat_visualizers(builder, scene_graph, meshcat)
    signals["q_robot"] = robot_source.get_output_port()
    signals["q_robot_measured"] = measured
    return BuiltScenario.from_builder(
        builder, scenario, signals, plot=plot, keep_alive=[plant]
    )


def _seeded(sensor_config, random_seed):
    """The sensor config with its noise seed mixed with the scenario's."""
    if isinstance(sensor_config, DepthCameraConfig):
        noise = dataclasses.replace(
            sensor_config.noise,
            seed=(random_seed * 7919 + sensor_config.noise.seed) % 2**31,
        )
        return dataclasses.replace(sensor_config, noise=noise)
    return dataclasses.replace(
        sensor_config, seed=(random_seed * 7919 + sensor_config.seed) % 2**31
    )


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    sensors = sorted(
        k[: -len("_counts")] for k in log if k.endswith("_counts")
    )
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name in sensors:
        counts = log[f"{name}_counts"]
        total = np.maximum(counts.sum(axis=1), 1)
        (line,) = axes[0].plot(
            t, counts[:, ROBOT] / total, label=f"{name} robot"
        )
        axes[0].plot(
            t,
            counts[:, OBSTACLE] / total,
            "--",
            color=line.get_color(),
            label=f"{name} obstacle",
        )
        if f"{name}_correct_fraction" in log:
            axes[1].plot(
                t, 100 * log[f"{name}_correct_fraction"][:, 0], label=name
            )
    axes[0].set_ylabel("share of rays")
    axes[0].set_title("Self-filter demo: robot (solid) / obstacle (dashed)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].set_ylabel("valid pixels correct vs label [%]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "self_filter_counts.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
