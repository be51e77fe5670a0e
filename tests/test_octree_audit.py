"""OctreeGroundTruthAudit: missed and false-alarm leaves against the
rendered label images, and the timing that pairs a render with the tree
fused from the same capture.

References: a box whose visible face is known analytically (the leaves it
must occupy are counted by hand from its corners), leaves placed by hand in
seen-empty and hidden space; in a running monitor with noise off and the
truth rendered at the cameras' own resolution, the fuser bins exactly the
truth's points (the props with thin legs removed: the Kinect model drops
grazing pixels the renderer shows), so a correctly paired audit finds no
miss while one paired a frame late or early does (the person walks at
1.6 m/s).
"""

import dataclasses

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from closerange.diagrams.close_range_monitor import build
from closerange.diagrams.randomize import object_sdf, write_object_model
from closerange.diagrams.runner import collect_log
from closerange.diagrams.scenario import load_scenario
from closerange.diagrams.scene import load_directives
from closerange.systems.common.config import ConfigError
from closerange.systems.common.model_paths import model_url
from closerange.systems.mapping.obstacle_octree import (
    FREE,
    OCCUPIED,
    LeafGrid,
    ObstacleOctree,
    ObstacleOctreeConfig,
    OctreeSensorConfig,
)
from closerange.systems.mapping.octree_audit import (
    AUDIT_COLUMNS,
    OctreeAuditConfig,
    OctreeGroundTruthAudit,
)
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    ensure_renderer,
)

H = 0.1  # leaf size [m]
# The box: centre (1.5, 0) on the floor, 0.3 x 0.5 x 0.55 m. Its front face
# x = 1.35 faces the camera; every edge of it lies mid-leaf, so the leaves
# it touches are unambiguous: ix 8, iy 7..12, iz 0..5 (the floor clearance
# 0.05 m keeps the bottom leaf, whose face part spans z 0.05-0.1).
BOX_SIZE = (0.3, 0.5, 0.55)


def camera_config(name="cam"):
    # In the world at (0, 0, 0.3) looking along +x, image down = -z (below
    # the box top: only the front face is visible).
    R_WS = RotationMatrix(
        np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    )
    return DepthCameraConfig(
        name=name,
        width=160,
        height=120,
        X_PS=Transform(RigidTransform(R_WS, [0.0, 0.0, 0.3])),
    )


