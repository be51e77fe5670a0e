"""Reachability demo (seed §3.2): the OmniRob + LWR follows a scripted joint
path and its close range, the reachability grid over a 0.5 s horizon, is
recomputed from the current state and drawn in Meshcat, each cell coloured by
the minimum time to reach it (red: now, blue: the horizon), like the seed's
Figures 1 and 6.
"""

import dataclasses

from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import DiagramBuilder

from closerange.diagrams.keyframes import KeyframeMotion, add_keyframe_source
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScenarioBase
from closerange.diagrams.scene import add_kinematic_scene
from closerange.systems.common.config import require
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSummary,
    ReachabilityGridSystem,
)
from closerange.systems.reachability.reachability_meshcat import (
    ReachabilityGridVisualizer,
    ReachabilityVisualizerConfig,
)


@dataclasses.dataclass
class Scenario(ScenarioBase):
    """Reachability demo scenario.

    Attributes:
      robot_instance: the robot model instance (its close range is drawn).
      robot_motion: keyframed joint trajectory of the robot (SI units).
      reachability: the grid's configuration (horizon, resolution, ...).
      visualizer: how the grid is drawn.
    """

    robot_instance: str = "omnirob_lwr"
    robot_motion: KeyframeMotion = dataclasses.field(
        default_factory=KeyframeMotion
    )
    reachability: ReachabilityGridConfig = dataclasses.field(
        default_factory=ReachabilityGridConfig
    )
    visualizer: ReachabilityVisualizerConfig = dataclasses.field(
        default_factory=ReachabilityVisualizerConfig
    )

    def validate(self):
        super().validate()
        require(
            bool(self.robot_instance),
            self,
            "robot_instance",
            "must name a model instance",
        )


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance],
    )
    plant = scene.plant
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    source = add_keyframe_source(builder, plant, robot, scenario.robot_motion)
    builder.Connect(
        source.get_output_port(), scene.position_input(scenario.robot_instance)
    )

    reachability = builder.AddSystem(
        ReachabilityGridSystem(
            plant, scene.scene_graph, [robot], scenario.reachability
        )
    )
    reachability.set_name("reachability_grid")
    builder.Connect(
        scene.position_mux.get_output_port(),
        reachability.GetInputPort("positions"),
    )
    summary = builder.AddSystem(ReachabilityGridSummary())
    summary.set_name("reachability_summary")
    builder.Connect(
        reachability.GetOutputPort("reachability_grid"),
        summary.GetInputPort("reachability_grid"),
    )
    if meshcat is not None:
        visualizer = builder.AddSystem(
            ReachabilityGridVisualizer(meshcat, scenario.visualizer)
        )
        visualizer.set_name("reachability_visualizer")
        builder.Connect(
            reachability.GetOutputPort("reachability_grid"),
            visualizer.GetInputPort("reachability_grid"),
        )
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene.scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"),
        )
    signals = {
        "q_robot": source.get_output_port(),
        "reachability_summary": summary.GetOutputPort("summary"),
    }
    return BuiltScenario.from_builder(
        builder, scenario, signals, plot=plot, keep_alive=[plant]
    )


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    summary = log["reachability_summary"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, log["q_robot"])
    axes[0].set_ylabel("joint positions [rad, m]")
    axes[0].set_title("Reachability demo: close range over a 0.5 s horizon")
    axes[1].plot(t, summary[:, 0], color="tab:blue")
    axes[1].set_ylabel("reachable volume [m³]")
    axes[2].plot(t, summary[:, 3], color="tab:green")
    axes[2].set_ylabel("mean min time [s]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "reachability_summary.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
