"""Surface samples lie on the collision shape's surface, with outward unit
normals, and cover it at the requested spacing; meshes are sampled on the
convex hull Drake collides with; an unsupported shape is an error naming
the body and the geometry."""

import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    HalfSpace,
    Mesh,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from scipy.spatial import ConvexHull, cKDTree

from closerange.systems.common.surface_sampling import (
    ConvexPolytope,
    sample_body_surfaces,
    sample_shape_surface,
    shape_covering_radius,
)
from tests.fixtures.third_party_robots import drake_models_dir
from tests.reference.reachability_montecarlo import random_surface_points


def _signed_distance_and_gradient(shape, p):
    """Independent analytic references (distance is only needed ~0)."""
    if isinstance(shape, Sphere):
        r = np.linalg.norm(p, axis=1)
        return r - shape.radius(), p / r[:, None]
    if isinstance(shape, Ellipsoid):
        radii = np.array([shape.a(), shape.b(), shape.c()])
        level = np.sum((p / radii) ** 2, axis=1)
        gradient = p / radii**2
        return level - 1.0, gradient / np.linalg.norm(
            gradient, axis=1, keepdims=True
        )
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        q = np.abs(p) - half
        return np.max(q, axis=1), None
    if isinstance(shape, Cylinder):
        radial = np.linalg.norm(p[:, :2], axis=1) - shape.radius()
        axial = np.abs(p[:, 2]) - shape.length() / 2
        return np.maximum(radial, axial), None
    if isinstance(shape, Capsule):
        z = np.clip(p[:, 2], -shape.length() / 2, shape.length() / 2)
        d = p - np.column_stack([np.zeros((len(p), 2)), z])
        r = np.linalg.norm(d, axis=1)
        return r - shape.radius(), d / r[:, None]
    raise TypeError


SHAPES = [
    Box(0.1, 0.2, 0.3),
    Sphere(0.07),
    Cylinder(0.05, 0.3),
    Capsule(0.04, 0.2),
    Ellipsoid(0.1, 0.2, 0.05),
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: type(s).__name__)
def test_points_on_surface_with_outward_normals(shape):
    p, n = sample_shape_surface(shape, 0.02)
    distance, gradient = _signed_distance_and_gradient(shape, p)
    np.testing.assert_allclose(distance, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    if gradient is not None:
        np.testing.assert_allclose(n, gradient, atol=1e-9)
    # Outward: moving a little along the normal leaves the shape.
    outside, _ = _signed_distance_and_gradient(shape, p + 1e-3 * n)
    assert np.all(outside > 0)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: type(s).__name__)
def test_coverage_every_surface_point_near_a_sample(shape):
    spacing = 0.02
    p, _ = sample_shape_surface(shape, spacing)
    # Dense reference samples of the same surface at a quarter spacing.
    dense, _ = sample_shape_surface(shape, spacing / 4)
    gaps, _ = cKDTree(p).query(dense)
    # A grid of spacing s leaves every point within s/sqrt(2) of a sample;
    # curved faces and ring seams stretch that a little: allow s.
    assert gaps.max() <= spacing


def _mesh_files():
    folder = drake_models_dir() / "iiwa_description/meshes/iiwa14/collision"
    return [folder / f"link_{n}.obj" for n in (0, 3, 7)]


def _hull_planes(path):
    """The convex hull of the OBJ's own vertices (read here, with SciPy's
    Qhull), as outward planes (normals (F, 3), offsets (F,))."""
    vertices = np.array(
        [
            [float(v) for v in line.split()[1:4]]
            for line in path.read_text().splitlines()
            if line.startswith("v ")
        ]
    )
    hull = ConvexHull(vertices)
    return hull.equations[:, :3], -hull.equations[:, 3]


@pytest.mark.parametrize("kind", [Mesh, Convex])
def test_mesh_samples_lie_on_the_convex_hull_with_outward_normals(kind):
    for path in _mesh_files():
        shape = kind(str(path))
        p, n = sample_shape_surface(shape, 0.02)
        normals, offsets = _hull_planes(path)
        # On the hull: inside every plane, on one of them.
        gap = offsets[None, :] - p @ normals.T
        assert np.all(gap >= -1e-9)
        np.testing.assert_allclose(gap.min(axis=1), 0.0, atol=1e-9)
        # The normal is that of a supporting plane through the sample
        # (what the inward covering balls need): every hull vertex lies
        # behind it.
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
        corners = ConvexPolytope(shape).triangles.reshape(-1, 3)
        behind = (
            np.einsum("ij,kj->ik", n, corners) - np.sum(n * p, axis=1)[:, None]
        )
        assert behind.max() <= 1e-9
        # About one sample per 0.02 m cube: the hull's area / spacing^2.
        area = ConvexHull(corners).area
        assert 0.5 < len(p) * 0.02**2 / area < 3.0


@pytest.mark.parametrize("spacing", [0.03, 0.015])
def test_mesh_covering_radius_bounds_random_surface_points(spacing):
    # The bound holds for 100 000 random points on the hull (drawn by the
    # Monte Carlo module from Drake's hull), and is tight: the farthest of
    # them is within 15 % of it.
    rng = np.random.default_rng(1)
    for path in _mesh_files():
        shape = Mesh(str(path))
        p, _ = sample_shape_surface(shape, spacing)
        h = shape_covering_radius(shape, spacing)
        y = random_surface_points(shape, 100000, rng)
        gap, _ = cKDTree(p).query(y)
        assert gap.max() <= h
        assert gap.max() > 0.85 * h
        assert h < 1.2 * spacing


def test_bad_spacing_and_shapes_are_errors():
    with pytest.raises(ValueError, match="spacing"):
        sample_shape_surface(Sphere(0.1), 0.0)
    with pytest.raises(TypeError, match="HalfSpace"):
        sample_shape_surface(HalfSpace(), 0.1)


def test_body_surfaces_name_the_body_and_geometry_of_an_unsupported_shape():
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    instance = plant.AddModelInstance("robot")
    body = plant.AddRigidBody(
        "link_a",
        instance,
        SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1)),
    )
    friction = CoulombFriction(0.5, 0.5)
    plant.RegisterCollisionGeometry(
        body, RigidTransform(), Sphere(0.05), "ball", friction
    )
    plant.RegisterCollisionGeometry(
        body, RigidTransform(), HalfSpace(), "ground_plane", friction
    )
    plant.Finalize()
    with pytest.raises(ValueError) as error:
        sample_body_surfaces(
            plant, scene_graph.model_inspector(), [instance], 0.02
        )
    message = str(error.value)
    assert "'link_a'" in message and "ground_plane'" in message
    assert "HalfSpace" in message
