"""Walk-by demo: the OmniRob + LWR moves along a scripted joint path while a
person walks past it.

The smallest complete scenario: a kinematic scene (robot, human, props from
model directives), scripted motion for both, the true robot–human distance
from SceneGraph, Meshcat, and a log. The close-range monitor scenario builds
its sensors and monitors on the same pattern.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from closerange.diagrams.keyframes import add_scripted_motion
from closerange.diagrams.runner import BuiltScenario
from closerange.diagrams.scenario import ScriptedScenario
from closerange.diagrams.scene import (
    add_kinematic_scene,
    add_meshcat_visualizers,
)
from closerange.systems.distance.true_distance import GroundTruthDistance


@dataclasses.dataclass
class Scenario(ScriptedScenario):
    """Walk-by demo scenario (robot and person fields: ScriptedScenario).

    Attributes:
      show_collision: draw collision geometry in Meshcat as well.
    """

    show_collision: bool = False


def build(scenario, meshcat):
    builder = DiagramBuilder()
    scene = add_kinematic_scene(
        builder,
        scenario.directives,
        moving_instances=[scenario.robot_instance, scenario.human_instance],
    )
    plant = scene.plant
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    human = plant.GetModelInstanceByName(scenario.human_instance)
    robot_source = add_scripted_motion(
        builder, scene, scenario.robot_instance, scenario.robot_motion
    )
    human_source = add_scripted_motion(
        builder, scene, scenario.human_instance, scenario.human_motion
    )

    distance = builder.AddSystem(GroundTruthDistance(plant, [robot], [human]))
    distance.set_name("robot_human_distance")
    builder.Connect(
        scene.query_output_port(), distance.GetInputPort("query_object")
    )

    if meshcat is not None:  # None: headless (validation)
        add_meshcat_visualizers(
            builder, scene.scene_graph, meshcat, scenario.show_collision
        )

    signals = {
        "q_robot": robot_source.get_output_port(),
        "q_human": human_source.get_output_port(),
        "robot_human_distance": distance.GetOutputPort("min_distance"),
    }
    return BuiltScenario.from_builder(
        builder, scenario, signals, plot=plot, keep_alive=[plant]
    )


def plot(log, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(t, log["q_robot"])
    axes[0].set_ylabel("robot joint positions [rad, m]")
    axes[0].set_title("Walk-by demo")
    axes[1].plot(t, log["robot_human_distance"][:, 0], color="tab:red")
    axes[1].axhline(0.0, color="k", lw=0.5)
    axes[1].set_ylabel("robot–human distance [m]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "walkby_distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def closest_approach(log):
    """(time [s], distance [m]) of the closest robot–human approach."""
    k = int(np.argmin(log["robot_human_distance"][:, 0]))
    return log["t"][k], log["robot_human_distance"][k, 0]


# Validation (closerange.diagrams.validate) ---------------------------------

#: build(scenario, None) draws nothing (validation runs headless).
HEADLESS_BUILD = True
#: The metric a validation ranks its worst samples by (largest first).
METRICS_WORST = "closeness_m"
METRIC_NOTES = {
    "event_contact": "the person touched the robot (true distance <= 0)",
    "min_distance_m": "closest robot-person distance [m]",
    "closeness_m": "minus min_distance_m [m] (largest: the closest pass)",
    "closest_time_s": "when the closest approach happened [s]",
}


def metrics(log, scenario, timing):
    """Per-sample validation metrics (keys: METRIC_NOTES)."""
    t, d = closest_approach(log)
    return {
        "event_contact": float(d <= 0.0),
        "min_distance_m": float(d),
        "closeness_m": -float(d),
        "closest_time_s": float(t),
    }
