"""Mesh reading and sampling against Drake's own view of the same files:
the triangles we read (Drake's OBJ reader; trimesh for glTF, turned z-up)
have exactly Drake's convex hull (GetConvexHull), scale included; surface
samples lie on the triangles and cover them."""

import numpy as np
import pytest
from pydrake.geometry import Convex, Mesh
from scipy.spatial import ConvexHull, cKDTree

from closerange.systems.common.mesh_geometry import (
    convex_hull,
    mesh_triangles,
    sample_triangle_surface,
)
from tests.fixtures.third_party_robots import drake_models_dir

FILES = [
    "iiwa_description/meshes/iiwa14/collision/link_3.obj",
    "iiwa_description/meshes/iiwa14/visual/link_6_orange.gltf",
    "ur_description/meshes/wrist1.gltf",
]


@pytest.mark.parametrize("scale", [1.0, (1.2, 0.8, 1.5)])
@pytest.mark.parametrize("name", FILES)
def test_triangles_have_drakes_convex_hull(name, scale):
    path = str(drake_models_dir() / name)
    shape = (
        Mesh(path, scale)
        if np.isscalar(scale)
        else Mesh(path, np.array(scale, float))
    )
    vertices, faces = mesh_triangles(shape)
    ours = vertices[ConvexHull(vertices).vertices]
    drakes, _, _ = convex_hull(shape)
    # The same point sets (each of ours has a Drake hull vertex on it and
    # vice versa).
    assert cKDTree(drakes).query(ours)[0].max() < 1e-9
    assert cKDTree(ours).query(drakes)[0].max() < 1e-9
    # Faces wind outward: the signed volume is positive.
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0


def test_convex_gives_its_hull_triangles():
    path = str(drake_models_dir() / FILES[1])
    vertices, faces = mesh_triangles(Convex(path))
    hull, normals, offsets = convex_hull(Convex(path))
    assert cKDTree(hull).query(vertices)[0].max() < 1e-12
    # Every triangle lies on the hull's boundary (on some face plane).
    centroids = vertices[faces].mean(axis=1)
    gap = (centroids @ normals.T - offsets).max(axis=1)
    assert np.abs(gap).max() < 1e-9


def test_surface_samples_lie_on_and_cover_the_triangles():
    path = str(drake_models_dir() / FILES[0])
    vertices, faces = mesh_triangles(Mesh(path))
    spacing = 0.01
    p, n = sample_triangle_surface(vertices, faces, spacing, seed=3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # On the surface: each sample within 1e-9 of the plane of a triangle
    # whose centroid is within a triangle's size of it.
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    centroids = (a + b + c) / 3
    tree = cKDTree(centroids)
    radius = np.linalg.norm(np.stack([a, b, c]) - centroids, axis=2).max()
    for q in p[:: max(1, len(p) // 300)]:
        k = np.array(tree.query_ball_point(q, radius + 1e-9))
        e1, e2, w = b[k] - a[k], c[k] - a[k], q - a[k]
        normal = np.cross(e1, e2)
        area = np.linalg.norm(normal, axis=1)
        ok = area > 1e-15  # the files hold a few degenerate triangles
        normal = normal[ok] / area[ok, None]
        off_plane = np.abs(np.einsum("ij,ij->i", w[ok], normal))
        assert off_plane.min() < 1e-9
    # Cover: every point of a dense sampling of the surface is within a
    # cube diagonal of a kept sample.
    dense, _ = sample_triangle_surface(vertices, faces, spacing / 4, seed=8)
    assert cKDTree(p).query(dense)[0].max() <= np.sqrt(3) * spacing
    # Thinned: no two kept samples in one spacing cube.
    keys = np.floor(p / spacing).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(p)
