"""FramePoseInWorld against the plant's own kinematics."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.frame_pose import FramePoseInWorld
from closerange.systems.common.model_paths import (
    add_closerange_models,
    model_url,
)


def test_frame_pose_in_world_matches_plant_kinematics():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    parser.AddModels(url=model_url("omnirob_lwr/omnirob_lwr.sdf"))
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("omnirob_origin")
    )
    plant.Finalize()
    # A fixed offset frame on a moving body, and a further offset X_FS.
    frame = plant.GetFrameByName("camera_left_mount")
    X_FS = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0, 0, 0.03])
    pose = builder.AddSystem(FramePoseInWorld(plant, frame, X_FS))
    builder.Connect(
        scene_graph.get_query_output_port(), pose.GetInputPort("query_object")
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(context)
    rng = np.random.default_rng(0)
    for _ in range(3):
        plant.SetPositions(pc, rng.uniform(-1, 1, plant.num_positions()))
        X_WS = pose.GetOutputPort("X_WS").Eval(
            pose.GetMyContextFromRoot(context)
        )
        X_ref = (
            plant.CalcRelativeTransform(pc, plant.world_frame(), frame) @ X_FS
        )
        np.testing.assert_allclose(
            X_WS.GetAsMatrix4(), X_ref.GetAsMatrix4(), atol=1e-12
        )