def octree_config():
    return ObstacleOctreeConfig(
        box_min_B=[0.5, -1.0, 0.0],
        box_max_B=[2.5, 1.0, 1.5],
        leaf_size=H,
        update_period=1.0 / 30.0,
        floor_clearance=0.05,
        sensors=[OctreeSensorConfig(name="cam", kind="camera")],
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    import os

    os.environ.setdefault(
        "CLOSERANGE_OBJECT_DIR", str(tmp_path_factory.mktemp("objects"))
    )
    from pydrake.multibody.parsing import (
        AddModel,
        AddWeld,
        ModelDirective,
    )

    directives = [
        ModelDirective(
            add_model=AddModel(name="floor", file=model_url("props/floor.sdf"))
        ),
        ModelDirective(add_weld=AddWeld(parent="world", child="floor::floor")),
        ModelDirective(
            add_model=AddModel(
                name="box",
                file=write_object_model(
                    object_sdf("box", BOX_SIZE, [0.5, 0.5, 0.5, 1])
                ),
            )
        ),
        ModelDirective(
            add_weld=AddWeld(
                parent="world",
                child="box::body",
                X_PC=Transform(RigidTransform([1.5, 0.0, 0.0])),
            )
        ),
    ]
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    load_directives(plant, directives)
    plant.Finalize()
    ensure_renderer(scene_graph)
    audit = builder.AddSystem(
        OctreeGroundTruthAudit(
            plant,
            [camera_config()],
            [],
            octree_config(),
            OctreeAuditConfig(period=0.1, resolution_scale=1.0),
        )
    )
    builder.Connect(
        scene_graph.get_query_output_port(),
        audit.GetInputPort("query_object"),
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    return audit, query, LeafGrid([0.5, -1.0, 0.0], [2.5, 1.0, 1.5], H)


def face_leaves(grid):
    ijk = [(8, iy, iz) for iy in range(7, 13) for iz in range(0, 6)]
    return np.array([np.ravel_multi_index(i, grid.shape) for i in ijk])


def tree_with(grid, obstacle, close_range=None, time=1.0):
    labels = np.full(grid.n_leaves, FREE, np.uint8)
    labels[obstacle] = OCCUPIED
    in_close_range = (
        np.ones(grid.n_leaves, bool) if close_range is None else close_range
    )
    return ObstacleOctree(
        grid,
        RigidTransform(),
        labels,
        in_close_range,
        np.ones(grid.n_leaves, bool),
        np.zeros((1, grid.n_leaves), np.uint8),
        np.zeros(1, int),
        False,
        time,
    )


def counts(audit, truth, tree):
    return dict(zip(AUDIT_COLUMNS, audit.compare(truth, tree)))


def test_truth_leaves_are_the_visible_face(scene):
    audit, query, grid = scene
    truth = audit.render(query, 0.0)
    face = face_leaves(grid)
    result = counts(audit, truth, tree_with(grid, face))
    assert result["truth_leaves"] == len(face) == 36
    assert result["missed_leaves"] == 0
    assert result["false_alarm_leaves"] == 0
    assert result["obstacle_leaves"] == 36


def test_missed_and_isolated_leaves(scene):
    audit, query, grid = scene
    truth = audit.render(query, 0.0)
    face = face_leaves(grid)
    # Three face leaves left out: missed, but each has a neighbour in O(t).
    result = counts(audit, truth, tree_with(grid, face[3:]))
    assert result["missed_leaves"] == 3
    assert result["missed_isolated"] == 0
    # O(t) empty: every face leaf is missed, and isolated.
    result = counts(audit, truth, tree_with(grid, []))
    assert result["missed_leaves"] == result["missed_isolated"] == 36
    # Only half the face in C(t): the other half is no claim of the monitor.
    in_c = np.ones(grid.n_leaves, bool)
    half = face[face % grid.shape[2] < 3]  # iz 0..2
    in_c[half] = False
    result = counts(audit, truth, tree_with(grid, [], close_range=in_c))
    assert result["truth_leaves"] == 36 - len(half) == 18


def test_false_alarms_are_obstacle_leaves_seen_empty(scene):
    audit, query, grid = scene
    truth = audit.render(query, 0.0)
    face = face_leaves(grid)

    def leaf(x, y, z):
        return grid.flat_index_B(np.array([[x, y, z]]))[0]

    seen_empty = leaf(1.05, 0.05, 0.35)  # between the camera and the box
    behind = leaf(1.85, 0.05, 0.35)  # hidden behind the box
    outside_view = leaf(0.65, 0.95, 0.35)  # outside the field of view
    result = counts(
        audit,
        truth,
        tree_with(grid, [*face, seen_empty, behind, outside_view]),
    )
    assert result["false_alarm_leaves"] == 1
    assert result["obstacle_leaves"] == 39


def test_true_closest_point_in_close_range(scene):
    audit, _, grid = scene
    context = audit.CreateDefaultContext()
    in_c = np.zeros(grid.n_leaves, bool)
    inside = grid.flat_index_B(np.array([[1.35, 0.0, 0.25]]))[0]
    in_c[inside] = True
    audit.GetInputPort("octree").FixValue(
        context, tree_with(grid, [inside], close_range=in_c)
    )
    port = audit.GetInputPort("true_closest_points_W")
    output = audit.GetOutputPort("true_closest_in_close_range")
    port.FixValue(context, [0, 0, 0, 1.35, 0.0, 0.25])
    np.testing.assert_array_equal(output.Eval(context), [1.0, OCCUPIED])
    port.FixValue(context, [0, 0, 0, 1.65, 0.0, 0.25])  # a leaf not in C(t)
    np.testing.assert_array_equal(output.Eval(context), [0.0, FREE])
    port.FixValue(context, [0, 0, 0, 9.0, 0.0, 0.25])  # outside the box
    np.testing.assert_array_equal(output.Eval(context), [0.0, 255.0])


def test_bad_configs_name_the_field(scene):
    audit, query, grid = scene
    with pytest.raises(ConfigError, match="period"):
        OctreeAuditConfig(period=-1.0).validate()
    with pytest.raises(ConfigError, match="resolution_scale"):
        OctreeAuditConfig(period=0.1, resolution_scale=0.0).validate()
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.Finalize()
    slow = dataclasses.replace(camera_config(), rate_hz=15.0)
    with pytest.raises(ConfigError, match="15.0 Hz"):
        OctreeGroundTruthAudit(
            plant,
            [slow],
            [],
            octree_config(),
            OctreeAuditConfig(period=0.1),
        )
    with pytest.raises(ConfigError, match="background_instances"):
        OctreeGroundTruthAudit(
            plant,
            [camera_config()],
            [],
            octree_config(),
            OctreeAuditConfig(period=0.1),
        )


class _OneFrameLate(OctreeGroundTruthAudit):
    """A control: pairs a render with the tree fused one frame before the
    one built from its capture (the tree lags the scene)."""

    @staticmethod
    def is_tree_of(tree, truth):
        return tree.time > truth.time - 1e-9


class _OneFrameEarly(OctreeGroundTruthAudit):
    """A control: pairs a render with the tree fused one frame after."""

    @staticmethod
    def is_tree_of(tree, truth):
        return tree.time > truth.time + 1.5 / 30.0


def run_monitor(monkeypatch, audit_class):
    """The monitor with one camera, no lasers, noise off, the truth at the
    camera's resolution, and the person walking across the camera's
    view at 1.6 m/s; returns the final audit totals."""
    import closerange.diagrams.close_range_monitor as monitor

    monkeypatch.setattr(monitor, "OctreeGroundTruthAudit", audit_class)
    _, scenario = load_scenario("close_range_monitor")
    scenario.duration = 0.45
    scenario.cameras = scenario.cameras[:1]
    scenario.cameras[0].noise.enabled = False
    scenario.cameras[0].width, scenario.cameras[0].height = 320, 240
    scenario.lasers = []
    scenario.octree.sensors = [
        s
        for s in scenario.octree.sensors
        if s.name == scenario.cameras[0].name
    ]
    scenario.audit = OctreeAuditConfig(period=0.1, resolution_scale=1.0)
    # Without the props: a Kinect drops grazing pixels (the table's thin
    # legs) that the renderer shows, a sensor limit the audit rightly
    # counts, but not the pairing this test is about.
    props = ("table", "box", "crate", "column")
    scenario.directives = [
        d
        for d in scenario.directives
        if not (d.add_model and d.add_model.name in props)
        and not (d.add_weld and d.add_weld.child.split("::")[0] in props)
    ]
    scenario.ground_truth_obstacles = ["human"]
    keyframes = scenario.human_motion.keyframes
    scenario.human_motion.interpolation = "linear"
    keyframes[:] = keyframes[:2]
    keyframes[0].time, keyframes[1].time = 0.0, 1.0
    # Across the front of the platform (its front edge is at x = 0.6), in
    # the camera's view and the arm's close range.
    keyframes[0].positions.update(human_x=1.1, human_y=0.9, human_yaw=-1.57)
    keyframes[1].positions.update(human_x=1.1, human_y=-0.7, human_yaw=-1.57)
    built = build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(scenario.duration)
    log = collect_log(built, simulator.get_context())
    return dict(zip(AUDIT_COLUMNS, log["leaf_audit"][-1]))


def test_the_audit_pairs_a_render_with_the_tree_of_its_capture(monkeypatch):
    paired = run_monitor(monkeypatch, OctreeGroundTruthAudit)
    assert paired["audits"] >= 3
    assert paired["truth_leaves"] > 50  # the person and the room are seen
    assert paired["missed_leaves"] == 0
    for control in (_OneFrameLate, _OneFrameEarly):
        # A frame off, the walk shows: leaves the person entered.
        assert run_monitor(monkeypatch, control)["missed_leaves"] > 5
