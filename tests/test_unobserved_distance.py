"""ObstacleDistance's blind-spot outputs (``unobserved_distance``,
``unobserved_closest_points_W``, ``blind_spot``) against Drake's signed
distance between every robot geometry and every leaf box of U(t), on the
random scenes of tests/test_obstacle_distance.py."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from closerange.systems.distance.obstacle_distance import ObstacleDistance
from closerange.systems.mapping.obstacle_octree import (
    OCCUPIED,
    ObstacleOctree,
)
from tests.test_obstacle_distance import TOL, build_scene, random_tree


def _unobserved_tree(tree, rng):
    """The same leaves as U(t) (the scene's boxes), and half of them also
    in O(t) so that the two distances differ."""
    n = tree.grid.n_leaves
    unobserved = tree.labels >= OCCUPIED
    labels = tree.labels.copy()
    keep = np.flatnonzero(unobserved)
    labels[keep[rng.random(len(keep)) < 0.5]] = 0  # not in O(t) any more
    return ObstacleOctree(
        tree.grid,
        tree.X_WB,
        labels,
        np.ones(n, bool),
        np.ones(n, bool),
        np.zeros((1, n), np.uint8),
        np.zeros(1, int),
        False,
        0.0,
        unobserved=unobserved,
    )


@pytest.mark.parametrize("seed", range(3))
def test_unobserved_distance_equals_drake_signed_distance(seed):
    rng = np.random.default_rng(10 + seed)
    X_WB = RigidTransform(
        RotationMatrix.MakeZRotation(rng.uniform(-3, 3)),
        [rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0],
    )
    scene_tree = random_tree(rng, X_WB, leaf=0.09, n_leaves=60)
    diagram, plant, scene_graph, context, robot = build_scene(rng, scene_tree)
    tree = _unobserved_tree(scene_tree, rng)
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    system = ObstacleDistance(plant, query.inspector(), [robot])
    sys_context = system.CreateDefaultContext()
    system.GetInputPort("query_object").FixValue(sys_context, query)
    system.GetInputPort("octree").FixValue(sys_context, tree)
    # Reference: every robot geometry against every U(t) leaf box (the
    # scene's world boxes are exactly those leaves).
    world_ids = plant.GetCollisionGeometriesForBody(plant.world_body())
    best = np.inf
    for b in plant.GetBodyIndices(robot):
        for ga in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
            for gb in world_ids:
                r = query.ComputeSignedDistancePairClosestPoints(ga, gb)
                best = min(best, max(r.distance, 0.0))
    got = system.GetOutputPort("unobserved_distance").Eval(sys_context)[0]
    assert got == pytest.approx(best, abs=TOL)
    if best > 0:
        pts = system.GetOutputPort("unobserved_closest_points_W").Eval(
            sys_context
        )
        assert np.linalg.norm(pts[:3] - pts[3:]) == pytest.approx(got, abs=TOL)
    # O(t) holds only some of U(t)'s leaves here: never nearer than U(t).
    d_obstacle = system.GetOutputPort("min_distance").Eval(sys_context)[0]
    assert d_obstacle >= got - TOL
    blind = system.GetOutputPort("blind_spot").Eval(sys_context)[0]
    assert blind == float(got < d_obstacle)
