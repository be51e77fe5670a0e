"""Kinematic scenes: a plant that is posed, not simulated.

Most of the seed's experiments are kinematic: the robots are commanded in
joint velocity or follow a path, the human is scripted. A kinematic scene is
one :class:`MultibodyPlant` (robots, human, props) registered with a
:class:`SceneGraph` but not added to the diagram; its geometry poses come from
Drake's :class:`MultibodyPositionToGeometryPose`, fed by the full position
vector that :class:`ModelInstancePositionMux`
(``closerange.systems.common.model_instance_position_mux``) assembles from
one input per moving model instance. Cameras, Meshcat and the closerange
systems all read the same SceneGraph, and systems needing kinematics use
``scene.plant``.
"""

import dataclasses

from pydrake.geometry import (
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
    SceneGraph,
)
from pydrake.multibody.parsing import (
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from closerange.systems.common.config import ConfigError
from closerange.systems.common.model_instance_position_mux import (
    ModelInstancePositionMux,
)
from closerange.systems.common.model_paths import add_closerange_models


@dataclasses.dataclass
class KinematicScene:
    """Handles to a kinematic scene inside a DiagramBuilder.

    Attributes:
      plant: the finalized MultibodyPlant (not a system of the diagram).
      scene_graph: the SceneGraph system in the diagram.
      position_mux: ModelInstancePositionMux; connect each moving instance's
        positions to ``position_input(name)``.
      to_pose: the MultibodyPositionToGeometryPose system.
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    position_mux: ModelInstancePositionMux
    to_pose: MultibodyPositionToGeometryPose

    def position_input(self, model_instance_name):
        """The mux's ``<name>_positions`` input port."""
        port_name = f"{model_instance_name}_positions"
        if not self.position_mux.HasInputPort(port_name):
            raise ConfigError(
                f"model instance {model_instance_name!r} has no position "
                f"input: the moving instances are "
                f"{_moving_names(self.position_mux)}"
            )
        return self.position_mux.GetInputPort(port_name)

    def instance(self, name):
        """The model instance called ``name`` (ConfigError if absent)."""
        return model_instance(self.plant, name)

    def query_output_port(self):
        return self.scene_graph.get_query_output_port()


def _moving_names(mux):
    return [
        mux.get_input_port(i).get_name().removesuffix("_positions")
        for i in range(mux.num_input_ports())
    ]


def model_instance(plant, name):
    """``plant.GetModelInstanceByName(name)``, with a short ConfigError
    naming the value and the scene's instances when there is none."""
    if not plant.HasModelInstanceNamed(name):
        names = [
            plant.GetModelInstanceName(ModelInstanceIndex(i))
            for i in range(2, plant.num_model_instances())
        ]
        raise ConfigError(
            f"no model instance {name!r} in the scene (its instances: "
            f"{', '.join(names)})"
        )
    return plant.GetModelInstanceByName(name)


def load_directives(plant, directives):
    """Adds a list of ``ModelDirective`` to ``plant`` (closerange_models
    registered). Returns the added models (``ModelInstanceInfo`` list)."""
    parser = Parser(plant)
    add_closerange_models(parser)
    return ProcessModelDirectives(
        ModelDirectives(directives=list(directives)), plant, parser
    )


def add_kinematic_scene(builder, directives, moving_instances=None):
    """Builds a kinematic scene from model directives.

    Args:
      builder: the DiagramBuilder to add the SceneGraph and posing systems to.
      directives: list of ``ModelDirective`` (add_model, add_weld, ...).
      moving_instances: names of model instances that get a position input;
        default: every instance with at least one position.

    Returns: KinematicScene.
    """
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.set_name("scene_graph")
    plant = MultibodyPlant(time_step=0.0)
    plant.set_name("plant")
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    load_directives(plant, directives)
    plant.Finalize()
    if moving_instances is None:
        instances = [
            ModelInstanceIndex(i)
            for i in range(plant.num_model_instances())
            if plant.num_positions(ModelInstanceIndex(i)) > 0
        ]
    else:
        instances = [model_instance(plant, n) for n in moving_instances]
    mux = builder.AddSystem(ModelInstancePositionMux(plant, instances))
    mux.set_name("position_mux")
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    to_pose.set_name("to_geometry_pose")
    builder.Connect(mux.GetOutputPort("positions"), to_pose.get_input_port())
    builder.Connect(
        to_pose.get_output_port(),
        scene_graph.get_source_pose_port(plant.get_source_id()),
    )
    return KinematicScene(
        plant=plant, scene_graph=scene_graph, position_mux=mux, to_pose=to_pose
    )


def add_meshcat_visualizers(
    builder, scene_graph, meshcat, show_collision=False
):
    """Draws the scene's illustration geometry in Meshcat (path
    ``visual``) and, if asked, its collision geometry (``collision``,
    hidden until switched on in the Meshcat controls)."""
    MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        meshcat,
        MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual"),
    )
    if show_collision:
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kProximity,
                prefix="collision",
                visible_by_default=False,
            ),
        )
