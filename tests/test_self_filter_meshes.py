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


SCENE = """
directives:
- add_model: {{name: {name}, file: "{url}"}}
- add_weld: {{parent: world, child: {name}::{base}}}
- add_model: {{name: floor, file: package://closerange_models/props/floor.sdf}}
- add_weld: {{parent: world, child: floor::floor}}
- add_model: {{name: crate, file: package://closerange_models/props/crate.sdf}}
- add_weld:
    parent: world
    child: crate::crate
    X_PC: {{translation: [0.5, 0.4, 0.0]}}
"""


def depth_harness(robot, tmp_path, padding, width=160, height=120):
    """FilterHarness of a mesh robot beside a crate, a world-fixed camera
    looking at it (Kinect noise on), and the VTK reference of the padded
    robot (tests/reference/robot_render)."""
    import os

    from closerange.systems.common.model_paths import DRAKE_MODELS_ENV
    from closerange.systems.perception.depth_camera import DepthCameraConfig
    from tests.fixtures.self_filter_scenes import (
        FilterHarness,
        directives_from_yaml,
        look_at,
    )
    from tests.fixtures.third_party_robots import (
        drake_models_dir,
        iiwa14_mesh_collision_urdf,
    )
    from tests.reference.robot_render import PaddedRobotRenderer

    os.environ[DRAKE_MODELS_ENV] = str(drake_models_dir())
    if robot == "iiwa":
        url = "file://" + str(iiwa14_mesh_collision_urdf(tmp_path))
        text = SCENE.format(name="iiwa", url=url, base="base")
        eye, target = [1.6, -1.1, 1.3], [0.0, 0.0, 0.5]
    else:
        text = SCENE.format(
            name="ur3e", url=UR3E_CYLINDERS_URDF, base="ur_base_link"
        )
        eye, target = [1.0, -0.7, 0.8], [0.0, 0.0, 0.3]
    camera = DepthCameraConfig(
        name="cam",
        width=width,
        height=height,
        X_PS=Transform(look_at(eye, target)),
    )
    camera.noise.enabled = True
    config = SelfFilterConfig(robot_model_instances=[robot], padding=padding)
    harness = FilterHarness(
        directives_from_yaml(text), [robot], [camera], config
    )
    reference = PaddedRobotRenderer(
        harness.plant, harness.scene.scene_graph, camera, config
    )
    return harness, reference


@pytest.mark.parametrize("robot", ["iiwa", "ur3e"])
def test_depth_filter_on_mesh_robot_against_label_image(robot, tmp_path):
    """Against the label image: every robot pixel removed (bar a few
    grazing ones), ≥ 99.5 % of valid pixels right; the padded virtual depth
    (padded meshes drawn as polytopes, the base's render cached) equals
    VTK's render of the same padded robot; and every pixel the exact robot
    (padding 0, VTK renders the true meshes) calls robot, the padded filter
    calls robot too."""
    from tests.fixtures.self_filter_scenes import random_free_positions

    harness, reference = depth_harness(robot, tmp_path, 0.02)
    exact, _ = depth_harness(robot, tmp_path, 0.0)
    filt = harness.filters[0]
    classifier = filt.GetSubsystemByName("self_filter_classifier_cam")
    # Every moving link's perception meshes are cast, none rendered.
    assert classifier._moving_meshes is not None
    assert len(classifier._moving[0]) == 0
    rng = np.random.default_rng(4)
    right = valid = missed = robot_px = 0
    for k in range(4):
        q = random_free_positions(harness, robot, rng)
        harness.set_positions({robot: q})
        depth, labels = harness.measure(0, time=k / 30.0, seed=k)
        classes, _ = harness.classify(0, depth, q)
        exact.set_positions({robot: q})
        exact_classes, _ = exact.classify(0, depth, q)
        ok = np.isfinite(depth)
        truth = np.where(
            np.isin(labels, harness.robot_labels), ROBOT, OBSTACLE
        )
        right += np.count_nonzero(ok & (classes == truth))
        valid += np.count_nonzero(ok)
        missed += np.count_nonzero(ok & (truth == ROBOT) & (classes != ROBOT))
        robot_px += np.count_nonzero(ok & (truth == ROBOT))
        assert not np.any((exact_classes == ROBOT) & (classes != ROBOT))
        z = (
            filt.GetOutputPort("virtual_depth_image")
            .Eval(filt.GetMyContextFromRoot(harness.context))
            .data[:, :, 0]
        )
        z_ref = reference.depth(
            q, harness.cameras[0].X_PS.GetDeterministicValue()
        )
        seen, seen_ref = np.isfinite(z), np.isfinite(z_ref)
        # Polytopes render exactly: the same pixels but on silhouettes,
        # the same depth to the depth buffer's resolution.
        assert np.count_nonzero(seen != seen_ref) <= 0.03 * seen_ref.sum()
        both = seen & seen_ref
        assert np.quantile(np.abs(z[both] - z_ref[both]), 0.99) < 1e-3
    assert robot_px > 1000
    assert missed <= 0.002 * robot_px, (missed, robot_px)
    assert right / valid >= 0.995, right / valid
