"""The self-filters on robots whose perception geometry is meshes (the
UR3e's glTF visuals with textures), against an analytic scene."""

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
)
from closerange.systems.perception.laser_scanner import (
    AddLaserScanner,
    LaserScannerConfig,
)
from closerange.systems.perception.self_filter import (
    AddScanSelfFilter,
    SelfFilterConfig,
)
from tests.fixtures.third_party_robots import (
    UR3E_CYLINDERS_URDF,
    drake_models_parser,
)

COLUMN_XY = np.array([0.45, 0.35])
COLUMN_R = 0.1
P_WS = np.array([-0.9, -0.2, 0.06])  # scanner, at the UR3e base's height


def ur3e_scan_scene(padding):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    (ur,) = drake_models_parser(plant).AddModels(url=UR3E_CYLINDERS_URDF)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("ur_base_link"))
    column = plant.AddRigidBody(
        "column",
        plant.AddModelInstance("env"),
        SpatialInertia.SolidSphereWithMass(1, 0.1),
    )
    plant.WeldFrames(
        plant.world_frame(),
        column.body_frame(),
        RigidTransform([*COLUMN_XY, 0.5]),
    )
    plant.RegisterVisualGeometry(
        column, RigidTransform(), Cylinder(COLUMN_R, 1.0), "column", [1] * 4
    )
    plant.Finalize()
    laser = LaserScannerConfig(
        X_PS=Transform(RigidTransform(P_WS)),
        max_range=4.0,
        noise_enabled=False,
    )
    scanner = AddLaserScanner(builder, plant, scene_graph, laser)
    filt = AddScanSelfFilter(
        builder,
        plant,
        scene_graph,
        scanner,
        SelfFilterConfig(robot_model_instances=["ur3e"], padding=padding),
    )
    builder.ExportInput(filt.GetInputPort("robot_positions"), "q_measured")
    diagram = builder.Build()
    return diagram, plant, ur, scanner, filt, laser


@pytest.mark.parametrize("padding", [0.0, 0.02])
def test_scan_filter_on_mesh_robot_matches_analytic_scene(padding):
    """Beams ending on the analytic column (or nothing) are obstacle or
    invalid, the rest hit the UR3e's meshes and are robot."""
    diagram, plant, ur, scanner, filt, laser = ur3e_scan_scene(padding)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q = np.array([0.4, -1.2, 1.0, -0.5, 0.3, 0.0])
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), ur, q)
    diagram.GetInputPort("q_measured").FixValue(context, q)
    simulator.Initialize()
    ranges = scanner.GetOutputPort("ranges").Eval(
        scanner.GetMyContextFromRoot(context)
    )
    classes = (
        filt.GetOutputPort("classes")
        .Eval(filt.GetMyContextFromRoot(context))
        .astype(np.uint8)
    )
    theta = laser.beam_angles()
    hit = P_WS[:2] + ranges[:, None] * np.stack(
        [np.cos(theta), np.sin(theta)], axis=1
    )
    on_column = (
        np.abs(np.linalg.norm(hit - COLUMN_XY, axis=1) - COLUMN_R) < 0.005
    )
    finite = np.isfinite(ranges)
    truth = np.where(on_column, OBSTACLE, ROBOT).astype(np.uint8)
    truth[~finite] = INVALID
    assert np.count_nonzero(truth == ROBOT) > 8
    assert np.count_nonzero(truth == OBSTACLE) > 15
    # Beams next to a silhouette (a class change) may differ: the tangent
    # beam; everywhere else the class is exact.
    edge = np.zeros(len(truth), bool)
    change = np.nonzero(np.diff(truth.astype(int)) != 0)[0]
    edge[change] = edge[np.minimum(change + 1, len(edge) - 1)] = True
    np.testing.assert_array_equal(classes[~edge], truth[~edge])
